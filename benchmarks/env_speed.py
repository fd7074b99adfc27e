"""Env steps per second of every follow-env id, as ratios to gymnasium references in this run.

The machines are shared and noisy, so absolute numbers mean little: each figure is measured
in the same process as ``CartPole-v1`` and ``BipedalWalker-v3`` and printed as a ratio to them.
Targets (issue 2): the default id at >= 2x BipedalWalker-v3's steps/s, and
``gymnasium.make_vec(..., vectorization_mode="async")`` with 2 workers >= 1.6x one env.

The async figure is printed against one env stepped in this process and against the same
async vector env with 1 worker, and next to the *ceiling*: the ratio that a stand-in env
whose step is plain Python work of the same cost (calibrated here, empty ``info``) reaches
through the same ``make_vec`` call. The ceiling is what inter-process round trips and the
worker wake-ups cost on this machine, whatever the env does.

Usage::

    python benchmarks/env_speed.py            # ~1.5 minutes
    python benchmarks/env_speed.py --seconds 5 --ids FollowEnv/PersonFollow-v0
    python benchmarks/env_speed.py --breakdown --ceiling-curve   # + where a step's time goes
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import follow_env

BUSY_ID = "FollowEnvBench/Busy-v0"


class BusyEnv(gym.Env):
    """A stand-in env whose step is ``work`` iterations of plain Python arithmetic."""

    def __init__(self, work: int = 1000, n_obs: int = 30) -> None:
        self.work = int(work)
        self.observation_space = spaces.Box(-1.0, 1.0, (n_obs,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self._obs = np.zeros(n_obs, dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._obs.copy(), {}

    def step(self, action):
        acc = 0.0
        for i in range(self.work):
            acc += i * 1e-9
        self._obs[0] = acc % 1.0
        return self._obs.copy(), 0.0, False, False, {}


def steps_per_second(env_id: str, seconds: float, **kwargs) -> float:
    """Random-action steps/s of one env over ``seconds`` of wall time (resets included)."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(256)]
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(actions[n % 256])
        n += 1
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return n / elapsed


