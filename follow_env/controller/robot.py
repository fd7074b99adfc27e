"""The robot's physical description, shared by the controller, the world and the sensors.

A real robot fills this in from its design values or calibration (patent [0058]); the
simulated world builds its body from the same numbers, so the controller that was tuned in
simulation reads exactly the geometry it will meet on the robot.

Frames: robot frame X forward, Y left, Z up, origin at the base centre on the floor [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from follow_env.config import choice, require

PITCH_RULES = ("elevation", "patent")
BASE_KINDS = ("differential", "mecanum", "omni3")
OMNIDIRECTIONAL = ("mecanum", "omni3")


@dataclass(frozen=True)
class OutlineConfig:
    """Footprint of the robot in the floor plane.

    Attributes:
        shape: ``"circle"`` (radius ``radius``) or ``"rectangle"`` (``length`` along X,
            ``width`` along Y, centred on the origin).
        radius: circle radius [m].
        length: rectangle extent along X [m].
        width: rectangle extent along Y [m].
    """

    shape: Literal["circle", "rectangle"] = "circle"
    radius: float = 0.25
    length: float = 0.55
    width: float = 0.45

    def __post_init__(self) -> None:
        require(self.radius > 0.0, "radius", f"must be > 0 [m], got {self.radius}")
        require(self.length > 0.0, "length", f"must be > 0 [m], got {self.length}")
        require(self.width > 0.0, "width", f"must be > 0 [m], got {self.width}")

    @property
    def circumradius(self) -> float:
        """Radius of the smallest circle around the origin that contains the outline [m]."""
        if self.shape == "circle":
            return self.radius
        return 0.5 * math.hypot(self.length, self.width)

    @property
    def inradius(self) -> float:
        """Radius of the largest circle around the origin inside the outline [m]."""
        if self.shape == "circle":
            return self.radius
        return 0.5 * min(self.length, self.width)


@dataclass(frozen=True)
class BaseConfig:
    """Drive train (patent [0092]-[0098]: 4-wheel mecanum, 3-wheel omni, 2-wheel differential).

    Attributes:
        kind: ``"differential"``, ``"mecanum"`` or ``"omni3"``.
        wheel_radius: [m].
        track_width: differential: distance between the two wheels [m].
        half_length: mecanum: half the wheelbase along X, ``lx`` [m].
        half_width: mecanum: half the track along Y, ``ly`` [m].
        omni_radius: omni3: distance of each wheel from the centre [m]; wheels at 0, 120, 240°.
        max_wheel_speed: wheel speed limit [rad/s].
        mass: base mass [kg].
        friction: tyre-floor friction coefficient; traction force limit = friction * m * g.
        motor_tau: first-order motor time constant [s].
    """

    kind: Literal["differential", "mecanum", "omni3"] = "differential"
    wheel_radius: float = 0.06
    track_width: float = 0.40
    half_length: float = 0.18
    half_width: float = 0.20
    omni_radius: float = 0.20
    max_wheel_speed: float = 25.0
    mass: float = 25.0
    friction: float = 0.6
    motor_tau: float = 0.05

    def __post_init__(self) -> None:
        for name in ("wheel_radius", "track_width", "half_length", "half_width", "omni_radius",
                     "max_wheel_speed", "mass", "friction", "motor_tau"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0.0, name, f"must be > 0, got {value}")

    @property
    def omnidirectional(self) -> bool:
        """True for bases that can move sideways (mecanum, omni3)."""
        return self.kind in OMNIDIRECTIONAL

    @property
    def n_wheels(self) -> int:
        return {"differential": 2, "mecanum": 4, "omni3": 3}[self.kind]


@dataclass(frozen=True)
class HeadConfig:
    """Head with 0, 1 (yaw) or 2 (yaw, pitch) joints carrying the camera (patent [0058]).

    Attributes:
        dof: 0 = fixed head, 1 = yaw, 2 = yaw and pitch.
        pivot: (3,) head joint position in the robot frame [m].
        camera_offset: (3,) camera optical centre in the head frame (X fwd, Y left, Z up) [m].
        yaw_limits: (min, max) yaw joint angle [rad]; positive turns left.
        pitch_limits: (min, max) pitch joint angle [rad]; positive looks up.
        max_rate: joint speed limit [rad/s].
        fixed_pitch: pitch of a head without a pitch joint [rad].
        pitch_rule: how a 2-DOF head's pitch target ``Ry`` follows the person ([0115]):
            ``"elevation"`` (default): ``atan2(Z - pivot_z, |(X, Y) - pivot_xy|)``, the
            elevation of the person seen from the head pivot, which points the optical axis
            at the person in this joint convention (pitch 0 = horizontal, positive up);
            ``"patent"``: [0115]'s literal ``Ry = arctan(X / Z)`` of the person's robot-frame
            ``X`` and ``Z``, an angle measured from the vertical, which the joint limits
            then clip (kept to compare with the text; the default is the rule that keeps the
            person in view).
    """

    dof: Literal[0, 1, 2] = 1
    pivot: tuple[float, float, float] = (0.0, 0.0, 1.1)
    camera_offset: tuple[float, float, float] = (0.06, 0.0, 0.08)
    yaw_limits: tuple[float, float] = (-2.5, 2.5)
    pitch_limits: tuple[float, float] = (-0.6, 0.6)
    max_rate: float = 2.5
    fixed_pitch: float = 0.0
    pitch_rule: Literal["elevation", "patent"] = "elevation"

    def __post_init__(self) -> None:
        choice(self.pitch_rule, "pitch_rule", PITCH_RULES)
        require(self.yaw_limits[0] < self.yaw_limits[1], "yaw_limits",
                f"must be (min, max) with min < max, got {self.yaw_limits}")
        require(self.pitch_limits[0] < self.pitch_limits[1], "pitch_limits",
                f"must be (min, max) with min < max, got {self.pitch_limits}")
        require(self.max_rate > 0.0, "max_rate", f"must be > 0 [rad/s], got {self.max_rate}")


@dataclass(frozen=True)
class RobotConfig:
    """Outline, base and head of the robot."""

    outline: OutlineConfig = field(default_factory=OutlineConfig)
    base: BaseConfig = field(default_factory=BaseConfig)
    head: HeadConfig = field(default_factory=HeadConfig)
