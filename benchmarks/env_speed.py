"""Env steps per second of every follow-env id, as ratios to gymnasium references in this run.

The machines are shared and noisy, so absolute numbers mean little: each figure is measured
in the same process as ``CartPole-v1`` and ``BipedalWalker-v3`` and printed as a ratio to them.
Targets (issue 2): the default id at >= 2x BipedalWalker-v3's steps/s, and
``gymnasium.make_vec(..., vectorization_mode="async")`` with 2 workers >= 1.6x one env.

Usage::

    python benchmarks/env_speed.py            # ~1 minute
    python benchmarks/env_speed.py --seconds 5 --ids FollowEnv/PersonFollow-v0
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym

import follow_env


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


def vector_steps_per_second(env_id: str, seconds: float, n_envs: int, mode: str) -> float:
    """Env steps/s (summed over sub-envs) of ``gymnasium.make_vec``."""
    envs = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode=mode)
    envs.reset(seed=0)
    envs.action_space.seed(0)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        envs.step(envs.action_space.sample())
        n += n_envs
    elapsed = time.perf_counter() - start
    envs.close()
    return n / elapsed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0,
                        help="Wall time per measurement [s] (default: 4).")
    parser.add_argument("--ids", nargs="*", default=list(follow_env.ENV_IDS),
                        help="Env ids to measure (default: every registered follow-env id).")
    parser.add_argument("--no-vector", action="store_true",
                        help="Skip the make_vec async measurement.")
    args = parser.parse_args(argv)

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
        single = vector_steps_per_second(env_id, args.seconds, 1, "sync")
        double = vector_steps_per_second(env_id, args.seconds, 2, "async")
        print(f"\nmake_vec {env_id}: 1 env (sync) {single:.0f} steps/s, "
              f"2 envs (async) {double:.0f} steps/s, ratio {double / single:.2f}x")
    print(f"\ncores: {os.cpu_count()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
