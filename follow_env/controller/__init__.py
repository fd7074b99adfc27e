"""The patent controller (CN 113485362 A) as a pure-numpy library.

One module per patent module (Fig. 3, claim 11): ``follow_path`` (1001), ``obstacle`` (1002),
``potential`` (1003), ``synthesis`` (1004), ``motion`` (1005), composed by
``PatentController``. Nothing here imports pymunk, gymnasium, pygame, torch, optuna or
stable-baselines3, so the same code and curve files run on a real robot.

Every layer works on arrays with a leading robot axis (``docs/batching.md``):
``PatentController(config, curves, n_robots=N)`` steps N robots in lockstep, ``n_robots=None``
is one robot (unbatched readings, the same code on a batch of one); ``readings.stack`` /
``unstack`` convert between single readings and a batch.
"""

from follow_env.config import ConfigError
from follow_env.controller.apf import KhatibConfig
from follow_env.controller.config import AvoidanceConfig, ControllerConfig, MotionConfig
from follow_env.controller.controller import AVOIDANCE_LAWS, PatentController, Perception
from follow_env.controller.curves import (
    CURVE_FAMILIES,
    CURVE_NAMES,
    Constant,
    Curve,
    CurveBatch,
    GainCurves,
    Monotone,
    PiecewiseLinear,
    Power,
    default_curves,
)
from follow_env.controller.potential import DOF_CURVES, DOFS, FORMS, potential_field
from follow_env.controller.presets import PRESETS, preset
from follow_env.controller.readings import (
    CameraDetection,
    Command,
    LidarScan,
    RangeRing,
    Readings,
    stack,
    unstack,
)
from follow_env.controller.robot import BaseConfig, HeadConfig, OutlineConfig, RobotConfig
from follow_env.controller.synthesis import synthesize

__all__ = [
    "AVOIDANCE_LAWS",
    "CURVE_FAMILIES",
    "CURVE_NAMES",
    "DOFS",
    "DOF_CURVES",
    "FORMS",
    "PRESETS",
    "AvoidanceConfig",
    "BaseConfig",
    "CameraDetection",
    "Command",
    "ConfigError",
    "Constant",
    "ControllerConfig",
    "Curve",
    "CurveBatch",
    "GainCurves",
    "HeadConfig",
    "KhatibConfig",
    "LidarScan",
    "Monotone",
    "MotionConfig",
    "OutlineConfig",
    "PatentController",
    "Perception",
    "PiecewiseLinear",
    "Power",
    "RangeRing",
    "Readings",
    "RobotConfig",
    "default_curves",
    "potential_field",
    "preset",
    "stack",
    "synthesize",
    "unstack",
]
