"""The environments of a training run: the training VecEnv and the evaluation vector env.

Training runs on the **train** split (``env_kwargs.split``), the periodic and the final
evaluation on another split, through :func:`follow_env.evaluation.run_episodes` on
:func:`make_eval_envs` (the one evaluation path and seeding rule, shared with ``follow-eval``).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np

import follow_env
from follow_env.config import ConfigError
from follow_env.registration import ENTRY_POINT
from tuning.train.config import TrainConfig

EVAL_BATCH = 32
"""Most sub-envs of an evaluation vector env (episodes beyond it wait for a free slot)."""


def check_env_id(env_id: str) -> None:
    """Raise a ConfigError unless ``env_id`` is a registered follow-env environment."""
    ours = sorted(k for k, spec in gym.registry.items() if spec.entry_point == ENTRY_POINT)
    if env_id not in gym.registry:
        raise ConfigError(f"env_id: unknown id {env_id!r}; choose from {ours}")
    if gym.registry[env_id].entry_point != ENTRY_POINT:
        raise ConfigError(f"env_id: {env_id!r} is not a follow-env environment; "
                          f"choose from {ours}")


def make_env(env_id: str, env_kwargs: Mapping[str, Any]) -> gym.Env:
    """One monitored env (module level so ``SubprocVecEnv`` can pickle it by reference)."""
    from stable_baselines3.common.monitor import Monitor

    follow_env.register_envs()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        env = gym.make(env_id, **env_kwargs)
    return Monitor(env)


def build_train_env(cfg: TrainConfig) -> Any:
    """The training VecEnv (not yet normalised), seeded: env i gets ``seed + i``.

    ``native``: the vector env, every sub-env in this process (:class:`tuning.vec_env.
    FollowVecEnv` under SB3's ``VecMonitor``), or in ``processes`` blocks of sub-envs, one per
    worker process (:class:`tuning.vec_env.SubprocFollowVecEnv`); ``subproc`` / ``dummy``: one
    single env per sub-env, each under ``Monitor``, in processes or here.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from tuning.vec_env import FollowVecEnv, SubprocFollowVecEnv

    if cfg.vec_env_kind == "native" and cfg.processes > 1:
        venv = VecMonitor(SubprocFollowVecEnv(cfg.env_id, cfg.n_envs, cfg.processes,
                                              dict(cfg.env_kwargs)))
    elif cfg.vec_env_kind == "native":
        venv = VecMonitor(FollowVecEnv(cfg.env_id, cfg.n_envs, dict(cfg.env_kwargs)))
    else:
        factory = partial(make_env, cfg.env_id, dict(cfg.env_kwargs))
        fns = [factory] * cfg.n_envs
        venv = DummyVecEnv(fns) if cfg.vec_env_kind == "dummy" else SubprocVecEnv(fns)
    venv.seed(cfg.seed)
    return venv


def wrap_normalize(cfg: TrainConfig, venv: Any) -> Any:
    """``venv`` behind ``VecNormalize`` as ``cfg.normalize`` says (or ``venv`` itself)."""
    from stable_baselines3.common.vec_env import VecNormalize

    if not cfg.normalize.enabled:
        return venv
    n = cfg.normalize
    return VecNormalize(venv, norm_obs=n.norm_obs, norm_reward=n.norm_reward,
                        clip_obs=n.clip_obs, clip_reward=n.clip_reward,
                        gamma=float(cfg.algo_options.get("gamma", 0.99)))


def eval_kwargs(cfg: TrainConfig, split: str) -> dict[str, Any]:
    """The training env kwargs with the scenario split replaced."""
    return {**cfg.env_kwargs, "split": split}


def make_eval_envs(cfg: TrainConfig, env_kwargs: Mapping[str, Any], n_episodes: int) -> Any:
    """The vector env :func:`follow_env.evaluation.run_episodes` plays ``n_episodes`` on:
    ``min(EVAL_BATCH, n_episodes)`` sub-envs of ``cfg.env_id``, autoreset disabled (slots are
    refilled from the queue of episodes)."""
    follow_env.register_envs()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return gym.make_vec(cfg.env_id, num_envs=max(1, min(EVAL_BATCH, n_episodes)),
                            vectorization_mode="vector_entry_point", autoreset_mode="Disabled",
                            **dict(env_kwargs))


def template_action(env: Any) -> np.ndarray:
    """The env's template curves as its normalised action, shape (n,)."""
    base = env.unwrapped
    return np.asarray(base.template.to_vector(base.active_curves), dtype=np.float32)
