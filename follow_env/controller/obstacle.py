"""Module 1002, obstacle detection: range readings -> ``r``, ``d``, ``theta`` (patent
[0064]-[0071], docs/design.md §2).

The sensors ([0065]: a 2D lidar, a ring of IR sensors, a ring of ultrasonic sensors, a ring of
line lasers) give obstacle points in the robot frame (X forward, Y left). The quantity the
potential field needs is the shortest segment ``r`` between the robot's outline and the
obstacle's outline, pointing **from the obstacle to the robot** ([0071]), its length
``d = |r|`` and its angle ``theta = atan2(ry, rx)`` to the robot X axis. A sensed point is
the part of the obstacle outline that faces the robot, so the shortest outline-to-outline
segment is the shortest segment from the robot outline to the nearest sensed point.

Examples of the sign convention: an obstacle dead ahead gives ``r`` pointing backwards,
``theta = pi``; an obstacle on the right (negative Y) gives ``r`` pointing left,
``theta = +pi/2``. ``theta`` lies in ``(-pi, pi]`` (dead ahead is ``+pi``, never ``-pi``).

Contact: a point on or inside the outline has ``d = 0`` and ``r = (0, 0)``; ``theta`` is then
the direction opposite to the outward normal of the nearest outline edge (still "from the
obstacle into the robot"), so the potential field keeps a direction to push in.

Arrays (``docs/batching.md``): points are ``(N, m, 2)``, one robot per row, a ``nan`` row
being no return (a beam without echo, or a point gated out as the followed person); every
robot has the same ``m`` (no ragged arrays). A single robot's ``(m, 2)`` works the same way
and gives the unbatched results (a reading with float ``d`` and ``theta``). One vectorised
implementation serves both: detecting for N robots is a handful of numpy calls.

Choices the patent leaves open (documented here):
    * ultrasonic cone: an echo at range ``rho`` lies somewhere on the arc of radius ``rho``
      spanning ``+-half_angle`` about the beam axis; the point used is the point of that arc
      nearest the robot outline (the conservative choice: the obstacle may be that close),
      found in closed form (see :func:`ring_points`).
    * a robot-frame point exactly at the centre of a circle outline has no direction; it
      counts as dead ahead (``theta = pi``).
    * several points at the same smallest distance: the first one (sensor order of
      :func:`sensor_points`, then beam order) is the reading.
    * extensions not in the patent: :func:`sector_minima` (a fixed-size summary for learning
      agents) and :func:`clusters` (one reading per obstacle for ``potential_field_sum``).

Two implementations: the numpy functions here are the reference; the optional compiled
extension ``follow_env.controller.obstacle_native`` (``obstacle_native.c``, built by
``pip install``) runs the same formulas in the same order as plain C loops, one call for a
whole batch, giving the same bits. :func:`lidar_points`, :func:`detect_points` (the person
gate, the outline distances, the nearest point and its reading) and :func:`sector_minima` call
it when it is loaded (:data:`NATIVE`) and their arguments are arrays it takes; the ring
sensors, :func:`clusters` and the other functions are numpy only. At import the kernels are
checked against the reference on a few hand-made batches; ``FOLLOW_ENV_NATIVE``
(:mod:`follow_env.native`) forces or requires them, :func:`use_native` switches inside a
``with`` block (tests, benchmarks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from follow_env.config import choice
from follow_env.controller.readings import RANGE_SENSORS, LidarScan, RangeRing, Readings
from follow_env.controller.robot import OutlineConfig
from follow_env.native import Switch, Unsupported, libm_differs, load_extension, same_numbers

OBSTACLE_SENSORS = RANGE_SENSORS
"""Names of the obstacle sensors detection can pool: the range-sensor fields of ``Readings``
(a line-laser ring is read like an IR ring, one ray per entry)."""

_TWO_PI = 2.0 * math.pi
_FACE_DIRECTIONS = np.array([0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi])
"""Directions of the rectangle's face normals (+-X, +-Y) [rad]."""
_CORNER_SIGNS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


