"""The simulated world: robot, person, pedestrians and static obstacles in a pymunk space.

Top-down, no gravity (SPEC §2.1). One :meth:`World.step` advances one control period:

1. the period is cut into physics steps of at most ``1 / physics_rate`` and each of those into
   ``n_substeps`` equal parts (:func:`substep_count`), so no body moves more than half its
   radius, nor half the half-size of the thinnest obstacle, in one step;
2. the wheel loops of the period run in one vectorised call (helper A's ``WheelDrive``) and
   forward kinematics turns each step's wheel speeds into the control body's velocity
   (:mod:`follow_env.world.robot_body`); at each key step (every ``agent_key_dt``) the person
   and the pedestrians are aimed at their next trajectory point
   (:mod:`follow_env.world.agents`); every step pymunk steps, the robot's speed is clamped
   and its state is checked to be finite;
3. the head joints move toward their targets at the head's rate limit.

Contacts are counted by pymunk collision callbacks: ``collisions`` counts the begin events
of the robot with obstacles and pedestrians, ``person_collisions`` those with the person. A
begin within ``contact_debounce`` of the same pair parting is the same contact resumed (a
body pushed along by a walker, or scraping a wall, loses and regains contact for single
steps) and is not counted again.

Faults: a non-finite input or state sets :attr:`World.fault` to a message and stops the
world (later steps do nothing) without raising; the state is left as it was at the start of
the failed step.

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

from follow_env.controller.robot import RobotConfig
from follow_env.controller.schema import ConfigError, require
from follow_env.scenarios import Scenario
from follow_env.sensors.snapshot import WorldSnapshot
from follow_env.world.agents import KinematicAgent
from follow_env.world.config import CollisionType, WorldConfig
from follow_env.world.obstacles import add_static_obstacles, smallest_feature
from follow_env.world.robot_body import RobotBody

__all__ = ["World", "substep_count"]

_CONTACT_TYPES = (CollisionType.OBSTACLE, CollisionType.PEDESTRIAN, CollisionType.PERSON)
_NO_CIRCLES = np.zeros((0, 3))
_NO_CIRCLES.setflags(write=False)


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


@dataclass
class _Saved:
    """State at the start of a control period, restored when the period faults."""

    robot: tuple[tuple[float, float], float, tuple[float, float], float]
    wheel_speeds: np.ndarray
    wheel_integral: np.ndarray
    agents: list[tuple[float, float, float]]
    counters: tuple[int, int, int, float]


class World:
    """The robot, the person, the pedestrians and the static obstacles of one scenario.

    Args:
        scenario: helper D's scenario (robot start pose, person walk, obstacles,
            pedestrians).
        robot: the robot's outline, base and head.
        config: physics settings.

    Raises:
        ConfigError: a bad obstacle, or no free spawn for the person or the robot.

    Attributes:
        t: world time [s].
        fault: ``None``, or why the world stopped (a non-finite input or state).
        collisions: number of contact begins of the robot with an obstacle or a pedestrian.
        person_collisions: number of contact begins of the robot with the person.
        robot_path_length: distance travelled by the robot centre [m].
        person_path_length: distance walked by the person [m].
        robot_start: (3,) the robot's start pose after spawn re-sampling [m, m, rad].
        person_time_offset: the person's trajectory time at world time 0 [s] (> 0 after spawn
            re-sampling).
        head_angles: (2,) head joint angles (yaw, pitch) [rad].
        n_substeps: parts each physics step is cut into (:func:`substep_count`).
        space: the pymunk space (for drawing with ``space.debug_draw``).
        static: the static obstacles as helper C's ``StaticGeometry``.
        robot_body: the driven base (:class:`~follow_env.world.robot_body.RobotBody`).
        person: the person; ``pedestrians``: the other walkers
            (:class:`~follow_env.world.agents.KinematicAgent`).
    """

    def __init__(self, scenario: Scenario, robot: RobotConfig, config: WorldConfig) -> None:
        self.scenario = scenario
        self.robot = robot
        self.config = config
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
        pose = np.asarray(scenario.robot_pose, dtype=float)
        self.robot_body = RobotBody(space, self.robot, pose, config.wheel_loop,
                                    config.contact_friction, config.contact_elasticity)
        self.robot_start = self._respawn_robot(pose)
        self._setup_contacts()
        self.n_substeps = self._substeps(circles, boxes, walls)
        self._schedule_cache: dict[float, tuple[int, float]] = {}
        self._reset_state()

    def _add_walkers(self) -> None:
        """The person and the pedestrians as kinematic agents on their trajectories."""
        scenario, max_speed = self.scenario, self.config.max_agent_speed
        spec = scenario.person
        self.person = KinematicAgent(self.space, scenario.person_trajectory(), spec.radius,
                                     CollisionType.PERSON, max_speed)
        self.person_height = float(spec.torso_height)
        self.pedestrians = [
            KinematicAgent(self.space, trajectory, pedestrian.radius, CollisionType.PEDESTRIAN,
                           max_speed)
            for pedestrian, trajectory in zip(scenario.pedestrians,
                                              scenario.pedestrian_trajectories())
        ]
        self._agents = [self.person, *self.pedestrians]

    def _reset_state(self) -> None:
        """Clock, fault, path length and head at their start values."""
        head = self.robot.head
        pitch = head.fixed_pitch
        if head.dof == 2:
            pitch = min(max(pitch, head.pitch_limits[0]), head.pitch_limits[1])
        self.head_angles = np.array([0.0, pitch])
        self.t = 0.0
        self.fault: str | None = None
        self.robot_path_length = 0.0
        self._x, self._y = (float(v) for v in self.robot_start[:2])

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
        parted = self._separated_at.get(self._other(arbiter))
        if parted is None or self._t_physics - parted > self.config.contact_debounce:
            setattr(self, counter, getattr(self, counter) + 1)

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

    def snapshot(self) -> WorldSnapshot:
        """The true state for the sensors and the metrics (helper C's ``WorldSnapshot``)."""
        person = self.person
        body = self.robot_body
        pedestrians = self.pedestrians
        if pedestrians:
            dynamic = np.array([agent.circle() for agent in pedestrians], dtype=float)
        else:
            dynamic = _NO_CIRCLES
        return WorldSnapshot(
            t=self.t,
            pose=np.array(body.position()),
            twist_world=np.array(body.velocity()),
            wheel_speeds=body.drive.wheel_speeds.copy(),
            head_angles=self.head_angles.copy(),
            person_position=np.array((person.x, person.y)),
            person_height=self.person_height,
            person_radius=person.radius,
            static=self.static,
            dynamic_circles=dynamic,
            robot=self.robot,
        )

    # ---------------------------------------------------------------------------------------
    # stepping
    # ---------------------------------------------------------------------------------------

    def step(self, wheel_setpoints: np.ndarray, head_targets: np.ndarray,
             duration: float) -> None:
        """Advance the world by one control period.

        Args:
            wheel_setpoints: (n_wheels,) wheel speed set-points [rad/s], held for the period.
            head_targets: (2,) head joint targets (yaw, pitch) [rad]; targets of joints the
                head lacks are ignored.
            duration: the control period [s], > 0.

        Does nothing once :attr:`fault` is set; sets it (and leaves the state as it was) when
        an input or the state becomes non-finite.

        Raises:
            ValueError: ``wheel_setpoints`` of the wrong length, or ``duration <= 0``.
        """
        if self.fault is not None:
            return
        setpoints = np.asarray(wheel_setpoints, dtype=float)
        n_wheels = self.robot_body.drive.n_wheels
        if setpoints.shape != (n_wheels,):
            require(False, "wheel_setpoints",
                    f"must have shape ({n_wheels},), got {setpoints.shape}")
        targets = np.asarray(head_targets, dtype=float).reshape(2)
        message = self._check_inputs(setpoints, targets, duration)
        if message is not None:
            self.fault = message
            return
        require(duration > 0.0, "duration", f"must be > 0 [s], got {duration}")
        n_steps, h, keys = self._schedule(float(duration))
        saved = self._save()
        t0 = self.t
        # The wheel loops of the whole period in one vectorised call; the walkers are aimed
        # at their next trajectory point at each key step and coast on that chord between.
        twists = self.robot_body.drive_period(setpoints, h, n_steps)
        message = self._advance(twists, keys, t0, h)
        if message is not None:
            self._restore(saved)
            self.fault = message
            return
        self.t = t0 + duration
        self.robot_body.sync_control()
        self._move_head(targets, float(duration))

    def _check_inputs(self, setpoints: np.ndarray, targets: np.ndarray,
                      duration: float) -> str | None:
        if not math.isfinite(duration):
            return f"t={self.t:.4f} s: duration is not finite ({duration})"
        if not math.isfinite(float(setpoints.sum())):
            return f"t={self.t:.4f} s: wheel_setpoints not finite {setpoints.tolist()}"
        used = targets[: self.robot.head.dof]
        if not math.isfinite(float(used.sum())):
            return f"t={self.t:.4f} s: head_targets not finite {targets.tolist()}"
        return None

    def _schedule(self, duration: float) -> tuple[int, float, tuple[int, ...]]:
        """Physics steps of a control period of ``duration`` [s].

        Returns:
            ``(n, h, keys)``: the number of steps, their length [s], and the (ascending)
            step counts at which the walkers reach a key point (the last one is ``n``).
        """
        cached = self._schedule_cache.get(duration)
        if cached is None:
            config = self.config
            n_physics = max(1, math.ceil(duration * config.physics_rate - 1e-9))
            n_steps = n_physics * self.n_substeps
            h = duration / n_steps
            stride = max(1, math.floor(config.agent_key_dt / h + 1e-9))
            keys = (*range(stride, n_steps, stride), n_steps)
            cached = (n_steps, h, keys)
            self._schedule_cache[duration] = cached
        return cached

    def _advance(self, twists: list, keys: tuple[int, ...], t0: float,
                 h: float) -> str | None:
        """Run the physics steps of one period; returns a fault message or None.

        Args:
            twists: the robot-frame body twists ``(vx, vy, wz)`` of the wheels, one per step.
            keys: step counts at which the walkers reach their next key point.
            t0: world time at the start of the period [s].
            h: step length [s].
        """
        robot, space, agents = self.robot_body, self.space, self._agents
        max_speed, max_spin = self.config.max_robot_speed, self.config.max_robot_spin
        start = 0
        for key in keys:
            t_key = t0 + key * h
            for agent in agents:
                x1, y1 = agent.position_at(t_key)
                if not (math.isfinite(x1) and math.isfinite(y1)):
                    kind = CollisionType(agent.shape.collision_type).name.lower()
                    return f"t={t_key:.4f} s: trajectory of the {kind} not finite"
                agent.move_to(x1, y1, (key - start) * h)
            for k in range(start, key):
                t_end = t0 + (k + 1) * h
                self._t_physics = t_end  # the clock the contact callbacks read
                vx, vy, wz = twists[k]
                if not math.isfinite(vx + vy + wz):
                    return (f"t={t_end:.4f} s: wheel speeds not finite "
                            f"{robot.drive.wheel_speeds.tolist()}")
                robot.steer(vx, vy, wz, h)
                space.step(h)
                bvx, bvy, bw = robot.clamp_speed(max_speed, max_spin)
                x, y, angle = robot.position()
                if not math.isfinite(x + y + angle + bvx + bvy + bw):
                    return f"t={t_end:.4f} s: robot body state not finite"
                self.robot_path_length += math.hypot(x - self._x, y - self._y)
                self._x, self._y = x, y
            start = key
        return None

    def _move_head(self, targets: np.ndarray, duration: float) -> None:
        """Move each head joint toward its target by at most ``max_rate * duration``."""
        head = self.robot.head
        reach = head.max_rate * duration
        joints = ((0, head.yaw_limits), (1, head.pitch_limits))
        for index, (lo, hi) in joints[: head.dof]:
            angle = self.head_angles[index]
            target = min(max(float(targets[index]), lo), hi)
            self.head_angles[index] = angle + min(max(target - angle, -reach), reach)

    def _save(self) -> _Saved:
        body = self.robot_body.body
        drive = self.robot_body.drive
        x, y, angle = self.robot_body.position()
        return _Saved(
            robot=((x, y), angle, tuple(body.velocity), body.angular_velocity),
            wheel_speeds=drive.wheel_speeds,
            wheel_integral=drive.integral,
            agents=[(agent.x, agent.y, agent.path_length) for agent in self._agents],
            counters=(self.collisions, self.person_collisions, self._touching,
                      self.robot_path_length),
        )

    def _restore(self, saved: _Saved) -> None:
        body = self.robot_body.body
        drive = self.robot_body.drive
        body.position, body.angle, body.velocity, body.angular_velocity = saved.robot
        self.robot_body.sync_control()
        drive.wheel_speeds = saved.wheel_speeds
        drive.integral = saved.wheel_integral
        for agent, (x, y, length) in zip(self._agents, saved.agents):
            agent.x, agent.y, agent.path_length = x, y, length
            agent.body.position = (x, y)
        self.collisions, self.person_collisions, self._touching, self.robot_path_length = (
            saved.counters)
        self._x, self._y = saved.robot[0]
