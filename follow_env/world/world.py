"""The simulated world: robot, person, pedestrians and static obstacles in a pymunk space.

Top-down, no gravity. :class:`World` is one world: its construction, contacts and
state (the renderer draws it). :func:`step_worlds` advances any number of worlds by one control
period in lockstep; :meth:`World.step` is that function for a batch of one, and
:class:`~follow_env.world.batch.WorldBatch` calls it for its ``N`` worlds (``docs/batching.md``).
One period:

1. the period is cut into physics steps of at most ``1 / physics_rate`` and each of those into
   ``n_substeps`` equal parts (:func:`substep_count`), so no body moves more than half its
   radius, nor half the half-size of the thinnest obstacle, in one step;
2. the wheel loops of every world's whole period run in one batched call
   (:meth:`~follow_env.world.drive.WheelDrive.step_many`, one call per distinct physics
   schedule) and forward kinematics turns each step's wheel speeds into the control body's
   velocity (:func:`~follow_env.world.robot_body.body_twists`); at each key step (every
   ``agent_key_dt``) the person and the pedestrians are aimed at their next trajectory point
   (:mod:`follow_env.world.agents`), taken from a table of the key points of the coming
   periods, computed with one trajectory call per agent; every physics step pymunk steps,
   the robot's speed is clamped and its state is checked to be finite;
3. the head joints move toward their targets at the head's rate limit.

Each world has its own pymunk space, so a world's motion and contacts are bit-identical
whatever batch it is stepped in, and the same as the world stepped alone.

The physics steps of step 2 are the Python loop :meth:`World._advance` (the reference) or,
when the extension is built and enabled (:mod:`follow_env.world.physics`), one call of the
compiled loop ``follow_env.world.physics_native`` for all the worlds of the batch: the same
arithmetic in the same order on the same Chipmunk functions, so the two are bit-identical
(``tests/test_world_native.py``). That call also saves each world's start state for the
rollback of a fault and moves the control body onto the base; the clock, the key table and
the rollback itself stay in Python. A space with pymunk work pending (bodies just added, whose
masses ``Space.step`` checks first) steps in Python for that period.

Contacts are counted by pymunk collision callbacks: ``collisions`` counts the begin events
of the robot with obstacles and pedestrians, ``person_collisions`` those with the person. A
begin within ``contact_debounce`` of the same pair parting is the same contact resumed (a
body pushed along by a walker, or scraping a wall, loses and regains contact for single
steps) and is not counted again. Each counted begin is also attributed: what the robot hit
(the :class:`CollisionType` of the other shape), the physics time, and whether the robot was
moving toward it (:data:`TOWARD_SPEED`); :attr:`World.contacts` lists them and the batch's
:class:`BatchState` holds the first and the last (the failure causes of docs/design.md §7).

Faults: a non-finite input or state sets :attr:`World.fault` to a message and stops that
world (later steps do nothing) without raising; its state is left as it was at the start of
the failed step. The other worlds of a batch go on.

Spawn re-sampling (construction): if the person's start overlaps an obstacle, the person is
moved forward along its path (its trajectory clock is advanced by ``person_spawn_step`` until
its circle is free); if then the robot's start overlaps anything (obstacle, person,
pedestrian), the robot is moved back along its heading in steps of ``spawn_step`` until it is
free. Both are found with a pymunk shape query; giving up raises ``ConfigError``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymunk

from follow_env.config import ConfigError, require
from follow_env.controller.robot import RobotConfig
from follow_env.geometry import CircleBatch, GeometryBatch, StaticGeometry
from follow_env.scenarios import Scenario
from follow_env.sensors.snapshot import WorldSnapshot
from follow_env.world import physics
from follow_env.world.agents import WALKER_COLUMNS, KinematicAgent
from follow_env.world.config import CollisionType, WorldConfig
from follow_env.world.crowd import Crowd, CrowdBatch, walk_crowd_batch
from follow_env.world.drive import WheelDrive
from follow_env.world.obstacles import add_static_obstacles, smallest_feature
from follow_env.world.robot_body import RobotBody, body_twists, forward_matrix

__all__ = ["BatchState", "Slot", "World", "step_worlds", "substep_count"]

_CONTACT_TYPES = (CollisionType.OBSTACLE, CollisionType.PEDESTRIAN, CollisionType.PERSON)
_NO_CIRCLES = np.zeros((0, 3))
_NO_CONTACT = np.array((0.0, math.nan, 0.0))  # a BatchState contact row before any contact
_NO_CIRCLES.setflags(write=False)
_ROBOT_COLUMNS = np.array((0, 1, 3, 4))  # x, y, vx, vy of BatchState.kinematics
_ROBOT_COLUMNS.setflags(write=False)
_KEY_PERIODS = 256
"""Control periods of walker key points computed per table fill (12.8 s at 20 Hz; a fill
costs about 120 µs whatever its length, 0.7 µs per period at this length)."""


def substep_count(dt: float, robot_speed: float, robot_radius: float, agent_speed: float,
                  agent_radii: Sequence[float], obstacle_half_size: float) -> int:
    """Number of equal parts a physics step of ``dt`` must be cut into.

    Within one part of length ``h = dt / n``:

    * the robot moves at most ``robot_speed * h <= 0.5 * min(robot_radius,
      obstacle_half_size)`` relative to the static obstacles;
    * robot and an agent close in at most ``(robot_speed + agent_speed) * h <= 0.5 *
      min(robot_radius, agent_radius)``, which also keeps each agent below half its radius.

    Args:
        dt: nominal physics step [s].
        robot_speed: bound on the speed of any point of the robot outline [m/s].
        robot_radius: the robot's inradius [m].
        agent_speed: clamp on the person's and pedestrians' speed [m/s].
        agent_radii: radii of the person and the pedestrians [m].
        obstacle_half_size: half-size of the thinnest static obstacle [m] (``inf`` if none).

    Returns:
        ``n >= 1``.
    """
    travel = [(robot_speed * dt, min(robot_radius, obstacle_half_size))]
    travel += [((robot_speed + agent_speed) * dt, min(robot_radius, r)) for r in agent_radii]
    return max(1, *(math.ceil(d / (0.5 * size) - 1e-9) for d, size in travel))


TOWARD_SPEED = 0.05
"""[m/s] A contact begin counts as the robot moving toward the other body when the robot's
world velocity projected on the contact normal pointing from the robot to the other shape
exceeds this (a robot at rest, sliding along, or backing away is below it)."""

CONTACT_COLUMNS = 3
"""Columns of :attr:`BatchState.first_contact` and ``last_contact``: the other shape's
:class:`CollisionType` value (0 = no contact yet), the physics time [s] (``nan``), 1.0 if the
robot was moving toward it (:data:`TOWARD_SPEED`) else 0.0."""

STATE_COLUMNS = 8
"""Columns of :attr:`BatchState.kinematics`: x [m], y [m], yaw [rad], vx [m/s], vy [m/s],
wz [rad/s] of the base (world frame), x [m], y [m] of the person."""


class BatchState:
    """State shared by the worlds of one batch (one per ``WorldBatch``, or per lone world):
    the per-world quantities of the snapshot and the counters as arrays, row ``i`` = world
    ``i`` (``docs/batching.md``), so the batch reads them with a few array copies.

    A world writes its row when it is built, after each control period it completes (the
    compiled loop writes the kinematics row itself) and when a fault rolls it back; its
    counters write their row whenever they change. State changed behind the world's back
    (a pymunk body moved by hand) shows in the row after the next period.

    Args:
        n: number of worlds ``N``.

    Attributes:
        kinematics: (N, 8) base pose, base world velocity and person position
            (:data:`STATE_COLUMNS`).
        t: (N,) world times [s].
        t_physics: (N,) each world's physics clock [s], the end of the physics step being
            taken (what the contact callbacks read; the compiled loop sets it every step).
        path: (N, 4) the robot's path length [m], the (x, y) [m] it was last summed at (the
            world's own state: the compiled loop reads and writes it) and the person's path
            length [m].
        robot_path_length, person_path_length: ``path[:, 0]`` and ``path[:, 3]`` (views).
        counts: (N, 3) int64 contact counters, whose columns are the views ``collisions``,
            ``person_collisions`` and ``touching`` (contacts open now).
        first_contact, last_contact: (N, 3) the first and the latest counted contact begin of
            each world since it was built (:data:`CONTACT_COLUMNS`).
        person_height, person_radius: (N,) [m] (set with :meth:`set_built`; read-only copies
            for the snapshots once per change, :meth:`person_sizes`); robot_start: (N, 3)
            [m, m, rad].
        fault: per world ``None`` or why it stopped; ``faulted`` (N,) bool: which have one.
        statics: per world its ``StaticGeometry`` (set with :meth:`set_built`; packed for the
            sensors once per change, :meth:`packed_statics`).
        pedestrians: the pedestrians' circles ``(cx, cy, radius)`` [m] of every world as one
            ``CircleBatch``, whose ``circles`` are written in place each period; replaced by
            a repacked one when a world is built with another number of pedestrians
            (:meth:`set_circles`).
        packs: the compiled loop's constant arguments (``_Pack``) by member rows; a rebuilt
            world's rows of them are rewritten (a pack whose world has another number of
            walkers is dropped).
        crowd_batches: the ``CrowdBatch`` of the crowds of the worlds of the given rows
            (emptied when a world of the batch is rebuilt).
        key_tables: per world its key table, the walkers' trajectory points at the key times
            of the coming control periods: ``key_tables[i][p, j, a]`` is agent ``a``'s
            ``(x, y)`` [m] at key ``j`` of the table's period ``p``, a float64 array
            ``(periods, keys, agents, 2)`` (what the compiled loop reads); ``None`` before the
            first period. With an ORCA crowd the pedestrians' points of a period are written
            when the crowd walks it, at its start (:func:`walk_world_crowds`); until then the
            table holds their positions at the table's start.
        key_next: (N,) int64 the table's period that starts at the world's clock ``t``.
        key_periods: (N,) int64 the table's number of periods; 0 when it is stale (none yet,
            the clock set by hand, a walker's trajectory replaced): refilled before the next
            period, as when it is used up (:func:`refresh_key_tables`).
        key_duration: (N,) the control period the table was made for [s] (``nan``: none).
        crowd_walked: (N,) int64 the table's period whose pedestrian points the world's crowd
            wrote (-1: none).
        has_crowd: (N,) bool, the world's pedestrians are an ORCA crowd.
        substeps: (N,) int64 the parts each physics step of the world is cut into
            (:func:`substep_count`); the worlds of one value share a period's schedule.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self.kinematics = np.zeros((n, STATE_COLUMNS))
        self.t = np.zeros(n)
        self.t_physics = np.zeros(n)
        self.path = np.zeros((n, 4))
        self.counts = np.zeros((n, 3), dtype=np.int64)
        self._views()
        self.first_contact = np.tile(_NO_CONTACT, (n, 1))
        self.last_contact = np.tile(_NO_CONTACT, (n, 1))
        self.person_height = np.zeros(n)
        self.person_radius = np.zeros(n)
        self.robot_start = np.zeros((n, 3))
        self.fault: list[str | None] = [None] * n
        self.faulted = np.zeros(n, dtype=bool)  # fault[i] is not None
        self.statics: list = [None] * n
        self._packed_statics: GeometryBatch | None = None
        self._person_sizes: tuple[np.ndarray, np.ndarray] | None = None
        self.pedestrians = CircleBatch.of([None] * n)
        self.packs: dict[tuple[int, ...], _Pack] = {}
        self.crowd_batches: dict[tuple[int, ...], CrowdBatch] = {}
        self.key_tables: list[np.ndarray | None] = [None] * n
        self.key_next = np.zeros(n, dtype=np.int64)
        self.key_periods = np.zeros(n, dtype=np.int64)
        self.key_duration = np.full(n, math.nan)
        self.crowd_walked = np.full(n, -1, dtype=np.int64)
        self.has_crowd = np.zeros(n, dtype=bool)
        self.substeps = np.ones(n, dtype=np.int64)

    def set_built(self, row: int, static: StaticGeometry, person_height: float,
                  person_radius: float) -> None:
        """World ``row`` was built with the static obstacles ``static`` and a person of torso
        height ``person_height`` [m] and footprint radius ``person_radius`` [m] (what stays
        the same until the world is built again)."""
        self.statics[row] = static
        self.person_height[row] = person_height
        self.person_radius[row] = person_radius
        self._packed_statics = None
        self._person_sizes = None

    def packed_statics(self) -> GeometryBatch:
        """The worlds' statics packed for the batched queries, once per change of a world's
        statics (every world must have been built)."""
        if self._packed_statics is None:
            self._packed_statics = GeometryBatch.of(self.statics)
        return self._packed_statics

    def person_sizes(self) -> tuple[np.ndarray, np.ndarray]:
        """Read-only copies of ``(person_height, person_radius)`` [m], made once per change of
        a world's person (the snapshots of the ticks in between share them)."""
        if self._person_sizes is None:
            height, radius = self.person_height.copy(), self.person_radius.copy()
            height.flags.writeable = radius.flags.writeable = False
            self._person_sizes = height, radius
        return self._person_sizes

    def set_circles(self, row: int, circles: np.ndarray) -> None:
        """Write world ``row``'s (m, 3) pedestrian circles [m], repacking the batch's array
        when ``m`` is not the world's current count."""
        packed = self.pedestrians
        lo, hi = packed.offsets[row:row + 2].tolist()
        if hi - lo == circles.shape[0]:
            packed.circles[lo:hi] = circles
            return
        blocks = list(packed)
        blocks[row] = circles
        self.pedestrians = CircleBatch.of(blocks)

    def _views(self) -> None:
        """The named columns of ``path`` and ``counts`` (views: one array is the state)."""
        self.robot_path_length = self.path[:, 0]
        self.person_path_length = self.path[:, 3]
        self.collisions = self.counts[:, 0]
        self.person_collisions = self.counts[:, 1]
        self.touching = self.counts[:, 2]

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for view in _VIEWS:  # a pickled view would be a copy of its own
            del state[view]
        # rebuilt when next used: Chipmunk pointers and RVO2 simulators do not pickle
        state["packs"], state["crowd_batches"] = {}, {}
        state["_packed_statics"] = state["_person_sizes"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._views()


_VIEWS = ("robot_path_length", "person_path_length", "collisions", "person_collisions",
          "touching")


@dataclass(frozen=True, eq=False)
class Slot:
    """Where a world's batched state lives: row ``row`` of a batch's arrays.

    Attributes:
        drive: the wheel loops of the batch (state ``(N, n_wheels)``).
        heads: (N, 2) head joint angles (yaw, pitch) [rad], updated in place.
        forward: (3, n_wheels) forward kinematics map
            (:func:`~follow_env.world.robot_body.forward_matrix`).
        head_limits: (2, 2) ``(yaw_limits, pitch_limits)`` of the head [rad].
        row: the world's row.
        shared: the batch's :class:`BatchState`.
    """

    drive: WheelDrive
    heads: np.ndarray
    forward: np.ndarray
    head_limits: np.ndarray
    row: int
    shared: BatchState

    @classmethod
    def of(cls, robot: RobotConfig, drive: WheelDrive, heads: np.ndarray, row: int,
           forward: np.ndarray | None = None, shared: BatchState | None = None) -> Slot:
        """Row ``row`` of a batch's ``drive``, ``heads`` (N, 2) and ``shared`` state for worlds
        of ``robot`` (``forward``: the batch's :func:`forward_matrix`, computed here when not
        given; ``shared``: a new :class:`BatchState` when not given)."""
        limits = np.array((robot.head.yaw_limits, robot.head.pitch_limits), dtype=float)
        if forward is None:
            forward = forward_matrix(robot.base)
        if shared is None:
            shared = BatchState(drive.n_worlds)
        return cls(drive, heads, forward, limits, row, shared)

    @classmethod
    def alone(cls, robot: RobotConfig, config: WorldConfig) -> Slot:
        """Row 0 of a batch of one: the state of a world stepped on its own."""
        forward = forward_matrix(robot.base)
        drive = WheelDrive(1, forward.shape[1], robot.base, config.wheel_loop)
        return cls.of(robot, drive, np.zeros((1, 2)), 0, forward)


@dataclass(frozen=True, eq=False)
class _Handles:
    """A world's Chipmunk pointers: ``bodies`` = (space, robot body, control body) and the
    bodies of its walkers (``World._agents`` order); ``limits`` = (max robot speed [m/s], max
    robot spin [rad/s]) of its config; ``walkers``: its walkers' state array (``World._walkers``,
    the compiled loop reads and writes it)."""

    bodies: tuple[int, int, int]
    agents: tuple[int, ...]
    limits: tuple[float, float]
    walkers: np.ndarray


def _address(pointer) -> int:
    """The address of a cffi pointer (pymunk's ``Space._space``, ``Body._body``)."""
    return int(pymunk.ffi.cast("uintptr_t", pointer))


@dataclass
class _Saved:
    """State at the start of a control period, restored when the period faults (the wheel
    arrays are the batch's whole ``(N, n_wheels)`` arrays of before the step)."""

    robot: tuple[tuple[float, float], float, tuple[float, float], float]
    wheel_speeds: np.ndarray
    wheel_integral: np.ndarray
    agents: list[tuple[float, float, float, tuple[float, float], tuple[float, float]]]
    counters: tuple[int, int, int, float]


class World:
    """The robot, the person, the pedestrians and the static obstacles of one scenario.

    Args:
        scenario: the scenario (robot start pose, person walk, obstacles, pedestrians).
        robot: the robot's outline, base and head.
        config: physics settings.
        slot: the row of a batch's wheel and head arrays this world's state lives in (a
            ``WorldBatch`` passes it); ``None``: a batch of one of its own.

    Raises:
        ConfigError: a bad obstacle, or no free spawn for the person or the robot.

    Attributes:
        t: world time [s].
        fault: ``None``, or why the world stopped (a non-finite input or state).
        collisions: number of contact begins of the robot with an obstacle or a pedestrian.
        person_collisions: number of contact begins of the robot with the person.
        contacts: every counted contact begin since the world was built, in order:
            ``(CollisionType value of the other shape, physics time [s], moving toward it)``.
        robot_path_length: distance travelled by the robot centre [m].
        person_path_length: distance walked by the person [m].
        robot_start: (3,) the robot's start pose after spawn re-sampling [m, m, rad].
        person_time_offset: the person's trajectory time at world time 0 [s] (> 0 after spawn
            re-sampling).
        head_angles: (2,) head joint angles (yaw, pitch) [rad].
        wheel_speeds: (n_wheels,) actual wheel speeds [rad/s].
        n_substeps: parts each physics step is cut into (:func:`substep_count`).
        space: the pymunk space (for drawing with ``space.debug_draw``).
        static: the static obstacles as the sensors' ``StaticGeometry``.
        robot_body: the driven base (:class:`~follow_env.world.robot_body.RobotBody`).
        person: the person; ``pedestrians``: the other walkers
            (:class:`~follow_env.world.agents.KinematicAgent`).
    """

    def __init__(self, scenario: Scenario, robot: RobotConfig, config: WorldConfig,
                 slot: Slot | None = None) -> None:
        self.scenario = scenario
        self.robot = robot
        self.config = config
        self.slot = slot if slot is not None else Slot.alone(robot, config)
        self._shared, self._row = self.slot.shared, self.slot.row
        self._build()

    # ---------------------------------------------------------------------------------------
    # construction
    # ---------------------------------------------------------------------------------------

    def reset(self) -> None:
        """Rebuild the world at the scenario's start (same spawn re-sampling, t = 0)."""
        self._build()

    def _build(self) -> None:
        scenario, config = self.scenario, self.config
        self.space = space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.collision_slop = config.collision_slop
        space.iterations = config.solver_iterations
        circles, boxes, walls = scenario.circles(), scenario.boxes(), scenario.walls()
        self.static, _ = add_static_obstacles(space, circles, boxes, walls,
                                              config.contact_friction, config.contact_elasticity)
        self._add_walkers()
        self._respawn_person()
        if self.crowd is not None:
            self.crowd.place_person(self.person.x, self.person.y)
        pose = np.asarray(scenario.robot_pose, dtype=float)
        self.robot_body = RobotBody(space, self.robot, pose, config.contact_friction,
                                    config.contact_elasticity)
        self.robot_start = self._respawn_robot(pose)
        self._setup_contacts()
        self.n_substeps = self._substeps(circles, boxes, walls)
        self._schedule_cache: dict[float, tuple[tuple[int, float, tuple[int, ...]],
                                                np.ndarray]] = {}
        self._handles: _Handles | None = None
        shared, row = self._shared, self._row
        _repack(self)  # the batch's packs held its old handles
        shared.crowd_batches.clear()  # and its old crowd
        shared.key_tables[row] = None
        shared.key_periods[row] = 0
        shared.has_crowd[row] = self.crowd is not None
        shared.substeps[row] = self.n_substeps
        self._reset_state()
        shared.set_built(row, self.static, self.person_height, self.person.radius)
        shared.robot_start[row] = self.robot_start
        self._sync_shared()

    def _sync_shared(self) -> None:
        """Write this world's kinematics, person path length and pedestrian circles into its
        row of the batch's :class:`BatchState` from the bodies and walkers."""
        shared, row = self._shared, self._row
        person = self.person
        shared.kinematics[row] = (*self.robot_body.position(), *self.robot_body.velocity(),
                                  person.x, person.y)
        shared.person_path_length[row] = person.path_length
        shared.set_circles(row, self.pedestrian_circles())

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_handles"] = None  # Chipmunk pointers: taken again from the unpickled space
        return state

    def _native_handles(self) -> _Handles:
        """The Chipmunk pointers of this world's space and bodies (for the compiled loop)."""
        handles = self._handles
        if handles is None:
            robot = self.robot_body
            handles = self._handles = _Handles(
                (_address(self.space._space), _address(robot.body._body),
                 _address(robot.control._body)),
                tuple(_address(agent.body._body) for agent in self._agents),
                (self.config.max_robot_speed, self.config.max_robot_spin), self._walkers)
        return handles

    def _add_walkers(self) -> None:
        """The person and the pedestrians as kinematic agents on their trajectories."""
        scenario, max_speed = self.scenario, self.config.max_agent_speed
        spec = scenario.person
        changed = self._walker_changed
        # the walkers' state rows (x, y, path length, max speed): person first, then the
        # pedestrians, as _agents; the compiled loop reads and writes this array
        self._walkers = walkers = np.zeros((1 + len(scenario.pedestrians), WALKER_COLUMNS))
        self.person = KinematicAgent(self.space, scenario.person_trajectory(), spec.radius,
                                     CollisionType.PERSON, max_speed, on_change=changed,
                                     walkers=walkers, index=0)
        self.person_height = float(spec.torso_height)
        self.pedestrians = [
            KinematicAgent(self.space, trajectory, pedestrian.radius, CollisionType.PEDESTRIAN,
                           max_speed, on_change=changed, walkers=walkers, index=k)
            for k, (pedestrian, trajectory) in enumerate(
                zip(scenario.pedestrians, scenario.pedestrian_trajectories()), start=1)
        ]
        self._agents = [self.person, *self.pedestrians]
        self.crowd: Crowd | None = None
        if self.pedestrians and self.config.pedestrians.model == "orca":
            self.crowd = Crowd(scenario, self.config.pedestrians,
                               self.robot.outline.circumradius, max_speed)

    def _walker_changed(self) -> None:
        """A walker's trajectory or time offset was set: the key points taken from them are
        stale (:func:`refresh_key_tables`)."""
        self._shared.key_periods[self._row] = 0

    def _reset_state(self) -> None:
        """Clock, fault, path length, wheels and head at their start values."""
        head = self.robot.head
        pitch = head.fixed_pitch
        if head.dof == 2:
            pitch = min(max(pitch, head.pitch_limits[0]), head.pitch_limits[1])
        slot = self.slot
        slot.heads[slot.row] = (0.0, pitch)
        mask = np.zeros(slot.drive.n_worlds, dtype=bool)
        mask[slot.row] = True
        slot.drive.reset(mask)
        self.t = 0.0
        self.fault = None
        self._shared.path[self._row, :3] = (0.0, *self.robot_start[:2])

    def _substeps(self, circles: list, boxes: list, walls: list) -> int:
        outline, config = self.robot.outline, self.config
        spin_reach = 0.0 if outline.shape == "circle" else outline.circumradius
        return substep_count(config.physics_dt,
                             config.max_robot_speed + config.max_robot_spin * spin_reach,
                             outline.inradius, config.max_agent_speed,
                             [agent.radius for agent in self._agents],
                             smallest_feature(circles, boxes, walls))

    def _overlaps(self, shape: pymunk.Shape, kinds: Sequence[CollisionType]) -> bool:
        """True if ``shape`` overlaps any shape of a collision type in ``kinds``."""
        return any(info.shape is not None and info.shape.collision_type in kinds
                   for info in self.space.shape_query(shape))

    def _respawn_person(self) -> None:
        """Advance the person's trajectory clock until its circle is clear of obstacles."""
        person, step = self.person, self.config.person_spawn_step
        n_tries = int(self.scenario.duration / step) + 1
        for k in range(n_tries):
            person.time_offset = k * step
            person.place(0.0)
            if not self._overlaps(person.shape, (CollisionType.OBSTACLE,)):
                return
        raise ConfigError("person.waypoints: the person overlaps an obstacle everywhere along "
                          "its path; move the waypoints clear of the obstacles")

    def _respawn_robot(self, pose: np.ndarray) -> np.ndarray:
        """Move the robot back along its heading until its outline overlaps nothing."""
        config = self.config
        x, y, yaw = (float(v) for v in pose)
        c, s = math.cos(yaw), math.sin(yaw)
        for k in range(int(config.spawn_max_shift / config.spawn_step) + 1):
            back = k * config.spawn_step
            candidate = np.array([x - back * c, y - back * s, yaw])
            self.robot_body.set_pose(candidate)
            if not self._overlaps(self.robot_body.shape, _CONTACT_TYPES):
                return candidate
        raise ConfigError(f"robot.pose: the robot overlaps something at {list(pose)} and "
                          f"within {config.spawn_max_shift} m behind it; move the start")

    def _setup_contacts(self) -> None:
        self.collisions = 0
        self.person_collisions = 0
        self._touching = 0
        self.contacts: list[tuple[int, float, bool]] = []
        self._mirror_contacts()
        self._separated_at: dict[pymunk.Shape, float] = {}
        self._t_physics = 0.0
        robot = CollisionType.ROBOT
        for other in (CollisionType.OBSTACLE, CollisionType.PEDESTRIAN):
            self.space.on_collision(robot, other, begin=self._begin, separate=self._separate,
                                    data="collisions")
        self.space.on_collision(robot, CollisionType.PERSON, begin=self._begin,
                                separate=self._separate, data="person_collisions")

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, counter: str) -> None:
        """Contact begin: count it unless the pair parted less than ``contact_debounce`` ago."""
        self._touching += 1
        other = self._other(arbiter)
        parted = self._separated_at.get(other)
        if parted is None or self._t_physics - parted > self.config.contact_debounce:
            setattr(self, counter, getattr(self, counter) + 1)
            self._attribute(arbiter, other)

    def _attribute(self, arbiter: pymunk.Arbiter, other: pymunk.Shape) -> None:
        """Append a counted contact begin to :attr:`contacts` (reads only: changes nothing in
        the space, so both physics paths stay bit-identical)."""
        nx, ny = arbiter.normal  # from shapes[0] to shapes[1]
        if arbiter.shapes[0] is other:
            nx, ny = -nx, -ny
        vx, vy = self.robot_body.body.velocity
        toward = vx * nx + vy * ny > TOWARD_SPEED
        self.contacts.append((int(other.collision_type), self._t_physics, toward))
        self._mirror_contacts()

    def _mirror_contacts(self) -> None:
        """Write the first and last of :attr:`contacts` into this world's BatchState row."""
        shared, row = self._shared, self._row
        if not self.contacts:
            shared.first_contact[row] = shared.last_contact[row] = _NO_CONTACT
            return
        for target, (kind, t, toward) in ((shared.first_contact, self.contacts[0]),
                                          (shared.last_contact, self.contacts[-1])):
            target[row] = (float(kind), t, 1.0 if toward else 0.0)

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, counter: str) -> None:
        self._touching -= 1
        self._separated_at[self._other(arbiter)] = self._t_physics

    @staticmethod
    def _other(arbiter: pymunk.Arbiter) -> pymunk.Shape:
        """The shape of a robot contact that is not the robot."""
        a, b = arbiter.shapes
        return b if a.collision_type == CollisionType.ROBOT else a

    # ---------------------------------------------------------------------------------------
    # state
    # ---------------------------------------------------------------------------------------

    # the clock and the fault are the world's rows of the batch's BatchState; the counters
    # are the world's own values, mirrored into its row on every change

    @property
    def t(self) -> float:
        """World time [s] (the world's row of the batch's ``BatchState.t``)."""
        return float(self._shared.t[self._row])

    @t.setter
    def t(self, value: float) -> None:
        shared, row = self._shared, self._row
        shared.t[row] = value
        shared.key_periods[row] = 0  # the key table's periods start at the old clock

    @property
    def fault(self) -> str | None:
        """``None``, or why the world stopped (a non-finite input or state; the world's row
        of the batch's ``BatchState.fault``)."""
        return self._shared.fault[self._row]

    @fault.setter
    def fault(self, value: str | None) -> None:
        self._shared.fault[self._row] = value
        self._shared.faulted[self._row] = value is not None

    @property
    def collisions(self) -> int:
        """Contact begins of the robot with an obstacle or a pedestrian."""
        return self._collisions

    @collisions.setter
    def collisions(self, value: int) -> None:
        self._collisions = value
        self._shared.collisions[self._row] = value

    @property
    def person_collisions(self) -> int:
        """Contact begins of the robot with the person."""
        return self._person_collisions

    @person_collisions.setter
    def person_collisions(self, value: int) -> None:
        self._person_collisions = value
        self._shared.person_collisions[self._row] = value

    @property
    def _touching(self) -> int:
        """Contacts of the robot open now."""
        return self._open_contacts

    @_touching.setter
    def _touching(self, value: int) -> None:
        self._open_contacts = value
        self._shared.touching[self._row] = value

    @property
    def robot_path_length(self) -> float:
        """Distance travelled by the robot centre [m]."""
        return float(self._shared.path[self._row, 0])

    @property
    def _t_physics(self) -> float:
        """The physics clock [s]: the end of the physics step being taken (what the contact
        callbacks stamp contacts with)."""
        return float(self._shared.t_physics[self._row])

    @_t_physics.setter
    def _t_physics(self, value: float) -> None:
        self._shared.t_physics[self._row] = value

    @property
    def in_contact(self) -> bool:
        """True while the robot touches an obstacle, a pedestrian or the person."""
        return self._touching > 0

    @property
    def person_path_length(self) -> float:
        """Distance walked by the person since the start [m]."""
        return self.person.path_length

    @property
    def person_time_offset(self) -> float:
        """The person's trajectory time at world time 0 [s] (> 0 after spawn re-sampling)."""
        return self.person.time_offset

    @property
    def pose(self) -> np.ndarray:
        """(3,) true robot pose (x [m], y [m], yaw [rad]) in the world frame."""
        return self.robot_body.pose

    @property
    def head_angles(self) -> np.ndarray:
        """(2,) head joint angles (yaw, pitch) [rad] (a view of the batch's row)."""
        return self.slot.heads[self.slot.row]

    @property
    def wheel_speeds(self) -> np.ndarray:
        """(n_wheels,) actual wheel speeds [rad/s] (a copy)."""
        return self.slot.drive.wheel_speeds[self.slot.row].copy()

    @property
    def wheel_integral(self) -> np.ndarray:
        """(n_wheels,) integral terms of the wheel PI loops [normalised command] (a copy)."""
        return self.slot.drive.integral[self.slot.row].copy()

    def pedestrian_circles(self) -> np.ndarray:
        """(m, 3) the pedestrians' ``(cx, cy, radius)`` [m], world frame (not the person)."""
        pedestrians = self.pedestrians
        if not pedestrians:
            return _NO_CIRCLES
        return np.array([agent.circle() for agent in pedestrians], dtype=float)

    def snapshot(self) -> WorldSnapshot:
        """The true state for the sensors and the metrics (``WorldSnapshot``)."""
        person = self.person
        body = self.robot_body
        return WorldSnapshot(
            t=self.t,
            pose=np.array(body.position()),
            twist_world=np.array(body.velocity()),
            wheel_speeds=self.wheel_speeds,
            head_angles=self.head_angles.copy(),
            person_position=np.array((person.x, person.y)),
            person_height=self.person_height,
            person_radius=person.radius,
            static=self.static,
            dynamic_circles=self.pedestrian_circles(),
            robot=self.robot,
        )

    # ---------------------------------------------------------------------------------------
    # stepping
    # ---------------------------------------------------------------------------------------

    def step(self, wheel_setpoints: np.ndarray, head_targets: np.ndarray,
             duration: float) -> None:
        """Advance the world by one control period (:func:`step_worlds` of this world alone).

        Args:
            wheel_setpoints: (n_wheels,) wheel speed set-points [rad/s], held for the period.
            head_targets: (2,) head joint targets (yaw, pitch) [rad]; targets of joints the
                head lacks are ignored.
            duration: the control period [s], > 0.

        Does nothing once :attr:`fault` is set; sets it (and leaves the state as it was) when
        an input or the state becomes non-finite.

        Raises:
            ValueError: ``wheel_setpoints`` of the wrong length, or ``duration <= 0``.
            RuntimeError: the world belongs to a ``WorldBatch`` of more than one world (step
                the batch).
        """
        if self.slot.drive.n_worlds != 1:
            raise RuntimeError("this world is row of a WorldBatch: step it with the batch")
        if self.fault is not None:
            return
        setpoints = np.asarray(wheel_setpoints, dtype=float)
        n_wheels = self.slot.drive.n_wheels
        if setpoints.shape != (n_wheels,):
            require(False, "wheel_setpoints",
                    f"must have shape ({n_wheels},), got {setpoints.shape}")
        targets = np.asarray(head_targets, dtype=float).reshape(1, 2)
        step_worlds([self], setpoints.reshape(1, n_wheels), targets, duration)

    def _schedule(self, duration: float) -> tuple[int, float, tuple[int, ...]]:
        """Physics steps of a control period of ``duration`` [s].

        Returns:
            ``(n, h, keys)``: the number of steps, their length [s], and the (ascending)
            step counts at which the walkers reach a key point (the last one is ``n``).
        """
        cached = self._schedule_cache.get(duration)
        if cached is None:
            cached = self._schedule_cache[duration] = self._new_schedule(duration)
        return cached[0]

    def _schedule_keys(self, duration: float) -> np.ndarray:
        """The ``keys`` of :meth:`_schedule` as a read-only (n_keys,) int64 array (what the
        compiled loop reads), computed with the schedule and kept with it."""
        cached = self._schedule_cache.get(duration)
        if cached is None:
            cached = self._schedule_cache[duration] = self._new_schedule(duration)
        return cached[1]

    def _new_schedule(self, duration: float) -> tuple[tuple[int, float, tuple[int, ...]],
                                                      np.ndarray]:
        """:meth:`_schedule` of ``duration`` [s] and its keys as an int64 array."""
        config = self.config
        n_physics = max(1, math.ceil(duration * config.physics_rate - 1e-9))
        n_steps = n_physics * self.n_substeps
        h = duration / n_steps
        stride = max(1, math.floor(config.agent_key_dt / h + 1e-9))
        keys = (*range(stride, n_steps, stride), n_steps)
        array = np.array(keys, dtype=np.int64)
        array.setflags(write=False)
        return (n_steps, h, keys), array

    def _key_points(self) -> tuple[list[list[list[float]]], list[int]]:
        """The walkers' points at this period's keys (from the key table) and the first bad
        agent per key (-1: all finite).

        The table must be current, its crowd walked (:func:`refresh_key_tables`,
        :func:`walk_world_crowds`: :func:`step_worlds` does both before it asks).
        """
        shared, row = self._shared, self._row
        points = shared.key_tables[row][shared.key_next[row]]  # (keys, agents, 2)
        finite = np.isfinite(points).all(axis=2)
        bad = np.where(finite.all(axis=1), -1, np.argmin(finite, axis=1))
        return points.tolist(), bad.tolist()

    def _fill_keys(self, duration: float) -> None:
        """A new key table from the current time on: the key points of the next
        ``_KEY_PERIODS`` periods (of the next period only when a walker's trajectory is
        ``live``: steered as the episode runs, as ``follow-play``'s hand-walked person), one
        ``positions_at`` call per agent for all of them. With an ORCA crowd only the person's
        points come from its trajectory; the pedestrians' are their current positions until
        the crowd walks each period."""
        _, h, keys = self._schedule(duration)
        live = any(getattr(agent.trajectory, "live", False) for agent in self._agents)
        n_periods = 1 if live else _KEY_PERIODS
        starts = np.full(n_periods, duration)
        starts[0] = self.t
        np.cumsum(starts, out=starts)  # the clock's own float sums, one by one in order
        offsets = np.array(keys, dtype=float) * h
        times = (starts[:, None] + offsets[None, :]).reshape(-1)
        scripted = self._agents if self.crowd is None else self._agents[:1]
        points = np.empty((len(self._agents), times.size, 2))  # (a, m, 2)
        for a, agent in enumerate(scripted):
            points[a] = agent.positions_at(times)
        if self.crowd is not None:
            points[1:] = self.crowd.positions()[:, None, :]
        shape = (n_periods, len(keys))
        shared, row = self._shared, self._row
        shared.key_tables[row] = np.ascontiguousarray(
            points.transpose(1, 0, 2).reshape(*shape, -1, 2))
        shared.key_next[row] = 0
        shared.key_periods[row] = n_periods
        shared.key_duration[row] = duration
        shared.crowd_walked[row] = -1

    def _advance(self, twists: list, keys: tuple[int, ...], points: list, bad: list[int],
                 t0: float, h: float) -> str | None:
        """Run the physics steps of one period; returns a fault message or None.

        Args:
            twists: the robot-frame body twists ``(vx, vy, wz)`` of the wheels, one per step.
            keys: step counts at which the walkers reach their next key point.
            points: per key, each agent's ``[x, y]`` there [m]; ``bad``: per key, the first
                agent whose point is not finite (-1: none).
            t0: world time at the start of the period [s].
            h: step length [s].
        """
        robot, space, agents = self.robot_body, self.space, self._agents
        max_speed, max_spin = self.config.max_robot_speed, self.config.max_robot_spin
        path = self._shared.path[self._row]
        length, rx, ry, _ = path.tolist()
        start = 0
        for key, key_points, first_bad in zip(keys, points, bad):
            if first_bad >= 0:
                return _trajectory_fault(agents[first_bad], t0 + key * h)
            chord = (key - start) * h
            for agent, (x1, y1) in zip(agents, key_points):
                agent.move_to(x1, y1, chord)
            for k in range(start, key):
                t_end = t0 + (k + 1) * h
                self._t_physics = t_end  # the clock the contact callbacks read
                vx, vy, wz = twists[k]
                if not math.isfinite(vx + vy + wz):
                    return _wheel_fault(self, t_end)
                robot.steer(vx, vy, wz, h)
                space.step(h)
                bvx, bvy, bw = robot.clamp_speed(max_speed, max_spin)
                x, y, angle = robot.position()
                if not math.isfinite(x + y + angle + bvx + bvy + bw):
                    return _state_fault(t_end)
                dx, dy = x - rx, y - ry
                length += math.sqrt(dx * dx + dy * dy)  # as the compiled loop
                rx, ry = x, y
            start = key
        path[:3] = (length, rx, ry)
        return None

    def _save(self) -> _Saved:
        drive = self.slot.drive
        x, y, angle = self.robot_body.position()
        vx, vy, spin = self.robot_body.velocity()
        return _Saved(
            robot=((x, y), angle, (vx, vy), spin),
            # whole arrays, not row copies: step_many replaces them, never writes into them
            wheel_speeds=drive.wheel_speeds,
            wheel_integral=drive.integral,
            agents=[(agent.x, agent.y, agent.path_length, tuple(agent.body.position),
                     tuple(agent.body.velocity)) for agent in self._agents],
            counters=(self.collisions, self.person_collisions, self._touching,
                      self.robot_path_length),
        )

    def _restore(self, saved: _Saved) -> None:
        body = self.robot_body.body
        drive, row = self.slot.drive, self.slot.row
        body.position, body.angle, body.velocity, body.angular_velocity = saved.robot
        self.robot_body.sync_control()
        drive.wheel_speeds[row] = saved.wheel_speeds[row]
        drive.integral[row] = saved.wheel_integral[row]
        for agent, (x, y, length, position, velocity) in zip(self._agents, saved.agents):
            agent.x, agent.y, agent.path_length = x, y, length
            agent.body.position, agent.body.velocity = position, velocity
        self.collisions, self.person_collisions, self._touching, length = saved.counters
        del self.contacts[self.collisions + self.person_collisions:]  # begun in the period
        self._mirror_contacts()
        self._shared.path[self._row, :3] = (length, *saved.robot[0])
        self._sync_shared()


