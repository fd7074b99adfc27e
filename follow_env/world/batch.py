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

from collections.abc import Sequence

import numpy as np

from follow_env.controller.robot import RobotConfig
from follow_env.controller.schema import require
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
        self.worlds[i] = world
        return world

    def _built(self) -> list[World]:
        missing = [i for i, world in enumerate(self.worlds) if world is None]
        require(not missing, "worlds", f"worlds {missing} have not been reset yet")
        return self.worlds  # type: ignore[return-value]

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

    def _gather(self, name: str, dtype: type = float) -> np.ndarray:
        return np.array([getattr(world, name) for world in self._built()], dtype=dtype)

    @property
    def t(self) -> np.ndarray:
        """(N,) world times [s]."""
        return self._gather("t")

    @property
    def collisions(self) -> np.ndarray:
        """(N,) contact begins of each robot with obstacles and pedestrians."""
        return self._gather("collisions", int)

    @property
    def person_collisions(self) -> np.ndarray:
        """(N,) contact begins of each robot with its person."""
        return self._gather("person_collisions", int)

    @property
    def robot_path_length(self) -> np.ndarray:
        """(N,) distance travelled by each robot centre [m]."""
        return self._gather("robot_path_length")

    @property
    def person_path_length(self) -> np.ndarray:
        """(N,) distance walked by each person [m]."""
        return self._gather("person_path_length")

    @property
    def in_contact(self) -> np.ndarray:
        """(N,) bool, robots touching an obstacle, a pedestrian or their person."""
        return self._gather("in_contact", bool)

    @property
    def fault(self) -> list[str | None]:
        """Per world ``None``, or why it stopped."""
        return [world.fault for world in self._built()]

    @property
    def robot_start(self) -> np.ndarray:
        """(N, 3) robot start poses after spawn re-sampling [m, m, rad], world frame."""
        return np.array([world.robot_start for world in self._built()], dtype=float)

    @property
    def pose(self) -> np.ndarray:
        """(N, 3) true robot poses (x [m], y [m], yaw [rad]), world frame."""
        return np.array([world.robot_body.position() for world in self._built()])

    @property
    def wheel_speeds(self) -> np.ndarray:
        """(N, n_wheels) actual wheel speeds [rad/s] (a copy)."""
        return self.drive.wheel_speeds.copy()

    def snapshot(self) -> SnapshotBatch:
        """The true state of every world for the sensors and the metrics (world frame)."""
        worlds: Sequence[World] = self._built()
        persons = [world.person for world in worlds]
        return SnapshotBatch(
            t=np.array([world.t for world in worlds]),
            pose=np.array([world.robot_body.position() for world in worlds]),
            twist_world=np.array([world.robot_body.velocity() for world in worlds]),
            wheel_speeds=self.drive.wheel_speeds,  # SnapshotBatch copies its arrays
            head_angles=self.head_angles,
            person_position=np.array([(person.x, person.y) for person in persons]),
            person_height=np.array([world.person_height for world in worlds]),
            person_radius=np.array([person.radius for person in persons]),
            statics=tuple(world.static for world in worlds),
            dynamic_circles=tuple(world.pedestrian_circles() for world in worlds),
            robot=self.robot,
        )
