"""Seeded scenario generators: nine named families, each with a difficulty knob in [0, 1].

Every family puts the robot at the origin facing +x and the person 1.5-2.5 m straight ahead of
it; the person walks 8-18 m and the episode lasts the walk plus :data:`FOLLOW_TAIL` seconds,
clipped to 25-45 s. The obstacles sit where a potential-field follower meets them: beside the
person's path, on the inside of its bends (the robot cuts corners toward the person) and
between the robot and the person, not only far away.

============ ================================================================================
family        layout (difficulty 0 -> 1)
============ ================================================================================
open          no obstacles; the person wanders with turns, pauses and speed changes (more and
              sharper turns, more pauses, bigger speed changes)
pillars       round pillars beside a gently bending path, mostly on the inside of the bends
              (more, bigger, closer to the path, sharper bends)
corridor      two parallel walls around the path with one or two bends (narrower, sharper,
              more often two bends)
doorway       a wall across the path with a door gap the person crosses at an angle and turns
              sharply right behind (narrower gap, door further off-axis, sharper turn)
u_trap        a U-shaped cup of walls opening toward the robot; the person walks close round it
              and stands on its axis behind it, the potential-field local minimum (wider and
              deeper cup, person closer to it, longer stand behind it)
clutter       boxes and pillars in a walled room, many beside the path (more, closer, sharper
              turns)
crossing      walkers across the person's path (some stepping between the person and the
              robot), one coming the other way, one overtaking from behind, a group of two or
              three crossing between the person and the robot (more of each, faster, closer)
slalom        a line of pillars the person weaves through (tighter spacing, more and bigger
              pillars, less clearance)
crowd         a walled lobby the person crosses with 8-20 walkers going between points of the
              room, round loops or there and back (more walkers, faster, more pauses)
============ ================================================================================

In every family a higher difficulty also makes the person walk faster (0.6-0.9 m/s at 0,
0.9-1.2 m/s at 1).

Each generator is seeded only by ``seed`` (and the family's name): attempt ``k`` draws from
``default_rng(SeedSequence([seed, crc32(family), k]))``. :func:`generate` checks each draw
with :func:`~follow_env.scenarios.check_feasible` and draws again, up to
:data:`MAX_ATTEMPTS` times, before raising :class:`GenerationError` with the last problem
found.
"""

from __future__ import annotations

import math
import numbers
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from follow_env.config import choice, require
from follow_env.scenarios.feasibility import (
    MARGIN,
    ROBOT_RADIUS,
    check_feasible,
    clearance_lower_bound,
    gap_lower_bound,
    obstacle_clearance,
    obstacle_gap,
    route_points,
)
from follow_env.scenarios.spec import (
    BoxObstacle,
    CircleObstacle,
    Obstacle,
    Pedestrian,
    PersonSpec,
    Point,
    Scenario,
    WallObstacle,
    fmt,
)
from follow_env.scenarios.trajectory import PersonTrajectory

__all__ = ["FAMILIES", "GenerationError", "Layout", "generate"]

PERSON_LEAD = (1.5, 2.5)
"""Distance of the person's start ahead of the robot [m]."""
WALK_LENGTH = (8.0, 18.0)
"""Length of the person's walk [m]."""
DURATION = (25.0, 45.0)
"""Episode duration [s]."""
FOLLOW_TAIL = 8.0
"""Time after the person's walk ends for the robot to close up [s]."""
MIN_TAIL = 3.0
"""Least time between the end of the walk and the end of the episode [s]."""
MAX_PERSON_SPEED = 1.1
"""Fastest cruising speed of the person [m/s]: the default base drives 1.5 m/s, and a
follower that is slowed by avoidance must be able to catch up."""
MAX_ATTEMPTS = 200
"""Draws per :func:`generate` call before it gives up."""
WALL_THICKNESS = 0.15
"""Thickness of generated walls [m]."""
CLEAR = ROBOT_RADIUS + MARGIN
"""Clearance the robot needs from any obstacle when retracing the person [m]."""
_SLACK = 0.02  # [m] placements keep this much more than the feasibility check demands
_PLACE_TRIES = 30  # tries to place one obstacle before it is left out


class GenerationError(RuntimeError):
    """A family found no feasible scenario for a seed within MAX_ATTEMPTS draws."""


@dataclass(frozen=True)
class Layout:
    """What a family's builder draws: the person, obstacles and pedestrians."""

    person: PersonSpec
    obstacles: tuple[Obstacle, ...] = ()
    pedestrians: tuple[Pedestrian, ...] = ()


