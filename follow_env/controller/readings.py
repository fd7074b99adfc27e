"""What the controller reads from its sensors and what it sends to its actuators.

These are the only types shared between the controller (pure numpy, runs on a real robot)
and whatever feeds it (the simulated sensors of ``follow_env.sensors`` or real drivers).

Frames (SPEC §1.1, patent [0057], [0071]):
    * robot frame: origin at the base centre on the floor, X forward, Y left, Z up [m, rad];
    * camera optical frame: z forward along the optical axis, x right, y down [m];
    * odometry frame: the robot frame at start-up, integrated by odometry (``pr``).

A missing value (no echo, dropout, out of range) is ``nan`` in a range array and ``None`` for
a whole sensor or a missed camera detection.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class LidarScan:
    """One sweep of a 2D lidar.

    Attributes:
        angles: (n,) beam directions in the robot frame [rad], counter-clockwise from X.
        ranges: (n,) measured range along each beam from ``origin`` [m]; ``nan`` = no return.
        origin: (2,) sensor position in the robot frame [m].
        range_max: the sensor's maximum range [m].
    """

    angles: np.ndarray
    ranges: np.ndarray
    origin: np.ndarray = field(default_factory=lambda: np.zeros(2))
    range_max: float = 8.0

    def __post_init__(self) -> None:
        # A scan is a value: its arrays are made read-only (copied first if the caller may still
        # write to them), so a driver cannot refill one scan in place and consumers may cache
        # per scan object (``obstacle.lidar_points`` does).
        for name in ("angles", "ranges"):
            a = getattr(self, name)
            if not isinstance(a, np.ndarray) or a.flags.writeable:
                a = np.array(a, dtype=float)
                a.setflags(write=False)
                object.__setattr__(self, name, a)


@dataclass(frozen=True)
class RangeRing:
    """A ring of single-range sensors on the robot outline: IR (narrow) or ultrasonic (cones).

    Each sensor reports the shortest range to anything inside its beam: an IR beam is a ray
    (``half_angle`` 0), an ultrasonic cone returns the nearest echo within ``+-half_angle``
    without telling where in the cone it came from.

    Attributes:
        positions: (n, 2) sensor positions in the robot frame [m] (on the outline).
        directions: (n,) beam axis directions in the robot frame [rad].
        ranges: (n,) measured ranges [m]; ``nan`` = no echo within ``range_max``.
        half_angle: cone half-angle [rad]; 0 for IR.
        range_max: maximum range [m].
        kind: ``"ir"`` or ``"ultrasonic"``.
    """

    positions: np.ndarray
    directions: np.ndarray
    ranges: np.ndarray
    half_angle: float = 0.0
    range_max: float = 1.5
    kind: str = "ir"


@dataclass(frozen=True)
class CameraDetection:
    """The person as the head camera sees it.

    Attributes:
        point: (3,) the person's reference point (torso centre) in the camera optical
            frame [m]: x right, y down, z forward.
        stamp: time of the image [s].
    """

    point: np.ndarray
    stamp: float = 0.0


@dataclass(frozen=True)
class Observation:
    """Everything the controller receives in one control tick.

    Attributes:
        t: time [s].
        camera: the person detection, or ``None`` when the camera missed it.
        lidar / ir / ultrasonic: the obstacle sensors fitted (``None`` when absent).
        wheel_speeds: (n_wheels,) encoder wheel angular speeds [rad/s].
        imu_yaw: IMU heading in the odometry frame [rad].
        head_angles: (2,) measured head joint angles (yaw, pitch) [rad]; yaw positive to the
            left (about +Z), pitch positive looking up.
    """

    t: float
    camera: CameraDetection | None
    wheel_speeds: np.ndarray
    imu_yaw: float
    head_angles: np.ndarray = field(default_factory=lambda: np.zeros(2))
    lidar: LidarScan | None = None
    ir: RangeRing | None = None
    ultrasonic: RangeRing | None = None


@dataclass(frozen=True)
class Command:
    """What the controller sends out in one control tick, with every intermediate.

    Attributes:
        wheel_speeds: (n_wheels,) wheel angular speed set-points for the wheel velocity loops
            [rad/s].
        body_velocity: (3,) commanded body twist (vx [m/s], vy [m/s], wz [rad/s]), robot frame.
        head_targets: (2,) head joint angle set-points (yaw, pitch) [rad].
        p1: follow set-point relative to the robot, per base DOF: (X, Y) [m] for an omni base,
            (X [m], Rz [rad]) for a differential one (patent [0061]-[0063]).
        p2: avoidance offset in the same DOFs (patent [0072]-[0086]); zeros when off.
        p12: ``p1 + p2`` (patent [0089]).
        d: shortest outline-to-outline obstacle distance [m]; ``inf`` when nothing is seen.
        theta: angle of ``r`` (from obstacle to robot) to the robot X axis [rad].
        avoiding: ``d <= d0`` this tick (patent [0081]).
        person_visible: the person estimate is fresh or held (not timed out).
        following: the robot is following (person known and farther than ``Ds``).
        pose: (3,) odometry pose (x, y, yaw) in the odometry frame [m, m, rad].
    """

    wheel_speeds: np.ndarray
    body_velocity: np.ndarray
    head_targets: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    p12: np.ndarray
    d: float
    theta: float
    avoiding: bool
    person_visible: bool
    following: bool
    pose: np.ndarray