def _trajectory_fault(agent: KinematicAgent, t: float) -> str:
    """The fault of a walker whose key point at world time ``t`` [s] is not finite."""
    kind = CollisionType(agent.shape.collision_type).name.lower()
    return f"t={t:.4f} s: trajectory of the {kind} not finite"


def _wheel_fault(world: World, t: float) -> str:
    """The fault of a step ending at ``t`` [s] whose wheel twist is not finite."""
    return f"t={t:.4f} s: wheel speeds not finite {world.wheel_speeds.tolist()}"


def _state_fault(t: float) -> str:
    """The fault of a step ending at ``t`` [s] after which the robot's state is not finite."""
    return f"t={t:.4f} s: robot body state not finite"


def _input_faults(worlds: Sequence[World], rows: list[int], setpoints: np.ndarray,
                  targets: np.ndarray, duration: float) -> list[int]:
    """Set the fault of the worlds in ``rows`` whose inputs are not finite.

    Returns:
        the rows whose inputs are fine.
    """
    if not math.isfinite(duration):
        for i in rows:
            worlds[i].fault = f"t={worlds[i].t:.4f} s: duration is not finite ({duration})"
        return []
    dof = worlds[rows[0]].robot.head.dof
    if len(rows) == len(worlds):
        wheels, heads = setpoints, targets[:, :dof]
    else:
        wheels, heads = setpoints[rows], targets[rows, :dof]
    if math.isfinite(float(wheels.sum()) + float(heads.sum())):
        return rows  # all finite (a sum that overflows takes the exact check below)
    wheels_ok = np.isfinite(wheels).all(axis=1).tolist()
    heads_ok = np.isfinite(heads).all(axis=1).tolist()
    good = []
    for i, wheel_ok, head_ok in zip(rows, wheels_ok, heads_ok):
        world = worlds[i]
        if not wheel_ok:
            world.fault = (f"t={world.t:.4f} s: wheel_setpoints not finite "
                           f"{setpoints[i].tolist()}")
        elif not head_ok:
            world.fault = f"t={world.t:.4f} s: head_targets not finite {targets[i].tolist()}"
        else:
            good.append(i)
    return good


