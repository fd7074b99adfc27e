"""What a scenario is: the robot's start, the person's walk, static obstacles, pedestrians.

All frozen dataclasses, world frame (x, y on the floor, yaw counter-clockwise from +x), metres,
seconds and radians. Every ``__post_init__`` checks its fields and normalises points to tuples
of Python floats (so two scenarios built from lists, tuples or numpy arrays compare equal);
errors are :class:`~follow_env.config.ConfigError` naming the field, which the YAML
loader prefixes with the entry (``"obstacles[2].radius: must be > 0, got -1"``).

Static obstacles are solid: a circle (a pillar), a rotated box, or a thick wall (a box of
``thickness`` around the centre line from ``start`` to ``end``, flat ends flush with the end
points, as in :func:`follow_env.geometry.wall_corners`). Walls are at least
:data:`MIN_WALL_THICKNESS` thick: pymunk lets a body tunnel through a thinner one.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from follow_env.config import ConfigError, number_text_hint, require

if TYPE_CHECKING:
    from follow_env.geometry import StaticGeometry
    from follow_env.scenarios.trajectory import PersonTrajectory

SCHEMA_VERSION = 1
"""Version of the scenario file format (the ``version:`` key)."""

MIN_WALL_THICKNESS = 0.1
"""Thinnest wall accepted [m] (thin walls would let bodies tunnel through)."""

TORSO_HEIGHT_RATIO = 0.55
"""Height of the person's tracked torso point as a fraction of body height: the body's centre
of mass (about 0.55 of stature in standard anthropometric tables), close to the centre of a
person detector's bounding box."""

MAX_DURATION = 3600.0
"""Longest episode a scenario may ask for [s] (one hour). The world retries a blocked
person's respawn once per 0.1 s of episode, and the env runs ``duration / dt`` steps: a
``duration`` of ``1e9`` would make either loop run practically for ever. The generated
families stay far below (see :data:`follow_env.scenarios.families.DURATION`)."""

MIN_WAYPOINT_SPACING = 1e-3
"""Consecutive waypoints closer than this [m] are rejected (they define no direction)."""

Point = tuple[float, float]


def fmt(value: float) -> str:
    """A number as an error message shows it: ``-1`` rather than ``-1.0``."""
    return f"{value:.12g}"


def _real(value: Any, field: str) -> float:
    """``value`` as a finite float, else a ConfigError naming ``field``."""
    out = value
    if type(value) is not float:  # generated scenarios hold floats: no ABC check for them
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            hint = number_text_hint(value)
            shown = f"the text {value!r}{hint}" if hint else repr(value)
            raise ConfigError(f"{field}: expected a number, got {shown}")
        out = float(value)
    require(math.isfinite(out), field, f"must be finite, got {value!r}")
    return out


def _positive(value: Any, field: str, unit: str = "") -> float:
    out = _real(value, field)
    require(out > 0.0, field, f"must be > 0{unit}, got {fmt(out)}")
    return out


def _non_negative(value: Any, field: str, unit: str = "") -> float:
    out = _real(value, field)
    require(out >= 0.0, field, f"must be >= 0{unit}, got {fmt(out)}")
    return out


def _vector(value: Any, field: str, n: int) -> tuple[float, ...]:
    """A length-``n`` sequence of finite numbers as a tuple of floats."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ConfigError(f"{field}: expected a list of {n} numbers, got {value!r}")
    require(len(value) == n, field, f"expected {n} numbers, got {len(value)}")
    return tuple(_real(v, f"{field}[{i}]") for i, v in enumerate(value))


def _point(value: Any, field: str) -> Point:
    x, y = _vector(value, field, 2)
    return x, y


def _waypoints(value: Any, field: str) -> tuple[Point, ...]:
    """At least two points, consecutive ones more than MIN_WAYPOINT_SPACING apart."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ConfigError(f"{field}: expected a list of [x, y] points, got {value!r}")
    require(len(value) >= 2, field, f"needs at least 2 points, got {len(value)}")
    points = tuple(_point(p, f"{field}[{i}]") for i, p in enumerate(value))
    for i in range(1, len(points)):
        gap = math.dist(points[i - 1], points[i])
        require(gap > MIN_WAYPOINT_SPACING, f"{field}[{i}]",
                f"must differ from the previous waypoint (they are {fmt(gap)} m apart)")
    return points


