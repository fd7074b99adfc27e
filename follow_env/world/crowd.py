"""The pedestrians as a crowd: ORCA (RVO2, through ``pyrvo``) steers each walker to its goals.

A scripted pedestrian (``pedestrians.model: scripted``) walks its waypoints whatever is in the
way, so it walks through a robot that has stopped. Here each pedestrian is an ORCA agent
(van den Berg et al., "Reciprocal n-body collision avoidance", 2011; the RVO2 library that
CrowdNav uses): at every key time of the world (``WorldConfig.agent_key_dt``) it is given a
*preferred* velocity toward its current waypoint at its own speed, and ORCA picks the velocity
closest to it that keeps clear, within ``time_horizon``, of the other pedestrians, the followed
person, the robot (unless ``see_robot`` is false: CrowdNav's invisible-robot setting) and,
within ``time_horizon_obst``, of the static obstacles (walls and boxes as their polygons,
circles as circumscribed polygons). The world then moves the pedestrian's kinematic pymunk body
along the chord to ORCA's next position (:mod:`follow_env.world.agents`), so contacts with the
robot are still counted and still push the robot out of the way.

Goals. A pedestrian keeps the scenario's walk (:class:`follow_env.scenarios.spec.Pedestrian`):
it waits ``delay`` seconds at its first waypoint, then heads for the next waypoint; a waypoint
counts as reached within ``goal_tolerance`` of it; the walk goes on forever, there and back
(``loop: false``) or round the loop (``loop: true``). Its preferred speed is ``speed``, slowed
as ``distance / key interval`` on the last stretch so it does not overshoot.

The robot and the person. Both are agents whose position and velocity are set from the world
at each key time (their preferred velocity is their actual one); ORCA's answer for them is not
used: the robot is driven by its controller and the person walks its trajectory. With
``person_gives_way`` the person is steered by ORCA too, its preferred velocity carrying it to
its trajectory point of the next key time, so it yields to pedestrians and drifts back onto
its walk once clear.

Determinism. RVO2 has no random draws and runs in single precision (positions are rounded to
float32 at every step); the same scenario and the same robot motion give bit-identical walks.
The simulator holds C++ state that cannot be pickled: :class:`Crowd` pickles the agents' state
(positions, velocities, goals) and builds an equal simulator from it when unpickled.

Speed. :func:`walk_crowd_batch` walks the crowds of a batch together (a :class:`CrowdBatch`
holds what stays the same while they do, and their positions and goals): the goals and
preferred velocities over arrays, then every crowd's ORCA step in one call of the compiled
loop (:func:`follow_env.world.physics.crowd_kernel`, the same RVO2 library pyrvo calls), which
writes the walked points into each crowd's table of key points, with the loop of pyrvo calls
:func:`_walk_key` as its bit-identical reference. :func:`walk_crowds` is the same for a list of
crowds, each crowd's points apart.

Units: metres, seconds, world frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pyrvo

from follow_env.config import choice, require, require_positive
from follow_env.scenarios.spec import (
    BoxObstacle,
    CircleObstacle,
    Scenario,
    WallObstacle,
)
from follow_env.world import physics

__all__ = ["CROWD_MODELS", "Crowd", "CrowdBatch", "CrowdConfig", "preferred_velocities",
           "walk_crowd_batch", "walk_crowds"]

CROWD_MODELS = ("orca", "scripted")
"""``pedestrians.model``: ORCA agents (:class:`Crowd`) or the scenario's scripted walks."""

_CIRCLE_SIDES = 12  # a static circle is the regular polygon of this many sides round it