def _move_heads(worlds: Sequence[World], heads: np.ndarray, rows: list[int],
                targets: np.ndarray, duration: float) -> None:
    """Move each head joint of the worlds in ``rows`` toward its target by at most
    ``max_rate * duration`` (targets clipped to the joint's limits), in place in ``heads``
    (N, 2) [rad]; joints the head lacks stay where they are."""
    head = worlds[rows[0]].robot.head
    dof = head.dof
    if dof == 0:
        return
    reach = head.max_rate * duration
    limits = worlds[rows[0]].slot.head_limits[:dof]  # (dof, 2)
    if len(rows) == len(worlds):
        angles = heads[:, :dof]  # a view: updated in place
        move = np.minimum(np.maximum(targets[:, :dof], limits[:, 0]), limits[:, 1])
        move -= angles
        np.minimum(np.maximum(move, -reach, out=move), reach, out=move)
        angles += move
        return
    index = np.array(rows)
    angles = heads[index, :dof]
    move = np.minimum(np.maximum(targets[index, :dof], limits[:, 0]), limits[:, 1])
    move -= angles
    np.minimum(np.maximum(move, -reach, out=move), reach, out=move)
    heads[index, :dof] = angles + move


def refresh_key_tables(worlds: Sequence[World], rows: np.ndarray, duration: float) -> None:
    """Fill the key tables of the worlds of ``rows`` (batch rows, (M,) int64) that are stale
    for a control period of ``duration`` [s] (``BatchState.key_periods``): made for another
    period, used up, the clock set by hand or a walker's trajectory replaced."""
    shared = worlds[int(rows[0])]._shared
    stale = ((shared.key_next[rows] >= shared.key_periods[rows])
             | (shared.key_duration[rows] != duration))
    for i in rows[stale].tolist():
        worlds[i]._fill_keys(duration)