def _set(obj: object, name: str, value: Any) -> None:
    """Normalise a field of a frozen dataclass in ``__post_init__``."""
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class CircleObstacle:
    """A round pillar.

    Attributes:
        center: (x, y) [m].
        radius: [m], > 0.
    """

    kind: ClassVar[str] = "circle"
    center: Point
    radius: float

    def __post_init__(self) -> None:
        _set(self, "center", _point(self.center, "center"))
        _set(self, "radius", _positive(self.radius, "radius"))


@dataclass(frozen=True)
class BoxObstacle:
    """A rotated rectangle.

    Attributes:
        center: (x, y) [m].
        size: (w, h) [m]: extent along the box's own x and y axes, both > 0.
        angle: rotation of the box's x axis from world +x [rad], counter-clockwise.
    """

    kind: ClassVar[str] = "box"
    center: Point
    size: Point
    angle: float = 0.0

    def __post_init__(self) -> None:
        _set(self, "center", _point(self.center, "center"))
        w, h = _point(self.size, "size")
        require(w > 0.0 and h > 0.0, "size", f"must be > 0, got [{fmt(w)}, {fmt(h)}]")
        _set(self, "size", (w, h))
        _set(self, "angle", _real(self.angle, "angle"))

    def corners(self) -> np.ndarray:
        """(4, 2) corners [m], counter-clockwise from the local (-w/2, -h/2) corner."""
        (cx, cy), (w, h) = self.center, self.size
        c, s = math.cos(self.angle), math.sin(self.angle)
        local = 0.5 * np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
        return local @ np.array([[c, s], [-s, c]]) + np.array([cx, cy])


@dataclass(frozen=True)
class WallObstacle:
    """A straight wall: a box of ``thickness`` around the segment ``start``-``end``.

    Attributes:
        start: (x, y) of one end of the centre line [m].
        end: (x, y) of the other end [m]; must differ from ``start``.
        thickness: [m], >= MIN_WALL_THICKNESS.
    """

    kind: ClassVar[str] = "wall"
    start: Point
    end: Point
    thickness: float = MIN_WALL_THICKNESS

    def __post_init__(self) -> None:
        _set(self, "start", _point(self.start, "start"))
        _set(self, "end", _point(self.end, "end"))
        length = math.dist(self.start, self.end)
        require(length > MIN_WAYPOINT_SPACING, "end",
                f"must differ from start (the wall is {fmt(length)} m long)")
        thickness = _real(self.thickness, "thickness")
        require(thickness >= MIN_WALL_THICKNESS, "thickness",
                f"must be >= {MIN_WALL_THICKNESS} [m] (thinner walls let bodies tunnel "
                f"through), got {fmt(thickness)}")
        _set(self, "thickness", thickness)

    @property
    def length(self) -> float:
        """Length of the centre line [m]."""
        return math.dist(self.start, self.end)

    def corners(self) -> np.ndarray:
        """(4, 2) corners [m], counter-clockwise; flat ends flush with start and end."""
        (x0, y0), (x1, y1) = self.start, self.end
        length = self.length
        h = 0.5 * self.thickness
        nx, ny = -(y1 - y0) / length * h, (x1 - x0) / length * h
        return np.array([[x0 - nx, y0 - ny], [x1 - nx, y1 - ny],
                         [x1 + nx, y1 + ny], [x0 + nx, y0 + ny]])


Obstacle = CircleObstacle | BoxObstacle | WallObstacle
OBSTACLE_TYPES: dict[str, type] = {cls.kind: cls for cls in (CircleObstacle, BoxObstacle,
                                                              WallObstacle)}
"""Static obstacle classes by their YAML ``type:``."""