@dataclass(frozen=True)
class CrowdConfig:
    """How the pedestrians walk (``world.pedestrians``).

    Attributes:
        model: ``orca`` (they steer round everything, :class:`Crowd`) or ``scripted`` (they
            walk their scenario paths exactly, through whatever is in the way).
        see_robot: the robot is an obstacle to the pedestrians (``false``: they do not see
            it, CrowdNav's invisible-robot setting).
        person_gives_way: the followed person is steered by ORCA too (yields to pedestrians);
            by default it walks its trajectory exactly.
        neighbor_dist: how far a pedestrian looks for other agents [m], > 0.
        max_neighbors: how many of the nearest agents it takes into account, >= 1.
        time_horizon: how far ahead it keeps clear of other agents [s], > 0.
        time_horizon_obst: how far ahead it keeps clear of static obstacles [s], > 0.
        safety_margin: added to every agent's radius in ORCA (not in the physics) [m], >= 0,
            so that ORCA's touching distance is not yet a contact.
        goal_tolerance: a waypoint counts as reached within this distance [m], > 0.
    """

    model: str = "orca"
    see_robot: bool = True
    person_gives_way: bool = False
    neighbor_dist: float = 4.0
    max_neighbors: int = 10
    time_horizon: float = 2.0
    time_horizon_obst: float = 1.0
    safety_margin: float = 0.05
    goal_tolerance: float = 0.3

    def __post_init__(self) -> None:
        choice(self.model, "model", CROWD_MODELS)
        for name in ("see_robot", "person_gives_way"):
            value = getattr(self, name)
            require(isinstance(value, bool), name, f"expected true/false, got {value!r}")
        require_positive(self, ("neighbor_dist", "time_horizon", "time_horizon_obst",
                                "goal_tolerance"))
        require_positive(self, ("safety_margin",), allow_zero=True, unit=" [m]")
        require(self.max_neighbors >= 1, "max_neighbors",
                f"must be >= 1, got {self.max_neighbors}")


def obstacle_polygons(scenario: Scenario) -> list[list[tuple[float, float]]]:
    """The static obstacles as counter-clockwise polygons [m], as RVO2 takes them."""
    polygons = []
    for obstacle in scenario.obstacles:
        if isinstance(obstacle, (BoxObstacle, WallObstacle)):
            corners = obstacle.corners()
        elif isinstance(obstacle, CircleObstacle):
            (cx, cy), r = obstacle.center, obstacle.radius / math.cos(math.pi / _CIRCLE_SIDES)
            angles = 2.0 * math.pi * np.arange(_CIRCLE_SIDES) / _CIRCLE_SIDES
            corners = np.column_stack((cx + r * np.cos(angles), cy + r * np.sin(angles)))
        else:  # pragma: no cover - Scenario accepts only the three kinds
            raise TypeError(f"unknown obstacle {obstacle!r}")
        polygons.append([(float(x), float(y)) for x, y in corners])
    return polygons


@dataclass
class _Walk:
    """Where a pedestrian is in its walk: the waypoint it heads for and the way it goes."""

    target: int = 1
    step: int = 1  # +1 forward, -1 on the way back of a ping-pong

    def advance(self, n_waypoints: int, loop: bool) -> None:
        """Head for the next waypoint of the walk."""
        if loop:
            self.target = (self.target + 1) % n_waypoints
            return
        if not 0 <= self.target + self.step < n_waypoints:
            self.step = -self.step
        self.target += self.step


