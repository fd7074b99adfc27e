"""The controller's configuration: one validated, frozen tree built from YAML.

``configs/controller/*.yaml`` hold one file per patent configuration (docs/design.md §5):

==================  ===============  ==========  ========================  =========
file                 base             head DOF    avoidance DOFs (2-D)      patent
==================  ===============  ==========  ========================  =========
omni_fixed_head      mecanum          0           (X, Y)  -> ``"xy"``        [0099]
diff_fixed_head      differential     0           (X, Rz) -> ``"xrz"``       [0103]
diff_yaw_head        differential     1 (yaw)     (X, Rz) -> ``"xrz"``       [0108]
diff_yaw_pitch_head  differential     2           (X, Rz) -> ``"xrz"``       [0113]
==================  ===============  ==========  ========================  =========

With ``avoidance.mode: 1d`` the offset acts on Y (omni) or Rz (differential) only
([0083]-[0086]). ``avoidance.law`` picks the avoidance law of module 1003: the patent's field
of the gain curves (default) or Khatib's classic repulsive field (the baseline, gains in
``avoidance.khatib``).

The wheel velocity loops are the (simulated) robot's, not the controller's: they are
configured in ``world.wheel_loop`` (``docs/batching.md``); a controller config that still
names ``motion.wheel_loop`` is rejected with a message saying so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from follow_env.config import ConfigError, choice, from_mapping, read_yaml, require
from follow_env.controller.apf import KhatibConfig
from follow_env.controller.follow_path import FollowConfig
from follow_env.controller.motion import OdometryConfig, PIDConfig
from follow_env.controller.obstacle import OBSTACLE_SENSORS
from follow_env.controller.robot import RobotConfig

AVOIDANCE_LAW_NAMES = ("patent", "khatib")
"""The avoidance laws ``avoidance.law`` may name (``controller.AVOIDANCE_LAWS`` implements
them)."""


@dataclass(frozen=True)
class AvoidanceConfig:
    """Module 1003 settings.

    Attributes:
        enabled: False gives the follow-only controller (``p2 = 0``).
        mode: ``"2d"`` (patent [0073]-[0079]) or ``"1d"`` ([0083]-[0086]).
        form: ``"patent"`` (literal ``f_x``) or ``"directional"`` (docs/design.md §4 sign note).
        preferred_side: 1-D side when the obstacle is dead ahead: +1 left, -1 right.
        sensors: which fitted obstacle sensors feed the detection (their points are pooled).
        multi_obstacle: extension, not in the patent: sum the field over obstacle clusters
            instead of using the nearest point only.
        cluster_gap: distance between consecutive points that starts a new cluster [m].
        person_gate: range points within this radius of the person estimate are the person,
            not an obstacle [m]; 0 disables (see ``obstacle.exclude_person``).
        law: the avoidance law giving ``p2``: ``"patent"`` (the field of the gain curves,
            [0072]-[0086], on for ``d <= d0`` [0081]) or ``"khatib"`` (Khatib's repulsive
            field with the gains of ``khatib``, on for ``d < rho0``; not the patent's).
        khatib: gains of the ``"khatib"`` law (``eta``, ``rho0``, ``d_min``, ``max_offset``).
    """

    enabled: bool = True
    mode: Literal["2d", "1d"] = "2d"
    form: Literal["patent", "directional"] = "patent"
    preferred_side: float = 1.0
    sensors: tuple[str, ...] = OBSTACLE_SENSORS
    multi_obstacle: bool = False
    cluster_gap: float = 0.3
    person_gate: float = 0.5
    law: Literal["patent", "khatib"] = "patent"
    khatib: KhatibConfig = field(default_factory=KhatibConfig)

    def __post_init__(self) -> None:
        choice(self.law, "law", AVOIDANCE_LAW_NAMES)
        require(self.person_gate >= 0.0, "person_gate",
                f"must be >= 0 [m], got {self.person_gate}")
        require(self.preferred_side in (1.0, -1.0), "preferred_side",
                f"must be 1 (left) or -1 (right), got {self.preferred_side}")
        require(len(self.sensors) > 0, "sensors", f"name at least one of {list(OBSTACLE_SENSORS)}")
        for i, name in enumerate(self.sensors):
            choice(name, f"sensors[{i}]", OBSTACLE_SENSORS)
        require(self.cluster_gap > 0.0, "cluster_gap", f"must be > 0 [m], got {self.cluster_gap}")


def _pid(kp: float, ki: float, kd: float, out: float) -> PIDConfig:
    """A position loop whose integral may supply at most 10 % of the output limit."""
    return PIDConfig(kp=kp, ki=ki, kd=kd, out_limit=out, i_limit=0.1 * out, d_filter_tau=0.05)


@dataclass(frozen=True)
class MotionConfig:
    """Module 1005 settings: position loops, twist limits, odometry, head (the wheel velocity
    loops are the robot's: ``world.wheel_loop``).

    Attributes:
        pid_x, pid_y: position loops on the X and Y set-points [m -> m/s].
        pid_rz: loop on the Rz set-point [rad -> rad/s] (differential heading; omni bases use
            it to keep facing the person).
        v_max: (vx [m/s], vy [m/s], wz [rad/s]) body speed limits.
        a_max: (ax [m/s^2], ay [m/s^2], alpha [rad/s^2]) body acceleration limits.
        heading_gate: differential only, an addition to the patent's independent loops:
            scale a forward vx by ``max(cos(Rz error), 0)`` so the base turns toward the
            set-point before it drives forward (backing off is never gated; off = the
            literal independent loops).
        face_person: omni only, an option not in the patent: the omnidirectional base also
            turns toward the person (a ``pid_rz`` loop on ``atan2(Y, X)``). Example 1
            ([0099]-[0102]) moves the omni base in (X, Y) only and does not turn it; a fixed
            camera would lose a person walking sideways, so this is on by default; off = the
            literal (X, Y)-only example.
        odometry: encoder + IMU fusion.
        head_kp: head joint proportional gain [1/s].
    """

    pid_x: PIDConfig = field(default_factory=lambda: _pid(1.2, 0.05, 0.1, 1.5))
    pid_y: PIDConfig = field(default_factory=lambda: _pid(1.2, 0.05, 0.1, 1.0))
    pid_rz: PIDConfig = field(default_factory=lambda: _pid(2.5, 0.0, 0.1, 2.0))
    v_max: tuple[float, float, float] = (1.5, 1.0, 2.0)
    a_max: tuple[float, float, float] = (1.5, 1.5, 5.0)
    heading_gate: bool = True
    face_person: bool = True
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    head_kp: float = 4.0

    def __post_init__(self) -> None:
        for name in ("v_max", "a_max"):
            for i, value in enumerate(getattr(self, name)):
                require(math.isfinite(value) and value > 0.0, f"{name}[{i}]",
                        f"must be > 0, got {value}")
        require(self.head_kp > 0.0, "head_kp", f"must be > 0 [1/s], got {self.head_kp}")


@dataclass(frozen=True)
class ControllerConfig:
    """The whole controller: robot, follow path, avoidance, motion, control rate.

    Attributes:
        robot: outline, base and head.
        follow: module 1001 (``Ds``, smoothing, hold timeout, ``target``: the person or,
            beyond the patent, the person's trail).
        avoidance: module 1003 (mode, form, sensors).
        motion: module 1005 (loops and limits).
        control_rate: control loop frequency [Hz].
        name: a label for logs and tables.
    """

    robot: RobotConfig = field(default_factory=RobotConfig)
    follow: FollowConfig = field(default_factory=FollowConfig)
    avoidance: AvoidanceConfig = field(default_factory=AvoidanceConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    control_rate: float = 20.0
    name: str = "controller"

    def __post_init__(self) -> None:
        require(math.isfinite(self.control_rate) and 1.0 <= self.control_rate <= 1000.0,
                "control_rate", f"must be in [1, 1000] Hz, got {self.control_rate}")

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_rate

    @property
    def dofs(self) -> str:
        """The potential-field DOFs: ``"xy"``, ``"xrz"``, ``"y"`` or ``"rz"``."""
        omni = self.robot.base.omnidirectional
        if self.avoidance.mode == "2d":
            return "xy" if omni else "xrz"
        return "y" if omni else "rz"

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> ControllerConfig:
        """Build from a mapping; unknown keys, wrong types and bad ranges name the field.

        Raises:
            ConfigError: also for ``motion.wheel_loop``, a key that was removed (the wheel
                velocity loops are the simulated robot's: ``world.wheel_loop``).
        """
        motion = (data or {}).get("motion") if isinstance(data, dict) else None
        if isinstance(motion, dict) and "wheel_loop" in motion:
            raise ConfigError("controller.motion.wheel_loop: removed: the wheel velocity loops "
                              "are the simulated robot's; set world.wheel_loop instead")
        return from_mapping(cls, data)

    @classmethod
    def from_yaml(cls, path: str | Path) -> ControllerConfig:
        """Read a controller YAML file (see ``configs/controller/``) with the project's one
        YAML reader (``follow_env.config.read_yaml``: errors are one line naming the file)."""
        return cls.from_dict(read_yaml(path, "controller config"))