@dataclass(frozen=True)
class ObstacleReading:
    """The nearest obstacle as module 1002 reports it (patent [0071]).

    One robot: ``d`` and ``theta`` floats, ``r`` and ``point`` (2,). A batch of N robots:
    ``d``, ``theta`` (N,), ``r``, ``point`` (N, 2), row ``i`` robot ``i``'s.

    Attributes:
        d: shortest outline-to-outline distance ``|r|`` [m]; ``inf`` when nothing is seen.
        theta: angle of ``r`` to the robot X axis [rad] in (-pi, pi]; ``nan`` when nothing.
        r: shortest segment from the obstacle point to the robot outline, robot frame [m];
            ``(0, 0)`` in contact; ``nan`` when nothing is seen.
        point: the nearest obstacle point in the robot frame [m]; ``nan`` when nothing.
    """

    d: float | np.ndarray
    theta: float | np.ndarray
    r: np.ndarray
    point: np.ndarray

    def row(self, i: int) -> ObstacleReading:
        """Robot ``i``'s reading of a batched reading (:data:`NO_OBSTACLE` when it saw
        nothing)."""
        d = float(self.d[i])
        if not d < math.inf:
            return NO_OBSTACLE
        return ObstacleReading(d=d, theta=float(self.theta[i]), r=self.r[i].copy(),
                               point=self.point[i].copy())


NO_OBSTACLE = ObstacleReading(
    d=math.inf, theta=math.nan, r=np.full(2, np.nan), point=np.full(2, np.nan)
)
"""The reading of one robot when no sensor sees anything."""


# ------------------------------------------------------------------ outline distance
def _half_extents(outline: OutlineConfig) -> tuple[float, float]:
    """Half length (X) and half width (Y) of a rectangle outline [m]."""
    return 0.5 * outline.length, 0.5 * outline.width


def _outline_args(outline: OutlineConfig) -> tuple[int, float, float]:
    """The outline as the compiled kernels take it: ``(0, R, 0)`` for a circle,
    ``(1, hx, hy)`` (half extents) for a rectangle [m]."""
    if outline.shape == "circle":
        return 0, float(outline.radius), 0.0
    hx, hy = _half_extents(outline)
    return 1, float(hx), float(hy)


def _distance(q: np.ndarray, outline: OutlineConfig) -> np.ndarray:
    """Outline distance only: points ``q`` (..., 2) [m] -> (...,) [m], 0 on or inside,
    ``nan`` for a ``nan`` point.

    Circle: ``max(|q| - R, 0)``; rectangle: ``hypot(max(|x| - hx, 0), max(|y| - hy, 0))``.
    """
    x, y = q[..., 0], q[..., 1]
    if outline.shape == "circle":
        return np.maximum(np.hypot(x, y) - outline.radius, 0.0)
    hx, hy = _half_extents(outline)
    return np.hypot(np.maximum(np.abs(x) - hx, 0.0), np.maximum(np.abs(y) - hy, 0.0))


def outline_distance(points: np.ndarray, outline: OutlineConfig) -> tuple[np.ndarray, np.ndarray]:
    """Shortest distance from each point to the robot outline (patent [0065]).

    Circle: ``max(|q| - R, 0)``. Rectangle (``length`` along X, ``width`` along Y, centred):
    the exact point-to-box distance, 0 on or inside.

    Args:
        points: (..., 2) points in the robot frame [m], e.g. (m, 2) or (N, m, 2).
        outline: the robot footprint.

    Returns:
        ``d`` (...,) distances [m] and ``closest`` (..., 2) the nearest points of the outline
        boundary [m] (for a point inside, the nearest boundary point; for the centre of a
        circle, ``(R, 0)``); ``nan`` for ``nan`` points.
    """
    q = np.asarray(points, dtype=float)
    d = _distance(q, outline)
    if outline.shape == "circle":
        norm = np.hypot(q[..., 0], q[..., 1])[..., None]
        centre = norm == 0.0
        unit = np.where(centre, (1.0, 0.0), q / np.where(centre, 1.0, norm))
        return d, outline.radius * unit
    half = np.array(_half_extents(outline))
    sign = np.where(q >= 0.0, 1.0, -1.0)
    slack = half - np.abs(q)  # (..., 2) distance to the X faces and to the Y faces
    pin_x = slack[..., 0] <= slack[..., 1]  # inside: the nearest face is an X face
    pinned = np.stack((pin_x, ~pin_x), axis=-1)
    inner = np.where(pinned, sign * half, q)
    closest = np.where((d > 0.0)[..., None], np.clip(q, -half, half), inner)
    return d, closest


