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

:class:`SubprocFollowVecEnv` splits the N sub-envs into contiguous blocks, one
:class:`FollowVecEnv` per worker process, so the blocks step on different cores while each
block still pays the Python of a tick once; sub-env ``i`` plays exactly what it plays in one
:class:`FollowVecEnv` of N (same seeds, same options, same actions: same transitions).
"""

from __future__ import annotations

import multiprocessing as mp
import warnings
from collections.abc import Iterable, Sequence
from multiprocessing.connection import Connection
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

    def seed_each(self, seeds: Sequence[int | None]) -> None:
        """One seed per sub-env for the next ``reset`` (``seed(s)`` gives ``s + i``); a
        worker of :class:`SubprocFollowVecEnv` gets its block's seeds so."""
        if len(seeds) != self.num_envs:
            raise ValueError(f"seeds: expected {self.num_envs}, got {len(seeds)}")
        self._seeds = list(seeds)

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


def blocks(num_envs: int, n_workers: int) -> list[tuple[int, int]]:
    """Contiguous ``[start, stop)`` sub-env ranges of ``n_workers`` workers, sizes differing by
    at most one (the first ones larger)."""
    size, extra = divmod(num_envs, n_workers)
    out, start = [], 0
    for k in range(n_workers):
        stop = start + size + (1 if k < extra else 0)
        out.append((start, stop))
        start = stop
    return out


def _worker(remote: Connection, parent: Connection, env_id: str, num_envs: int,
            env_kwargs: dict[str, Any]) -> None:
    """One block: a :class:`FollowVecEnv` serving commands from the pipe until ``close``."""
    parent.close()
    venv = FollowVecEnv(env_id, num_envs, env_kwargs)
    try:
        while True:
            command, data = remote.recv()
            if command == "step":
                venv.step_async(data)
                remote.send(venv.step_wait())
            elif command == "reset":
                seeds, options = data
                venv.seed_each(seeds)
                venv.set_options(options)
                obs = venv.reset()
                remote.send((obs, venv.reset_infos))
            elif command == "get_attr":
                remote.send(venv.get_attr(data, [0])[0])
            elif command == "set_attr":
                venv.set_attr(*data)
                remote.send(None)
            elif command == "env_method":
                name, args, kwargs = data
                remote.send(getattr(venv.envs, name)(*args, **kwargs))
            elif command == "close":
                remote.send(None)
                break
            else:
                raise ValueError(f"unknown command {command!r}")
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        venv.close()
        remote.close()


class SubprocFollowVecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` native sub-envs in ``n_workers`` worker processes.

    Args:
        env_id: a follow-env id.
        num_envs: sub-envs in all.
        n_workers: worker processes (each steps its block of sub-envs in lockstep), in
            ``[1, num_envs]``.
        env_kwargs: ``EnvConfig`` keys, as for ``gym.make``.
        start_method: ``multiprocessing`` start method (SB3's default: ``forkserver`` where
            available, else ``spawn``).
    """

    def __init__(self, env_id: str, num_envs: int, n_workers: int,
                 env_kwargs: dict[str, Any] | None = None, start_method: str | None = None
                 ) -> None:
        if not 1 <= n_workers <= num_envs:
            raise ValueError(f"n_workers: must be in [1, num_envs = {num_envs}], got "
                             f"{n_workers}")
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() \
                else "spawn"
        ctx = mp.get_context(start_method)
        self.blocks = blocks(num_envs, n_workers)
        self.remotes, self.processes = [], []
        for start, stop in self.blocks:
            remote, child = ctx.Pipe()
            process = ctx.Process(target=_worker, args=(child, remote, env_id, stop - start,
                                                        dict(env_kwargs or {})), daemon=True)
            process.start()
            child.close()
            self.remotes.append(remote)
            self.processes.append(process)
        self.env_id = env_id
        self.closed = False
        self.remotes[0].send(("get_attr", "single_observation_space"))
        observation_space = self.remotes[0].recv()
        self.remotes[0].send(("get_attr", "single_action_space"))
        action_space = self.remotes[0].recv()
        super().__init__(num_envs, observation_space, action_space)

    def reset(self) -> np.ndarray:
        for remote, (start, stop) in zip(self.remotes, self.blocks):
            remote.send(("reset", (self._seeds[start:stop], self._options[start:stop])))
        results = [remote.recv() for remote in self.remotes]
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [info for _, infos in results for info in infos]
        return np.concatenate([obs for obs, _ in results])

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        for remote, (start, stop) in zip(self.remotes, self.blocks):
            remote.send(("step", actions[start:stop]))

    def step_wait(self):
        results = [remote.recv() for remote in self.remotes]
        obs, rewards, dones, infos = zip(*results)
        return (np.concatenate(obs), np.concatenate(rewards), np.concatenate(dones),
                [info for block in infos for info in block])

    def close(self) -> None:
        if self.closed:
            return
        for remote in self.remotes:
            try:
                remote.send(("close", None))
                remote.recv()
            except (BrokenPipeError, EOFError):
                pass
        for process in self.processes:
            process.join(timeout=10)
        self.closed = True

    def _owner(self, i: int) -> int:
        """The worker whose block holds sub-env ``i``."""
        return next(k for k, (start, stop) in enumerate(self.blocks) if start <= i < stop)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        self.remotes[0].send(("get_attr", attr_name))
        value = self.remotes[0].recv()
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for k in sorted({self._owner(i) for i in self._get_indices(indices)}):
            self.remotes[k].send(("set_attr", (attr_name, value)))
            self.remotes[k].recv()

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        wanted = list(self._get_indices(indices))
        values = {}
        for k in sorted({self._owner(i) for i in wanted}):
            self.remotes[k].send(("env_method", (method_name, method_args, method_kwargs)))
            values[k] = self.remotes[k].recv()
        return [values[self._owner(i)] for i in wanted]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