Builder = Callable[[np.random.Generator, float], Layout]


# ------------------------------------------------------------------------------ helpers
def _lerp(a: float, b: float, t: float) -> float:
    return a + (b - a) * t


def _person(rng: np.random.Generator, d: float, waypoints: list[Point], pause_rate: float,
            speed_change: float, **knobs: float) -> PersonSpec:
    """The person: speed, height, pauses at interior waypoints and per-segment speeds.

    Args:
        rng: the family's generator.
        d: difficulty in [0, 1] (faster person).
        waypoints: the walk [m].
        pause_rate: probability of a pause at each interior waypoint.
        speed_change: segment speed factors are drawn in [1 - c, 1 + c/2].
        knobs: other PersonSpec fields (turn_radius, ...).
    """
    speed = rng.uniform(0.5, 0.8) + 0.2 * d
    pauses = tuple((j, float(rng.uniform(1.0, 1.5 + 2.0 * d)))
                   for j in range(1, len(waypoints) - 1) if rng.random() < pause_rate)
    factors = rng.uniform(1.0 - speed_change, 1.0 + 0.5 * speed_change, len(waypoints) - 1)
    factors = np.minimum(factors, MAX_PERSON_SPEED / speed)
    return PersonSpec(waypoints=tuple(waypoints), speed=speed,
                      height=float(rng.uniform(1.5, 1.9)), pauses=pauses,
                      segment_speeds=tuple(float(f) for f in factors), **knobs)


def _wander(rng: np.random.Generator, start: Point, length: float, n_turns: int,
            max_turn: float, y_limit: float, max_heading: float = math.radians(75.0)
            ) -> list[Point]:
    """A polyline of ``length`` [m] from ``start`` heading +x, turning at ``n_turns`` points
    by up to ``max_turn`` [rad], kept within ``|y| <= y_limit`` and ``|heading| <=
    max_heading`` so the person keeps walking away from the robot."""
    weights = rng.uniform(0.7, 1.3, n_turns + 1)
    segments = length * weights / weights.sum()
    points, heading = [start], 0.0
    for k, seg in enumerate(segments):
        if k > 0:
            turn = rng.uniform(-max_turn, max_turn)
            if abs(points[-1][1] + seg * math.sin(heading + turn)) > y_limit:
                turn = -turn
            heading = float(np.clip(heading + turn, -max_heading, max_heading))
        x, y = points[-1]
        points.append((x + seg * math.cos(heading), y + seg * math.sin(heading)))
    return points