def walk_world_crowds(worlds: Sequence[World], rows: np.ndarray, duration: float) -> None:
    """Walk the ORCA crowds of the worlds of ``rows`` (batch rows, (M,) int64) through the
    control period about to start, in one :func:`~follow_env.world.crowd.walk_crowd_batch`
    call, and write the walked points into each world's key table (the person's too when it
    gives way); worlds without a crowd, or whose crowd already walked this period, are left
    alone.

    The worlds must share the period's physics schedule (one group of :func:`step_worlds`)
    and have current key tables (:func:`refresh_key_tables`).
    """
    shared = worlds[int(rows[0])]._shared
    due = rows[shared.has_crowd[rows] & (shared.crowd_walked[rows] != shared.key_next[rows])]
    if not due.size:
        return
    first = worlds[int(due[0])]
    _, h, keys = first._schedule(duration)
    intervals = [(key - start) * h for start, key in zip((0, *keys), keys)]
    rows_list = due.tolist()
    # a batch found is current: rebuilding a world (a new crowd) empties crowd_batches
    batch = shared.crowd_batches.get(tuple(rows_list))
    if batch is None:
        if len(shared.crowd_batches) >= 16:
            shared.crowd_batches.clear()
        batch = shared.crowd_batches[tuple(rows_list)] = CrowdBatch.of(
            [worlds[i].crowd for i in rows_list])
    key_tables = shared.key_tables
    tables = [key_tables[i][p] for i, p in zip(rows_list, shared.key_next[due].tolist())]
    robots = shared.kinematics[due[:, None], _ROBOT_COLUMNS]  # (M, 4)
    walk_crowd_batch(batch, shared.t[due], intervals, robots, tables)  # writes the tables
    shared.crowd_walked[due] = shared.key_next[due]