def _outward_normal(q: np.ndarray, d: np.ndarray,
                    outline: OutlineConfig) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normal ``(nx, ny)`` of the outline at the boundary point nearest each
    finite point ``q`` (..., 2) at outline distance ``d`` (...,) [m].

    Outside: ``(q - closest) / d``. Circle: ``q / |q|``, and ``(1, 0)`` at the centre.
    Rectangle, on or inside: the normal of the nearest face (an X face on a tie).
    """
    x, y = q[..., 0], q[..., 1]
    if outline.shape == "circle":
        norm = np.hypot(x, y)
        centre = norm == 0.0
        safe = np.where(centre, 1.0, norm)
        return np.where(centre, 1.0, x / safe), np.where(centre, 0.0, y / safe)
    hx, hy = _half_extents(outline)
    sx = np.where(x >= 0.0, 1.0, -1.0)
    sy = np.where(y >= 0.0, 1.0, -1.0)
    ex, ey = np.abs(x) - hx, np.abs(y) - hy
    outside = (ex > 0.0) | (ey > 0.0)
    safe = np.where(outside, d, 1.0)
    face_x = -ex <= -ey  # inside or on: the slack to the X faces is the smaller
    nx = np.where(outside, sx * np.maximum(ex, 0.0) / safe, np.where(face_x, sx, 0.0))
    ny = np.where(outside, sy * np.maximum(ey, 0.0) / safe, np.where(face_x, 0.0, sy))
    return nx, ny


def _readings(point: np.ndarray, d: np.ndarray,
              outline: OutlineConfig) -> tuple[np.ndarray, np.ndarray]:
    """``theta`` (...,) [rad] and ``r`` (..., 2) [m] of obstacle points ``point`` (..., 2) at
    outline distances ``d`` (...,); ``nan`` where ``d`` is not finite (nothing seen).

    ``r`` is ``d`` times the inward normal at the nearest boundary point, ``theta =
    atan2(ry, rx)`` of that direction (defined in contact too), wrapped into (-pi, pi].
    """
    seen = np.isfinite(d)
    q = np.where(seen[..., None], point, 0.0)  # nothing seen: any finite point, masked below
    dd = np.where(seen, d, 0.0)
    nx, ny = _outward_normal(q, dd, outline)
    theta = np.arctan2(-ny, -nx) + 0.0  # + 0.0 turns -0.0 into 0.0
    theta = np.where(theta == -math.pi, math.pi, theta)  # dead ahead is +pi
    r = np.stack((0.0 - dd * nx, 0.0 - dd * ny), axis=-1)
    return np.where(seen, theta, np.nan), np.where(seen[..., None], r, np.nan)


# --------------------------------------------------------------------- sensors
def _unit(angle: np.ndarray) -> np.ndarray:
    """Unit vectors ``(cos angle, sin angle)``: (...,) [rad] -> (..., 2)."""
    return np.stack((np.cos(angle), np.sin(angle)), axis=-1)


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Wrap angles to ``[-pi, pi]`` [rad]."""
    return angle - _TWO_PI * np.rint(angle / _TWO_PI)


def _valid_ranges(ranges: np.ndarray) -> np.ndarray:
    """``ranges`` [m] with no-return entries (``nan``, ``inf``, ``<= 0``) set to ``nan``."""
    rho = np.asarray(ranges, dtype=float)
    return np.where(np.isfinite(rho) & (rho > 0.0), rho, np.nan)


def lidar_points(scan: LidarScan) -> np.ndarray:
    """A lidar scan's beams as robot-frame points (patent [0065]).

    Args:
        scan: the scan; ``ranges`` (n,) for one robot or (N, n) for a batch (``angles`` and
            ``origin`` shared); ``nan``/``inf``/non-positive ranges are no return.

    Returns:
        ``origin + range * (cos angle, sin angle)`` [m], robot frame: (n, 2) or (N, n, 2),
        one row per beam, a ``nan`` row where the beam has no return.
    """
    kernel = _SWITCH.active
    if kernel is not None:
        points = _lidar_points_native(kernel, scan)
        if points is not None:
            return points
    rho = _valid_ranges(scan.ranges)
    unit = _unit(np.asarray(scan.angles, dtype=float))
    return rho[..., None] * unit + np.asarray(scan.origin, dtype=float)


def _lidar_points_native(kernel: ModuleType, scan: LidarScan) -> np.ndarray | None:
    """:func:`lidar_points` in one compiled call (``cos`` and ``sin`` of the angles by numpy),
    or None for a scan it does not take (angles other than one per range column, an origin
    other than (2,))."""
    ranges = np.ascontiguousarray(scan.ranges, dtype=float)
    angles = np.asarray(scan.angles, dtype=float)
    origin = np.ascontiguousarray(scan.origin, dtype=float)
    if ranges.ndim == 0 or angles.shape != ranges.shape[-1:] or origin.shape != (2,):
        return None
    points = np.empty((*ranges.shape, 2))
    kernel.lidar_points(points, ranges, np.cos(angles), np.sin(angles), origin)
    return points


