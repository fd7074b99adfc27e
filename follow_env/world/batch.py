"""``N`` independent worlds stepped in lockstep in one process (``docs/batching.md``).

Each world is a :class:`~follow_env.world.world.World` with **its own pymunk space**: sharing
one space is no cheaper per world and would let a world's contacts depend on the others, while
separate spaces keep every world bit-identical to the same world stepped alone. The worlds'
wheel loops (:class:`~follow_env.world.drive.WheelDrive`, state ``(N, n_wheels)``) and head
joints (``(N, 2)``) are rows of arrays shared by the batch, so a control period runs the wheel
loops, the forward kinematics and the head joints of all worlds as array operations and only
the physics steps world by world (:func:`~follow_env.world.world.step_worlds`, the same code
:meth:`World.step` runs for one world).
"""

from __future__ import annotations

import numpy as np

from follow_env.config import require
from follow_env.controller.robot import RobotConfig
from follow_env.scenarios import Scenario
from follow_env.sensors.snapshot import SnapshotBatch
from follow_env.world.config import WorldConfig
from follow_env.world.drive import WheelDrive
from follow_env.world.robot_body import forward_matrix
from follow_env.world.world import BatchState, Slot, World, step_worlds

__all__ = ["WorldBatch"]


class WorldBatch:
    """``n`` independent worlds of one robot and one physics config, stepped in lockstep.

    Args:
        robot: the robot of every world (outline, base, head).
        config: the physics settings of every world.
        n: number of worlds ``N``, >= 1. World ``i`` exists once :meth:`reset` built it.

    Attributes:
        worlds: ``N`` per-world objects (:class:`World`, for the renderer and per-world
            queries), ``None`` until reset.
        drive: the wheel loops of all worlds (state ``(N, n_wheels)``).
        head_angles: (N, 2) head joint angles (yaw, pitch) [rad].
    """

    def __init__(self, robot: RobotConfig, config: WorldConfig, n: int) -> None:
        require(n >= 1, "n", f"must be >= 1, got {n}")
        self.robot = robot
        self.config = config
        self.n = n
        self._forward = forward_matrix(robot.base)
        self.n_wheels = self._forward.shape[1]
        self.drive = WheelDrive(n, self.n_wheels, robot.base, config.wheel_loop)
        self.head_angles = np.zeros((n, 2))
        self.worlds: list[World | None] = [None] * n
        # how many of ``worlds`` are still None (every state read checks); kept by reset(),
        # the only writer of ``worlds``
        self._unbuilt = n
        self._shared = BatchState(n)

    def __len__(self) -> int:
        return self.n

    def reset(self, i: int, scenario: Scenario) -> World:
        """(Re)build world ``i`` for ``scenario`` at its start (``World``'s construction:
        spawn re-sampling, contact counting, t = 0); the other worlds are untouched.

        Raises:
            ConfigError: a bad obstacle, or no free spawn for the person or the robot.
        """
        require(0 <= i < self.n, "i", f"must be in [0, {self.n}), got {i}")
        slot = Slot.of(self.robot, self.drive, self.head_angles, i, self._forward, self._shared)
        world = World(scenario, self.robot, self.config, slot)
        if self.worlds[i] is None:
            self._unbuilt -= 1
        self.worlds[i] = world
        return world

    def step(self, wheel_setpoints: np.ndarray, head_targets: np.ndarray, duration: float,
             active: np.ndarray | None = None) -> None:
        """Advance every active world by one control period (:func:`step_worlds`).

        Args:
            wheel_setpoints: (N, n_wheels) wheel speed set-points [rad/s], held for the period.
            head_targets: (N, 2) head joint targets (yaw, pitch) [rad].
            duration: the control period [s], > 0.
            active: (N,) bool, the worlds to step (``None`` = all); worlds with a fault never
                step.

        A world whose input or state is not finite gets its :attr:`fault` and is rolled back
        to the start of the period; the others go on.

        Raises:
            ValueError: wrong shapes, ``duration <= 0``, or an active world not yet reset.
        """
        setpoints = np.asarray(wheel_setpoints, dtype=float)
        shape = (self.n, self.n_wheels)
        require(setpoints.shape == shape, "wheel_setpoints",
                f"must have shape {shape}, got {setpoints.shape}")
        targets = np.asarray(head_targets, dtype=float)
        require(targets.shape == (self.n, 2), "head_targets",
                f"must have shape ({self.n}, 2), got {targets.shape}")
        if active is not None:
            active = np.asarray(active, dtype=bool)
            require(active.shape == (self.n,), "active",
                    f"must have shape ({self.n},), got {active.shape}")
            missing = [i for i in np.flatnonzero(active).tolist() if self.worlds[i] is None]
            require(not missing, "active", f"worlds {missing} have not been reset yet")
            step_worlds(self.worlds, setpoints, targets, duration, active)  # type: ignore[arg-type]
            return
        step_worlds(self._built(), setpoints, targets, duration)

    # ---------------------------------------------------------------------------------------
    # state
    # ---------------------------------------------------------------------------------------

    # per-world state: copies of the rows of the batch's BatchState, which the worlds keep
    # up to date (built, stepped, rolled back)

    def _built(self) -> list[World]:
        if self._unbuilt:
            missing = [i for i, world in enumerate(self.worlds) if world is None]
            require(False, "worlds", f"worlds {missing} have not been reset yet")
        return self.worlds  # type: ignore[return-value]

    def _state(self) -> BatchState:
        self._built()
        return self._shared

    @property
    def t(self) -> np.ndarray:
        """(N,) world times [s]."""
        return self._state().t.copy()

    @property
    def collisions(self) -> np.ndarray:
        """(N,) int64 contact begins of each robot with obstacles and pedestrians."""
        return self._state().collisions.copy()

    @property
    def person_collisions(self) -> np.ndarray:
        """(N,) int64 contact begins of each robot with its person."""
        return self._state().person_collisions.copy()

    @property
    def first_contact(self) -> np.ndarray:
        """(N, 3) each robot's first counted contact begin since its world was built: other
        shape's ``CollisionType`` value (0 = none), physics time [s], 1.0 if the robot moved
        toward it (``world.world.CONTACT_COLUMNS``)."""
        return self._state().first_contact.copy()

    @property
    def last_contact(self) -> np.ndarray:
        """(N, 3) the same for each robot's latest counted contact begin."""
        return self._state().last_contact.copy()

    @property
    def robot_path_length(self) -> np.ndarray:
        """(N,) distance travelled by each robot centre [m]."""
        return self._state().robot_path_length.copy()

    @property
    def person_path_length(self) -> np.ndarray:
        """(N,) distance walked by each person [m]."""
        return self._state().person_path_length.copy()

    @property
    def in_contact(self) -> np.ndarray:
        """(N,) bool, robots touching an obstacle, a pedestrian or their person."""
        return self._state().touching > 0

    @property
    def fault(self) -> list[str | None]:
        """Per world ``None``, or why it stopped."""
        return list(self._state().fault)

    @property
    def faulted(self) -> np.ndarray:
        """(N,) bool, the worlds with a :attr:`fault`."""
        return self._state().faulted.copy()

    @property
    def robot_start(self) -> np.ndarray:
        """(N, 3) robot start poses after spawn re-sampling [m, m, rad], world frame."""
        return self._state().robot_start.copy()

    @property
    def pose(self) -> np.ndarray:
        """(N, 3) true robot poses (x [m], y [m], yaw [rad]), world frame."""
        return self._state().kinematics[:, :3].copy()

    @property
    def wheel_speeds(self) -> np.ndarray:
        """(N, n_wheels) actual wheel speeds [rad/s] (a copy)."""
        return self.drive.wheel_speeds.copy()

    def snapshot(self) -> SnapshotBatch:
        """The true state of every world for the sensors and the metrics (world frame): the
        same values as each world's :meth:`World.snapshot`, from the batch's arrays.

        A value: its arrays are fresh read-only copies of the batch's (the person's sizes and
        the packed statics are read-only ones shared by the snapshots until a world is
        rebuilt), so nothing the batch does later changes a snapshot already handed out.
        """
        shared = self._state()
        kinematics = shared.kinematics
        height, radius = shared.person_sizes()
        return SnapshotBatch.adopt(  # the per-tick arrays copied here for it alone
            t=shared.t.copy(),
            pose=kinematics[:, 0:3].copy(),
            twist_world=kinematics[:, 3:6].copy(),
            wheel_speeds=self.drive.wheel_speeds.copy(),
            head_angles=self.head_angles.copy(),
            person_position=kinematics[:, 6:8].copy(),
            person_height=height,
            person_radius=radius,
            dynamic_circles=shared.pedestrians.copy(),
            robot=self.robot,
            geometry=shared.packed_statics(),
        )