class Crowd:
    """The ORCA simulator of one world: the pedestrians, the person and the robot.

    Args:
        scenario: the pedestrians' walks and radii, the static obstacles, the person's radius.
        config: the crowd settings.
        robot_radius: the radius of the circle round the robot's outline [m].
        max_speed: the pedestrians' speed limit (the world's ``max_agent_speed``) [m/s].
    """

    def __init__(self, scenario: Scenario, config: CrowdConfig, robot_radius: float,
                 max_speed: float) -> None:
        self.config = config
        self.walks = tuple(scenario.pedestrians)
        self.max_speed = float(max_speed)
        self._polygons = obstacle_polygons(scenario)
        self._goals = [_Walk() for _ in self.walks]
        self._robot_radius = float(robot_radius)
        self._person_radius = scenario.person.radius
        rest = ((0.0, 0.0), (0.0, 0.0))
        self._build([rest] * (1 + int(config.see_robot))
                    + [(walk.waypoints[0], (0.0, 0.0)) for walk in self.walks])

    def _build(self, agents: list[tuple[tuple[float, float], tuple[float, float]]]) -> None:
        """A new simulator with the obstacles and the agents (robot if seen, person,
        pedestrians) at the given ``(position, velocity)``."""
        config, margin = self.config, self.config.safety_margin
        home = getattr(self, "_batch", None)
        if home is not None:  # its arrays no longer hold this crowd's state
            home.adopted = False
        self._batch: CrowdBatch | None = None  # the batch whose arrays hold its state
        sim = self._sim = pyrvo.RVOSimulator()
        sim.set_agent_defaults(config.neighbor_dist, config.max_neighbors, config.time_horizon,
                               config.time_horizon_obst, 0.3, self.max_speed, (0.0, 0.0))
        for polygon in self._polygons:
            sim.add_obstacle(polygon)
        sim.process_obstacles()
        radii = [self._person_radius] + [walk.radius for walk in self.walks]
        speeds = [self.max_speed] + [min(self.max_speed, 2.0 * w.speed) for w in self.walks]
        if config.see_robot:
            radii.insert(0, self._robot_radius)
            speeds.insert(0, self.max_speed)
        ids = []
        for (position, velocity), radius, speed in zip(agents, radii, speeds, strict=True):
            agent = sim.add_agent(position)
            sim.set_agent_radius(agent, radius + margin)
            sim.set_agent_max_speed(agent, speed)
            sim.set_agent_velocity(agent, velocity)
            ids.append(agent)
        self._robot = ids.pop(0) if config.see_robot else None
        self._person = ids.pop(0)
        self._pedestrians = ids
        # the agent numbers as the compiled walk takes them: (robot or -1, person, gives way)
        # and the pedestrians' (physics.crowd_kernel)
        self._agent_row = (-1 if self._robot is None else self._robot, self._person,
                           int(config.person_gives_way))
        self._pedestrian_ids = np.array(ids, dtype=np.int64)
        self._time_step: float | None = None  # what the simulator's time step was set to
        self._positions = np.array(self._where(), dtype=float).reshape(-1, 2)
        # (m,) the pedestrians' radii [m]: their circles in the physics, without the margin
        self.radii = np.array([walk.radius for walk in self.walks], dtype=float)
        self._speeds = np.array([walk.speed for walk in self.walks], dtype=float)
        self._delays = np.array([walk.delay for walk in self.walks], dtype=float)
        self._goal_xy = np.array([walk.waypoints[g.target]
                                  for walk, g in zip(self.walks, self._goals)],
                                 dtype=float).reshape(-1, 2)

    # ------------------------------------------------------------------------------ state

    def positions(self) -> np.ndarray:
        """(m, 2) the pedestrians' current positions [m] (a copy: ``_positions`` may be rows of
        a :class:`CrowdBatch`'s array)."""
        return self._positions.copy()

    def _where(self) -> list[tuple[float, float]]:
        """The pedestrians' current positions, read from the simulator [m] (only ORCA moves
        them: read once after each of its steps and kept in ``_positions``)."""
        sim = self._sim
        return [sim.get_agent_position(a).to_tuple() for a in self._pedestrians]

    def _next_goal(self, i: int) -> None:
        """Pedestrian ``i`` reached its waypoint: aim it at the next waypoint of its walk
        (its row of ``_goal_xy``) [m]."""
        walk, goal = self.walks[i], self._goals[i]
        goal.advance(len(walk.waypoints), walk.loop)
        self._goal_xy[i] = walk.waypoints[goal.target]

    def _set_time_step(self, dt: float) -> None:
        """Give the simulator the key interval ``dt`` [s] as its time step (a call into RVO2
        only when it changes)."""
        if dt != self._time_step:
            self._sim.set_time_step(dt)
            self._time_step = dt

    def place_person(self, x: float, y: float) -> None:
        """Put the person agent at ``(x, y)`` [m] at rest (the world's spawn)."""
        self._sim.set_agent_position(self._person, (x, y))
        self._sim.set_agent_velocity(self._person, (0.0, 0.0))

    def advance(self, t0: float, intervals: Sequence[float], robot: Sequence[float],
                person: np.ndarray) -> np.ndarray:
        """Walk the crowd through one control period (:func:`walk_crowds` of this crowd).

        Args:
            t0: world time at the start of the period [s].
            intervals: the lengths of the period's key intervals [s] (each > 0).
            robot: ``(x, y, vx, vy)`` of the robot at the start of the period [m, m/s].
            person: (k, 2) the person's trajectory points at the period's key times [m].

        Returns:
            (k, 1 + m, 2): at each key time, the person's point (``person`` itself unless the
            person gives way) and the pedestrians' points [m].
        """
        robots = np.asarray(robot, dtype=float).reshape(1, 4)
        return walk_crowds([self], [t0], intervals, robots, [person])[0]

    # --------------------------------------------------------------------------- pickling

    def __getstate__(self) -> dict:
        sim = self._sim
        agents = [a for a in (self._robot, self._person, *self._pedestrians) if a is not None]
        return {
            "config": self.config, "walks": self.walks, "max_speed": self.max_speed,
            "polygons": self._polygons, "goals": [(g.target, g.step) for g in self._goals],
            "robot_radius": self._robot_radius, "person_radius": self._person_radius,
            "agents": [(sim.get_agent_position(a).to_tuple(),
                        sim.get_agent_velocity(a).to_tuple()) for a in agents],
        }

    def __setstate__(self, state: dict) -> None:
        self.config = state["config"]
        self.walks, self.max_speed = state["walks"], state["max_speed"]
        self._polygons = state["polygons"]
        self._goals = [_Walk(target, step) for target, step in state["goals"]]
        self._robot_radius, self._person_radius = state["robot_radius"], state["person_radius"]
        self._build(state["agents"])