def _clip_to_cone(direction: np.ndarray, axis: np.ndarray, half_angle: float) -> np.ndarray:
    """The direction inside each cone ``axis +- half_angle`` closest to ``direction`` [rad];
    ``direction`` and ``axis`` broadcast."""
    return axis + np.minimum(np.maximum(_wrap(direction - axis), -half_angle), half_angle)


def _cone_directions(
    pos: np.ndarray,
    axis: np.ndarray,
    rho: np.ndarray,
    half_angle: float,
    outline: OutlineConfig | None,
) -> np.ndarray:
    """Direction [rad] of the point of each ultrasonic arc nearest the outline.

    ``pos`` (n, 2) mounts, ``axis`` (n,) beam axes, ``rho`` (..., n) ranges -> (n,) or
    (..., n). Circle outline or none (nearest the robot centre): ``|m + rho u(a)|`` is
    smallest for the ``a`` in the cone closest to the direction from the mount ``m`` to the
    centre, whatever ``rho``. Rectangle: the distance to the box along the arc is smallest at
    a cone edge or where the arc's radial direction points at a corner (corner nearest) or
    along a face normal (face nearest); the best of those candidates, clipped to the cone, is
    taken. Exact whenever the arc stays outside the outline.
    """
    to_centre = np.arctan2(-pos[:, 1], -pos[:, 0])
    if outline is None or outline.shape == "circle":
        return _clip_to_cone(to_centre, axis, half_angle)
    corners = _CORNER_SIGNS * np.array(_half_extents(outline))  # (4, 2)
    candidates = np.concatenate(
        (
            to_centre[:, None],
            (axis - half_angle)[:, None],
            (axis + half_angle)[:, None],
            np.arctan2(corners[:, 1] - pos[:, 1:2], corners[:, 0] - pos[:, 0:1]),
            np.broadcast_to(_FACE_DIRECTIONS, (axis.shape[0], 4)),
        ),
        axis=1,
    )  # (n, 11)
    candidates = _clip_to_cone(candidates, axis[:, None], half_angle)
    arc = rho[..., None, None] * _unit(candidates) + pos[:, None, :]  # (..., n, 11, 2)
    pick = np.argmin(_distance(arc, outline), axis=-1)  # (..., n)
    candidates = np.broadcast_to(candidates, (*pick.shape, candidates.shape[-1]))
    return np.take_along_axis(candidates, pick[..., None], axis=-1)[..., 0]


def ring_points(ring: RangeRing, outline: OutlineConfig | None = None) -> np.ndarray:
    """An IR or ultrasonic ring's echoes as robot-frame points (patent [0065]).

    IR (``half_angle == 0``): ``position + range * (cos dir, sin dir)``. Ultrasonic cone
    (``half_angle > 0``): the echo is somewhere on the arc of radius ``range`` about the mount
    spanning ``dir +- half_angle``; the point used is the arc point nearest the robot outline
    (conservative: the obstacle may be that close), in closed form. Without ``outline`` it is
    the arc point nearest the robot centre (the same point for a circle outline).

    Args:
        ring: the ring readings; ``ranges`` (n,) or (N, n) for a batch (``positions``,
            ``directions`` shared); ``nan``/``inf``/non-positive ranges are no echo.
        outline: the robot footprint, to pick the ultrasonic arc point (optional).

    Returns:
        (n, 2) or (N, n, 2) points [m], robot frame, one row per sensor, a ``nan`` row where
        it has no echo.
    """
    rho = _valid_ranges(ring.ranges)
    pos = np.asarray(ring.positions, dtype=float).reshape(-1, 2)
    direction = np.asarray(ring.directions, dtype=float)
    if ring.half_angle > 0.0:
        direction = _cone_directions(pos, direction, rho, float(ring.half_angle), outline)
    return rho[..., None] * _unit(direction) + pos


def _check_sensors(sensors: tuple[str, ...]) -> None:
    """Raise ``ConfigError`` for a name not in :data:`OBSTACLE_SENSORS`."""
    for i, name in enumerate(sensors):
        if name not in OBSTACLE_SENSORS:
            choice(name, f"sensors[{i}]", OBSTACLE_SENSORS)