def step_worlds(worlds: Sequence[World], setpoints: np.ndarray, targets: np.ndarray,
                duration: float, active: np.ndarray | None = None) -> None:
    """Advance the active worlds of one batch by one control period, in lockstep.

    ``worlds[i]`` must be row ``i`` of one batch (``worlds[i].slot.row == i``, one ``drive``,
    ``heads`` and robot for all). Worlds with a fault, and those not in ``active``, are left
    alone. The wheel loops of all stepped worlds run in one :meth:`WheelDrive.step_many` call
    per distinct physics schedule, their forward kinematics in one array operation, then each
    world's physics steps run (a tight loop per world) and the heads move in one array
    operation. A world whose input or state is not finite gets a fault and is rolled back to
    the start of the period; the others go on. The physics steps of all those worlds run in
    one call of the compiled loop when it is enabled (:mod:`follow_env.world.physics`),
    bit-identical to the Python loop.

    Args:
        worlds: the batch's worlds, row order.
        setpoints: (N, n_wheels) wheel speed set-points [rad/s], held for the period.
        targets: (N, 2) head joint targets (yaw, pitch) [rad]; joints a head lacks ignored.
        duration: the control period [s], > 0.
        active: (N,) bool, the worlds to step; ``None`` = all.

    Raises:
        ValueError: ``duration <= 0`` (a non-finite duration is a fault of every stepped
            world instead).
    """
    first = next(world for world in worlds if world is not None).slot  # rows not built: inactive
    drive, heads, forward = first.drive, first.heads, first.forward
    n = len(worlds)
    healthy = ~first.shared.faulted
    rows = np.flatnonzero(healthy if active is None else healthy & active).tolist()
    if not rows:
        return
    good = _input_faults(worlds, rows, setpoints, targets, duration)
    if not good:
        return
    if not duration > 0.0:
        require(False, "duration", f"must be > 0 [s], got {duration}")
    duration = float(duration)
    kernel = physics.kernel()
    shared = first.shared
    stepped = np.array(good, dtype=np.int64)
    refresh_key_tables(worlds, stepped, duration)
    # the worlds of a batch share their config: one physics schedule per substep count
    substeps = shared.substeps[stepped]
    groups = ([stepped] if (substeps == substeps[0]).all()
              else [stepped[substeps == value] for value in np.unique(substeps)])
    # rows whose space has pending pymunk work (bodies just added, ...): the Python loop
    pending = (set() if kernel is None else set(kernel.pending_rows(
        [None if world is None else world.space for world in worlds], good)))
    done: list[int] = []
    for group in groups:
        members = group.tolist()
        n_steps, h, keys = worlds[members[0]]._schedule(duration)
        walk_world_crowds(worlds, group, duration)
        if kernel is None:
            slow, fast = members, []
        else:  # bodies just added, ...: the Python loop
            slow = [i for i in members if i in pending]
            fast = [i for i in members if i not in pending] if slow else members
        saved = [worlds[i]._save() for i in slow]
        wheels = (drive.wheel_speeds, drive.integral)  # step_many replaces, never writes them
        if len(members) == n:
            speeds = drive.step_many(setpoints, h, n_steps)  # (n_steps, N, n_wheels)
        else:
            mask = np.zeros(n, dtype=bool)
            mask[members] = True
            speeds = drive.step_many(setpoints, h, n_steps, mask)[:, members]
        twists = body_twists(speeds, forward)  # (n_steps, M, 3)
        if fast:
            fast_twists = twists if not slow else twists[:, [k for k, i in enumerate(members)
                                                              if i not in pending]]
            _advance_native(kernel, worlds, fast, np.ascontiguousarray(
                fast_twists.transpose(1, 0, 2)), keys, h, duration, wheels, done)
        if not slow:
            continue
        if fast:
            twists = twists[:, [k for k, i in enumerate(members) if i in pending]]
        for i, twist, state in zip(slow, twists.transpose(1, 0, 2).tolist(), saved):
            world = worlds[i]
            t0 = world.t
            points, bad = world._key_points()
            message = world._advance(twist, keys, points, bad, t0, h)
            if message is not None:
                world._restore(state)
                world.fault = message
                continue
            shared.t[i] = t0 + duration  # not the setter: the key table goes on
            shared.key_next[i] += 1
            world.robot_body.sync_control()
            world._sync_shared()
            done.append(i)
    if done:
        done.sort()
        _move_heads(worlds, heads, done, targets, duration)


