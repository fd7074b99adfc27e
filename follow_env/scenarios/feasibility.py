"""Is a scenario feasible: can the person walk it and the robot follow through it?

:func:`check_feasible` checks, for the robot's footprint radius ``robot_radius`` and a safety
``margin`` (the checks: "person path collision-free; every gap the robot must pass wider than its
footprint plus a margin"):

1. **Person path.** Every point of the person's path (arcs included) keeps at least
   ``person.radius + margin`` from every static obstacle.
2. **Robot start.** The robot's disc plus ``margin`` is clear of the obstacles, and the person
   starts at least ``robot_radius + person.radius + margin`` from the robot.
3. **Robot route.** The route the robot must be able to take -- from its start straight to the
   person's start, then along the person's path -- keeps ``robot_radius + margin`` from every
   obstacle, so the robot can always retrace the person: every gap the route threads is at
   least ``2 * (robot_radius + margin)`` wide.
4. **No slits.** Any two obstacles, one of them within ``corridor`` of that route, either
   touch (they form one obstacle, like the walls of a U) or leave a gap wider than
   ``2 * (robot_radius + margin)``: when the robot leaves the route to avoid something it can
   never wedge itself into a gap it cannot pass.
5. **Pedestrians.** Each pedestrian's path keeps ``radius + margin`` from the static obstacles;
   at every ``time_step`` over the episode no pedestrian overlaps the person or another
   pedestrian (radii plus ``margin``); at t = 0 none overlaps the robot's start disc. With
   ``walkers_meet`` the scripted paths of the walkers may cross each other (an ORCA crowd,
   :mod:`follow_env.world.crowd`, steers them apart as the episode runs): only the paths
   against the obstacles and the start against the robot are checked.

The distance helpers here are exact for circles and convex polygons and vectorised over query
points; they run at scenario generation, never per control step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from follow_env.config import require
from follow_env.geometry import cyclic_next
from follow_env.scenarios.spec import (
    BoxObstacle,
    CircleObstacle,
    Obstacle,
    Scenario,
    fmt,
)
from follow_env.scenarios.trajectory import PersonTrajectory

__all__ = [
    "FeasibilityReport",
    "check_feasible",
    "clearance_lower_bound",
    "gap_lower_bound",
    "obstacle_clearance",
    "obstacle_gap",
    "route_points",
]

ROBOT_RADIUS = 0.25
"""Default robot footprint radius [m] (the default circular outline)."""

MARGIN = 0.1
"""Default safety margin on top of every footprint [m]."""

CORRIDOR = 1.5
"""Default half-width of the band around the robot route inside which slits are looked for
[m]: about how far an avoiding robot strays from the person's path."""

_TOUCH = 1e-9  # [m] obstacles closer than this are one obstacle
_ROUNDING = 1e-9  # [m] what the lower bounds leave for the rounding of the exact distances


STEERED_WALKERS = frozenset({"crossing", "crowd"})
"""Scenario families whose walkers are meant to meet: their scripted walks may cross each
other's and the person's (an ORCA crowd steers them apart, check 5 ``walkers_meet``)."""

@dataclass(frozen=True)
class FeasibilityReport:
    """Outcome of :func:`check_feasible`; truthy when feasible.

    Attributes:
        ok: every check passed.
        problems: one sentence per failed check, naming the obstacle and the distances.
        person_clearance: least distance of the person's path to an obstacle [m].
        route_clearance: least distance of the robot route to an obstacle [m].
        narrowest_gap: narrowest non-zero gap between two obstacles near the route [m]
            (inf if none).
    """

    ok: bool
    problems: tuple[str, ...]
    person_clearance: float
    route_clearance: float
    narrowest_gap: float

    def __bool__(self) -> bool:
        return self.ok


def _points_to_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance (n,) [m] of points (n, 2) to a convex CCW polygon (k, 2), 0 inside."""
    p0 = polygon
    e = cyclic_next(polygon) - p0
    w = points[:, None, :] - p0[None, :, :]
    u = np.clip(np.einsum("nki,ki->nk", w, e) / np.einsum("ki,ki->k", e, e), 0.0, 1.0)
    d = np.linalg.norm(w - u[..., None] * e[None], axis=2).min(axis=1)
    cross = e[None, :, 0] * w[..., 1] - e[None, :, 1] * w[..., 0]
    return np.where((cross >= 0.0).all(axis=1), 0.0, d)


def obstacle_clearance(points: np.ndarray, obstacles: Sequence[Obstacle]) -> np.ndarray:
    """Distance of each point to each obstacle.

    Args:
        points: (n, 2) world points [m].
        obstacles: m static obstacles.

    Returns:
        (n, m) distances [m], 0 for a point inside an obstacle.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    out = np.empty((points.shape[0], len(obstacles)))
    for j, obstacle in enumerate(obstacles):
        if isinstance(obstacle, CircleObstacle):
            d = np.linalg.norm(points - np.array(obstacle.center), axis=1) - obstacle.radius
            out[:, j] = np.maximum(d, 0.0)
        else:
            out[:, j] = _points_to_polygon(points, obstacle.corners())
    return out