def sensor_points(
    observation: Readings, outline: OutlineConfig, sensors: tuple[str, ...] = OBSTACLE_SENSORS
) -> np.ndarray:
    """The pooled robot-frame points of the fitted obstacle sensors named in ``sensors``.

    Args:
        observation: this tick's readings, one robot's or a batch's; sensors that are
            ``None`` are skipped.
        outline: the robot footprint (picks the ultrasonic arc point).
        sensors: names from :data:`OBSTACLE_SENSORS`; pooled in this order.

    Returns:
        (m, 2) or (N, m, 2) points [m], robot frame: the beams of each named, fitted sensor
        one after the other (:func:`lidar_points`, :func:`ring_points`), ``nan`` rows for no
        return; ``m = 0`` when none is fitted.

    Raises:
        ConfigError: an unknown sensor name.
    """
    _check_sensors(sensors)
    parts = []
    for name in sensors:
        reading = getattr(observation, name)
        if reading is None:
            continue
        if name == "lidar":
            parts.append(lidar_points(reading))
        else:
            parts.append(ring_points(reading, outline))
    if not parts:
        return np.empty((*np.shape(observation.t), 0, 2))
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=-2)


def exclude_person(points: np.ndarray, person: np.ndarray | None,
                   gate: float | np.ndarray) -> np.ndarray:
    """The points with those within ``gate`` of the tracked person set to ``nan`` (they are
    the person, not an obstacle).

    The range sensors see the followed person too, and at the follow distance ``Ds`` the person
    is inside ``d0``: without this gate the field would push the robot away from the very
    person it follows. The patent's obstacle is everything but the target; this is how we
    tell them apart (an addition the patent does not spell out).

    Args:
        points: (m, 2) or (N, m, 2) obstacle points, robot frame [m].
        person: (2,) or (N, 2) person estimates in the robot frame [m]; a ``nan`` row (or
            ``None``) is no person: nothing gated.
        gate: radius around the person estimate [m] (a scalar or one per robot); a point at
            distance ``<= gate`` is gated; 0 disables the gate.

    Returns:
        ``points``' shape, gated rows ``nan`` (``points`` itself when nothing can be gated).
    """
    gate = np.asarray(gate, dtype=float)
    if person is None or not (gate > 0.0).any():
        return points
    person = np.asarray(person, dtype=float)[..., None, :]  # (..., 1, 2)
    offset = points - person
    offset *= offset
    dist2 = offset[..., 0] + offset[..., 1]  # (..., m) squared distance to the person [m^2]
    gate = gate[..., None]  # one per robot: broadcast along the points
    gated = (dist2 <= gate * gate) & (gate > 0.0)  # False for a nan person
    return np.where(gated[..., None], np.nan, points)


# ------------------------------------------------------------------ the reading
def _nearest(q: np.ndarray, d: np.ndarray, outline: OutlineConfig) -> ObstacleReading:
    """The reading of the point of ``q`` (..., m, 2) with the smallest outline distance
    ``d`` (..., m) (the first on a tie; ``nan`` distances never win)."""
    batch = d.shape[:-1]
    key = np.fmin(d, math.inf)  # nan -> inf
    if d.shape[-1] == 0:
        d_min = np.full(batch, math.inf)
        point = np.full((*batch, 2), np.nan)
    else:
        i = np.argmin(key, axis=-1)  # (...,): the first minimum
        d_min = key.min(axis=-1)
        point = np.take_along_axis(q, i[..., None, None], axis=-2)[..., 0, :]
    seen = d_min < math.inf
    point = np.where(seen[..., None], point, np.nan)
    theta, r = _readings(point, d_min, outline)
    return _reading(d_min, theta, r, point)


def _reading(d: np.ndarray, theta: np.ndarray, r: np.ndarray,
             point: np.ndarray) -> ObstacleReading:
    """The reading of the nearest points' ``d`` (...,) [m], ``theta`` (...,) [rad], ``r`` and
    ``point`` (..., 2) [m]: batched as they are; for one robot (0-d ``d``) floats, or
    :data:`NO_OBSTACLE` when nothing is seen (``d`` not finite)."""
    if np.ndim(d):
        return ObstacleReading(d=d, theta=theta, r=r, point=point)
    if not d < math.inf:
        return NO_OBSTACLE
    return ObstacleReading(d=float(d), theta=float(theta), r=r, point=point)


def nearest_obstacle(points: np.ndarray, outline: OutlineConfig) -> ObstacleReading:
    """The shortest outline-to-outline segment over all points (patent [0071]).

    ``r = closest_outline_point - obstacle_point``, ``theta = atan2(ry, rx)``, ``d = |r|``.
    For a circle robot of radius ``R`` and an obstacle point straight ahead at ``(1, 0)``:
    ``r`` points backwards, ``theta = pi``, ``d = 1 - R``.

    Args:
        points: (m, 2) obstacle points in the robot frame [m], or (N, m, 2) for a batch;
            non-finite rows are ignored.
        outline: the robot footprint.

    Returns:
        The reading of the point with the smallest ``d`` (the first one on a tie). For
        (m, 2): float ``d``, ``theta`` and :data:`NO_OBSTACLE` when there are no points; for
        (N, m, 2): ``d``, ``theta`` (N,), ``r``, ``point`` (N, 2) with ``inf`` / ``nan``
        rows for the robots that see nothing.
    """
    q = np.asarray(points, dtype=float)
    if q.ndim < 3:
        q = q.reshape(-1, 2)
    return _nearest(q, _distance(q, outline), outline)