def _pending(space: pymunk.Space) -> bool:
    """True if ``Space.step`` would do more than ``cpSpaceStep`` for ``space`` (bodies to
    check, additions, removals or post-step callbacks queued, a threaded space); the
    reference of the compiled ``pending_rows``, which :func:`step_worlds` calls."""
    return bool(space._bodies_to_check or space._add_later or space._remove_later
                or space._post_step_callbacks or space._removed_shapes or space.threaded)


@dataclass(eq=False)
class _Pack:
    """The arguments of the compiled loop that stay the same from period to period for one
    list of worlds (rebuilt when a world or its space changes).

    Attributes:
        handles: (M, 3) uint64 (space, robot body, control body) pointers.
        agent_handles: (A,) uint64 walker body pointers; world ``i``'s are
            ``offsets[i]:offsets[i + 1]`` ((M + 1,) int64).
        limits: (M, 2) (max robot speed [m/s], max robot spin [rad/s]).
        rows: (M,) int64 the member rows (of the batch's ``BatchState.kinematics``).
        walkers: the worlds' walker state arrays (``World._walkers``).
    """

    handles: np.ndarray
    agent_handles: np.ndarray
    offsets: np.ndarray
    limits: np.ndarray
    rows: np.ndarray
    walkers: list[np.ndarray]