class _Walker:
    """What the two walker specs share: their walk as a trajectory, built once."""

    def trajectory(self) -> PersonTrajectory:
        """This walk as a :class:`~follow_env.scenarios.PersonTrajectory`, built on first use
        and kept by the spec: a trajectory is a function of the frozen spec alone, so the
        scenario's generator, its feasibility check and every world built from it share one."""
        walk = self.__dict__.get("_trajectory")
        if walk is None:
            from follow_env.scenarios.trajectory import PersonTrajectory

            walk = PersonTrajectory(self)
            object.__setattr__(self, "_trajectory", walk)
        return walk

    def __getstate__(self) -> dict[str, Any]:
        """The fields only: a pickled spec builds its trajectory again where it is used."""
        return {k: v for k, v in self.__dict__.items() if k != "_trajectory"}


@dataclass(frozen=True)
class Pedestrian(_Walker):
    """Another walker on a scripted path: a moving circular obstacle.

    It stands at the first waypoint for ``delay`` seconds, then walks the waypoints at
    ``speed`` forever: there and back (``loop=False``, ping-pong) or round the closed polygon
    back to the first waypoint (``loop=True``). It stops briefly at each end of a ping-pong and
    at the first waypoint of a loop, so its velocity stays continuous.

    Attributes:
        waypoints: ((x, y), ...) [m], at least two.
        speed: cruising speed [m/s], > 0.
        radius: body radius [m], > 0.
        loop: closed loop instead of ping-pong.
        delay: time at the first waypoint before walking [s], >= 0.
    """

    kind: ClassVar[str] = "pedestrian"
    waypoints: tuple[Point, ...]
    speed: float
    radius: float = 0.25
    loop: bool = False
    delay: float = 0.0

    def __post_init__(self) -> None:
        _set(self, "waypoints", _waypoints(self.waypoints, "waypoints"))
        _set(self, "speed", _positive(self.speed, "speed", " [m/s]"))
        _set(self, "radius", _positive(self.radius, "radius", " [m]"))
        require(isinstance(self.loop, bool), "loop", f"expected true/false, got {self.loop!r}")
        _set(self, "delay", _non_negative(self.delay, "delay", " [s]"))


