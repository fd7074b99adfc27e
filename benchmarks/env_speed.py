"""Env steps per second of every follow-env id, as ratios to gymnasium references in this run.

The machines are shared and noisy, so absolute numbers mean little: each figure is measured
in the same process as ``CartPole-v1`` and ``BipedalWalker-v3`` and printed as a ratio to them,
by wall time and by the CPU time of this thread (``/BipedalWalker (CPU)``: the ratio that the
load of other jobs on the machine moves least).

What it prints:

* the single env of every id (``gym.make``: the batch of one);
* the native vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``) of the
  first id for N = 1, 8, 64, 256 sub-envs: aggregate steps/s (summed over sub-envs, autoresets
  included), each row as a ratio to BipedalWalker-v3 run right before and after it (the load
  moves within a run; the last column is that reference's steps/s), and the resident memory
  each sub-env adds (measured in fresh subprocesses);
* ``--breakdown``: where the time of one batched step goes (N = 64), measured by wrapping the
  parts of the real step in this process;
* ``--physics-floor``: pymunk's own ``Space.step`` per world and control period, against the
  per-sub-env budget that the N = 64 target leaves, and the time a real step spends inside
  compiled calls (the project's kernels, pymunk, RVO2) at N = 64 and N = 1 against the
  budgets of both targets: what is left for the Python and numpy around them;
* ``--async``: ``make_vec(..., "async")`` with 1 and 2 workers against one env, next to the
  ceiling a stand-in env of the same step cost reaches (``--ceiling-curve``: by step cost).

Targets: the native vector env at N = 64 >= 8x BipedalWalker-v3's steps/s on one core; at
N = 1 no slower than the single env before the batching (its float path: 0.56x
BipedalWalker-v3).

Usage::

    python benchmarks/env_speed.py            # ~2 minutes
    python benchmarks/env_speed.py --seconds 5 --ids FollowEnv/PersonFollow-v0 --breakdown
    python benchmarks/env_speed.py --async --ceiling-curve
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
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


def steps_per_second(env_id: str, seconds: float, cpu: bool = False, **kwargs) -> float:
    """Random-action steps/s of one env over ``seconds`` of wall time (resets included); per
    second of this thread's CPU time instead with ``cpu``."""
    wall, per_cpu = rates(env_id, seconds, **kwargs)
    return per_cpu if cpu else wall


