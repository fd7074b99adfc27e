"""PPO training steps/s on the native vector env, next to SB3's ceiling on this machine.

The ceiling is SB3 PPO on a zero-cost ``VecEnv`` with the same observation and action shapes
and the same number of sub-envs: what learning alone (rollout bookkeeping, the policy's
forward passes, the gradient epochs) costs here, whatever the env. Both runs use the PPO
settings of ``configs/train/ppo.yaml`` (n_steps, batch size, epochs, network) and one torch
thread, in this process, one after the other; the ratio is the figure. ``--processes K``
adds a row per N with the sub-envs split over K worker processes
(:class:`tuning.vec_env.SubprocFollowVecEnv`, ``follow-train --set processes=K``).
``--config`` takes n_steps, batch size, epochs and network from another train config (e.g.
``configs/train/ppo_scale.yaml``).

Usage::

    python benchmarks/ppo_speed.py                 # N = 64, 3 rollouts each (~2 minutes)
    python benchmarks/ppo_speed.py --n-envs 8 32 64 --rollouts 2
    python benchmarks/ppo_speed.py --config configs/train/ppo_scale.yaml --processes 2
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from follow_env.config import read_yaml
from tuning.train.config import config_from_mapping
from tuning.train.model import algo_options
from tuning.vec_env import FollowVecEnv, SubprocFollowVecEnv

ENV_ID = "FollowEnv/PersonFollow-v0"


class ZeroCostVecEnv(VecEnv):
    """A VecEnv whose step costs nothing: constant observations, reward 0, episodes of 600."""

    def __init__(self, num_envs: int, observation_space: spaces.Box,
                 action_space: spaces.Box) -> None:
        self._obs = np.zeros((num_envs, *observation_space.shape), dtype=np.float32)
        self._t = 0
        self.render_mode = None
        super().__init__(num_envs, observation_space, action_space)

    def reset(self):
        return self._obs.copy()

    def step_async(self, actions):
        pass

    def step_wait(self):
        self._t += 1
        done = np.full(self.num_envs, self._t % 600 == 0)
        infos = [{"terminal_observation": self._obs[0]} if d else {} for d in done]
        return self._obs.copy(), np.zeros(self.num_envs, dtype=np.float32), done, infos

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


def ppo_steps_per_second(venv: VecEnv, rollouts: int, options: dict) -> float:
    """Environment steps/s of ``PPO.learn`` over ``rollouts`` rollouts (learning included)."""
    model = PPO("MlpPolicy", venv, device="cpu", seed=0, verbose=0, **options)
    total = rollouts * options["n_steps"] * venv.num_envs
    start = time.perf_counter()
    model.learn(total_timesteps=total)
    return total / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-envs", nargs="*", type=int, default=[64],
                        help="Sub-envs of the vector env (default: 64).")
    parser.add_argument("--rollouts", type=int, default=3, help="Rollouts per run (default: 3).")
    parser.add_argument("--n-steps", type=int, default=128,
                        help="PPO n_steps per sub-env and rollout (default: 128).")
    parser.add_argument("--config", type=Path, default=None,
                        help="Train config whose PPO options and env kwargs to use "
                             "(default: configs/train/ppo.yaml's, with --n-steps).")
    parser.add_argument("--processes", type=int, default=1,
                        help="Also run the sub-envs in this many worker processes.")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.config is None:
        options = {"n_steps": args.n_steps, "batch_size": 128, "n_epochs": 10,
                   "policy_kwargs": {"net_arch": [64, 64]}}
        env_kwargs: dict = {}
    else:
        cfg = config_from_mapping(read_yaml(args.config, "--config"), str(args.config))
        options = {k: v for k, v in algo_options(cfg).items()
                   if k in ("n_steps", "batch_size", "n_epochs", "policy_kwargs",
                            "learning_rate", "gamma", "gae_lambda", "clip_range")}
        env_kwargs = dict(cfg.env_kwargs)
    print(f"{'N':>5s} {'procs':>5s} {'follow-env':>12s} {'zero-cost':>12s} {'ratio':>7s}   "
          "PPO steps/s")
    for n in args.n_envs:
        venv = FollowVecEnv(ENV_ID, n, env_kwargs)
        ceiling = ppo_steps_per_second(
            ZeroCostVecEnv(n, venv.observation_space, venv.action_space), args.rollouts,
            options)
        runs = [(1, venv)]
        if args.processes > 1:
            runs.append((args.processes,
                         SubprocFollowVecEnv(ENV_ID, n, args.processes, env_kwargs)))
        for processes, env in runs:
            ours = ppo_steps_per_second(env, args.rollouts, options)
            env.close()
            print(f"{n:5d} {processes:5d} {ours:12.0f} {ceiling:12.0f} {ours / ceiling:7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
