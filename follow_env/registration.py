"""Gymnasium registration of the env ids (one per patent configuration, a default, and the
default with the trail-following set-point of module 1001, ``follow.target: trail``).

This module imports only the standard library, so ``follow_env/__init__`` can import it on a
robot that has neither gymnasium nor pymunk installed (the bare ``pip install follow-env``).
The ids are registered

* at once when ``follow_env`` is imported after gymnasium (``import gymnasium as gym`` then
  ``import follow_env``, the order the README and an import sorter give);
* when gymnasium is imported later in a process that imported ``follow_env`` first (for
  instance ``follow_env.controller``): :func:`register_when_gymnasium_is_imported` puts a
  finder on ``sys.meta_path`` that runs :func:`register_envs` right after gymnasium's own
  ``__init__`` has run, and then takes itself off;
* by ``follow_env.envs`` (which needs gymnasium anyway) when it is imported.

Gymnasium 1.x (checked on 1.4: ``gymnasium/envs/registration.py`` has no
``load_plugin_envs``) discovers no plugin envs through entry points, so a package can only
register when it is imported; ``gym.make("follow_env.envs:FollowEnv/PersonFollow-v0")``
(gymnasium imports the module before the id is looked up) works too.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from collections.abc import Sequence
from types import ModuleType

ENTRY_POINT = "follow_env.envs.person_follow:PersonFollowEnv"
VECTOR_ENTRY_POINT = "follow_env.envs.vector:PersonFollowVectorEnv"

ENV_IDS: dict[str, str] = {
    "FollowEnv/PersonFollow-v0": "diff_yaw_head",
    "FollowEnv/OmniFixedHead-v0": "omni_fixed_head",
    "FollowEnv/DiffFixedHead-v0": "diff_fixed_head",
    "FollowEnv/DiffYawHead-v0": "diff_yaw_head",
    "FollowEnv/DiffYawPitchHead-v0": "diff_yaw_pitch_head",
    "FollowEnv/PersonFollowTrail-v0": "diff_yaw_head",
}
"""env id -> controller preset."""

ENV_CONFIGS: dict[str, dict] = {
    "FollowEnv/PersonFollowTrail-v0": {"controller": {"follow": {"target": "trail"}}},
}
"""env id -> the env's base config (its ``config`` keyword), for the ids that are more than a
preset. The env deep-merges keyword arguments into it, so ``gym.make(id, controller={...})``
keeps the id's settings; only a ``config=`` argument replaces them."""


def register_envs() -> None:
    """Register every id with Gymnasium (idempotent; imports gymnasium)."""
    import gymnasium as gym

    for env_id, preset_name in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        kwargs: dict = {"preset": preset_name}
        if env_id in ENV_CONFIGS:
            kwargs["config"] = ENV_CONFIGS[env_id]
        gym.register(id=env_id, entry_point=ENTRY_POINT,
                     vector_entry_point=VECTOR_ENTRY_POINT, kwargs=kwargs,
                     disable_env_checker=False)


class _RegisteringLoader(importlib.abc.Loader):
    """Runs gymnasium's own loader, then :func:`register_envs`."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self._loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._loader.exec_module(module)
        unhook()
        register_envs()

    def __getattr__(self, name: str) -> object:  # get_source, is_package, ... for inspect
        return getattr(self._loader, name)


class _GymnasiumImportHook(importlib.abc.MetaPathFinder):
    """A one-shot ``sys.meta_path`` finder for the top-level ``gymnasium`` module: it stays
    until gymnasium is really imported (a mere ``importlib.util.find_spec("gymnasium")``, as
    a check that a package is installed, leaves it in place)."""

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        for finder in sys.meta_path:
            if finder is self or isinstance(finder, _GymnasiumImportHook):
                continue
            find = getattr(finder, "find_spec", None)
            spec = find(fullname, path, target) if find is not None else None
            if spec is not None:
                if spec.loader is not None:
                    spec.loader = _RegisteringLoader(spec.loader)
                return spec
        return None  # not installed: the usual ModuleNotFoundError follows


def register_when_gymnasium_is_imported() -> None:
    """Register the ids now if gymnasium is already imported, else right after its import.

    Never imports gymnasium itself, so importing ``follow_env`` stays free of it.
    """
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _GymnasiumImportHook) for f in sys.meta_path):
        sys.meta_path.insert(0, _GymnasiumImportHook())


def unhook() -> None:
    """Take the import hook of :func:`register_when_gymnasium_is_imported` off again."""
    sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _GymnasiumImportHook)]