def detect_points(
    observation: Readings,
    outline: OutlineConfig,
    sensors: tuple[str, ...] = OBSTACLE_SENSORS,
    person: np.ndarray | None = None,
    person_gate: float | np.ndarray = 0.0,
) -> tuple[ObstacleReading, np.ndarray, np.ndarray]:
    """Module 1002 with its intermediates: the reading, the gated points and their distances.

    Args:
        observation: this tick's readings (one robot's or a batch's).
        outline: the robot footprint.
        sensors: which sensors to pool, from :data:`OBSTACLE_SENSORS`.
        person: (2,) or (N, 2) the followed person's estimate in the robot frame [m]; ``nan``
            rows or ``None``: no person.
        person_gate: points within this radius of ``person`` are ignored [m]
            (:func:`exclude_person`).

    Returns:
        ``(reading, points, points_d)``: the nearest-obstacle reading (as :func:`detect`);
        ``points`` (m, 2) or (N, m, 2), the pooled robot-frame points of
        :func:`sensor_points` with the person's rows gated to ``nan``; ``points_d`` (m,) or
        (N, m), their outline distances [m] (``nan`` for no return or gated), for
        :func:`sector_minima` and :func:`clusters` without computing them again.

    Raises:
        ConfigError: an unknown sensor name.
    """
    points = sensor_points(observation, outline, sensors)
    kernel = _SWITCH.active
    if kernel is not None:
        found = _detect_native(kernel, points, person, person_gate, outline)
        if found is not None:
            return found
    points = exclude_person(points, person, person_gate)
    points_d = _distance(points, outline)
    return _nearest(points, points_d, outline), points, points_d


def _detect_native(kernel: ModuleType, points: np.ndarray, person: np.ndarray | None,
                   gate: float | np.ndarray, outline: OutlineConfig
                   ) -> tuple[ObstacleReading, np.ndarray, np.ndarray] | None:
    """:func:`detect_points` from the pooled points (a new (..., m, 2) array of
    :func:`sensor_points`, gated in place) in one compiled call: :func:`exclude_person`,
    :func:`_distance`, :func:`_nearest`. None, nothing changed, for arguments the kernel does
    not take (a person or gate array not one per robot)."""
    if points.dtype != np.float64 or not points.flags.c_contiguous:
        return None
    batch = points.shape[:-2]
    if person is not None:
        person = np.ascontiguousarray(person, dtype=float)
        if person.shape != (*batch, 2):
            return None
    gate = np.asarray(gate, dtype=float)  # 0-d: one gate for every robot
    if gate.ndim:
        if gate.shape != batch:
            return None
        gate = np.ascontiguousarray(gate)
    points_d = np.empty(points.shape[:-1])
    d, theta = np.empty(batch), np.empty(batch)
    r, point = np.empty((*batch, 2)), np.empty((*batch, 2))
    kernel.detect(points, points_d, d, theta, r, point, None, points, person, gate,
                  *_outline_args(outline))
    return _reading(d, theta, r, point), points, points_d


def detect(
    observation: Readings,
    outline: OutlineConfig,
    sensors: tuple[str, ...] = OBSTACLE_SENSORS,
    person: np.ndarray | None = None,
    person_gate: float | np.ndarray = 0.0,
) -> ObstacleReading:
    """Module 1002: the nearest obstacle over the union of the named, fitted sensors.

    Args:
        observation: this tick's readings (one robot's or a batch's).
        outline: the robot footprint.
        sensors: which sensors to pool, from :data:`OBSTACLE_SENSORS`.
        person: (2,) or (N, 2) the followed person's estimate in the robot frame [m]; ``nan``
            rows or ``None``: no person.
        person_gate: points within this radius of ``person`` are ignored [m]
            (:func:`exclude_person`).

    Returns:
        The nearest obstacle reading: one robot's (:data:`NO_OBSTACLE` if nothing is seen),
        or a batched reading (see :func:`nearest_obstacle`).

    Raises:
        ConfigError: an unknown sensor name.
    """
    return detect_points(observation, outline, sensors, person, person_gate)[0]


