"""The true world state one control tick sees: what every simulated sensor reads from.

The world (``follow_env.world``) fills a :class:`SnapshotBatch` (N worlds in lockstep, see
docs/batching.md) once per control tick; the sensors turn it into the controller's batched
:class:`~follow_env.controller.readings.Readings` and the oracle turns it into the exact
clearances for metrics. :class:`WorldSnapshot` is one world of it (``SnapshotBatch.world(i)``,
``SnapshotBatch.stack``). Nothing here imports pymunk.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import InitVar, dataclass
from functools import cached_property

import numpy as np

from follow_env.controller.robot import RobotConfig
from follow_env.geometry import CircleBatch, GeometryBatch, StaticGeometry


@dataclass(frozen=True, eq=False)
class WorldSnapshot:
    """True state of the world at time ``t`` (world frame, SI units).

    Attributes:
        t: simulation time [s].
        pose: (3,) true robot pose ``(x [m], y [m], yaw [rad])``.
        twist_world: (3,) true robot velocity ``(vx [m/s], vy [m/s], wz [rad/s])``, world frame.
        wheel_speeds: (n_wheels,) true wheel angular speeds [rad/s].
        head_angles: (2,) true head joint angles ``(yaw, pitch)`` [rad].
        person_position: (2,) the person's centre [m].
        person_height: height of the person's torso point the camera looks at [m].
        person_radius: radius of the person's footprint circle [m].
        static: the static obstacles.
        dynamic_circles: (m, 3) pedestrians ``(cx, cy, radius)`` [m], NOT the person.
        robot: the robot's outline, base and head.
    """

    t: float
    pose: np.ndarray
    twist_world: np.ndarray
    wheel_speeds: np.ndarray
    head_angles: np.ndarray
    person_position: np.ndarray
    person_height: float
    person_radius: float
    static: StaticGeometry
    dynamic_circles: np.ndarray
    robot: RobotConfig

    @cached_property
    def person_circle(self) -> np.ndarray:
        """(1, 3) the person's footprint ``(cx, cy, radius)`` [m]."""
        return np.array([[self.person_position[0], self.person_position[1],
                          self.person_radius]], dtype=float)

    @cached_property
    def range_circles(self) -> np.ndarray:
        """(m + 1, 3) every moving circle a range sensor sees: pedestrians and the person [m].

        The person is an obstacle for the lidar, IR and ultrasonic sensors (a real scanner
        cannot tell a leg from a pillar), but not for the oracle, which reports obstacles only.
        Computed once per snapshot and shared by the range sensors (do not modify it).
        """
        dynamic = np.asarray(self.dynamic_circles, dtype=float).reshape(-1, 3)
        return np.concatenate((dynamic, self.person_circle))


_BATCH_FIELDS = (("t", 1), ("pose", 3), ("twist_world", 3), ("wheel_speeds", 0),
                 ("head_angles", 2), ("person_position", 2), ("person_height", 1),
                 ("person_radius", 1))
"""The per-world array fields of :class:`SnapshotBatch` and their width (1: shape (N,); 0:
any width)."""