def preferred_velocities(positions: np.ndarray, goals: np.ndarray, speeds: np.ndarray,
                         dt: float, waiting: np.ndarray) -> np.ndarray:
    """The velocities [m/s] walkers at ``positions`` (P, 2) [m] would walk at with nothing in
    their way, toward ``goals`` (P, 2) [m] at their ``speeds`` (P,) [m/s] (module docstring,
    "Goals")::

        v = (g - x) min(speed, |g - x| / dt) / |g - x|

    slowed on the last stretch so that a key interval of ``dt`` [s] does not overshoot the
    goal; 0 for a walker that is ``waiting`` (P,) or already at its goal.
    """
    offset = goals - positions
    distance = np.hypot(offset[:, 0], offset[:, 1])
    still = waiting | (distance < 1e-9)
    distance = np.where(still, 1.0, distance)
    speed = np.where(still, 0.0, np.minimum(speeds, distance / dt))
    return offset * speed[:, None] / distance[:, None]


def _walk_key(crowds: Sequence[Crowd], robots: np.ndarray | None, tables: Sequence[np.ndarray],
              key: int, dt: float, bounds: list[int], preferred: np.ndarray,
              out: np.ndarray) -> None:
    """One key interval of every crowd through pyrvo, the reference of the compiled walk
    (``physics_native.walk_crowds``, the same calls into RVO2 in the same order): each crowd's
    robot agent set to ``robots[c]`` = (x, y, vx, vy) unless ``robots`` is None, its person
    aimed at ``tables[c][key, 0]`` [m], its pedestrians given ``preferred`` (P, 2) [m/s] (rows
    ``bounds[c]:bounds[c + 1]``), one ORCA step of ``dt`` [s] (the time step already set);
    ``tables[c][key]`` (1 + m, 2) gets the person's and the pedestrians' points and ``out``
    (P, 2) the pedestrians' of all crowds."""
    velocities = preferred.tolist()
    rows = [None] * len(crowds) if robots is None else robots.tolist()
    for c, (crowd, robot, table) in enumerate(zip(crowds, rows, tables)):
        sim, gives_way = crowd._sim, crowd.config.person_gives_way
        points = table[key]  # (1 + m, 2)
        if robot is not None and crowd._robot is not None:
            x, y, vx, vy = robot
            sim.set_agent_position(crowd._robot, (x, y))
            sim.set_agent_velocity(crowd._robot, (vx, vy))
            sim.set_agent_pref_velocity(crowd._robot, (vx, vy))
        px, py = sim.get_agent_position(crowd._person).to_tuple()
        aim = (float(points[0, 0]), float(points[0, 1]))
        person_velocity = ((aim[0] - px) / dt, (aim[1] - py) / dt)
        if not gives_way:
            sim.set_agent_velocity(crowd._person, person_velocity)
        sim.set_agent_pref_velocity(crowd._person, person_velocity)
        for agent, velocity in zip(crowd._pedestrians, velocities[bounds[c]:bounds[c + 1]]):
            sim.set_agent_pref_velocity(agent, velocity)
        sim.do_step()
        if gives_way:
            aim = sim.get_agent_position(crowd._person).to_tuple()
        else:
            sim.set_agent_position(crowd._person, aim)
        points[0] = aim
        points[1:] = out[bounds[c]:bounds[c + 1]] = np.reshape(crowd._where(), (-1, 2))