# ------------------------------------------------------------------- extensions
def sector_minima(
    points: np.ndarray,
    outline: OutlineConfig,
    n_sectors: int,
    range_max: float,
    points_d: np.ndarray | None = None,
) -> np.ndarray:
    """Extension (not in the patent): the smallest outline distance per bearing sector.

    Sector ``k`` covers bearings (``atan2`` from the robot centre) in
    ``[-pi + k*2pi/n, -pi + (k+1)*2pi/n)``; a bearing of exactly ``pi`` falls in sector 0
    (it is ``-pi``). Values are capped at ``range_max``; an empty sector gives ``range_max``.

    Args:
        points: (m, 2) or (N, m, 2) obstacle points in the robot frame [m]; non-finite rows
            are ignored.
        outline: the robot footprint.
        n_sectors: number of sectors (>= 1).
        range_max: value of an empty sector and cap [m].
        points_d: the points' outline distances (m,) or (N, m) [m] if already known (as
            :func:`detect_points` returns them); computed when ``None``.

    Returns:
        (n_sectors,) or (N, n_sectors) minimum distances [m].

    Raises:
        ValueError: ``n_sectors < 1``.
    """
    if n_sectors < 1:
        raise ValueError(f"n_sectors: must be >= 1, got {n_sectors}")
    q = np.asarray(points, dtype=float)
    if q.ndim < 3:
        q = q.reshape(-1, 2)
    kernel = _SWITCH.active
    if kernel is not None:
        minima = _sector_minima_native(kernel, q, outline, n_sectors, range_max, points_d)
        if minima is not None:
            return minima
    d = _distance(q, outline) if points_d is None else np.asarray(points_d, dtype=float)
    valid = np.isfinite(d)
    bearing = np.where(valid, np.arctan2(q[..., 1], q[..., 0]), 0.0)
    k = np.floor((bearing + math.pi) * (n_sectors / _TWO_PI)).astype(np.intp) % n_sectors
    batch = d.shape[:-1]
    minima = np.full((*batch, n_sectors), float(range_max))
    # one flat index per point into the (..., n_sectors) result: robot row, then sector
    row_start = n_sectors * np.arange(math.prod(batch)).reshape((*batch, 1))
    np.minimum.at(minima.reshape(-1), (row_start + k).reshape(-1),
                  np.where(valid, d, math.inf).reshape(-1))
    return minima


def _sector_minima_native(kernel: ModuleType, q: np.ndarray, outline: OutlineConfig,
                          n_sectors: int, range_max: float,
                          points_d: np.ndarray | None) -> np.ndarray | None:
    """:func:`sector_minima` of the (..., m, 2) points ``q`` in one compiled call, or None
    when the kernel does not take the arguments (``points_d`` not (..., m), or a finite
    ``points_d`` for a ``nan`` point, which has no sector)."""
    if points_d is not None:
        points_d = np.ascontiguousarray(points_d, dtype=float)
        if points_d.shape != q.shape[:-1]:
            return None
    minima = np.empty((*q.shape[:-2], n_sectors))
    if kernel.sector_minima(minima, np.ascontiguousarray(q), points_d, *_outline_args(outline),
                            float(range_max)):
        return minima
    return None


def clusters(points: np.ndarray, outline: OutlineConfig, gap: float = 0.3) -> list[ObstacleReading]:
    """Extension (not in the patent): one nearest-obstacle reading per cluster of points.

    One robot at a time (the number of clusters differs between robots). Points are ordered
    by bearing (``atan2`` from the robot centre) and split wherever two consecutive points are
    more than ``gap`` apart; the ordering is circular, so the last and the first cluster merge
    when their end points are within ``gap``. The readings feed
    ``potential.potential_field_sum``.

    Args:
        points: (m, 2) obstacle points in the robot frame [m] (one robot's row of a batch);
            non-finite rows are ignored.
        outline: the robot footprint.
        gap: largest distance between consecutive points of one cluster [m].

    Returns:
        One reading per cluster, nearest first; empty when there are no points.
    """
    q = np.asarray(points, dtype=float).reshape(-1, 2)
    d = _distance(q, outline)
    ok = np.isfinite(d)
    q, d = q[ok], d[ok]
    if q.shape[0] == 0:
        return []
    order = np.argsort(np.arctan2(q[:, 1], q[:, 0]), kind="stable")
    q, d = q[order], d[order]
    step = np.hypot(*(q[1:] - q[:-1]).T)
    labels = np.concatenate(([0], np.cumsum(step > gap)))
    if labels[-1] > 0 and math.hypot(*(q[-1] - q[0])) <= gap:
        labels[labels == labels[-1]] = 0
    by_label = np.lexsort((d, labels))  # by label, then by distance
    sorted_labels = labels[by_label]
    first = by_label[np.concatenate(([True], sorted_labels[1:] != sorted_labels[:-1]))]
    first = first[np.argsort(d[first], kind="stable")]
    theta, r = _readings(q[first], d[first], outline)
    return [ObstacleReading(d=float(d[i]), theta=float(t), r=ri, point=q[i].copy())
            for i, t, ri in zip(first, theta, r)]


