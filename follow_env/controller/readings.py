"""What the controller reads from its sensors and what it sends to its actuators.

These are the only types shared between the controller (pure numpy, runs on a real robot)
and whatever feeds it (the simulated sensors of ``follow_env.sensors`` or real drivers).

Frames (docs/design.md §2, patent [0057], [0071]):
    * robot frame: origin at the base centre on the floor, X forward, Y left, Z up [m, rad];
    * camera optical frame: z forward along the optical axis, x right, y down [m];
    * odometry frame: the robot frame at start-up, integrated by odometry (``pr``).

A missing value (no echo, dropout, out of range) is ``nan`` in a range array and ``None`` for
a whole sensor or a missed camera detection.

Batched forms (``docs/batching.md``): for N robots in lockstep every per-robot field carries a
leading robot axis, the sensor geometry is shared:

================  ==========================  ==============================================
field             one robot                   batch of N
================  ==========================  ==============================================
``t``             float                       ``(N,)``
``camera``        ``CameraDetection``/None     ``CameraDetection(point (N, 3), stamp (N,))``,
                                              a ``nan`` row = missed; ``None`` = all missed
``wheel_speeds``  ``(n_w,)``                  ``(N, n_w)``
``imu_yaw``       float                       ``(N,)`` (``nan`` = no IMU sample)
``head_angles``   ``(2,)``                    ``(N, 2)``
``lidar``         ``ranges (n,)``             ``ranges (N, n)``; angles, origin, range_max
                                              shared
``ir``, ``us``    ``ranges (n,)``             ``ranges (N, n)``; positions, directions shared
================  ==========================  ==============================================

:func:`stack` builds a batch from single readings and :func:`unstack` the reverse. A
:class:`Command` is batched the same way (``Command.row(i)`` is robot ``i``'s).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields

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
    """A ring of single-range sensors on the robot outline: IR (narrow), ultrasonic (cones) or
    line lasers (a fan of rays per unit, [0065]).

    Each sensor reports the shortest range to anything inside its beam: an IR beam is a ray
    (``half_angle`` 0), an ultrasonic cone returns the nearest echo within ``+-half_angle``
    without telling where in the cone it came from. A line-laser unit is several entries, one
    per ray of its fan, sharing the unit's position (``half_angle`` 0).

    Attributes:
        positions: (n, 2) sensor positions in the robot frame [m] (on the outline).
        directions: (n,) beam axis directions in the robot frame [rad].
        ranges: (n,) measured ranges [m]; ``nan`` = no echo within ``range_max``.
        half_angle: cone half-angle [rad]; 0 for IR and line lasers.
        range_max: maximum range [m].
        kind: ``"ir"``, ``"ultrasonic"`` or ``"line_laser"``.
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
            frame [m]: x right, y down, z forward. Batched: (N, 3), a ``nan`` row = missed.
        stamp: time of the image [s]; batched (N,) (``nan`` where missed).
    """

    point: np.ndarray
    stamp: float = 0.0


@dataclass(frozen=True)
class Readings:
    """Everything the controller receives in one control tick (one robot, or N robots with a
    leading robot axis on every per-robot field: see the module table).

    Attributes:
        t: time [s]; batched (N,).
        camera: the person detection, or ``None`` when the camera missed it (batched: nan
            rows for the robots whose camera missed).
        lidar / ir / ultrasonic / line_laser: the obstacle sensors fitted (``None`` when
            absent).
        wheel_speeds: (n_wheels,) encoder wheel angular speeds [rad/s]; batched (N, n_w).
        imu_yaw: IMU heading in the odometry frame [rad]; batched (N,), ``nan`` = no sample.
        head_angles: (2,) measured head joint angles (yaw, pitch) [rad]; yaw positive to the
            left (about +Z), pitch positive looking up; batched (N, 2).
    """

    t: float
    camera: CameraDetection | None
    wheel_speeds: np.ndarray
    imu_yaw: float
    head_angles: np.ndarray = field(default_factory=lambda: np.zeros(2))
    lidar: LidarScan | None = None
    ir: RangeRing | None = None
    ultrasonic: RangeRing | None = None
    line_laser: RangeRing | None = None


RANGE_SENSORS = ("lidar", "ir", "ultrasonic", "line_laser")
"""The obstacle-sensor fields of :class:`Readings` (a :class:`LidarScan` or a
:class:`RangeRing` each)."""


@dataclass(frozen=True)
class Command:
    """What the controller sends out in one control tick, with every intermediate.

    Batched (N robots): every array field gains a leading robot axis (``wheel_speeds
    (N, n_w)``, ``body_velocity (N, 3)``, ``head_targets``, ``p1``, ``p2``, ``p12 (N, 2)``,
    ``pose (N, 3)``) and every scalar becomes ``(N,)`` (``d``, ``theta`` float, ``avoiding``,
    ``person_visible``, ``following`` bool). :meth:`row` gives one robot's command.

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
        avoiding: the avoidance field is on this tick: enabled and ``d <= d0`` (patent
            [0081]; the reach of the configured avoidance law).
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

    def row(self, i: int) -> Command:
        """Robot ``i``'s command of a batched command (arrays copied, scalars as Python
        ``float`` / ``bool``)."""
        return Command(
            wheel_speeds=self.wheel_speeds[i].copy(), body_velocity=self.body_velocity[i].copy(),
            head_targets=self.head_targets[i].copy(), p1=self.p1[i].copy(), p2=self.p2[i].copy(),
            p12=self.p12[i].copy(), d=float(self.d[i]), theta=float(self.theta[i]),
            avoiding=bool(self.avoiding[i]), person_visible=bool(self.person_visible[i]),
            following=bool(self.following[i]), pose=self.pose[i].copy())