def _pack(worlds: Sequence[World], rows: list[int]) -> _Pack:
    """The :class:`_Pack` of the worlds of ``rows`` (``worlds``: the batch's), kept in the
    batch's :attr:`BatchState.packs` by member rows: a world's handles change only when it is
    rebuilt, which rewrites its rows of the packs (:func:`_repack`), or unpickled (the packs
    do not pickle), so a pack found is current."""
    packs = worlds[rows[0]]._shared.packs
    name = tuple(rows)
    pack = packs.get(name)
    if pack is not None:
        return pack
    key = tuple(world._handles or world._native_handles() for world in map(worlds.__getitem__,
                                                                            rows))
    m = len(rows)
    agents = [h.agents for h in key]
    offsets = np.zeros(m + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(a) for a in agents])
    pack = _Pack(
        np.array([h.bodies for h in key], dtype=np.uint64).reshape(m, 3),
        np.array([p for a in agents for p in a], dtype=np.uint64), offsets,
        np.array([h.limits for h in key], dtype=float).reshape(m, 2),
        np.array(rows, dtype=np.int64), [h.walkers for h in key])
    if len(packs) >= 16:
        packs.clear()
    packs[name] = pack
    return pack


def _repack(world: World) -> None:
    """Put the new handles of the rebuilt ``world`` into the packs of its batch that hold it
    (a pack with another number of walkers for it is dropped)."""
    shared, row = world._shared, world._row
    for name, pack in list(shared.packs.items()):
        found = np.flatnonzero(pack.rows == row)
        if not found.size:
            continue
        handles = world._native_handles()
        k = int(found[0])
        lo, hi = pack.offsets[k:k + 2].tolist()
        if hi - lo != len(handles.agents):
            del shared.packs[name]
            continue
        pack.handles[k] = handles.bodies
        pack.agent_handles[lo:hi] = handles.agents
        pack.limits[k] = handles.limits
        pack.walkers[k] = handles.walkers