def _along(trajectory: PersonTrajectory, lead: float, s: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit tangent at distance ``s`` [m] along the robot route (origin -> person
    start at (lead, 0) -> the person's path)."""
    if s < lead:
        return np.array([s, 0.0]), np.array([1.0, 0.0])
    return trajectory.point_at(s - lead)


def _fits(candidate: Obstacle, placed: list[Obstacle], route: np.ndarray, clear: float,
          allow_touch: bool) -> bool:
    """``candidate`` keeps ``clear`` from the route and no slit with the placed obstacles
    (the exact distances only where the lower bounds do not decide)."""
    if (clearance_lower_bound(route, candidate) < clear
            and obstacle_clearance(route, [candidate]).min() < clear):
        return False
    slit = 2.0 * CLEAR + _SLACK
    for other in placed:
        if gap_lower_bound(candidate, other, slit) >= slit:
            continue
        gap = obstacle_gap(candidate, other)
        if not ((allow_touch and gap == 0.0) or gap >= slit):
            return False
    return True


def _bend_sides(waypoints: list[Point], lead: float) -> list[tuple[float, float]]:
    """(route distance [m], side: +1 left / -1 right) of the inside of each bend."""
    out, s = [], lead
    for j in range(1, len(waypoints) - 1):
        (x0, y0), (x1, y1), (x2, y2) = waypoints[j - 1], waypoints[j], waypoints[j + 1]
        s += math.dist(waypoints[j - 1], waypoints[j])
        cross = (x1 - x0) * (y2 - y1) - (y1 - y0) * (x2 - x1)
        out.append((s, 1.0 if cross > 0.0 else -1.0))
    return out


def _offset(points: list[Point], h: float) -> list[Point]:
    """The polyline offset by ``h`` [m] to its left (mitred corners)."""
    p = np.asarray(points, dtype=float)
    u = np.diff(p, axis=0)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    n = np.column_stack((-u[:, 1], u[:, 0]))
    out = [p[0] + h * n[0]]
    for j in range(1, len(p) - 1):
        m = n[j - 1] + n[j]
        out.append(p[j] + h * m / (1.0 + float(n[j - 1] @ n[j])))
    out.append(p[-1] + h * n[-1])
    return [(float(x), float(y)) for x, y in out]


def _walls_along(points: list[Point], thickness: float) -> list[WallObstacle]:
    """Walls along a polyline, each lengthened by thickness/2 at both ends so the joints
    overlap (closed for bends up to 90 degrees)."""
    walls = []
    for a, b in zip(points[:-1], points[1:]):
        u = np.subtract(b, a) / math.dist(a, b)
        ext = 0.5 * thickness * u
        walls.append(WallObstacle(start=tuple(np.subtract(a, ext)),
                                  end=tuple(np.add(b, ext)), thickness=thickness))
    return walls


# ----------------------------------------------------------------------------- families
def _open(rng: np.random.Generator, d: float) -> Layout:
    """No obstacles: a wandering walk that tests following alone."""
    lead = rng.uniform(*PERSON_LEAD)
    n_turns = 1 + int(rng.integers(0, 2)) + round(2.0 * d)
    waypoints = _wander(rng, (lead, 0.0), rng.uniform(10.0, 17.0), n_turns,
                        math.radians(20.0 + 70.0 * d), y_limit=4.0)
    return Layout(_person(rng, d, waypoints, pause_rate=0.2 + 0.5 * d,
                          speed_change=0.1 + 0.3 * d))


def _pillars(rng: np.random.Generator, d: float) -> Layout:
    """Pillars the walk detours around, standing on the chord a follower cuts, plus pillars
    beside the walk.

    The person steps round each *detour pillar* (out to the side and back onto the line), so
    the pillar stands where a follower that heads straight for the person would drive: plain
    following meets it, a working avoidance goes round. The side pillars are where a robot
    that swerves too far would meet them.
    """
    lead = rng.uniform(*PERSON_LEAD)
    n_detours = 1 + int(rng.integers(0, 2)) + round(d)
    leg = rng.uniform(1.3, 1.8) - 0.3 * d  # half-length of a detour [m]
    x = lead
    waypoints: list[Point] = [(lead, 0.0)]
    detours: list[tuple[float, float, float]] = []  # (x, radius, side)
    for _ in range(n_detours):
        x += rng.uniform(1.0, 2.5)
        radius = rng.uniform(0.15, 0.22 + 0.1 * d)
        detours.append((x + leg, radius, float(rng.choice([-1.0, 1.0]))))
        x += 2.0 * leg
    end = (x + rng.uniform(2.0, 4.0), rng.uniform(-1.5, 1.5))
    pillars: list[Obstacle] = [CircleObstacle(center=(px, 0.0), radius=r) for px, r, _ in detours]
    margin = CLEAR + _SLACK + rng.uniform(0.0, 0.15) + 0.25 * (1.0 - d)

    def walk(extra: float) -> list[Point]:
        out: list[Point] = [(lead, 0.0)]
        for px, r, side in detours:
            out += [(px - leg, 0.0), (px, side * (r + margin + extra)), (px + leg, 0.0)]
        return [*out, end]

    extra = 0.0
    person = _person(rng, d, walk(extra), pause_rate=0.05 + 0.1 * d, speed_change=0.1,
                     turn_radius=0.4)
    for _ in range(8):  # widen the detours until the rounded corners keep the margin
        path = person.trajectory().path(0.02)
        deficit = max(
            r + margin - float(np.min(np.hypot(path[:, 0] - px, path[:, 1])))
            for px, r, _ in detours)
        if deficit <= 1e-3:
            break
        extra += deficit + 1e-3
        person = replace(person, waypoints=tuple(walk(extra)))
    del waypoints
    trajectory = person.trajectory()
    route = route_points((0.0, 0.0), trajectory, 0.1)
    total = lead + trajectory.length
    for _ in range(2 + round(4.0 * d)):
        for _ in range(_PLACE_TRIES):
            s = rng.uniform(0.8, total - 0.5)
            point, tangent = _along(trajectory, lead, s)
            radius = rng.uniform(0.15, 0.25 + 0.15 * d)
            offset = CLEAR + rng.uniform(0.1, 0.3 + 0.6 * (1.0 - d)) + radius
            side = float(rng.choice([-1.0, 1.0]))
            normal = np.array([-tangent[1], tangent[0]])
            candidate = CircleObstacle(center=tuple(point + side * offset * normal),
                                       radius=radius)
            if _fits(candidate, pillars, route, CLEAR + _SLACK, allow_touch=False):
                pillars.append(candidate)
                break
    return Layout(person, tuple(pillars))


def _corridor(rng: np.random.Generator, d: float) -> Layout:
    """Two parallel walls round a walk with one or two bends; the robot starts inside."""
    lead = rng.uniform(*PERSON_LEAD)
    width = rng.uniform(1.9, 2.5) - 1.0 * d  # clear width between the wall faces [m]
    n_bends = 1 + int(rng.random() < 0.3 + 0.6 * d)
    sign = float(rng.choice([-1.0, 1.0]))
    centre: list[Point] = [(-1.5, 0.0), (lead + rng.uniform(2.0, 4.0), 0.0)]
    heading = 0.0
    for _ in range(n_bends):
        heading += sign * math.radians(rng.uniform(30.0, 45.0 + 45.0 * d))
        sign = sign if rng.random() < 0.5 else -sign
        seg = rng.uniform(3.0, 6.0)
        x, y = centre[-1]
        centre.append((x + seg * math.cos(heading), y + seg * math.sin(heading)))
    seg = rng.uniform(3.0, 5.0)
    x, y = centre[-1]
    end = (x + seg * math.cos(heading), y + seg * math.sin(heading))
    stop = (end[0] - math.cos(heading), end[1] - math.sin(heading))  # 1 m before the end
    centre.append(end)
    waypoints = [(lead, 0.0), *centre[1:-1], stop]
    person = _person(rng, d, waypoints, pause_rate=0.1 + 0.2 * d, speed_change=0.15,
                     turn_radius=min(0.8, 0.5 * width))
    h = 0.5 * (width + WALL_THICKNESS)
    walls = _walls_along(_offset(centre, h), WALL_THICKNESS)
    walls += _walls_along(_offset(centre, -h), WALL_THICKNESS)
    return Layout(person, tuple(walls))


def _doorway(rng: np.random.Generator, d: float) -> Layout:
    """A wall across the walk with a narrow door; the person crosses it at an angle and
    turns sharply right behind it.

    The person walks diagonally to the door, steps through it and turns along the far side
    of the wall within ``run`` of it. A follower about ``Ds`` behind is still before the wall
    when the person turns, so the straight line to the person runs over the door frame on
    the inside of the turn: plain following clips the jamb, a working avoidance steers
    through the middle of the door first.
    """
    lead = rng.uniform(*PERSON_LEAD)
    gap = 0.8 + 0.7 * (1.0 - d) + rng.uniform(0.0, 0.2)  # door width [m], > 2 * CLEAR
    x_wall = lead + rng.uniform(2.0, 3.5)
    turn_side = float(rng.choice([-1.0, 1.0]))  # the person turns toward this side
    y_door = -turn_side * rng.uniform(0.3, 0.6 + 1.0 * d)  # door off the straight line
    slant = math.radians(rng.uniform(0.0, 10.0 + 15.0 * d))  # approach angle to the normal
    run = 0.5 * WALL_THICKNESS + CLEAR + _SLACK + rng.uniform(0.1, 0.25) + 0.4 * (1.0 - d)
    before = (x_wall - 1.2, y_door - turn_side * 1.2 * math.tan(slant))
    after = (x_wall + run, y_door + turn_side * run * math.tan(slant))
    turn = turn_side * math.radians(rng.uniform(55.0, 70.0) + 30.0 * d)
    side_leg = rng.uniform(2.5, 4.0)
    bend = (after[0] + side_leg * math.cos(turn), after[1] + side_leg * math.sin(turn))
    so_far = math.dist((lead, 0.0), before) + math.dist(before, after) + side_leg
    rest = max(2.5, rng.uniform(9.0, 14.0) - so_far)
    final = (bend[0] + rest, bend[1] + turn_side * rng.uniform(0.0, 0.5) * rest)
    person = _person(rng, d, [(lead, 0.0), before, after, bend, final],
                     pause_rate=0.1 + 0.2 * d, speed_change=0.15, turn_radius=0.3)
    top, bottom = y_door + 0.5 * gap, y_door - 0.5 * gap
    walls = (WallObstacle(start=(x_wall, top), end=(x_wall, top + rng.uniform(3.0, 5.0)),
                          thickness=WALL_THICKNESS),
             WallObstacle(start=(x_wall, bottom), end=(x_wall, bottom - rng.uniform(3.0, 5.0)),
                          thickness=WALL_THICKNESS))
    return Layout(person, walls)


def _u_trap(rng: np.random.Generator, d: float) -> Layout:
    """A U-shaped cup opening toward the robot; the person walks close round it and stops
    behind it on its axis, the potential-field local minimum.

    The person starts just in front of the mouth, crosses it to one arm, walks along the
    arm's outside within a few decimetres, turns sharply round the back corner and stands on
    the cup's axis behind the back wall before walking on. A follower that heads straight
    for the person cuts across the arm's tip and the back corner, and while the person stands
    behind the cup the straight line to them runs through the cup: plain following meets the
    walls, a working avoidance has to go round.
    """
    lead = rng.uniform(*PERSON_LEAD)
    t = WALL_THICKNESS
    inner = rng.uniform(1.2, 1.5) + 0.6 * d  # inner width of the cup [m]
    depth = rng.uniform(0.8, 1.1) + 0.8 * d  # inner depth [m]
    x_mouth = lead + rng.uniform(0.9, 1.3) - 0.3 * d
    y_c = rng.uniform(-0.3, 0.3)
    h = 0.5 * (inner + t)  # arm centre lines at y_c +- h
    x_back = x_mouth + depth + 0.5 * t  # back wall centre line
    cup = (WallObstacle(start=(x_mouth, y_c + h), end=(x_back + 0.5 * t, y_c + h), thickness=t),
           WallObstacle(start=(x_mouth, y_c - h), end=(x_back + 0.5 * t, y_c - h), thickness=t),
           WallObstacle(start=(x_back, y_c - h - 0.5 * t), end=(x_back, y_c + h + 0.5 * t),
                        thickness=t))
    outer, x_out = h + 0.5 * t, x_back + 0.5 * t
    c = CLEAR + _SLACK + rng.uniform(0.05, 0.15) + 0.25 * (1.0 - d)  # person to cup [m]
    side = float(rng.choice([-1.0, 1.0]))
    lane = y_c + side * (outer + c)
    behind = (x_out + c, y_c)  # on the cup's axis, right behind the back wall
    waypoints = [(lead, 0.0), (x_mouth - c, lane), (x_out + c, lane), behind]
    so_far = sum(math.dist(a, b) for a, b in zip(waypoints[:-1], waypoints[1:]))
    rest = max(2.5, rng.uniform(9.0, 15.0) - so_far)
    waypoints.append((behind[0] + rest, y_c + rng.uniform(-0.5, 0.5)))
    person = _person(rng, d, waypoints, pause_rate=0.0, speed_change=0.1, turn_radius=0.3)
    pause = rng.uniform(1.0, 2.0) + 3.0 * d  # standing behind the cup [s]
    return Layout(replace(person, pauses=((3, float(pause)),)), cup)


def _room(waypoints: list[Point]) -> list[WallObstacle]:
    """Four walls round the walk, at least 1.5 m from it and 2 m behind the robot."""
    p = np.asarray(waypoints)
    x0, x1 = -2.0, float(p[:, 0].max()) + 2.0
    y0, y1 = min(-4.0, float(p[:, 1].min()) - 1.5), max(4.0, float(p[:, 1].max()) + 1.5)
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
    return _walls_along(corners, WALL_THICKNESS)


def _clutter(rng: np.random.Generator, d: float) -> Layout:
    """Boxes and pillars in a walled room, most of them beside the walk."""
    lead = rng.uniform(*PERSON_LEAD)
    waypoints = _wander(rng, (lead, 0.0), rng.uniform(9.0, 15.0), 2 + int(rng.integers(0, 2)),
                        math.radians(20.0 + 40.0 * d), y_limit=2.5)
    person = _person(rng, d, waypoints, pause_rate=0.1 + 0.2 * d, speed_change=0.15)
    trajectory = person.trajectory()
    route = route_points((0.0, 0.0), trajectory, 0.1)
    total = lead + trajectory.length
    room = _room(waypoints)
    xs, ys = [w.start[0] for w in room], [w.start[1] for w in room]
    placed: list[Obstacle] = list(room)
    for _ in range(5 + round(13.0 * d)):
        for _ in range(_PLACE_TRIES):
            is_circle = rng.random() < 0.4
            radius = rng.uniform(0.15, 0.45)
            size = (rng.uniform(0.3, 1.2), rng.uniform(0.3, 1.2))
            angle = rng.uniform(0.0, math.pi)
            reach = radius if is_circle else 0.5 * math.hypot(*size)
            if rng.random() < 0.6:  # beside the route
                point, tangent = _along(trajectory, lead, rng.uniform(0.5, total))
                offset = CLEAR + rng.uniform(0.05, 0.3 + 0.8 * (1.0 - d)) + reach
                centre = point + float(rng.choice([-1.0, 1.0])) * offset * np.array(
                    [-tangent[1], tangent[0]])
            else:
                centre = np.array([rng.uniform(min(xs), max(xs)), rng.uniform(min(ys), max(ys))])
            candidate: Obstacle = (CircleObstacle(center=tuple(centre), radius=radius)
                                   if is_circle else
                                   BoxObstacle(center=tuple(centre), size=size, angle=angle))
            if _fits(candidate, placed, route, CLEAR + _SLACK, allow_touch=True):
                placed.append(candidate)
                break
    return Layout(person, tuple(placed))


def _crossing_pedestrian(rng: np.random.Generator, d: float, trajectory: PersonTrajectory,
                         s_cross: float, cut_in: bool | None = None) -> Pedestrian | None:
    """A pedestrian crossing the person's path at arc length ``s_cross`` [m], timed to pass
    shortly before the person or (``cut_in``, drawn when None) between the person and the
    robot; None if it cannot."""
    point, tangent = trajectory.point_at(s_cross)
    tilt = rng.uniform(-0.4, 0.4)
    side = float(rng.choice([-1.0, 1.0]))
    c, s = math.cos(tilt), math.sin(tilt)
    direction = side * np.array([-tangent[1] * c - tangent[0] * s,
                                 tangent[0] * c - tangent[1] * s])
    d_in, d_out = rng.uniform(2.5, 4.0), rng.uniform(2.5, 4.0)
    speed = rng.uniform(0.6, 0.9) + 0.4 * d
    if cut_in is None:
        cut_in = bool(rng.random() < 0.3 + 0.6 * d)
    lag = rng.uniform(1.0, 2.0) if cut_in else -rng.uniform(1.5, 3.0)  # vs the person [s]
    waypoints = (tuple(point - d_in * direction), tuple(point + d_out * direction))
    walk_in = PersonTrajectory(Pedestrian(waypoints=waypoints, speed=speed)).time_at(d_in)
    delay = trajectory.time_at(s_cross) + lag - walk_in
    if delay < 0.0:
        return None
    return Pedestrian(waypoints=waypoints, speed=speed, delay=delay)


def _along_path(trajectory: PersonTrajectory, s: float, offset: float) -> Point:
    """The point ``offset`` [m] to the left of the person's path at arc length ``s`` [m]."""
    point, tangent = trajectory.point_at(s)
    return (float(point[0] - offset * tangent[1]), float(point[1] + offset * tangent[0]))


def _head_on(rng: np.random.Generator, d: float, trajectory: PersonTrajectory
             ) -> Pedestrian:
    """A walker coming down the person's walk the other way, a little to one side, meeting
    the robot about half way."""
    side = float(rng.choice([-1.0, 1.0]))
    offset = side * rng.uniform(0.5, 0.9 - 0.3 * d)
    s_far = trajectory.length - rng.uniform(0.5, 2.0)
    far, near = _along_path(trajectory, s_far, offset), (-3.0, offset)
    return Pedestrian(waypoints=(far, near), speed=rng.uniform(0.8, 1.1) + 0.3 * d,
                      delay=rng.uniform(0.0, 4.0))


def _overtaker(rng: np.random.Generator, d: float, trajectory: PersonTrajectory,
               person_speed: float) -> Pedestrian:
    """A walker from behind the robot going the person's way faster than the person."""
    side = float(rng.choice([-1.0, 1.0]))
    offset = side * rng.uniform(0.6, 1.0)
    end = _along_path(trajectory, trajectory.length - rng.uniform(0.0, 1.0), offset)
    return Pedestrian(waypoints=((-3.5, offset), end),
                      speed=person_speed + rng.uniform(0.3, 0.5) + 0.2 * d,
                      delay=rng.uniform(0.5, 3.0))


def _cutting_group(rng: np.random.Generator, d: float, trajectory: PersonTrajectory
                   ) -> tuple[Pedestrian, ...]:
    """Two or three walkers side by side crossing the walk just behind the person, between
    the person and the robot."""
    s = rng.uniform(3.0, max(3.5, trajectory.length - 3.0))
    leader = None
    for _ in range(_PLACE_TRIES):
        leader = _crossing_pedestrian(rng, 1.0, trajectory, s, cut_in=True)
        if leader is not None:
            break
    if leader is None:
        return ()
    (x0, y0), (x1, y1) = leader.waypoints
    length = math.hypot(x1 - x0, y1 - y0)
    nx, ny = -(y1 - y0) / length, (x1 - x0) / length  # across the group's walk
    group = [leader]
    for k in range(1, 2 + int(rng.random() < d)):
        shift = 0.7 * k * (1.0 if k % 2 else -1.0)
        group.append(replace(leader, waypoints=((x0 + shift * nx, y0 + shift * ny),
                                                (x1 + shift * nx, y1 + shift * ny))))
    return tuple(group)


def _crossing(rng: np.random.Generator, d: float) -> Layout:
    """Walkers across, against and along the person's walk: cross flows (some cutting in
    between the person and the robot), a walker coming the other way, one overtaking from
    behind, and a group crossing between the person and the robot."""
    lead = rng.uniform(*PERSON_LEAD)
    waypoints = _wander(rng, (lead, 0.0), rng.uniform(11.0, 17.0), 1, math.radians(25.0),
                        y_limit=2.0)
    person = _person(rng, d, waypoints, pause_rate=0.0, speed_change=0.1)
    trajectory = person.trajectory()
    crossings: list[float] = []
    for _ in range(1 + round(2.0 * d)):
        for _ in range(_PLACE_TRIES):
            s = rng.uniform(3.0, trajectory.length - 1.5)
            if all(abs(s - other) >= 2.5 for other in crossings):
                crossings.append(s)
                break
    pedestrians: list[Pedestrian] = []
    for s in sorted(crossings):
        for _ in range(_PLACE_TRIES):
            pedestrian = _crossing_pedestrian(rng, d, trajectory, s)
            if pedestrian is not None:
                pedestrians.append(pedestrian)
                break
    if rng.random() < 0.5 + 0.5 * d:
        pedestrians.append(_head_on(rng, d, trajectory))
    if rng.random() < 0.3 + 0.5 * d:
        pedestrians.append(_overtaker(rng, d, trajectory, trajectory.length
                                      / max(trajectory.walk_time, 1e-9)))
    if rng.random() < 0.2 + 0.6 * d:
        pedestrians.extend(_cutting_group(rng, d, trajectory))
    return Layout(person, (), tuple(pedestrians))


def _crowd(rng: np.random.Generator, d: float) -> Layout:
    """A lobby: a walled room the person crosses with 8-20 walkers going about their own
    business between points of the room."""
    lead = rng.uniform(*PERSON_LEAD)
    waypoints = _wander(rng, (lead, 0.0), rng.uniform(10.0, 15.0), 2, math.radians(35.0),
                        y_limit=2.5)
    person = _person(rng, d, waypoints, pause_rate=0.2 + 0.3 * d, speed_change=0.15)
    walls = _room(waypoints)
    xs = [x for w in walls for x in (w.start[0], w.end[0])]
    ys = [y for w in walls for y in (w.start[1], w.end[1])]
    inset = 0.6  # walker goals keep this far inside the walls [m]
    box = (min(xs) + inset, max(xs) - inset, min(ys) + inset, max(ys) - inset)
    pedestrians = []
    for _ in range(8 + round(12.0 * d)):
        n_points = int(rng.integers(2, 4))
        points = tuple((float(rng.uniform(box[0], box[1])), float(rng.uniform(box[2], box[3])))
                       for _ in range(n_points))
        if math.hypot(points[0][0], points[0][1]) < 1.2:  # not on the robot's start
            continue
        pedestrians.append(Pedestrian(waypoints=points, speed=rng.uniform(0.6, 1.2) + 0.2 * d,
                                      loop=n_points > 2, delay=rng.uniform(0.0, 3.0)))
    return Layout(person, tuple(walls), tuple(pedestrians))


def _slalom(rng: np.random.Generator, d: float) -> Layout:
    """A line of pillars on the x axis that the person weaves through."""
    lead = rng.uniform(*PERSON_LEAD)
    radius = rng.uniform(0.15, 0.22) + 0.1 * d
    clear = CLEAR + rng.uniform(0.05, 0.15) + 0.3 * (1.0 - d)  # person path to pillar [m]
    reach = radius + clear  # least distance of the path from a pillar centre [m]
    spacing = 2.0 * reach + rng.uniform(0.5, 0.9) + 0.8 * (1.0 - d)
    # the straight leg from one weave point (x_i, A) to the next (x_i + spacing, -A) passes
    # the pillar at (x_i, 0) at spacing * A / sqrt(spacing^2 + 4 A^2); solve that for `reach`
    amplitude = reach * spacing / math.sqrt(spacing**2 - 4.0 * reach**2)
    leg = math.hypot(spacing, 2.0 * amplitude)
    n = int(np.clip(int(rng.uniform(9.0, 14.0) / leg) + 1, 3, 7))
    x0 = lead + rng.uniform(1.2, 2.0)
    xs = [x0 + i * spacing for i in range(n)]
    first = float(rng.choice([-1.0, 1.0]))
    sides = [first * (-1.0) ** i for i in range(n)]
    end = (xs[-1] + rng.uniform(1.5, 3.0), 0.0)
    pillars = tuple(CircleObstacle(center=(x, 0.0), radius=radius) for x in xs)

    def weave(a: float) -> tuple[Point, ...]:
        return ((lead, 0.0), *[(x, s * a) for x, s in zip(xs, sides)], end)

    person = _person(rng, d, list(weave(amplitude)), pause_rate=0.0, speed_change=0.1,
                     turn_radius=0.6)
    for _ in range(5):  # widen the weave until the rounded corners keep `clear` too
        path = person.trajectory().path(0.02)
        deficit = reach - float(np.linalg.norm(
            path[:, None, :] - np.array([p.center for p in pillars])[None], axis=2).min())
        if deficit <= 1e-3:
            break
        amplitude += deficit + 1e-3
        person = replace(person, waypoints=weave(amplitude))
    return Layout(person, pillars)


FAMILIES: dict[str, Builder] = {
    "open": _open,
    "pillars": _pillars,
    "corridor": _corridor,
    "doorway": _doorway,
    "u_trap": _u_trap,
    "clutter": _clutter,
    "crossing": _crossing,
    "slalom": _slalom,
    "crowd": _crowd,
}
"""Family name -> builder ``(rng, difficulty) -> Layout``, in the order the families were
introduced."""


# ----------------------------------------------------------------------------- generate
def _rng(family: str, seed: int, attempt: int) -> np.random.Generator:
    """The generator of draw ``attempt`` for ``seed`` in ``family`` (crc32 is stable across
    processes, unlike ``hash``)."""
    return np.random.default_rng(np.random.SeedSequence(
        [seed, zlib.crc32(family.encode()), attempt]))


def _assemble(family: str, seed: int, difficulty: float, layout: Layout
              ) -> tuple[Scenario | None, tuple[str, ...]]:
    """The scenario of a layout, or None and why its walk is out of range."""
    trajectory = layout.person.trajectory()
    problems = []
    lo, hi = WALK_LENGTH
    if not lo <= trajectory.length <= hi:
        problems.append(f"walk length {fmt(round(trajectory.length, 2))} m outside "
                        f"[{fmt(lo)}, {fmt(hi)}]")
    if trajectory.walk_time + MIN_TAIL > DURATION[1]:
        problems.append(f"walk takes {fmt(round(trajectory.walk_time, 1))} s, more than "
                        f"{fmt(DURATION[1] - MIN_TAIL)} s")
    if problems:
        return None, tuple(problems)
    duration = float(np.clip(trajectory.walk_time + FOLLOW_TAIL, *DURATION))
    return Scenario(name=f"{family}_{seed}", duration=duration, person=layout.person,
                    obstacles=layout.obstacles, pedestrians=layout.pedestrians,
                    family=family, seed=seed, difficulty=difficulty), ()


def generate(family: str, seed: int, difficulty: float = 0.5) -> Scenario:
    """A feasible scenario of ``family``, determined by ``seed`` and ``difficulty``.

    Args:
        family: one of FAMILIES.
        seed: integer >= 0; the same seed always gives the same scenario.
        difficulty: in [0, 1]; see the module docstring for what it changes per family.

    Raises:
        ConfigError: unknown family (naming the choices), bad seed or difficulty.
        GenerationError: no feasible draw within MAX_ATTEMPTS.
    """
    choice(family, "family", FAMILIES)
    require(isinstance(seed, numbers.Integral) and not isinstance(seed, bool) and seed >= 0,
            "seed", f"must be an integer >= 0, got {seed!r}")
    require(isinstance(difficulty, numbers.Real) and not isinstance(difficulty, bool)
            and 0.0 <= difficulty <= 1.0, "difficulty", f"must be in [0, 1], got {difficulty!r}")
    seed, difficulty = int(seed), float(difficulty)
    problems: tuple[str, ...] = ()
    for attempt in range(MAX_ATTEMPTS):
        layout = FAMILIES[family](_rng(family, seed, attempt), difficulty)
        scenario, problems = _assemble(family, seed, difficulty, layout)
        if scenario is None:
            continue
        report = check_feasible(scenario, ROBOT_RADIUS, MARGIN)
        if report.ok:
            return scenario
        problems = report.problems
    raise GenerationError(f"{family}(seed={seed}, difficulty={fmt(difficulty)}): no feasible "
                          f"scenario in {MAX_ATTEMPTS} draws; last problem: {problems[0]}")