# ------------------------------------------------------------------ batches of readings
def is_batch(observation: Readings) -> bool:
    """True when ``observation`` carries a leading robot axis (``t`` is an array)."""
    return np.ndim(observation.t) == 1


def _shared(items: Sequence, name: str, attr: str):
    """The value of ``attr`` common to every item (sensor geometry is shared in a batch)."""
    first = getattr(items[0], attr)
    for item in items[1:]:
        other = getattr(item, attr)
        if other is not first and not np.array_equal(other, first):
            raise ValueError(f"stack: {name}.{attr} differs between robots; a batch shares "
                             "the sensor geometry")
    return first


def stack(observations: Sequence[Readings]) -> Readings:
    """The batch of N single-robot observations (robot ``i`` = ``observations[i]``).

    Missed camera detections become ``nan`` rows (``camera`` is ``None`` only when every
    robot missed); a range sensor must be fitted on all robots or none, with the same
    geometry (beam angles, origin, mounts, ``range_max``, ``half_angle``).

    Raises:
        ValueError: no observations, an already batched one, a sensor fitted on some robots
            only, or geometry that differs between robots.
    """
    if len(observations) == 0:
        raise ValueError("stack: no observations")
    if any(is_batch(o) for o in observations):
        raise ValueError("stack: expects single-robot observations")
    n = len(observations)
    cams = [o.camera for o in observations]
    camera = None
    if any(c is not None for c in cams):
        point = np.full((n, 3), np.nan)
        stamp = np.full(n, np.nan)
        for i, c in enumerate(cams):
            if c is not None:
                point[i] = c.point
                stamp[i] = c.stamp
        camera = CameraDetection(point=point, stamp=stamp)
    sensors = {}
    for name in RANGE_SENSORS:
        readings = [getattr(o, name) for o in observations]
        fitted = [r is not None for r in readings]
        if not any(fitted):
            continue
        if not all(fitted):
            raise ValueError(f"stack: {name} fitted on some robots only")
        ranges = np.array([r.ranges for r in readings], dtype=float)
        if name == "lidar":
            sensors[name] = LidarScan(angles=_shared(readings, name, "angles"), ranges=ranges,
                                      origin=_shared(readings, name, "origin"),
                                      range_max=_shared(readings, name, "range_max"))
        else:
            sensors[name] = RangeRing(
                positions=_shared(readings, name, "positions"),
                directions=_shared(readings, name, "directions"), ranges=ranges,
                half_angle=_shared(readings, name, "half_angle"),
                range_max=_shared(readings, name, "range_max"),
                kind=_shared(readings, name, "kind"))
    return Readings(
        t=np.array([o.t for o in observations], dtype=float), camera=camera,
        wheel_speeds=np.array([o.wheel_speeds for o in observations], dtype=float),
        imu_yaw=np.array([np.nan if o.imu_yaw is None else o.imu_yaw for o in observations],
                         dtype=float),
        head_angles=np.array([o.head_angles for o in observations], dtype=float), **sensors)


def unstack(batch: Readings) -> list[Readings]:
    """The N single-robot observations of a batch (the inverse of :func:`stack`; a ``nan``
    camera row becomes ``camera=None``)."""
    if not is_batch(batch):
        raise ValueError("unstack: expects a batched observation (t of shape (N,))")
    out = []
    for i in range(len(batch.t)):
        camera = None
        if batch.camera is not None and np.isfinite(batch.camera.point[i]).all():
            camera = CameraDetection(point=batch.camera.point[i].copy(),
                                     stamp=float(batch.camera.stamp[i]))
        sensors = {}
        for name in RANGE_SENSORS:
            reading = getattr(batch, name)
            if reading is None:
                continue
            values = {f.name: getattr(reading, f.name) for f in fields(reading)}
            values["ranges"] = np.array(reading.ranges[i], dtype=float)
            sensors[name] = type(reading)(**values)
        out.append(Readings(t=float(batch.t[i]), camera=camera,
                            wheel_speeds=batch.wheel_speeds[i].copy(),
                            imu_yaw=float(batch.imu_yaw[i]),
                            head_angles=batch.head_angles[i].copy(), **sensors))
    return out
