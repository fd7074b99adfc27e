"""stable-baselines3's ``VecEnv`` face of the native vector env (N sub-envs in one process).

:class:`FollowVecEnv` wraps one :class:`~follow_env.envs.vector.PersonFollowVectorEnv` made with
``autoreset_mode="SameStep"``, which is SB3's own convention: the step that ends an episode
returns the first observation of the next one, the last observation goes to
``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]`` says whether the episode
was cut by its duration (PPO then bootstraps its value). Episode-end keys
(``episode_metrics``, ``is_success``, ``sim_fault``) are copied into that sub-env's ``info``;
wrap it in SB3's ``VecMonitor`` for the ``episode`` returns.

Seeding follows SB3 (``seed(s)`` -> sub-env ``i`` gets ``s + i`` at the next ``reset``), which is
also what the vector env does with ``reset(seed=s)``.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

import follow_env

_END_KEYS = ("episode_metrics", "is_success", "sim_fault")


class FollowVecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``gymnasium.make_vec(env_id, num_envs, "vector_entry_point")``.

    Args:
        env_id: a follow-env id.
        num_envs: sub-envs stepped in lockstep in this process.
        env_kwargs: ``EnvConfig`` keys, as for ``gym.make``.
    """

    def __init__(self, env_id: str, num_envs: int, env_kwargs: dict[str, Any] | None = None
                 ) -> None:
        follow_env.register_envs()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            self.envs = gym.make_vec(env_id, num_envs=num_envs,
                                     vectorization_mode="vector_entry_point",
                                     autoreset_mode="SameStep", **dict(env_kwargs or {}))
        self.env_id = env_id
        self._actions: np.ndarray | None = None
        super().__init__(num_envs, self.envs.single_observation_space,
                         self.envs.single_action_space)

    # ---------------------------------------------------------------- the loop
    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        options = self._options[0] if self._options and self._options[0] else None
        obs, info = self.envs.reset(seed=seeds, options=options)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [self._row(info, i) for i in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.envs.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_obs, final_info = info["final_obs"], info["final_info"]
            for i in np.flatnonzero(dones):
                row = self._row(final_info, i, _END_KEYS)
                row["terminal_observation"] = final_obs[i]
                row["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i] = row
        return obs, rewards.astype(np.float32), dones, infos

    @staticmethod
    def _row(info: dict[str, Any], i: int, keys: Iterable[str] | None = None
             ) -> dict[str, Any]:
        """Sub-env ``i``'s entries of a batched ``info`` (nested dicts too)."""
        out: dict[str, Any] = {}
        for key, value in info.items():
            if key.startswith("_") or (keys is not None and key not in keys):
                continue
            mask = info.get(f"_{key}")
            if mask is not None and not mask[i]:
                continue
            if isinstance(value, dict):
                out[key] = FollowVecEnv._row(value, i)
            else:
                item = value[i]
                out[key] = item.item() if isinstance(item, np.generic) else item
        return out

    # ---------------------------------------------------------------- the rest
    def close(self) -> None:
        self.envs.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.envs, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.envs, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        method = getattr(self.envs, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