def _advance_native(kernel, worlds: Sequence[World], rows: list[int], twists: np.ndarray,
                    keys: tuple[int, ...], h: float, duration: float,
                    wheels: tuple[np.ndarray, np.ndarray], done: list[int]) -> None:
    """The physics steps of one period of the worlds in ``rows`` in one call of the compiled
    loop (``World._advance`` for each, then ``sync_control``), with the reference's
    bookkeeping: the loop itself moves the clock and the key table of a world that completes
    the period on and writes its pedestrians' circles; a world that faults gets its fault
    and is rolled back here.

    Args:
        kernel: the extension ``follow_env.world.physics_native``.
        worlds: the batch's worlds; ``rows``: those to step (current key tables, crowds
            walked: :func:`step_worlds`).
        twists: (M, n_steps, 3) robot-frame body twists ``(vx, vy, wz)`` of every step.
        keys: the step counts at which the walkers reach their next key point.
        h: step length [s]; ``duration``: the period [s].
        wheels: the batch's wheel speed and integral arrays of before the period.
        done: the rows that completed the period are appended to it.
    """
    pack = _pack(worlds, rows)
    shared = worlds[rows[0]]._shared
    starts = shared.t[pack.rows]  # a copy: the loop moves the clocks on
    keys_array = worlds[rows[0]]._schedule_keys(duration)
    m = len(rows)
    saved = np.empty((m, kernel.SAVED_ROBOT))
    agent_saved = np.empty((pack.agent_handles.shape[0], kernel.SAVED_AGENT))
    status = np.zeros((m, 3), dtype=np.int64)
    pedestrians = shared.pedestrians
    kernel.advance(pack.walkers, pack.handles, pack.agent_handles, pack.offsets, twists,
                   keys_array, shared.key_tables, shared.key_next, shared.t, duration, h,
                   pack.limits, saved, agent_saved, status, pack.rows, shared.kinematics,
                   shared.path, shared.t_physics, shared.counts, pedestrians.circles,
                   pedestrians.offsets)
    codes = status[:, 0]
    if not codes.any():
        done.extend(rows)
        return
    done.extend(pack.rows[codes == 0].tolist())
    for row in np.flatnonzero(codes).tolist():
        i, t0 = rows[row], float(starts[row])
        world = worlds[i]
        code, step, agent = status[row].tolist()
        if code == 1:
            message = _trajectory_fault(world._agents[agent], t0 + keys[step] * h)
        elif code == 2:
            message = _wheel_fault(world, t0 + (step + 1) * h)
        else:
            message = _state_fault(t0 + (step + 1) * h)
        r = saved[row].tolist()
        lo, hi = pack.offsets[row:row + 2].tolist()
        world._restore(_Saved(
            robot=((r[0], r[1]), r[2], (r[3], r[4]), r[5]),
            wheel_speeds=wheels[0], wheel_integral=wheels[1],
            agents=[(a[0], a[1], a[2], (a[3], a[4]), (a[5], a[6]))
                    for a in agent_saved[lo:hi].tolist()],
            counters=(int(r[7]), int(r[8]), int(r[9]), r[6])))
        world.fault = message