def _polygons_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex polygons."""
    for poly in (a, b):
        edges = cyclic_next(poly) - poly
        normals = np.column_stack((-edges[:, 1], edges[:, 0]))
        pa, pb = a @ normals.T, b @ normals.T
        if ((pa.max(axis=0) < pb.min(axis=0)) | (pb.max(axis=0) < pa.min(axis=0))).any():
            return False
    return True


def _bounding_circle(obstacle: Obstacle) -> tuple[float, float, float]:
    """``(x, y, r)`` [m]: a circle holding the whole obstacle (a circle itself; a box or a
    wall: the circle through its corners, round its centre)."""
    if isinstance(obstacle, CircleObstacle):
        return (*obstacle.center, obstacle.radius)
    if isinstance(obstacle, BoxObstacle):
        (x, y), (w, h) = obstacle.center, obstacle.size
        return x, y, 0.5 * math.hypot(w, h)
    (x0, y0), (x1, y1) = obstacle.start, obstacle.end
    return 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * math.hypot(obstacle.length,
                                                                obstacle.thickness)


def gap_lower_bound(a: Obstacle, b: Obstacle, need: float = math.inf) -> float:
    """A lower bound of :func:`obstacle_gap` [m], less an allowance for rounding, so that
    ``obstacle_gap(a, b) >= gap_lower_bound(a, b)`` always holds as computed (a cheap test
    that rules out pairs far apart before the exact one).

    First the distance between the obstacles' bounding circles; when that is below ``need``
    [m] and the larger obstacle is a box or a wall (a long wall's circle says little), the
    tighter distance from the smaller one's bounding circle to the larger one's rectangle
    (:func:`clearance_lower_bound` of the circle's centre, less its radius)."""
    xa, ya, ra = _bounding_circle(a)
    xb, yb, rb = _bounding_circle(b)
    bound = math.hypot(xa - xb, ya - yb) - ra - rb - _ROUNDING
    (x, y, r), large = ((xa, ya, ra), b) if ra <= rb else ((xb, yb, rb), a)
    if bound < need and not isinstance(large, CircleObstacle):
        bound = max(bound, clearance_lower_bound(np.array([[x, y]]), large) - r)
    return bound


def clearance_lower_bound(points: np.ndarray, obstacle: Obstacle) -> float:
    """A lower bound of ``obstacle_clearance(points, [obstacle]).min()`` [m] for points
    (n, 2) [m], n >= 1: the least distance to the obstacle by a cheaper formula (a circle's
    centre distance; a box's or a wall's offsets from its rectangle in its own frame), less
    the allowance for rounding of :func:`gap_lower_bound`."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if isinstance(obstacle, CircleObstacle):
        (x, y), r = obstacle.center, obstacle.radius
        return float(np.hypot(points[:, 0] - x, points[:, 1] - y).min()) - r - _ROUNDING
    if isinstance(obstacle, BoxObstacle):
        (x, y), (w, h) = obstacle.center, obstacle.size
        c, s = math.cos(obstacle.angle), math.sin(obstacle.angle)
    else:
        (x0, y0), (x1, y1) = obstacle.start, obstacle.end
        w, h = obstacle.length, obstacle.thickness
        x, y, c, s = 0.5 * (x0 + x1), 0.5 * (y0 + y1), (x1 - x0) / w, (y1 - y0) / w
    dx, dy = points[:, 0] - x, points[:, 1] - y
    along = np.maximum(np.abs(c * dx + s * dy) - 0.5 * w, 0.0)
    across = np.maximum(np.abs(c * dy - s * dx) - 0.5 * h, 0.0)
    return float(np.hypot(along, across).min()) - _ROUNDING


def obstacle_gap(a: Obstacle, b: Obstacle) -> float:
    """Shortest distance between two obstacles [m], 0 if they touch or overlap."""
    if isinstance(a, CircleObstacle) and isinstance(b, CircleObstacle):
        return max(0.0, float(np.hypot(*np.subtract(a.center, b.center))) - a.radius - b.radius)
    if isinstance(a, CircleObstacle) or isinstance(b, CircleObstacle):
        circle, other = (a, b) if isinstance(a, CircleObstacle) else (b, a)
        d = _points_to_polygon(np.array([circle.center]), other.corners())[0]
        return max(0.0, float(d) - circle.radius)
    pa, pb = a.corners(), b.corners()
    if _polygons_overlap(pa, pb):
        return 0.0
    return float(min(_points_to_polygon(pa, pb).min(), _points_to_polygon(pb, pa).min()))


def route_points(start: Sequence[float], trajectory: PersonTrajectory,
                 spacing: float = 0.05) -> np.ndarray:
    """The robot route of check 3: ``start`` -> the person's start -> the person's path.

    Args:
        start: (2,) robot start (x, y) [m].
        trajectory: the person's trajectory.
        spacing: largest distance between route points [m].

    Returns:
        (k, 2) points [m], at most ``spacing`` apart.
    """
    path = trajectory.path(spacing)
    start = np.asarray(start[:2], dtype=float)
    n = max(2, int(np.ceil(np.linalg.norm(path[0] - start) / spacing)) + 1)
    lead = start + np.linspace(0.0, 1.0, n)[:, None] * (path[0] - start)
    return np.vstack((lead, path))


def _closest(distances: np.ndarray, points: np.ndarray) -> tuple[float, int, np.ndarray]:
    """Least entry of an (n, m) distance table, its obstacle index and its point."""
    i, j = np.unravel_index(int(distances.argmin()), distances.shape)
    return float(distances[i, j]), int(j), points[i]


class _Clearances:
    """The distances of points (n, 2) [m] to each of m obstacles (the columns of
    :func:`obstacle_clearance`), each column computed only when a question needs it: an
    obstacle whose bounding circle (:func:`clearance_lower_bound`) already answers is never
    measured exactly, so the answers are those of the full table."""

    def __init__(self, points: np.ndarray, obstacles: Sequence[Obstacle]) -> None:
        self.points = np.asarray(points, dtype=float).reshape(-1, 2)
        self.obstacles = obstacles
        self.bounds = [clearance_lower_bound(self.points, o) for o in obstacles]
        self._columns: dict[int, np.ndarray] = {}

    def column(self, j: int) -> np.ndarray:
        """(n,) distances [m] of the points to obstacle ``j``."""
        if j not in self._columns:
            self._columns[j] = obstacle_clearance(self.points, [self.obstacles[j]])[:, 0]
        return self._columns[j]

    def closest(self) -> tuple[float, int, np.ndarray]:
        """:func:`_closest` of the full table: the obstacles in the order of their lower
        bounds, until a bound exceeds the least distance found (those obstacles are farther
        than it, so they neither hold nor tie the least entry)."""
        best = math.inf
        for j in sorted(range(len(self.bounds)), key=self.bounds.__getitem__):
            if self.bounds[j] > best:
                break
            best = min(best, float(self.column(j).min()))
        table = np.full((self.points.shape[0], len(self.obstacles)), np.inf)
        for j, column in self._columns.items():
            table[:, j] = column
        return _closest(table, self.points)

    def near(self, corridor: float) -> list[bool]:
        """Per obstacle: some point is within ``corridor`` [m] of it."""
        return [bound <= corridor and float(self.column(j).min()) <= corridor
                for j, bound in enumerate(self.bounds)]


def _check_path(name: str, clearances: _Clearances, need: float, problems: list[str]) -> float:
    """Append a problem if the points of ``clearances`` come closer than ``need`` [m] to one
    of its obstacles; return the least clearance [m]."""
    if not clearances.obstacles:
        return float("inf")
    least, j, where = clearances.closest()
    if least < need:
        problems.append(f"{name} passes {fmt(round(least, 3))} m from obstacles[{j}] near "
                        f"({where[0]:.2f}, {where[1]:.2f}); needs >= {fmt(need)} m")
    return least


def _check_slits(scenario: Scenario, route: _Clearances, need: float, corridor: float,
                 problems: list[str]) -> float:
    """Check 4 (``route``: the route's clearances); returns the narrowest non-zero gap near
    the route [m]."""
    obstacles = scenario.obstacles
    if len(obstacles) < 2:
        return float("inf")
    near = route.near(corridor)
    narrowest = float("inf")
    for i, j in combinations(range(len(obstacles)), 2):
        if not (near[i] or near[j]):
            continue
        enough = max(need, narrowest)  # a gap at least this wide is no problem, not the narrowest
        if enough < math.inf and gap_lower_bound(obstacles[i], obstacles[j], enough) >= enough:
            continue
        gap = obstacle_gap(obstacles[i], obstacles[j])
        if gap <= _TOUCH:
            continue
        narrowest = min(narrowest, gap)
        if gap < need:
            problems.append(f"gap between obstacles[{i}] and obstacles[{j}] is "
                            f"{fmt(round(gap, 3))} m; the robot needs > {fmt(need)} m")
    return narrowest


def _check_pedestrians(scenario: Scenario, person: PersonTrajectory, robot_radius: float,
                       margin: float, spacing: float, time_step: float, walkers_meet: bool,
                       problems: list[str]) -> None:
    """Check 5."""
    pedestrians = scenario.pedestrians
    if not pedestrians:
        return
    trajectories = scenario.pedestrian_trajectories()
    for k, (spec, trajectory) in enumerate(zip(pedestrians, trajectories)):
        path = _Clearances(trajectory.path(spacing), scenario.obstacles)
        if min(path.bounds, default=math.inf) < spec.radius + margin:  # else none comes near
            _check_path(f"pedestrians[{k}] path", path, spec.radius + margin, problems)
        gap = np.linalg.norm(trajectory.position(0.0) - np.array(scenario.robot_pose[:2]))
        need = spec.radius + robot_radius + margin
        if gap < need:
            problems.append(f"pedestrians[{k}] starts {fmt(round(gap, 3))} m from the robot; "
                            f"needs >= {fmt(need)} m")
    if walkers_meet:
        return
    times = np.arange(0.0, scenario.duration + 0.5 * time_step, time_step)
    walkers = [(scenario.person.radius, "the person", person.positions(times))]
    walkers += [(spec.radius, f"pedestrians[{k}]", trajectory.positions(times))
                for k, (spec, trajectory) in enumerate(zip(pedestrians, trajectories))]
    for (ra, na, pa), (rb, nb, pb) in combinations(walkers, 2):
        gaps = np.linalg.norm(pa - pb, axis=1)
        i = int(gaps.argmin())
        if gaps[i] < ra + rb + margin:
            problems.append(f"{nb} comes within {fmt(round(float(gaps[i]), 3))} m of {na} at "
                            f"t = {times[i]:.2f} s; needs >= {fmt(ra + rb + margin)} m")


def check_feasible(scenario: Scenario, robot_radius: float = ROBOT_RADIUS,
                   margin: float = MARGIN, corridor: float = CORRIDOR, spacing: float = 0.05,
                   time_step: float = 0.05, walkers_meet: bool | None = None
                   ) -> FeasibilityReport:
    """Run the checks of the module docstring.

    Args:
        scenario: the scenario to check.
        robot_radius: radius of a disc containing the robot's footprint [m].
        margin: safety margin [m].
        corridor: half-width of the band around the route searched for slits [m].
        spacing: sampling step along the paths [m].
        time_step: sampling step in time for the pedestrian checks [s].
        walkers_meet: the pedestrians' scripted walks may cross each other's and the
            person's (check 5: for crowds that steer); ``None``: when the scenario's family
            is one of :data:`STEERED_WALKERS`.

    Returns:
        A :class:`FeasibilityReport` (truthy when feasible).
    """
    require(robot_radius > 0.0, "robot_radius", f"must be > 0 [m], got {robot_radius}")
    require(margin >= 0.0, "margin", f"must be >= 0 [m], got {margin}")
    require(spacing > 0.0 and time_step > 0.0, "spacing",
            f"spacing and time_step must be > 0, got {spacing}, {time_step}")
    if walkers_meet is None:
        walkers_meet = scenario.family in STEERED_WALKERS
    person = scenario.person_trajectory()
    problems: list[str] = []
    person_path = person.path(spacing)
    obstacles = scenario.obstacles
    person_clearance = _check_path("the person's path", _Clearances(person_path, obstacles),
                                   scenario.person.radius + margin, problems)
    start = np.array([scenario.robot_pose[:2]])
    _check_path("the robot's start disc", _Clearances(start, obstacles), robot_radius + margin,
                problems)
    lead = float(np.linalg.norm(person_path[0] - start[0]))
    need = robot_radius + scenario.person.radius + margin
    if lead < need:
        problems.append(f"the person starts {fmt(round(lead, 3))} m from the robot; "
                        f"needs >= {fmt(need)} m")
    route = _Clearances(route_points(scenario.robot_pose, person, spacing), obstacles)
    route_clearance = _check_path("the robot route", route, robot_radius + margin, problems)
    narrowest = _check_slits(scenario, route, 2.0 * (robot_radius + margin), corridor,
                             problems)
    _check_pedestrians(scenario, person, robot_radius, margin, spacing, time_step,
                       walkers_meet, problems)
    return FeasibilityReport(ok=not problems, problems=tuple(problems),
                             person_clearance=person_clearance,
                             route_clearance=route_clearance, narrowest_gap=narrowest)
