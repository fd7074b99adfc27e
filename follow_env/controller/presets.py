"""The four patent configurations (SPEC §1.4) as controller-config mappings.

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

from typing import Any

from follow_env.controller.config import ControllerConfig
from follow_env.controller.schema import choice, merge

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