def vector_steps_per_second(env_id: str, seconds: float, n_envs: int, mode: str,
                            **kwargs) -> float:
    """Env steps/s (summed over sub-envs) of ``gymnasium.make_vec`` (autoreset included)."""
    envs = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode=mode, **kwargs)
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(64)]
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        envs.step(actions[(n // n_envs) % 64])
        n += n_envs
    elapsed = time.perf_counter() - start
    envs.close()
    return n / elapsed


def step_breakdown(env_id: str, n_steps: int) -> tuple[float, dict[str, float]]:
    """Mean wall time of one env step [us] and of its parts [us], random actions.

    The parts are timed by wrapping the env's world, sensors, controller and oracle calls in
    this process (each wrapper adds well under a microsecond).
    """
    import follow_env.envs.person_follow as person_follow

    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(256)]
    totals: dict[str, float] = {}

    def timed(name, function):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            result = function(*args, **kwargs)
            totals[name] = totals.get(name, 0.0) + time.perf_counter() - start
            return result
        return wrapper

    controller, template = env.controller, env.template
    controller.perceive = timed("controller: perceive (1001, 1002)", controller.perceive)
    controller.act = timed("controller: act (1003-1005)", controller.act)
    env.sensors.read = timed("sensors: lidar, camera, odometry", env.sensors.read)
    object.__setattr__(template, "from_vector",  # GainCurves is frozen
                       timed("action -> curves (from_vector)", template.from_vector))
    env._observe = timed("observation vector", env._observe)
    oracle = person_follow.oracle
    person_follow.oracle = timed("oracle clearance (reward, metrics)", oracle)
    try:
        world = None
        start = time.perf_counter()
        for n in range(n_steps):
            if env.world is not world:  # a new world every episode
                world = env.world
                world.step = timed("world: pymunk steps, wheel loops", world.step)
                world.snapshot = timed("world: snapshot", world.snapshot)
            _, _, terminated, truncated, _ = env.step(actions[n % 256])
            if terminated or truncated:
                env.reset()
        total = time.perf_counter() - start
    finally:
        person_follow.oracle = oracle
    parts = {name: seconds / n_steps * 1e6 for name, seconds in totals.items()}
    return total / n_steps * 1e6, parts


def calibrate_busy(target_sps: float, seconds: float) -> int:
    """Work count giving the stand-in env about ``target_sps`` steps/s in this process."""
    work = 1000
    for _ in range(3):
        sps = steps_per_second(BUSY_ID, seconds / 4, work=work)
        work = max(1, round(work * sps / target_sps))
    return work


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0,
                        help="Wall time per measurement [s] (default: 4).")
    parser.add_argument("--ids", nargs="*", default=list(follow_env.ENV_IDS),
                        help="Env ids to measure (default: every registered follow-env id).")
    parser.add_argument("--no-vector", action="store_true",
                        help="Skip the make_vec async measurement.")
    parser.add_argument("--breakdown", action="store_true",
                        help="Also print where the time of one step of the first id goes.")
    parser.add_argument("--ceiling-curve", action="store_true",
                        help="Also print the 2-worker async ratio of stand-in envs whose step "
                             "costs 60 us to 4 ms (what this machine allows any env).")
    args = parser.parse_args(argv)
    if BUSY_ID not in gym.registry:
        gym.register(BUSY_ID, entry_point=BusyEnv)

    cartpole = steps_per_second("CartPole-v1", args.seconds)
    walker = steps_per_second("BipedalWalker-v3", args.seconds)
    print(f"{'env':34s} {'steps/s':>10s} {'/CartPole':>10s} {'/BipedalWalker':>15s}")
    print(f"{'CartPole-v1':34s} {cartpole:10.0f} {1.0:10.3f} {cartpole / walker:15.2f}")
    print(f"{'BipedalWalker-v3':34s} {walker:10.0f} {walker / cartpole:10.3f} {1.0:15.2f}")
    results = {}
    for env_id in args.ids:
        sps = steps_per_second(env_id, args.seconds)
        results[env_id] = sps
        print(f"{env_id:34s} {sps:10.0f} {sps / cartpole:10.3f} {sps / walker:15.2f}")
    if not args.no_vector:
        env_id = args.ids[0]
        single = steps_per_second(env_id, args.seconds)
        one = vector_steps_per_second(env_id, args.seconds, 1, "async")
        two = vector_steps_per_second(env_id, args.seconds, 2, "async")
        work = calibrate_busy(single, args.seconds)
        busy_single = steps_per_second(BUSY_ID, args.seconds, work=work)
        busy_two = vector_steps_per_second(BUSY_ID, args.seconds, 2, "async", work=work)
        print(f"\nmake_vec(vectorization_mode='async') of {env_id}:")
        print(f"  one env in this process {single:8.0f} steps/s")
        print(f"  async, 1 worker         {one:8.0f} steps/s")
        print(f"  async, 2 workers        {two:8.0f} steps/s   {two / single:.2f}x one env, "
              f"{two / one:.2f}x 1 worker")
        print(f"  ceiling: a plain-Python env of the same step cost ({busy_single:.0f} "
              f"steps/s) reaches {busy_two / busy_single:.2f}x one env with 2 async workers")
    if args.ceiling_curve:
        print("\nstand-in env, plain-Python step of a given cost, make_vec async 2 workers:")
        for micros in (60, 225, 500, 1000, 2000, 4000):
            work = calibrate_busy(1e6 / micros, args.seconds)
            single = steps_per_second(BUSY_ID, args.seconds, work=work)
            two = vector_steps_per_second(BUSY_ID, args.seconds, 2, "async", work=work)
            print(f"  step {1e6 / single:6.0f} us: {two / single:.2f}x one env")
    if args.breakdown:
        total, parts = step_breakdown(args.ids[0], max(2000, int(2000 * args.seconds)))
        print(f"\none step of {args.ids[0]}: {total:.0f} us")
        for name, micros in sorted(parts.items(), key=lambda item: -item[1]):
            print(f"  {name:40s} {micros:6.1f} us  {micros / total:5.1%}")
        rest = total - sum(parts.values())
        print(f"  {'env bookkeeping (reward, info, log)':40s} {rest:6.1f} us  {rest / total:5.1%}")
    print(f"\ncores: {os.cpu_count()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