@dataclass(frozen=True)
class PersonSpec(_Walker):
    """The followed person's walk and body.

    The person stands at the first waypoint at t = 0 and walks the waypoints once, then stays
    at the last one. Speed profile (see :class:`~follow_env.scenarios.PersonTrajectory`):
    cruising at ``speed`` times the segment's factor, accelerating and braking at ``accel``,
    rounding each corner on an arc of ``turn_radius`` (shrunk to fit short segments) and
    slowing there, and stopping for the listed pauses.

    Attributes:
        waypoints: ((x, y), ...) [m], at least two.
        speed: nominal walking speed [m/s], > 0.
        height: body height [m], > 0 (the camera pitch tracks :attr:`torso_height`).
        radius: body radius [m], > 0.
        pauses: ((waypoint_index, seconds), ...): stand still at that waypoint that long.
        segment_speeds: one speed factor per segment (len(waypoints) - 1), each > 0; empty
            means 1 everywhere. Speed changes happen at ``accel``.
        turn_radius: radius of the arc that rounds each corner [m], >= 0; 0 makes the person
            stop and turn on the spot at every corner.
        turn_slowdown: fraction of the speed lost in a corner, scaled by the turn angle
            (lost entirely in a U-turn), in [0, 1).
        lateral_accel: largest centripetal acceleration in a corner [m/s^2], > 0: speed on an
            arc of radius R is at most sqrt(lateral_accel * R).
        accel: longitudinal acceleration and braking [m/s^2], > 0.
    """

    waypoints: tuple[Point, ...]
    speed: float = 1.0
    height: float = 1.6
    radius: float = 0.22
    pauses: tuple[tuple[int, float], ...] = ()
    segment_speeds: tuple[float, ...] = ()
    turn_radius: float = 0.8
    turn_slowdown: float = 0.4
    lateral_accel: float = 1.0
    accel: float = 0.8

    def __post_init__(self) -> None:
        _set(self, "waypoints", _waypoints(self.waypoints, "waypoints"))
        _set(self, "speed", _positive(self.speed, "speed", " [m/s]"))
        _set(self, "height", _positive(self.height, "height", " [m]"))
        _set(self, "radius", _positive(self.radius, "radius", " [m]"))
        _set(self, "pauses", self._check_pauses())
        _set(self, "segment_speeds", self._check_segment_speeds())
        _set(self, "turn_radius", _non_negative(self.turn_radius, "turn_radius", " [m]"))
        slowdown = _real(self.turn_slowdown, "turn_slowdown")
        require(0.0 <= slowdown < 1.0, "turn_slowdown", f"must be in [0, 1), got {fmt(slowdown)}")
        _set(self, "turn_slowdown", slowdown)
        _set(self, "lateral_accel", _positive(self.lateral_accel, "lateral_accel", " [m/s^2]"))
        _set(self, "accel", _positive(self.accel, "accel", " [m/s^2]"))

    def _check_pauses(self) -> tuple[tuple[int, float], ...]:
        n = len(self.waypoints)
        out, seen = [], set()
        for i, entry in enumerate(self.pauses):
            where = f"pauses[{i}]"
            require(isinstance(entry, (Sequence, np.ndarray)) and len(entry) == 2, where,
                    f"expected [waypoint_index, seconds], got {entry!r}")
            index, seconds = entry
            require(isinstance(index, numbers.Integral) and not isinstance(index, bool)
                    and 0 <= index < n, f"{where}[0]",
                    f"waypoint index must be an integer in [0, {n - 1}], got {index!r}")
            require(int(index) not in seen, f"{where}[0]", f"waypoint {index} paused twice")
            seen.add(int(index))
            out.append((int(index), _non_negative(seconds, f"{where}[1]", " [s]")))
        return tuple(out)

    def _check_segment_speeds(self) -> tuple[float, ...]:
        n_segments = len(self.waypoints) - 1
        factors = self.segment_speeds
        require(len(factors) in (0, n_segments), "segment_speeds",
                f"needs one factor per segment ({n_segments}) or none, got {len(factors)}")
        return tuple(_positive(f, f"segment_speeds[{i}]") for i, f in enumerate(factors))

    @property
    def torso_height(self) -> float:
        """Height of the torso point the camera tracks [m] (TORSO_HEIGHT_RATIO * height)."""
        return TORSO_HEIGHT_RATIO * self.height

    def segment_speed(self, i: int) -> float:
        """Cruising speed on segment ``i`` (waypoint i to i + 1) [m/s]."""
        return self.speed * (self.segment_speeds[i] if self.segment_speeds else 1.0)


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """One episode's world: what the world builds and the env runs for ``duration``.

    Attributes:
        version: file format version (SCHEMA_VERSION).
        name: a label, e.g. ``"pillars_42"``.
        duration: episode length [s], in (0, :data:`MAX_DURATION`].
        robot_pose: robot start (x [m], y [m], yaw [rad]).
        person: the followed person.
        obstacles: static circles, boxes and walls.
        pedestrians: moving obstacles.
        family: generator family, ``"custom"`` for a hand-written file.
        seed: generator seed (``None`` for custom scenarios).
        difficulty: generator difficulty in [0, 1] (``None`` for custom scenarios).
    """

    version: int = SCHEMA_VERSION
    name: str
    duration: float
    robot_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    person: PersonSpec
    obstacles: tuple[Obstacle, ...] = ()
    pedestrians: tuple[Pedestrian, ...] = ()
    family: str = "custom"
    seed: int | None = None
    difficulty: float | None = None

    def __post_init__(self) -> None:
        require(self.version == SCHEMA_VERSION, "version",
                f"unsupported scenario version {self.version!r}; this library reads "
                f"{SCHEMA_VERSION}")
        require(isinstance(self.name, str) and self.name != "", "name",
                f"expected a non-empty string, got {self.name!r}")
        _set(self, "duration", _positive(self.duration, "duration", " [s]"))
        require(self.duration <= MAX_DURATION, "duration",
                f"must be <= {fmt(MAX_DURATION)} [s] (the longest episode), got "
                f"{fmt(self.duration)}")
        _set(self, "robot_pose", _vector(self.robot_pose, "robot_pose", 3))
        require(isinstance(self.person, PersonSpec), "person",
                f"expected a PersonSpec, got {type(self.person).__name__}")
        obstacles = tuple(self.obstacles)
        for i, obstacle in enumerate(obstacles):
            require(isinstance(obstacle, tuple(OBSTACLE_TYPES.values())), f"obstacles[{i}]",
                    f"expected one of {sorted(OBSTACLE_TYPES)}, got {type(obstacle).__name__}")
        _set(self, "obstacles", obstacles)
        pedestrians = tuple(self.pedestrians)
        for i, pedestrian in enumerate(pedestrians):
            require(isinstance(pedestrian, Pedestrian), f"pedestrians[{i}]",
                    f"expected a Pedestrian, got {type(pedestrian).__name__}")
        _set(self, "pedestrians", pedestrians)
        require(isinstance(self.family, str) and self.family != "", "family",
                f"expected a non-empty string, got {self.family!r}")
        if self.seed is not None:
            require(isinstance(self.seed, numbers.Integral) and not isinstance(self.seed, bool),
                    "seed", f"expected an integer or null, got {self.seed!r}")
            _set(self, "seed", int(self.seed))
        if self.difficulty is not None:
            difficulty = _real(self.difficulty, "difficulty")
            require(0.0 <= difficulty <= 1.0, "difficulty",
                    f"must be in [0, 1], got {fmt(difficulty)}")
            _set(self, "difficulty", difficulty)

    # ------------------------------------------------------------------ obstacles as tuples
    def circles(self) -> list[tuple[float, float, float]]:
        """Static circles as ``(cx, cy, radius)`` [m]."""
        return [(*o.center, o.radius) for o in self.obstacles if isinstance(o, CircleObstacle)]

    def boxes(self) -> list[tuple[float, float, float, float, float]]:
        """Boxes as ``(cx, cy, w, h, angle)`` [m, m, m, m, rad]."""
        return [(*o.center, *o.size, o.angle) for o in self.obstacles
                if isinstance(o, BoxObstacle)]

    def walls(self) -> list[tuple[float, float, float, float, float]]:
        """Walls as ``(x0, y0, x1, y1, thickness)`` [m]."""
        return [(*o.start, *o.end, o.thickness) for o in self.obstacles
                if isinstance(o, WallObstacle)]

    def static_geometry(self) -> StaticGeometry:
        """The static obstacles as :class:`follow_env.geometry.StaticGeometry` (sensors and
        physics build on it)."""
        from follow_env.geometry import StaticGeometry

        return StaticGeometry.from_obstacles(self.circles(), self.boxes(), self.walls())

    # ------------------------------------------------------------------------ the walkers
    def person_trajectory(self) -> PersonTrajectory:
        """The person's walk as a :class:`~follow_env.scenarios.PersonTrajectory` (the one
        :meth:`PersonSpec.trajectory` keeps)."""
        return self.person.trajectory()

    def pedestrian_trajectories(self) -> list[PersonTrajectory]:
        """One trajectory per pedestrian, in order (:meth:`Pedestrian.trajectory`)."""
        return [p.trajectory() for p in self.pedestrians]

    def extent(self, margin: float = 1.0) -> tuple[float, float, float, float]:
        """Bounding box ``(x_min, y_min, x_max, y_max)`` [m] of everything, plus ``margin``.

        Covers the robot start, the person's and pedestrians' waypoints (with their radii) and
        every obstacle; for a renderer's view.
        """
        points = [np.array([self.robot_pose[:2]])]
        points.append(np.array(self.person.waypoints) + self.person.radius)
        points.append(np.array(self.person.waypoints) - self.person.radius)
        for p in self.pedestrians:
            points += [np.array(p.waypoints) + p.radius, np.array(p.waypoints) - p.radius]
        for o in self.obstacles:
            if isinstance(o, CircleObstacle):
                c = np.array(o.center)
                points.append(np.array([c - o.radius, c + o.radius]))
            else:
                points.append(o.corners())
        allp = np.vstack(points)
        lo, hi = allp.min(axis=0) - margin, allp.max(axis=0) + margin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
