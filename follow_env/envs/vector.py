"""The native vector env: N follow episodes stepped in lockstep in one process.

``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point", **kwargs)`` makes a
:class:`PersonFollowVectorEnv` for every registered id. One step costs one control tick of the
whole batch (:class:`~follow_env.envs.core.FollowEpisodes`): the Python of a tick is paid once
for all N sub-envs, the physics of each world runs in its own pymunk space. Sub-env ``i`` plays
exactly the episode a :class:`~follow_env.envs.person_follow.PersonFollowEnv` plays with the
same scenario, seed and actions (bit for bit: ``tests/test_vector_env.py``).

Autoreset (Gymnasium 1.x ``AutoresetMode``, chosen with ``autoreset_mode=``):

* ``NEXT_STEP`` (default, as ``SyncVectorEnv``): the step after a sub-env's episode ended
  resets it (its action is ignored, reward 0, not terminated) and returns the first
  observation of its new episode;
* ``SAME_STEP``: the step that ends an episode already returns the new episode's first
  observation; the last one and the last ``info`` are in ``info["final_obs"]`` and
  ``info["final_info"]``;
* ``DISABLED``: nothing resets by itself; a sub-env whose episode ended stays frozen (its
  action is ignored, reward 0, no ``info`` keys) until ``reset(options={"reset_mask":
  mask})`` restarts the sub-envs of ``mask`` (the batched evaluator refills slots this way).

``info`` is a dict of arrays with a ``_key`` mask per key, as ``SyncVectorEnv`` builds it from
the sub-envs' infos (same keys, same values).

Seeding: ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i`` (a list gives one seed per
sub-env); an autoreset draws the next episode from the sub-env's own generator. ``options``
apply to every sub-env (``{"family": "pillars"}``), or per sub-env: ``{"episodes": [opts_0,
..., opts_{N-1}]}`` with each entry a dict of ``reset`` options (or ``None``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from follow_env.config import from_mapping, merge, to_mapping
from follow_env.envs.config import EnvConfig
from follow_env.envs.core import FollowEpisodes, StepResult, check_reset_options
from follow_env.envs.person_follow import PersonFollowEnv, row_info
from follow_env.render.frame import RenderFrame


class PersonFollowVectorEnv(VectorEnv):
    """N sub-envs of :class:`~follow_env.envs.person_follow.PersonFollowEnv` in lockstep.

    Args:
        num_envs: number of sub-envs N (>= 1).
        render_mode: ``"rgb_array"`` (``render()`` returns sub-env 0's frame) or ``None``.
        autoreset_mode: an ``AutoresetMode`` or its value (``"NextStep"``, ``"SameStep"``,
            ``"Disabled"``).
        config, **kwargs: every key of ``EnvConfig``, as for the single env.

    Example:
        >>> import gymnasium as gym, follow_env
        >>> envs = gym.make_vec("FollowEnv/PersonFollow-v0", num_envs=64,
        ...                     vectorization_mode="vector_entry_point", scenario="pillars")
        >>> obs, info = envs.reset(seed=0)                               # doctest: +SKIP
        >>> obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 config: dict[str, Any] | None = None, **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs: must be an integer >= 1, got {num_envs!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: unknown value {render_mode!r}; choose from "
                             f"{self.metadata['render_modes']} or None (a window of N "
                             "sub-envs is not offered: render one with PersonFollowEnv)")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode: unknown value {autoreset_mode!r}; choose from "
                             f"{[m.value for m in AutoresetMode]}") from None
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = render_mode
        self.num_envs = int(num_envs)
        self.config: EnvConfig = from_mapping(EnvConfig, merge(config or {}, kwargs))
        self.episodes = FollowEpisodes(self.config, self.num_envs)
        core = self.episodes
        self.controller_config = core.controller_config
        self.template = core.template
        self.active_curves = core.active_curves
        self.single_action_space = spaces.Box(-1.0, 1.0, (core.n_action,), dtype=np.float32)
        self.single_observation_space = core.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._np_random_seed = None
        self._ended = np.ones(self.num_envs, dtype=bool)  # over (or never begun), not reset
        self._renderer = None

    # ------------------------------------------------------------------- reset
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None):
        n = self.num_envs
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=bool)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_
                  and mask.shape == (n,) and mask.any()):
            raise ValueError(f"options['reset_mask']: must be a bool numpy array of shape "
                             f"({n},) with at least one True, got {mask!r}")
        per_env = self._per_env_options(options)
        seeds = self._seeds(seed)
        core = self.episodes
        scenarios: list[Any] = [None] * n
        for i in np.flatnonzero(mask):
            if seeds[i] is not None or core.rngs[i] is None:
                core.rngs[i], used = seeding.np_random(seeds[i])
                if i == 0:
                    self._np_random_seed = used
            scenarios[i] = core.pick_scenario(per_env[i], core.rngs[i])
        core.begin(mask, scenarios, per_env)
        result = core.sense(mask, np.zeros(n, dtype=bool))
        self._ended[mask] = False
        return result.observation, self._reset_info(mask)

    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(n)]
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"seed: a list of seeds must have num_envs={n} entries, got "
                             f"{len(seeds)}")
        return seeds

    def _per_env_options(self, options: dict[str, Any]) -> list[dict[str, Any]]:
        n = self.num_envs
        if "episodes" in options:
            episodes = options.pop("episodes")
            if options:
                raise ValueError(f"options: {sorted(options)} cannot be combined with "
                                 "'episodes' (give them per episode)")
            if not isinstance(episodes, (list, tuple)) or len(episodes) != n:
                raise ValueError(f"options['episodes']: must be a list of num_envs={n} option "
                                 "dicts (or None)")
            return [check_reset_options(e) for e in episodes]
        checked = check_reset_options(options)
        return [checked] * n

    def _reset_info(self, mask: np.ndarray) -> dict[str, Any]:
        n = self.num_envs
        names = np.full(n, None, dtype=object)
        families = np.full(n, None, dtype=object)
        for i in np.flatnonzero(mask):
            scenario = self.episodes.scenarios[i]
            names[i], families[i] = scenario.name, scenario.family
        return {"scenario": names, "_scenario": mask.copy(), "family": families,
                "_family": mask.copy()}

    # -------------------------------------------------------------------- step
    def step(self, actions: Any):
        core = self.episodes
        n = self.num_envs
        if not core.started.any():
            raise RuntimeError("call reset() before step()")
        actions = core.check_actions(actions)
        mode = self.autoreset_mode
        restart = self._ended.copy() if mode == AutoresetMode.NEXT_STEP else \
            np.zeros(n, dtype=bool)
        # Disabled: a sub-env whose episode ended stays as it ended until reset (frozen)
        stepped = ~self._ended
        core.advance(actions, stepped)
        if restart.any():
            scenarios: list[Any] = [None] * n
            for i in np.flatnonzero(restart):
                if core.rngs[i] is None:  # never reset: an unseeded first episode
                    core.rngs[i], _ = seeding.np_random(None)
                scenarios[i] = core.pick_scenario({}, core.rngs[i])
            core.begin(restart, scenarios)
        result = core.sense(stepped | restart, stepped)
        info = self._step_info(result, stepped)
        if restart.any():
            info = merge_info(info, self._reset_info(restart))
        observation = result.observation
        ended = result.terminated | result.truncated
        if mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(n, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = observation[i].copy()
            final_info = info
            scenarios = [None] * n
            for i in np.flatnonzero(ended):
                scenarios[i] = core.pick_scenario({}, core.rngs[i])
            core.begin(ended, scenarios)
            observation = core.sense(ended, np.zeros(n, dtype=bool)).observation
            info = merge_info(_masked(info, ~ended), self._reset_info(ended))
            info["final_obs"], info["_final_obs"] = final_obs, ended.copy()
            info["final_info"], info["_final_info"] = _masked(final_info, ended), ended.copy()
            self._ended[:] = False
        elif mode == AutoresetMode.DISABLED:
            self._ended |= ended
        else:
            self._ended = ended
        reward = np.where(stepped, result.reward, 0.0)
        return (observation, reward, result.terminated & stepped, result.truncated & stepped,
                info)

    def _step_info(self, result: StepResult, stepped: np.ndarray) -> dict[str, Any]:
        """The per-step keys of the stepped sub-envs and the episode-end keys of those that
        ended, as ``SyncVectorEnv`` would batch the single envs' infos."""
        info: dict[str, Any] = {}
        every = bool(stepped.all())  # no sub-env frozen or just reset: nothing to zero
        for key, value in result.info.items():
            if key == "reward_terms":
                terms = {}
                for name, v in value.items():
                    terms[name] = v if every else np.where(stepped, v, 0.0)
                    terms[f"_{name}"] = stepped.copy()
                info[key] = terms
            elif every:  # the core's arrays are this step's own
                info[key] = value
            else:
                shape = (-1,) + (1,) * (value.ndim - 1)
                zero = np.zeros((), dtype=value.dtype)
                info[key] = np.where(stepped.reshape(shape), value, zero)
            info[f"_{key}"] = stepped.copy()
        if result.final:
            for i in sorted(result.final):
                info = merge_info(info, _only_end_keys(row_info(result, i)), i, self.num_envs)
        return info

    # ------------------------------------------------------------------ extras
    def render_frame(self, i: int = 0) -> RenderFrame:
        """What sub-env ``i`` shows now (a :class:`~follow_env.render.frame.RenderFrame`)."""
        return self.episodes.render_frame(i)

    def render(self):
        if self.render_mode is None:
            return None
        from follow_env.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.config.render, self.render_mode,
                                      PersonFollowEnv.metadata)
        return self._renderer.draw(self.render_frame(0))

    def config_dict(self) -> dict[str, Any]:
        """The resolved env config as plain data (for run folders)."""
        return to_mapping(self.config)

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