def rates(env_id: str, seconds: float, **kwargs) -> tuple[float, float]:
    """Random-action steps/s of one env over ``seconds`` of wall time (resets included), per
    second of wall time and per second of this thread's CPU time."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(256)]
    n, start, cpu_start = 0, time.perf_counter(), time.thread_time()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(actions[n % 256])
        n += 1
        if terminated or truncated:
            env.reset()
    wall, cpu = time.perf_counter() - start, time.thread_time() - cpu_start
    env.close()
    return n / wall, n / cpu


def bracketed(measure, seconds: float) -> tuple[float, float, float, float]:
    """``measure()`` -> (wall, CPU) steps/s, with BipedalWalker-v3 run for ``seconds / 2``
    right before and right after it: ``(wall, cpu, walker_wall, walker_cpu)``, the walker's
    the mean of the two runs (the load of a shared machine moves between the lines of one
    table; the reference next to each measurement moves with it)."""
    before = rates("BipedalWalker-v3", seconds / 2)
    wall, cpu = measure()
    after = rates("BipedalWalker-v3", seconds / 2)
    return wall, cpu, 0.5 * (before[0] + after[0]), 0.5 * (before[1] + after[1])


def vector_steps_per_second(env_id: str, seconds: float, n_envs: int, mode: str,
                            **kwargs) -> tuple[float, float]:
    """Env steps/s (summed over sub-envs) of ``gymnasium.make_vec`` (autoreset included):
    per second of wall time and per second of this thread's CPU time."""
    envs = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode=mode, **kwargs)
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(64)]
    n, start, cpu_start = 0, time.perf_counter(), time.thread_time()
    while time.perf_counter() - start < seconds:
        envs.step(actions[(n // n_envs) % 64])
        n += n_envs
    elapsed, cpu = time.perf_counter() - start, time.thread_time() - cpu_start
    envs.close()
    return n / elapsed, n / cpu


def native_steps_per_second(env_id: str, seconds: float, n_envs: int,
                            **kwargs) -> tuple[float, float]:
    """Aggregate env steps/s of the native vector env with ``n_envs`` sub-envs (wall, CPU)."""
    return vector_steps_per_second(env_id, seconds, n_envs, "vector_entry_point", **kwargs)


RSS_PROBE = """
import gymnasium as gym, numpy as np, follow_env, sys
n = int(sys.argv[1])
envs = gym.make_vec(sys.argv[2], num_envs=n, vectorization_mode="vector_entry_point")
envs.reset(seed=0)
for _ in range(50):
    envs.step(envs.action_space.sample())
for line in open("/proc/self/status"):
    if line.startswith("VmRSS:"):
        print(int(line.split()[1]))
"""


def rss_kib(env_id: str, n_envs: int) -> int:
    """Resident memory [KiB] of a fresh process holding a native vector env of ``n_envs``."""
    out = subprocess.run([sys.executable, "-c", RSS_PROBE, str(n_envs), env_id],
                         capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


def step_breakdown(env_id: str, n_envs: int, n_steps: int) -> tuple[float, dict[str, float]]:
    """Mean wall time of one batched step [us] and of its parts [us], random actions.

    The parts are the real step's calls, each wrapped in a timer in this process (a wrapper
    adds well under a microsecond per call, paid once per batch).
    """
    import follow_env.envs.core as core_module

    envs = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(64)]
    core = envs.unwrapped.episodes
    totals: dict[str, float] = {}

    def timed(name, function):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            result = function(*args, **kwargs)
            totals[name] = totals.get(name, 0.0) + time.perf_counter() - start
            return result
        return wrapper

    controller, template = core.controller, core.template
    controller.perceive = timed("controller: perceive (1001, 1002)", controller.perceive)
    controller.act = timed("controller: act (1003-1005)", controller.act)
    core.sensors.read = timed("sensors: lidar, camera, odometry", core.sensors.read)
    object.__setattr__(template, "params_from_vectors",  # GainCurves is frozen
                       timed("actions -> curve parameters", template.params_from_vectors))
    core._observe = timed("observation vectors", core._observe)
    core.world.step = timed("world: wheel loops, pymunk steps", core.world.step)
    core.world.snapshot = timed("world: snapshot", core.world.snapshot)
    core.begin = timed("episode starts (new worlds)", core.begin)
    core.pick_scenario = timed("episode starts (new scenarios)", core.pick_scenario)
    oracle = core_module.oracle
    core_module.oracle = timed("oracle clearance (reward, metrics)", oracle)
    try:
        start = time.perf_counter()
        for k in range(n_steps):
            envs.step(actions[k % 64])
        total = time.perf_counter() - start
    finally:
        core_module.oracle = oracle
        envs.close()
    parts = {name: seconds / n_steps * 1e6 for name, seconds in totals.items()}
    return total / n_steps * 1e6, parts


def calibrate_busy(target_sps: float, seconds: float) -> int:
    """Work count giving the stand-in env about ``target_sps`` steps/s in this process."""
    work = 1000
    for _ in range(3):
        sps = steps_per_second(BUSY_ID, seconds / 4, work=work)
        work = max(1, round(work * sps / target_sps))
    return work


COMPILED_MODULES = ("follow_env.", "pymunk", "pyrvo")
"""Modules whose builtins are compiled code: the project's extensions, pymunk's cffi library
and RVO2's binding (numpy's calls count with the Python around them)."""


class CompiledTimer:
    """A ``sys.setprofile`` hook that sums the time of each outermost call of a builtin of
    :data:`COMPILED_MODULES` (a compiled call that calls back into Python and on into more
    compiled calls counts once, with all it called) and counts every Python and builtin call.

    Attributes:
        totals: seconds per compiled function, keyed ``module.name`` (the module's last part).
        calls: Python and builtin calls seen.
    """

    def __init__(self, clock=time.perf_counter) -> None:
        self.clock = clock
        self.totals: dict[str, float] = {}
        self.calls = 0
        self._open: tuple = ()  # the outermost compiled call running: (function, start)

    def __call__(self, frame, event: str, arg) -> None:
        if event == "call":
            self.calls += 1
        elif event == "c_call":
            self.calls += 1
            module = getattr(arg, "__module__", None) or ""
            if not self._open and module.startswith(COMPILED_MODULES):
                self._open = (arg, self.clock())
        elif event in ("c_return", "c_exception") and self._open and self._open[0] is arg:
            name = f"{arg.__module__.rpartition('.')[2]}.{arg.__name__}"
            self.totals[name] = self.totals.get(name, 0.0) + self.clock() - self._open[1]
            self._open = ()


def compiled_floor(env_id: str, n_envs: int, n_steps: int
                   ) -> tuple[dict[str, float], float, float]:
    """The time of real batched steps spent inside compiled calls, per sub-env step [us].

    Plays ``n_steps`` random-action steps of the native vector env of ``n_envs`` under a
    :class:`CompiledTimer`. The hook slows the Python around the calls, not the calls, so the
    whole step is timed again without it.

    Returns:
        ``(per_call, step, calls)``: per compiled function (``module.name``) its time per
        sub-env step [us], the whole step per sub-env without the hook [us] (wall time), and
        the Python and builtin calls per batched step.
    """
    envs = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(64)]
    for k in range(20):  # past the first steps' one-off work
        envs.step(actions[k % 64])
    timer = CompiledTimer()
    sys.setprofile(timer)
    try:
        for k in range(n_steps):
            envs.step(actions[k % 64])
    finally:
        sys.setprofile(None)
    start = time.perf_counter()
    for k in range(n_steps):
        envs.step(actions[k % 64])
    step = (time.perf_counter() - start) / n_steps / n_envs * 1e6
    envs.close()
    per_call = {name: seconds / n_steps / n_envs * 1e6 for name, seconds in timer.totals.items()}
    return per_call, step, timer.calls / n_steps


def physics_floor(n: int, periods: int, dt: float = 0.05) -> float:
    """CPU time [us] per world per control period ``dt`` [s] of pymunk's own ``Space.step``
    alone, on ``n`` worlds of the scenario families in turn (the worlds the env builds, at
    the world's physics rate): the part of a batched step that no design of this project can
    remove while the physics is pymunk."""
    from follow_env.controller.robot import HeadConfig, RobotConfig
    from follow_env.scenarios import FAMILIES, generate
    from follow_env.world import WorldBatch, WorldConfig

    config = WorldConfig()
    batch = WorldBatch(RobotConfig(head=HeadConfig(dof=2)), config, n)
    names = sorted(FAMILIES)
    for j in range(n):
        batch.reset(j, generate(names[j % len(names)], j // len(names), 0.5))
    steps = max(1, math.ceil(dt * config.physics_rate - 1e-9))
    spaces = [world.space for world in batch.worlds]
    for space in spaces:
        space.step(dt / steps)  # pymunk's first step checks the bodies
    start = time.thread_time()
    for _ in range(periods):
        for space in spaces:
            for _ in range(steps):
                space.step(dt / steps)
    return (time.thread_time() - start) / periods / n * 1e6


def print_compiled_floor(env_id: str, n_steps: int) -> None:
    """Print :func:`compiled_floor` at N = 64 and N = 1 against what the targets allow
    (BipedalWalker-v3 run right before and after each, by wall time like the floor)."""
    targets = ((64, 8.0, "the N = 64 target (8x BipedalWalker-v3)"),
               (1, 0.56, "the N = 1 target (0.56x BipedalWalker-v3, the float path before "
                         "the batching)"))
    for n, ratio, target in targets:
        before, _ = rates("BipedalWalker-v3", 1.0)
        per_call, step, calls = compiled_floor(env_id, n, n_steps if n > 1 else 5 * n_steps)
        after, _ = rates("BipedalWalker-v3", 1.0)
        budget = 1e6 / (ratio * 0.5 * (before + after))
        compiled = sum(per_call.values())
        print(f"\ncompiled calls of a batched step, N = {n} (us per sub-env step, wall time; "
              f"{target} allows {budget:.1f} us):")
        shown = sorted(per_call.items(), key=lambda item: -item[1])
        for name, micros in shown[:8]:
            print(f"  {name:40s} {micros:8.2f} us  {micros / budget:5.0%} of the budget")
        rest = sum(micros for _, micros in shown[8:])
        print(f"  {f'{len(shown) - 8} other compiled functions':40s} {rest:8.2f} us  "
              f"{rest / budget:5.0%} of the budget")
        print(f"  {'all compiled calls':40s} {compiled:8.2f} us  {compiled / budget:5.0%} of "
              f"the budget")
        print(f"  the whole step {step:.1f} us: {step - compiled:.1f} us in Python and numpy "
              f"({calls:.0f} Python and builtin calls per batched step)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0,
                        help="Wall time per measurement [s] (default: 4).")
    parser.add_argument("--ids", nargs="*", default=list(follow_env.ENV_IDS),
                        help="Env ids to measure (default: every registered follow-env id).")
    parser.add_argument("--sizes", nargs="*", type=int, default=[1, 8, 64, 256],
                        help="Native vector env sizes (default: 1 8 64 256).")
    parser.add_argument("--no-memory", action="store_true",
                        help="Skip the per-sub-env memory probe.")
    parser.add_argument("--breakdown", action="store_true",
                        help="Also print where the time of one batched step (N = 64) goes.")
    parser.add_argument("--async", dest="async_", action="store_true",
                        help="Also measure make_vec(vectorization_mode='async').")
    parser.add_argument("--physics-floor", action="store_true",
                        help="Also print pymunk's own Space.step time per world and period "
                             "and the time inside all compiled calls of a step (N = 64 and "
                             "N = 1) against the budgets of the targets.")
    parser.add_argument("--ceiling-curve", action="store_true",
                        help="Also print the 2-worker async ratio of stand-in envs whose step "
                             "costs 60 us to 4 ms (what this machine allows any env).")
    args = parser.parse_args(argv)
    if BUSY_ID not in gym.registry:
        gym.register(BUSY_ID, entry_point=BusyEnv)

    cartpole = steps_per_second("CartPole-v1", args.seconds)
    walker = steps_per_second("BipedalWalker-v3", args.seconds)
    print(f"{'env':40s} {'steps/s':>10s} {'/CartPole':>10s} {'/BipedalWalker':>15s}")
    print(f"{'CartPole-v1':40s} {cartpole:10.0f} {1.0:10.3f} {cartpole / walker:15.2f}")
    print(f"{'BipedalWalker-v3':40s} {walker:10.0f} {walker / cartpole:10.3f} {1.0:15.2f}")
    single = {}
    for env_id in args.ids:
        sps = steps_per_second(env_id, args.seconds)
        single[env_id] = sps
        print(f"{env_id:40s} {sps:10.0f} {sps / cartpole:10.3f} {sps / walker:15.2f}")

    env_id = args.ids[0]
    print(f"\nnative vector env of {env_id} (one process, one core; each row against "
          "BipedalWalker-v3 run just before and after it):")
    print(f"  {'N':>5s} {'steps/s':>10s} {'/BipedalWalker':>15s} {'/single env':>12s} "
          f"{'us/step/sub-env':>16s} {'/BipedalWalker (CPU)':>21s} {'BipedalWalker':>14s}")
    for n in args.sizes:
        sps, cpu_sps, ref, ref_cpu = bracketed(
            lambda n=n: native_steps_per_second(env_id, args.seconds, n), args.seconds)
        print(f"  {n:5d} {sps:10.0f} {sps / ref:15.2f} {sps / single[env_id]:12.2f} "
              f"{1e6 / sps:16.1f} {cpu_sps / ref_cpu:21.2f} {ref:14.0f}")
    if not args.no_memory and len(args.sizes) > 1:
        lo, hi = min(args.sizes), max(args.sizes)
        small, large = rss_kib(env_id, lo), rss_kib(env_id, hi)
        print(f"  resident memory: {small / 1024:.0f} MiB with N = {lo}, {large / 1024:.0f} MiB "
              f"with N = {hi}: {(large - small) / (hi - lo):.0f} KiB per sub-env")

    if args.breakdown:
        total, parts = step_breakdown(env_id, 64, max(100, int(100 * args.seconds)))
        print(f"\none step of the native vector env, N = 64: {total:.0f} us "
              f"({total / 64:.1f} us per sub-env)")
        for name, micros in sorted(parts.items(), key=lambda item: -item[1]):
            print(f"  {name:40s} {micros:8.1f} us  {micros / total:5.1%}")
        rest = total - sum(parts.values())
        print(f"  {'env bookkeeping (reward, info, log)':40s} {rest:8.1f} us  "
              f"{rest / total:5.1%}")

    if args.physics_floor:  # both in CPU time of this thread: the load of others cancels
        floor = physics_floor(64, max(50, int(25 * args.seconds)))
        _, walker_cpu = rates("BipedalWalker-v3", args.seconds)
        budget = 1e6 / (8.0 * walker_cpu)
        print(f"\npymunk Space.step alone, 64 worlds: {floor:.1f} us per world per 50 ms "
              f"period; the N = 64 target (8x BipedalWalker-v3) allows {budget:.1f} us per "
              f"sub-env step in all: the physics alone is {floor / budget:.0%} of it")
        print_compiled_floor(env_id, max(100, int(100 * args.seconds)))

    if args.async_:
        one_env = single[env_id]
        one, _ = vector_steps_per_second(env_id, args.seconds, 1, "async")
        two, _ = vector_steps_per_second(env_id, args.seconds, 2, "async")
        work = calibrate_busy(one_env, args.seconds)
        busy_single = steps_per_second(BUSY_ID, args.seconds, work=work)
        busy_two, _ = vector_steps_per_second(BUSY_ID, args.seconds, 2, "async", work=work)
        print(f"\nmake_vec(vectorization_mode='async') of {env_id}:")
        print(f"  one env in this process {one_env:8.0f} steps/s")
        print(f"  async, 1 worker         {one:8.0f} steps/s")
        print(f"  async, 2 workers        {two:8.0f} steps/s   {two / one_env:.2f}x one env, "
              f"{two / one:.2f}x 1 worker")
        print(f"  ceiling: a plain-Python env of the same step cost ({busy_single:.0f} "
              f"steps/s) reaches {busy_two / busy_single:.2f}x one env with 2 async workers")
    if args.ceiling_curve:
        print("\nstand-in env, plain-Python step of a given cost, make_vec async 2 workers:")
        for micros in (60, 225, 500, 1000, 2000, 4000):
            work = calibrate_busy(1e6 / micros, args.seconds)
            one_env = steps_per_second(BUSY_ID, args.seconds, work=work)
            two, _ = vector_steps_per_second(BUSY_ID, args.seconds, 2, "async", work=work)
            print(f"  step {1e6 / one_env:6.0f} us: {two / one_env:.2f}x one env")
    print(f"\ncores: {os.cpu_count()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
