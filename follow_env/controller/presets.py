"""The four patent configurations (docs/design.md §5) as controller-config mappings.

``configs/controller/<name>.yaml`` are copies of these for users to edit (a test keeps them
equal); :func:`preset` returns the validated :class:`ControllerConfig`.

================================  ========================================  =============
name                               configuration                              patent
================================  ========================================  =============
``omni_fixed_head``                fixed head, mecanum base, avoid in (X, Y)   [0099]-[0102]
``diff_fixed_head``                fixed head, differential, avoid in (X, Rz)  [0103]-[0107]
``diff_yaw_head``                  yaw head, differential                      [0108]-[0112]
``diff_yaw_pitch_head``            yaw + pitch head, differential              [0113]-[0116]
================================  ========================================  =============
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from follow_env.config import choice, merge, to_mapping
from follow_env.controller.config import ControllerConfig

DESCRIPTIONS = {
    "omni_fixed_head": "Patent configuration 1 [0099]-[0102]: fixed head + omnidirectional "
                       "(mecanum) base, 2-D avoidance in (X, Y).",
    "diff_fixed_head": "Patent configuration 2 [0103]-[0107]: fixed head + differential base, "
                       "avoidance in (X, Rz).",
    "diff_yaw_head": "Patent configuration 3 [0108]-[0112]: head with yaw + differential base; "
                     "the head keeps facing the person, the base turns to avoid.",
    "diff_yaw_pitch_head": "Patent configuration 4 [0113]-[0116]: head with yaw and pitch + "
                           "differential base; pitch tracks the person's height.",
}

PRESETS: dict[str, dict[str, Any]] = {
    "omni_fixed_head": {
        "name": "omni_fixed_head",
        "robot": {"base": {"kind": "mecanum"}, "head": {"dof": 0}},
    },
    "diff_fixed_head": {
        "name": "diff_fixed_head",
        "robot": {"base": {"kind": "differential"}, "head": {"dof": 0}},
    },
    "diff_yaw_head": {
        "name": "diff_yaw_head",
        "robot": {"base": {"kind": "differential"}, "head": {"dof": 1}},
    },
    "diff_yaw_pitch_head": {
        "name": "diff_yaw_pitch_head",
        "robot": {"base": {"kind": "differential"}, "head": {"dof": 2}},
    },
}


def preset(name: str, overrides: dict[str, Any] | None = None) -> ControllerConfig:
    """The controller config of patent configuration ``name``, deep-merged with ``overrides``.

    Raises:
        ConfigError: unknown preset name (the message lists them) or a bad override.
    """
    choice(name, "preset", PRESETS)
    return ControllerConfig.from_dict(merge(PRESETS[name], overrides or {}))


def write_preset_files(folder: str | Path) -> list[Path]:
    """Write ``<folder>/<name>.yaml`` for every preset, every key spelled out (the files in
    ``configs/controller/`` are made this way)."""
    import yaml

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name in PRESETS:
        header = (f"# {DESCRIPTIONS[name]}\n"
                  "# Every key is shown with its value; units: m, s, rad, Hz. Load with\n"
                  "# ControllerConfig.from_yaml(path) or\n"
                  "# PatentController.from_yaml(path, curves_path).\n")
        text = yaml.safe_dump(to_mapping(preset(name)), sort_keys=False, default_flow_style=None)
        path = folder / f"{name}.yaml"
        path.write_text(header + text)
        written.append(path)
    return written
