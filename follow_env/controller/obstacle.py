"""Module 1002, obstacle detection: range readings -> ``r``, ``d``, ``theta`` (patent
[0064]-[0071], SPEC §1.1).

The sensors ([0065]: a 2D lidar, a ring of IR sensors, a ring of ultrasonic sensors) give
obstacle points in the robot frame (X forward, Y left). The quantity the potential field needs
is the shortest segment ``r`` between the robot's outline and the obstacle's outline, pointing
**from the obstacle to the robot** ([0071]), its length ``d = |r|`` and its angle
``theta = atan2(ry, rx)`` to the robot X axis. A sensed point is the part of the obstacle
outline that faces the robot, so the shortest outline-to-outline segment is the shortest
segment from the robot outline to the nearest sensed point.

Examples of the sign convention: an obstacle dead ahead gives ``r`` pointing backwards,
``theta = pi``; an obstacle on the right (negative Y) gives ``r`` pointing left,
``theta = +pi/2``.

Contact: a point on or inside the outline has ``d = 0`` and ``r = (0, 0)``; ``theta`` is then
the direction opposite to the outward normal of the nearest outline edge (still "from the
obstacle into the robot"), so the potential field keeps a direction to push in.

Choices the patent leaves open (documented here):
    * ultrasonic cone: an echo at range ``rho`` lies somewhere on the arc of radius ``rho``
      spanning ``+-half_angle`` about the beam axis; the point used is the point of that arc
      nearest the robot outline (the conservative choice: the obstacle may be that close),
      found in closed form (see :func:`ring_points`).
    * a robot-frame point exactly at the centre of a circle outline has no direction; it
      counts as dead ahead (``theta = pi``).
    * extensions not in the patent: :func:`sector_minima` (a fixed-size summary for learning
      agents) and :func:`clusters` (one reading per obstacle for ``potential_field_sum``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.controller.readings import LidarScan, Observation, RangeRing
from follow_env.controller.robot import OutlineConfig
from follow_env.controller.schema import choice

OBSTACLE_SENSORS = ("lidar", "ir", "ultrasonic")
_CHECKED_SENSORS: list = [OBSTACLE_SENSORS]
"""The sensor-name tuple :func:`detect` validated last (a config's, the same every tick)."""

_NO_POINTS = np.empty((0, 2))
_ZERO = np.zeros(())  # comparing with a 0-d array skips numpy's Python-scalar conversion
_TWO_PI = 2.0 * math.pi
_FACE_DIRECTIONS = np.array([0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi])
"""Directions of the rectangle's face normals (+-X, +-Y) [rad]."""
_CORNER_SIGNS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


@dataclass(frozen=True)
class ObstacleReading:
    """The nearest obstacle as module 1002 reports it (patent [0071]).

    Attributes:
        d: shortest outline-to-outline distance ``|r|`` [m]; ``inf`` when nothing is seen.
        theta: angle of ``r`` to the robot X axis [rad] in (-pi, pi]; ``nan`` when nothing.
        r: (2,) shortest segment from the obstacle point to the robot outline, robot frame
            [m]; ``(0, 0)`` in contact; ``nan`` when nothing is seen.
        point: (2,) the nearest obstacle point in the robot frame [m]; ``nan`` when nothing.
    """

    d: float
    theta: float
    r: np.ndarray
    point: np.ndarray


NO_OBSTACLE = ObstacleReading(
    d=math.inf, theta=math.nan, r=np.full(2, np.nan), point=np.full(2, np.nan)
)
"""The reading when no sensor sees anything."""


# ------------------------------------------------------------------ outline distance
def _half_extents(outline: OutlineConfig) -> tuple[float, float]:
    """Half length (X) and half width (Y) of a rectangle outline [m]."""
    return 0.5 * outline.length, 0.5 * outline.width


def _radius(outline: OutlineConfig) -> np.ndarray:
    """``outline.radius`` as a 0-d array (a cheaper numpy operand than a float), memoised."""
    global _LAST_RADIUS
    memo = _LAST_RADIUS  # read once, replaced whole (as the scan memos below)
    if memo[0] is not outline:
        memo = _LAST_RADIUS = (outline, np.array(float(outline.radius)))
    return memo[1]


_LAST_RADIUS: tuple = (None, None)


def _distance_xy(x: np.ndarray, y: np.ndarray, outline: OutlineConfig) -> np.ndarray:
    """:func:`_distance` of the points ``(x, y)``, both (m,) [m] -> (m,) [m]."""
    if outline.shape == "circle":
        d = np.hypot(x, y)
        d -= _radius(outline)
        return np.maximum(d, _ZERO, out=d)
    hx, hy = _half_extents(outline)
    ex = np.abs(x)
    ex -= hx
    np.maximum(ex, _ZERO, out=ex)
    ey = np.abs(y)
    ey -= hy
    np.maximum(ey, _ZERO, out=ey)
    return np.hypot(ex, ey, out=ex)


def _distance(q: np.ndarray, outline: OutlineConfig) -> np.ndarray:
    """Outline distance only (the cheap per-tick path): ``q`` (..., 2) [m] -> (...,) [m]."""
    if outline.shape == "circle":
        d = np.hypot(q[..., 0], q[..., 1])
        if type(d) is not np.ndarray:  # one point: a numpy scalar
            return np.maximum(d - outline.radius, 0.0)
        d -= outline.radius
        return np.maximum(d, _ZERO, out=d)
    hx, hy = _half_extents(outline)
    ex = np.maximum(np.abs(q[..., 0]) - hx, 0.0)
    ey = np.maximum(np.abs(q[..., 1]) - hy, 0.0)
    return np.hypot(ex, ey)


def _outline_geometry(points: np.ndarray, outline: OutlineConfig) -> tuple[np.ndarray, np.ndarray]:
    """Distance and nearest boundary point of the outline, vectorised.

    Args:
        points: (n, 2) points in the robot frame [m].
        outline: the robot footprint.

    Returns:
        ``d`` (n,) [m] (0 on or inside) and ``closest`` (n, 2) the nearest points of the
        outline boundary [m].
    """
    q = np.asarray(points, dtype=float).reshape(-1, 2)
    d = _distance(q, outline)
    if outline.shape == "circle":
        norm = np.hypot(q[:, 0], q[:, 1])
        safe = np.where(norm > 0.0, norm, 1.0)
        unit = np.where((norm > 0.0)[:, None], q / safe[:, None], np.array([1.0, 0.0]))
        return d, outline.radius * unit
    half = np.array(_half_extents(outline))
    sign = np.where(q >= 0.0, 1.0, -1.0)
    slack = half - np.abs(q)  # (n, 2) distance to the X faces and to the Y faces
    pin_x = slack[:, 0] <= slack[:, 1]  # inside: the nearest face is an X face
    pinned = np.column_stack((pin_x, ~pin_x))
    inner = np.where(pinned, sign * half, q)
    closest = np.where((d > 0.0)[:, None], np.clip(q, -half, half), inner)
    return d, closest


def outline_distance(points: np.ndarray, outline: OutlineConfig) -> tuple[np.ndarray, np.ndarray]:
    """Shortest distance from each point to the robot outline (patent [0065]).

    Circle: ``max(|q| - R, 0)``. Rectangle (``length`` along X, ``width`` along Y, centred):
    the exact point-to-box distance, 0 on or inside.

    Args:
        points: (n, 2) points in the robot frame [m].
        outline: the robot footprint.

    Returns:
        ``d`` (n,) distances [m] and ``closest`` (n, 2) the nearest points of the outline
        boundary [m] (for a point inside, the nearest boundary point; for the centre of a
        circle, ``(R, 0)``).
    """
    return _outline_geometry(points, outline)


def _contact(x: float, y: float, outline: OutlineConfig) -> tuple[float, float, float]:
    """Distance [m] of one point to the outline and the outward unit normal ``(nx, ny)`` of
    the outline at the nearest boundary point (for a point outside: ``(q - closest) / d``)."""
    if outline.shape == "circle":
        norm = math.hypot(x, y)
        if norm == 0.0:
            return 0.0, 1.0, 0.0
        return max(norm - outline.radius, 0.0), x / norm, y / norm
    hx, hy = _half_extents(outline)
    sx = 1.0 if x >= 0.0 else -1.0
    sy = 1.0 if y >= 0.0 else -1.0
    ex, ey = abs(x) - hx, abs(y) - hy
    if ex > 0.0 or ey > 0.0:
        ex, ey = max(ex, 0.0), max(ey, 0.0)
        d = math.hypot(ex, ey)
        return d, sx * ex / d, sy * ey / d
    if -ex <= -ey:  # inside or on: the nearest face is an X face
        return 0.0, sx, 0.0
    return 0.0, 0.0, sy


def _reading(x: float, y: float, d: float, outline: OutlineConfig) -> ObstacleReading:
    """The reading of obstacle point ``(x, y)`` at outline distance ``d`` [m]: ``r`` is
    ``d`` times the inward normal of the outline at the nearest boundary point."""
    if outline.shape == "circle":  # _contact, inlined
        norm = math.hypot(x, y)
        nx, ny = (1.0, 0.0) if norm == 0.0 else (x / norm, y / norm)
    else:
        _, nx, ny = _contact(x, y, outline)
    theta = math.atan2(-ny, -nx) + 0.0  # + 0.0 turns -0.0 into 0.0
    if theta == -math.pi:  # keep theta in (-pi, pi]: dead ahead is +pi
        theta = math.pi
    reading = object.__new__(ObstacleReading)  # frozen, no __post_init__: skip __init__
    reading.__dict__.update(d=float(d), theta=theta, r=np.array([0.0 - d * nx, 0.0 - d * ny]),
                            point=np.array([x, y]))
    return reading


# --------------------------------------------------------------------- sensors
def _polar(origin: np.ndarray, rho: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Points ``origin + rho * (cos angle, sin angle)``: (n, 2) [m]."""
    out = np.empty((rho.shape[0], 2))
    np.cos(angle, out=out[:, 0])
    np.sin(angle, out=out[:, 1])
    out *= rho[:, None]
    out += origin
    return out


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Wrap angles to ``[-pi, pi]`` [rad]."""
    return angle - _TWO_PI * np.rint(angle / _TWO_PI)


def lidar_points(scan: LidarScan) -> np.ndarray:
    """The valid returns of a lidar scan as robot-frame points (patent [0065]).

    Args:
        scan: the scan; ``nan``/``inf``/non-positive ranges are no return.

    Returns:
        (m, 2) points ``origin + range * (cos angle, sin angle)`` [m], robot frame, read-only
        (the last scan's points are memoised).
    """
    global _LAST_SCAN
    memo = _LAST_SCAN  # one read: the memo is replaced whole, never changed in place
    if memo[0] is scan and memo[1] is not None:
        return memo[1]
    x, y = _lidar_xy(scan)
    points = np.empty((x.shape[0], 2))
    points[:, 0] = x
    points[:, 1] = y
    points.setflags(write=False)
    _LAST_SCAN = (scan, points, x, y)
    return points


def _lidar_xy(scan: LidarScan) -> tuple[np.ndarray, np.ndarray]:
    """The coordinates ``x``, ``y`` (m,) [m] of :func:`lidar_points`, memoised per scan (the
    controller's detection needs only these; the (m, 2) points are made when asked for).
    Internal: the arrays are shared, callers must not write to them."""
    global _LAST_SCAN, _LAST_BEAMS, _LAST_MOUNT
    memo = _LAST_SCAN  # one read each: the memos are replaced whole (safe across threads)
    if memo[0] is scan:
        return memo[2], memo[3]
    rho = np.asarray(scan.ranges, dtype=float)
    angles = scan.angles
    beams = _LAST_BEAMS
    if beams[0] is angles:  # the same read-only beam directions as the last scan
        cos, sin = beams[1], beams[2]
    else:
        angles = np.asarray(angles, dtype=float)
        unit = np.empty((angles.shape[0], 2))
        np.cos(angles, out=unit[:, 0])  # as _polar does, so the points are bit-identical
        np.sin(angles, out=unit[:, 1])
        cos, sin = unit[:, 0].copy(), unit[:, 1].copy()
        if _constant(angles):
            _LAST_BEAMS = (angles, cos, sin)
    valid = np.isfinite(rho)
    valid &= rho > _ZERO
    rho, cos, sin = rho[valid], cos[valid], sin[valid]  # (no-return beams are the rule)
    origin = scan.origin
    mount = _LAST_MOUNT
    if mount[0] is origin:  # the same read-only mount as the last scan
        ox, oy = mount[1], mount[2]
    else:
        origin = np.asarray(origin, dtype=float)
        ox, oy = np.array(origin[0]), np.array(origin[1])  # 0-d: the cheapest operands
        if _constant(origin):
            _LAST_MOUNT = (origin, ox, oy)
    x = cos * rho  # origin + rho * (cos, sin), as _polar computes it
    x += ox
    y = sin * rho
    y += oy
    _LAST_SCAN = (scan, None, x, y)
    return x, y


_LAST_SCAN: tuple = (None, None, None, None)
"""One-entry memo of :func:`lidar_points`: ``(scan, points or None, x, y)``. A control tick asks
for the points of the same (frozen) scan several times (the controller's detection, the env's
observation and sector minima); the read-only results are shared."""

_LAST_BEAMS: tuple = (None, None, None)
_LAST_MOUNT: tuple = (None, None, None)
"""One-entry memos of the fixed scan geometry, ``(angles, cos, sin)`` and ``(origin, ox, oy)``:
a lidar driver hands out the same read-only ``angles`` and ``origin`` arrays with every scan,
so the trigonometry is done once (see :func:`_constant`). Each memo is a tuple replaced whole
and read once, so threads running controllers side by side never see a torn entry."""


def _constant(a: np.ndarray) -> bool:
    """A read-only array that owns its data: nothing can write to it without first making it
    writeable again, so it may be memoised by identity (as a frozen scan may)."""
    flags = a.flags
    return not flags.writeable and flags.owndata


def _clip_to_cone(direction: np.ndarray, axis: np.ndarray, half_angle: float) -> np.ndarray:
    """The direction inside each cone ``axis +- half_angle`` closest to ``direction`` [rad];
    ``direction`` (n, k), ``axis`` (n, 1)."""
    return axis + np.minimum(np.maximum(_wrap(direction - axis), -half_angle), half_angle)


def _cone_directions(
    pos: np.ndarray,
    axis: np.ndarray,
    rho: np.ndarray,
    half_angle: float,
    outline: OutlineConfig | None,
) -> np.ndarray:
    """Direction [rad] of the point of each ultrasonic arc nearest the outline.

    Circle outline or none (nearest the robot centre): ``|m + rho u(a)|`` is smallest for
    the ``a`` in the cone closest to the direction from the mount ``m`` to the centre.
    Rectangle: the distance to the box along the arc is smallest at a cone edge or where the
    arc's radial direction points at a corner (corner nearest) or along a face normal (face
    nearest); the best of those candidates, clipped to the cone, is taken. Exact whenever the
    arc stays outside the outline.
    """
    n = axis.shape[0]
    ax = axis[:, None]
    to_centre = np.arctan2(-pos[:, 1], -pos[:, 0])
    if outline is None or outline.shape == "circle":
        return _clip_to_cone(to_centre[:, None], ax, half_angle)[:, 0]
    corners = _CORNER_SIGNS * np.array(_half_extents(outline))  # (4, 2)
    candidates = np.empty((n, 11))
    candidates[:, 0] = to_centre
    candidates[:, 1] = axis - half_angle
    candidates[:, 2] = axis + half_angle
    candidates[:, 3:7] = np.arctan2(
        corners[None, :, 1] - pos[:, 1:2], corners[None, :, 0] - pos[:, 0:1]
    )
    candidates[:, 7:] = _FACE_DIRECTIONS
    candidates = _clip_to_cone(candidates, ax, half_angle)
    arc = np.empty((n, 11, 2))
    np.cos(candidates, out=arc[..., 0])
    np.sin(candidates, out=arc[..., 1])
    arc *= rho[:, None, None]
    arc += pos[:, None, :]
    pick = np.argmin(_distance(arc, outline), axis=1)
    return candidates[np.arange(n), pick]


def ring_points(ring: RangeRing, outline: OutlineConfig | None = None) -> np.ndarray:
    """The valid echoes of an IR or ultrasonic ring as robot-frame points (patent [0065]).

    IR (``half_angle == 0``): ``position + range * (cos dir, sin dir)``. Ultrasonic cone
    (``half_angle > 0``): the echo is somewhere on the arc of radius ``range`` about the mount
    spanning ``dir +- half_angle``; the point used is the arc point nearest the robot outline
    (conservative: the obstacle may be that close), in closed form. Without ``outline`` it is
    the arc point nearest the robot centre (the same point for a circle outline).

    Args:
        ring: the ring readings; ``nan``/``inf``/non-positive ranges are no echo.
        outline: the robot footprint, to pick the ultrasonic arc point (optional).

    Returns:
        (m, 2) points [m], robot frame.
    """
    rho = np.asarray(ring.ranges, dtype=float)
    pos = np.asarray(ring.positions, dtype=float).reshape(-1, 2)
    axis = np.asarray(ring.directions, dtype=float)
    valid = np.isfinite(rho)
    valid &= rho > _ZERO
    if np.count_nonzero(valid) != valid.shape[0]:
        rho, pos, axis = rho[valid], pos[valid], axis[valid]
    if ring.half_angle > 0.0 and rho.shape[0] > 0:
        axis = _cone_directions(pos, axis, rho, float(ring.half_angle), outline)
    return _polar(pos, rho, axis)


# ------------------------------------------------------------------ the reading
def nearest_obstacle(points: np.ndarray, outline: OutlineConfig) -> ObstacleReading:
    """The shortest outline-to-outline segment over all points (patent [0071]).

    ``r = closest_outline_point - obstacle_point``, ``theta = atan2(ry, rx)``, ``d = |r|``.
    For a circle robot of radius ``R`` and an obstacle point straight ahead at ``(1, 0)``:
    ``r`` points backwards, ``theta = pi``, ``d = 1 - R``.

    Args:
        points: (m, 2) obstacle points in the robot frame [m]; non-finite rows are ignored.
        outline: the robot footprint.

    Returns:
        The reading of the point with the smallest ``d`` (the first one on a tie);
        :data:`NO_OBSTACLE` when there are no points.
    """
    q = np.asarray(points, dtype=float).reshape(-1, 2)
    if q.shape[0] == 0:
        return NO_OBSTACLE
    d = np.fmin(_distance(q, outline), math.inf)  # nan rows -> inf
    i = int(np.argmin(d))
    if not d[i] < math.inf:
        return NO_OBSTACLE
    return _reading(float(q[i, 0]), float(q[i, 1]), float(d[i]), outline)


def sensor_points(
    observation: Observation, outline: OutlineConfig, sensors: tuple[str, ...] = OBSTACLE_SENSORS
) -> np.ndarray:
    """The pooled robot-frame points of the fitted obstacle sensors named in ``sensors``.

    Args:
        observation: this tick's readings; sensors that are ``None`` are skipped.
        outline: the robot footprint (picks the ultrasonic arc point).
        sensors: names from ``("lidar", "ir", "ultrasonic")``.

    Returns:
        (m, 2) points [m], robot frame.

    Raises:
        ConfigError: an unknown sensor name.
    """
    parts = []
    for i, name in enumerate(sensors):
        if name not in OBSTACLE_SENSORS:
            choice(name, f"sensors[{i}]", OBSTACLE_SENSORS)
        reading = getattr(observation, name)
        if reading is None:
            continue
        if name == "lidar":
            parts.append(lidar_points(reading))
        else:
            parts.append(ring_points(reading, outline))
    if not parts:
        return _NO_POINTS
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def exclude_person(points: np.ndarray, person: np.ndarray | None, gate: float) -> np.ndarray:
    """Drop the points within ``gate`` of the tracked person (they are the person, not an
    obstacle).

    The range sensors see the followed person too, and at the follow distance ``Ds`` the person
    is inside ``d0``: without this gate the field would push the robot away from the very
    person it follows. The patent's obstacle is everything but the target; this is how we
    tell them apart (an addition the patent does not spell out).

    Args:
        points: (m, 2) obstacle points, robot frame [m].
        person: (2,) person estimate in the robot frame [m], or None (nothing dropped).
        gate: radius around the person estimate [m]; 0 disables the gate.
    """
    if person is None or gate <= 0.0 or len(points) == 0:
        return points
    dx = points[:, 0] - person[0]
    dy = points[:, 1] - person[1]
    return points[dx * dx + dy * dy > gate * gate]


def detect(
    observation: Observation,
    outline: OutlineConfig,
    sensors: tuple[str, ...] = OBSTACLE_SENSORS,
    person: np.ndarray | None = None,
    person_gate: float = 0.0,
) -> ObstacleReading:
    """Module 1002: the nearest obstacle over the union of the named, fitted sensors.

    Args:
        observation: this tick's readings.
        outline: the robot footprint.
        sensors: which sensors to pool, from ``("lidar", "ir", "ultrasonic")``.
        person: (2,) the followed person's estimate in the robot frame [m], or None.
        person_gate: points within this radius of ``person`` are ignored [m]
            (:func:`exclude_person`).

    Returns:
        The nearest obstacle reading (:data:`NO_OBSTACLE` if nothing is seen).

    Raises:
        ConfigError: an unknown sensor name.
    """
    if sensors is not _CHECKED_SENSORS[0]:
        for i, name in enumerate(sensors):
            if name not in OBSTACLE_SENSORS:
                choice(name, f"sensors[{i}]", OBSTACLE_SENSORS)
        if type(sensors) is tuple:
            _CHECKED_SENSORS[0] = sensors
    lidar = None
    present = 0
    for name in sensors:
        reading = getattr(observation, name)
        if reading is not None:
            present += 1
            if name == "lidar":
                lidar = reading
    if present == 1 and lidar is not None:  # the lidar alone: no (m, 2) array needed
        x, y = _lidar_xy(lidar)
        if x.shape[0] == 0:
            return NO_OBSTACLE
        return _nearest_xy(x, y, _distance_xy(x, y, outline), outline, person, person_gate)
    return _nearest_excluding(sensor_points(observation, outline, sensors), outline, person,
                              person_gate)


def _nearest_excluding(points: np.ndarray, outline: OutlineConfig, person: np.ndarray | None,
                       gate: float) -> ObstacleReading:
    """``nearest_obstacle(exclude_person(points, person, gate), outline)``, cheaper, with the
    same result bit for bit.

    The nearest point overall is often not the person's: it is then also the nearest of the
    kept points (the first on a tie, as ``argmin`` picks), so the gate is tested on that one
    point only; when it is the person's, it is dropped and the next nearest tested, and only a
    gate holding many points gets the whole mask.
    """
    if len(points) == 0:
        return NO_OBSTACLE
    return _nearest_xy(points[:, 0], points[:, 1], _distance(points, outline), outline, person,
                       gate)


def _nearest_xy(xs: np.ndarray, ys: np.ndarray, d: np.ndarray, outline: OutlineConfig,
                person: np.ndarray | None, gate: float) -> ObstacleReading:
    """:func:`_nearest_excluding` of the (m >= 1) points ``(xs, ys)`` at outline distances
    ``d`` (a scratch array: entries are overwritten)."""
    i = d.argmin()
    di = float(d[i])
    if di != di:  # a nan row: the general path (nan rows count as no point)
        points = np.column_stack((xs, ys))
        return nearest_obstacle(exclude_person(points, person, gate), outline)
    x, y = float(xs[i]), float(ys[i])
    if person is not None and not gate <= 0.0:  # exclude_person's test, nan included
        px, py = float(person[0]), float(person[1])
        g2 = gate * gate
        tries = 0
        while True:
            dx, dy = x - px, y - py
            if dx * dx + dy * dy > g2 or not di < math.inf:
                break
            # The nearest remaining point is the person's: drop it and take the next one.
            # Each argmin is the first minimum of the points not yet dropped, so the first
            # kept one found is the first minimum of all kept points, as with the full mask.
            tries += 1
            if tries > 4:  # a large gate full of points: the mask at once
                dx = xs - px
                dx *= dx
                dy = ys - py
                dy *= dy
                dx += dy
                d = np.where(dx > g2, d, math.inf)
            else:
                d[i] = math.inf
            i = d.argmin()
            di = float(d[i])
            x, y = float(xs[i]), float(ys[i])
            if tries > 4:
                break
    if not di < math.inf:
        return NO_OBSTACLE
    return _reading(x, y, di, outline)


# ------------------------------------------------------------------- extensions
def _finite(points: np.ndarray, outline: OutlineConfig) -> tuple[np.ndarray, np.ndarray]:
    """The finite rows of ``points`` (m, 2) [m] and their outline distances (m,) [m]."""
    q = np.asarray(points, dtype=float).reshape(-1, 2)
    d = _distance(q, outline)
    ok = np.isfinite(d)
    if not ok.all():
        q, d = q[ok], d[ok]
    return q, d


def sector_minima(
    points: np.ndarray, outline: OutlineConfig, n_sectors: int, range_max: float
) -> np.ndarray:
    """Extension (not in the patent): the smallest outline distance per bearing sector.

    Sector ``k`` covers bearings (``atan2`` from the robot centre) in
    ``[-pi + k*2pi/n, -pi + (k+1)*2pi/n)``; a bearing of exactly ``pi`` falls in sector 0
    (it is ``-pi``). Values are capped at ``range_max``; an empty sector gives ``range_max``.

    Args:
        points: (m, 2) obstacle points in the robot frame [m]; non-finite rows are ignored.
        outline: the robot footprint.
        n_sectors: number of sectors (>= 1).
        range_max: value of an empty sector and cap [m].

    Returns:
        (n_sectors,) minimum distances [m].

    Raises:
        ValueError: ``n_sectors < 1``.
    """
    if n_sectors < 1:
        raise ValueError(f"n_sectors: must be >= 1, got {n_sectors}")
    q, d = _finite(points, outline)
    minima = np.full(n_sectors, float(range_max))
    if q.shape[0] == 0:
        return minima
    bearing = np.arctan2(q[:, 1], q[:, 0])
    k = np.floor((bearing + math.pi) * (n_sectors / _TWO_PI)).astype(np.intp) % n_sectors
    np.minimum.at(minima, k, d)
    return minima


def clusters(points: np.ndarray, outline: OutlineConfig, gap: float = 0.3) -> list[ObstacleReading]:
    """Extension (not in the patent): one nearest-obstacle reading per cluster of points.

    Points are ordered by bearing (``atan2`` from the robot centre) and split wherever two
    consecutive points are more than ``gap`` apart; the ordering is circular, so the last
    and the first cluster merge when their end points are within ``gap``. The readings feed
    ``potential.potential_field_sum``.

    Args:
        points: (m, 2) obstacle points in the robot frame [m]; non-finite rows are ignored.
        outline: the robot footprint.
        gap: largest distance between consecutive points of one cluster [m].

    Returns:
        One reading per cluster, nearest first; empty when there are no points.
    """
    q, d = _finite(points, outline)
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
    return [_reading(float(q[i, 0]), float(q[i, 1]), float(d[i]), outline) for i in first]