_END_KEYS = ("episode_metrics", "is_success", "sim_fault")


def _only_end_keys(info: dict[str, Any]) -> dict[str, Any]:
    return {key: info[key] for key in _END_KEYS if key in info}


def _masked(info: dict[str, Any], keep: np.ndarray) -> dict[str, Any]:
    """``info`` with every key's mask and-ed with ``keep`` and the values outside the new mask
    zeroed (``None`` for objects), as ``SyncVectorEnv`` leaves the rows a key is absent from;
    a key no sub-env has any more is dropped."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info.get(f"_{key}")
        if mask is not None and not (mask & keep).any():
            continue  # no sub-env has the key any more: Gymnasium leaves it out
        if isinstance(value, dict):
            out[key] = _masked(value, keep)
        elif mask is None:
            out[key] = value
            continue
        else:
            rows = (mask & keep).reshape((-1,) + (1,) * (np.ndim(value) - 1))
            blank = None if value.dtype == object else np.zeros((), dtype=value.dtype)
            out[key] = np.where(rows, value, blank).astype(value.dtype)
        out[f"_{key}"] = mask & keep
    return out


def merge_info(info: dict[str, Any], other: dict[str, Any], i: int | None = None,
               n: int | None = None) -> dict[str, Any]:
    """Merge ``other`` into ``info`` the way ``VectorEnv._add_info`` does.

    With ``i`` given, ``other`` is one sub-env's info (scalars) and goes to row ``i`` of
    ``n``; without, ``other`` is already batched (arrays with ``_key`` masks).
    """
    for key, value in other.items():
        if i is None:
            if key.startswith("_"):
                continue
            mask = other[f"_{key}"]
            if isinstance(value, dict):
                info[key] = merge_info(dict(info.get(key, {})), value)
            elif key in info:
                base = info[key]
                info[key] = np.where(mask.reshape((-1,) + (1,) * (base.ndim - 1)), value, base)
            else:
                info[key] = value
            info[f"_{key}"] = info.get(f"_{key}", np.zeros_like(mask)) | mask
            continue
        if isinstance(value, dict):
            array = merge_info(dict(info.get(key, {})), value, i, n)
        else:
            array = info.get(key)
            if array is None:
                if isinstance(value, (bool, int, float, np.number)):
                    array = np.zeros(n, dtype=type(value))
                elif isinstance(value, np.ndarray):
                    array = np.zeros((n, *value.shape), dtype=value.dtype)
                else:
                    array = np.full(n, None, dtype=object)
            array[i] = value
        mask = info.get(f"_{key}", np.zeros(n, dtype=bool))
        mask[i] = True
        info[key], info[f"_{key}"] = array, mask
    return info