@dataclass(frozen=True, eq=False)
class SnapshotBatch:
    """True state of N worlds stepped in lockstep (leading axis = world / robot index ``i``).

    The batched counterpart of :class:`WorldSnapshot` (docs/batching.md, "World"): the fields
    are the same, each with a leading axis ``N``; the static obstacles and the pedestrians are
    per world (sequences of length ``N``) because their counts differ between worlds. World
    frame, SI units. The per-world arrays are copied into read-only float64 arrays on
    construction, the pedestrians into one read-only packed array (:class:`CircleBatch`);
    :meth:`adopt` keeps arrays made for the batch instead (read-only too). Either way a batch
    is a value: nothing its maker does later changes it.

    Attributes:
        t: (N,) simulation time of each world [s].
        pose: (N, 3) true robot poses ``(x [m], y [m], yaw [rad])``.
        twist_world: (N, 3) true robot velocities ``(vx [m/s], vy [m/s], wz [rad/s])``.
        wheel_speeds: (N, n_wheels) true wheel angular speeds [rad/s].
        head_angles: (N, 2) true head joint angles ``(yaw, pitch)`` [rad].
        person_position: (N, 2) the person's centre [m].
        person_height: (N,) height of the torso point the camera looks at [m].
        person_radius: (N,) radius of the person's footprint circle [m].
        statics: the static obstacles of each world (length N).
        dynamic_circles: per world an (m_i, 3) array of pedestrians ``(cx, cy, radius)`` [m],
            NOT the person (length N): given as a sequence of arrays or as one
            :class:`CircleBatch` of the N worlds (what a batch of worlds keeps), kept as a
            read-only :class:`CircleBatch` copy (a sequence of the per-world arrays).
        robot: the robot's outline, base and head (shared by all worlds).

    ``packed_statics`` (construction only): the :class:`GeometryBatch` of ``statics`` when the
    caller keeps one (a world batch packs its statics once per reset), used as
    :attr:`geometry` instead of packing them again.
    """

    t: np.ndarray
    pose: np.ndarray
    twist_world: np.ndarray
    wheel_speeds: np.ndarray
    head_angles: np.ndarray
    person_position: np.ndarray
    person_height: np.ndarray
    person_radius: np.ndarray
    statics: tuple[StaticGeometry, ...]
    dynamic_circles: Sequence[np.ndarray] | CircleBatch  # a CircleBatch once built
    robot: RobotConfig
    packed_statics: InitVar[GeometryBatch | None] = None

    def __post_init__(self, packed_statics: GeometryBatch | None) -> None:
        n = len(self.statics)
        fields = self.__dict__  # frozen: set through the instance dict
        for name, width in _BATCH_FIELDS:
            a = np.array(fields[name], dtype=float)  # a copy: the world may reuse its own
            shape = a.shape
            if (shape[:1] != (n,) or len(shape) != (1 if width == 1 else 2)
                    or (width > 1 and shape[1] != width)):
                want = "(N,)" if width == 1 else f"(N, {width or 'n_wheels'})"
                raise ValueError(f"SnapshotBatch.{name}: expected {want} with N = {n}, "
                                 f"got {shape}")
            a.setflags(write=False)
            fields[name] = a
        fields["statics"] = tuple(self.statics)
        given = self.dynamic_circles
        # one array for all worlds, a copy either way
        packed = (given.copy() if isinstance(given, CircleBatch)
                  else CircleBatch.of(list(given)))
        if packed.n != n:
            raise ValueError(f"SnapshotBatch.dynamic_circles: expected {n} arrays, "
                             f"got {packed.n}")
        packed.circles.setflags(write=False)
        fields["dynamic_circles"] = packed
        if packed_statics is not None:  # a batch of worlds keeps its statics packed
            theirs = packed_statics.statics
            if len(theirs) != n or not all(map(operator.is_, theirs, self.statics)):
                raise ValueError("SnapshotBatch.packed_statics: must be the GeometryBatch of "
                                 "these statics")
            fields["geometry"] = packed_statics  # the cached_property's value

    @classmethod
    def adopt(cls, *, t: np.ndarray, pose: np.ndarray, twist_world: np.ndarray,
              wheel_speeds: np.ndarray, head_angles: np.ndarray, person_position: np.ndarray,
              person_height: np.ndarray, person_radius: np.ndarray,
              dynamic_circles: CircleBatch, robot: RobotConfig,
              geometry: GeometryBatch) -> SnapshotBatch:
        """A batch that keeps the given arrays themselves: no copies, no checks.

        For a caller that makes fresh arrays of the N worlds' state every tick anyway (a world
        batch, ``WorldBatch.snapshot``), where the constructor's copies would be second ones.
        Each array must already be what the constructor keeps (a C-contiguous float64 array
        of its field's shape, see the class docstring, world frame and SI units) and the
        batch's alone: the caller does not write it again, and keeps at most arrays that are
        read-only already (shared by its snapshots until the state they hold changes). The
        arrays and ``dynamic_circles.circles`` are made read-only here; ``geometry`` is the N
        worlds' packed static obstacles, and :attr:`statics` is its ``statics``, the very
        tuple it packed.
        """
        batch = object.__new__(cls)
        fields = batch.__dict__  # frozen: set through the instance dict
        for name, a in (("t", t), ("pose", pose), ("twist_world", twist_world),
                        ("wheel_speeds", wheel_speeds), ("head_angles", head_angles),
                        ("person_position", person_position), ("person_height", person_height),
                        ("person_radius", person_radius)):
            a.setflags(write=False)
            fields[name] = a
        dynamic_circles.circles.setflags(write=False)
        fields["statics"] = geometry.statics
        fields["dynamic_circles"] = dynamic_circles
        fields["robot"] = robot
        fields["geometry"] = geometry  # the cached_property's value
        return batch

    @property
    def n(self) -> int:
        """Number of worlds N."""
        return len(self.statics)

    @cached_property
    def person_circles(self) -> np.ndarray:
        """(N, 3) each world's person footprint ``(cx, cy, radius)`` [m]."""
        circles = np.empty((self.n, 3))
        circles[:, :2] = self.person_position
        circles[:, 2] = self.person_radius
        return circles

    @cached_property
    def geometry(self) -> GeometryBatch:
        """The N worlds' static obstacles packed for the batched queries (``packed_statics``
        when given, else packed on first use)."""
        return GeometryBatch.of(self.statics)

    @property
    def pedestrians(self) -> CircleBatch:
        """The N worlds' pedestrians (not the person) as one :class:`CircleBatch` [m]
        (:attr:`dynamic_circles` itself)."""
        return self.dynamic_circles

    @cached_property
    def range_circles(self) -> CircleBatch:
        """Per world every moving circle a range sensor sees: pedestrians, then the person.

        See :attr:`WorldSnapshot.range_circles` (the person is an obstacle to the lidar, IR and
        ultrasonic sensors, not to the oracle); world ``i``'s block is exactly
        ``self.world(i).range_circles``. Computed once per batch (do not modify).
        """
        return self.pedestrians.append_each(self.person_circles)

    def world(self, i: int) -> WorldSnapshot:
        """World ``i`` as a single :class:`WorldSnapshot` (copies of its rows)."""
        return WorldSnapshot(
            t=float(self.t[i]), pose=self.pose[i].copy(), twist_world=self.twist_world[i].copy(),
            wheel_speeds=self.wheel_speeds[i].copy(), head_angles=self.head_angles[i].copy(),
            person_position=self.person_position[i].copy(),
            person_height=float(self.person_height[i]),
            person_radius=float(self.person_radius[i]), static=self.statics[i],
            dynamic_circles=np.array(self.dynamic_circles[i]), robot=self.robot)

    @classmethod
    def stack(cls, snapshots: Sequence[WorldSnapshot]) -> SnapshotBatch:
        """A batch of the given single-world snapshots (row ``i`` = ``snapshots[i]``).

        Raises:
            ValueError: no snapshots, or they do not share one robot description.
        """
        snapshots = list(snapshots)
        if not snapshots:
            raise ValueError("SnapshotBatch.stack: needs at least one snapshot")
        robot = snapshots[0].robot
        if any(s.robot != robot for s in snapshots):
            raise ValueError("SnapshotBatch.stack: every snapshot must have the same robot")
        return cls(
            t=np.array([float(s.t) for s in snapshots]),
            pose=np.array([np.asarray(s.pose, dtype=float) for s in snapshots]),
            twist_world=np.array([np.asarray(s.twist_world, dtype=float) for s in snapshots]),
            wheel_speeds=np.array([np.asarray(s.wheel_speeds, dtype=float)
                                   for s in snapshots]),
            head_angles=np.array([np.asarray(s.head_angles, dtype=float) for s in snapshots]),
            person_position=np.array([np.asarray(s.person_position, dtype=float)
                                      for s in snapshots]),
            person_height=np.array([float(s.person_height) for s in snapshots]),
            person_radius=np.array([float(s.person_radius) for s in snapshots]),
            statics=tuple(s.static for s in snapshots),
            dynamic_circles=tuple(np.asarray(s.dynamic_circles, dtype=float).reshape(-1, 3)
                                  for s in snapshots),
            robot=robot)