@dataclass(eq=False)
class CrowdBatch:
    """Crowds of several worlds walked together: what stays the same while they are (their
    pedestrians' rows, speeds, delays, goal tolerances and radii, their simulators and agent
    numbers) and the pedestrians' positions and goals of all of them, so a period's walk
    assembles only times.

    The batch holds the crowds' state while it has them (:attr:`adopted`): each crowd's
    ``_positions`` and ``_goal_xy`` are then its rows of :attr:`positions` and :attr:`goals`
    (views), which the walk reads and writes in place. A batch takes its crowds on at its
    first walk (:meth:`adopt`, one copy of their state); a crowd taken on by another batch,
    or rebuilt, leaves it, and it takes them on again at its next walk.

    Build it with :meth:`of`; it serves for as long as the crowds are the same objects (a
    rebuilt world has a new crowd, and rebuilding empties ``BatchState.crowd_batches``, where
    the world batch keeps its crowd batches).

    Attributes:
        crowds: the crowds, one per world.
        bounds: (M + 1,) crowd ``c``'s pedestrians are rows ``bounds[c]:bounds[c + 1]``.
        speeds, delays, tolerance, radii: (P,) per pedestrian [m/s], [s], [m], [m].
        sims, agents, ids, bounds_array: the compiled walk's arguments (simulators, (M, 3)
            agent numbers, (P,) pedestrian agent numbers, ``bounds`` as int64).
        crowd_of: (P,) int64 the crowd of each pedestrian row.
        positions: (P, 2) the pedestrians' positions [m], world frame (while adopted).
        goals: (P, 2) the waypoints they head for [m], world frame (while adopted).
        adopted: the crowds' state is in :attr:`positions` and :attr:`goals`.
        time_step: the ORCA time step [s] every crowd's simulator has while adopted (None:
            not known).
    """

    crowds: tuple[Crowd, ...]
    bounds: list[int]
    speeds: np.ndarray
    delays: np.ndarray
    tolerance: np.ndarray
    radii: np.ndarray
    sims: list
    agents: np.ndarray
    ids: np.ndarray
    bounds_array: np.ndarray
    crowd_of: np.ndarray
    positions: np.ndarray
    goals: np.ndarray
    adopted: bool = False
    time_step: float | None = None

    @classmethod
    def of(cls, crowds: Sequence[Crowd]) -> CrowdBatch:
        """The batch of ``crowds`` (in this order)."""
        crowds = tuple(crowds)
        sizes = [len(crowd._pedestrians) for crowd in crowds]
        bounds = np.cumsum([0, *sizes]).tolist()
        n = bounds[-1]
        return cls(
            crowds, bounds,
            _concatenate([crowd._speeds for crowd in crowds]),
            _concatenate([crowd._delays for crowd in crowds]),
            np.repeat([crowd.config.goal_tolerance for crowd in crowds], sizes),
            _concatenate([crowd.radii for crowd in crowds]),
            [crowd._sim for crowd in crowds],
            np.array([crowd._agent_row for crowd in crowds], dtype=np.int64).reshape(-1, 3),
            np.concatenate([crowd._pedestrian_ids for crowd in crowds]
                           or [np.zeros(0, dtype=np.int64)]),
            np.array(bounds, dtype=np.int64),
            np.repeat(np.arange(len(crowds), dtype=np.int64), sizes),
            np.zeros((n, 2)), np.zeros((n, 2)))

    def adopt(self) -> None:
        """Take the crowds' positions and goals into :attr:`positions` and :attr:`goals` and
        make each crowd's ``_positions`` and ``_goal_xy`` views of its rows (the batch that
        held a crowd before lets it go)."""
        crowds, bounds = self.crowds, self.bounds
        for crowd in crowds:
            home = crowd._batch
            if home is not None and home is not self:
                home.adopted = False
        if crowds:
            np.concatenate([crowd._positions for crowd in crowds], out=self.positions)
            np.concatenate([crowd._goal_xy for crowd in crowds], out=self.goals)
        for c, crowd in enumerate(crowds):
            lo, hi = bounds[c], bounds[c + 1]
            crowd._positions = self.positions[lo:hi]
            crowd._goal_xy = self.goals[lo:hi]
            crowd._batch = self
        self.adopted = True
        self.time_step = None  # another batch may have set another one

    def set_time_step(self, dt: float) -> None:
        """Give every crowd's simulator the key interval ``dt`` [s] as its time step (a loop
        over the crowds only when it changes; the batch must be adopted)."""
        if dt != self.time_step:
            for crowd in self.crowds:
                crowd._set_time_step(dt)
            self.time_step = dt