# ------------------------------------------------------------------ compiled kernels
_OBSTACLE_ABI = 1
"""Version of the kernels' calls; the extension must report the same (``ABI``)."""

_NATIVE_NAME = "follow_env.controller.obstacle_native"


def _same_reading(a: ObstacleReading, b: ObstacleReading) -> bool:
    """Two readings with the same numbers (:func:`~follow_env.native.same_numbers` field by
    field)."""
    return all(same_numbers(getattr(a, name), getattr(b, name))
               for name in ("d", "theta", "r", "point"))


def _problem(extension: ModuleType) -> str | None:
    """Why the compiled kernels cannot be used (a stale build, this CPU's numpy arctan2 not
    the C library's: :class:`~follow_env.native.Unsupported`, or other numbers than the numpy
    reference on a few hand-made batches), or None."""
    abi = getattr(extension, "ABI", None)
    if abi != _OBSTACLE_ABI:
        return (f"{_NATIVE_NAME} is stale (ABI {abi}, need {_OBSTACLE_ABI}); rebuild it with "
                "pip install -e .")
    differs = libm_differs(("arctan2",))  # the kernels call atan2 (and hypot: never SIMD)
    if differs is not None:
        return Unsupported(f"{_NATIVE_NAME} is not used on this CPU: numpy's float64 "
                           f"{differs} is not the C library's, which the kernels call")
    nan, inf = math.nan, math.inf
    # three robots, eight beams: no returns, a tie (+-angle), contact, the person at a beam
    angles = np.array([0.0, 0.5, -0.5, 1.0, math.pi, -2.0, 2.5, -math.pi / 2])
    ranges = np.array([[2.0, 1.0, 1.0, nan, 0.3, inf, -1.0, 0.0],
                       [0.25, 3.0, 0.2, 1.5, nan, 0.8, 0.8, 2.0],
                       [nan, nan, nan, nan, nan, nan, nan, nan]])
    scan = LidarScan(angles=angles, ranges=ranges, origin=np.array([0.05, 0.0]))
    readings = Readings(t=np.zeros(3), camera=None, wheel_speeds=np.zeros((3, 2)),
                        imu_yaw=np.zeros(3), lidar=scan)
    person = np.array([[2.05, 0.0], [nan, nan], [0.0, 1.0]])
    # bearings of exactly +-pi, the centre, a point on the outline, no return
    points = np.array([[[-1.0, 0.0], [-1.0, -0.0], [0.0, 0.0], [0.3, 0.0], [nan, nan],
                        [0.1, -2.0]]])
    for outline in (OutlineConfig(shape="circle", radius=0.25),
                    OutlineConfig(shape="rectangle", length=0.6, width=0.4)):
        if not same_numbers(_lidar_points_native(extension, scan), lidar_points(scan)):
            break
        found = _detect_native(extension, sensor_points(readings, outline), person,
                               np.array([0.5, 0.5, 0.0]), outline)
        want = detect_points(readings, outline, person=person,
                             person_gate=np.array([0.5, 0.5, 0.0]))
        if found is None or not (_same_reading(found[0], want[0])
                                 and same_numbers(found[1], want[1])
                                 and same_numbers(found[2], want[2])):
            break
        if not all(same_numbers(_sector_minima_native(extension, q, outline, n, 3.0, d),
                                sector_minima(q, outline, n, 3.0, d))
                   for q, d in ((points, None), (want[1], None), (want[1], want[2]))
                   for n in (1, 3, 8)):
            break
    else:
        return None
    return (f"{_NATIVE_NAME} gives other numbers than the numpy reference (built with other "
            "floating-point flags?); rebuild it with pip install -e .")


_SWITCH = Switch(None, _NATIVE_NAME)  # the reference while the built kernels are checked
_EXTENSION = load_extension(_NATIVE_NAME, _problem, "using numpy")
NATIVE: bool = _EXTENSION is not None
"""True when the compiled kernels ``follow_env.controller.obstacle_native`` loaded (and are
used by default)."""

_SWITCH = Switch(_EXTENSION, _NATIVE_NAME)  # .active: what the functions call
use_native = _SWITCH.use
"""``with use_native(False):`` the numpy reference inside the block (``True``: the kernels;
RuntimeError when they are not loaded)."""