def _concatenate(arrays: list[np.ndarray]) -> np.ndarray:
    """(P,) float arrays end to end (an empty one for none)."""
    return np.concatenate(arrays) if arrays else np.zeros(0)


def walk_crowd_batch(batch: CrowdBatch, t0: np.ndarray, intervals: Sequence[float],
                     robots: np.ndarray, tables: Sequence[np.ndarray]) -> None:
    """Walk the crowds of several worlds through one control period, in lockstep.

    Every key interval, the goals and preferred velocities of all the crowds' pedestrians are
    found in one pass over arrays (:func:`preferred_velocities`); each crowd's simulator then
    takes its own ORCA step (the crowds share nothing, so each walks as it would alone).

    Args:
        batch: the crowds (:meth:`CrowdBatch.of`); adopted here if it is not.
        t0: (M,) per crowd the world time at the start of the period [s].
        intervals: the lengths of the period's key intervals [s] (each > 0), the same for all.
        robots: (M, 4) per crowd ``(x, y, vx, vy)`` of its robot at the period's start
            [m, m/s].
        tables: per crowd its key points [m], a C-contiguous float64 array
            ``(k, 1 + m, 2)``: at each key time the person's point (column 0: its trajectory
            point, rewritten with where it walked when it gives way) and its pedestrians'
            points (columns 1..: written here).
    """
    if not batch.adopted:
        batch.adopt()
    crowds, bounds = batch.crowds, batch.bounds
    speeds, delays, tolerance = batch.speeds, batch.delays, batch.tolerance
    t = np.asarray(t0, dtype=float)[batch.crowd_of]  # (P,) world times [s]
    positions, goals = batch.positions, batch.goals  # (P, 2), the crowds' rows of them
    robots = np.ascontiguousarray(robots, dtype=float)
    kernel = physics.crowd_kernel()
    for j, dt in enumerate(intervals):
        waiting = t < delays
        offset = goals - positions
        reached = ~waiting & (np.hypot(offset[:, 0], offset[:, 1]) <= tolerance)
        for p in np.flatnonzero(reached).tolist():  # on to the next waypoint of the walk
            c = int(batch.crowd_of[p])
            crowds[c]._next_goal(p - bounds[c])  # writes its row of goals
        preferred = preferred_velocities(positions, goals, speeds, dt, waiting)
        batch.set_time_step(dt)
        # the walked points overwrite the positions in place (the crowds' rows of them)
        if kernel is not None:
            kernel.walk_crowds(batch.sims, batch.agents, robots if j == 0 else None, None, dt,
                               batch.ids, batch.bounds_array, preferred, None, positions,
                               tables, j)
        else:
            _walk_key(crowds, robots if j == 0 else None, tables, j, dt, bounds, preferred,
                      positions)
        t = t + dt


def walk_crowds(crowds: Sequence[Crowd], t0: Sequence[float], intervals: Sequence[float],
                robots: np.ndarray, persons: Sequence[np.ndarray]) -> list[np.ndarray]:
    """:func:`walk_crowd_batch` of ``crowds``, each crowd's points apart.

    Args:
        crowds: the crowds, one per world.
        t0, intervals, robots: as :func:`walk_crowd_batch`.
        persons: per crowd (k, 2) the person's trajectory points at the key times [m].

    Returns:
        Per crowd (k, 1 + m, 2): at each key time, the person's point (its trajectory point
        unless the person gives way) and the pedestrians' points [m].
    """
    batch = CrowdBatch.of(crowds)
    tables = []
    for crowd, person in zip(crowds, persons):
        table = np.empty((len(intervals), 1 + len(crowd.walks), 2))
        table[:, 0] = person
        tables.append(table)
    walk_crowd_batch(batch, t0, intervals, robots, tables)
    return tables
