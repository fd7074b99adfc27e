"""``PatentController``: the patent's five modules composed, one ``step()`` per control tick.

Data flow (patent Fig. 3, claim 11, SPEC §1):

1. odometry (module 1005, "kinematic synthesis" [0098]): encoder wheel speeds + IMU yaw ->
   robot pose ``pr`` in the odometry frame;
2. follow path (1001, [0060]-[0063]): camera detection -> robot frame -> smoothed target
   ``pd = pr + p`` -> set-point ``p1`` (``Ds`` short of the person);
3. obstacle detection (1002, [0064]-[0071]): range readings -> ``d``, ``theta``;
4. potential field (1003, [0072]-[0086]): ``p2`` from ``k_x(d), k_y(d), k_rz(d)``;
5. synthesis (1004, [0089]): ``p12 = p1 + p2``;
6. motion control (1005, [0092]-[0116]): one PID position loop per DOF on ``p12`` -> body
   twist, speed and acceleration limits -> inverse kinematics -> wheel speed set-points for
   the wheel velocity loops; the head loop keeps the camera on the person.

A tick is two halves: :meth:`PatentController.perceive` (steps 1-3 and the person estimate:
everything that depends only on the readings) returns a :class:`Perception`;
:meth:`PatentController.act` (the rest: set-point, field with the *current* curves,
synthesis, loops, head) turns it into a :class:`Command`. ``step(obs)`` is
``act(perceive(obs))``. A simulator can so perceive right after reading its sensors (and build
its own observation from the :class:`Perception`), change the curves, and act later.

All set-points are expressed relative to the robot at the current tick (robot frame), so the
position-loop error of each DOF is the set-point itself: ``e = p12 - pr`` with ``pr = 0``.

The per-tick path works on Python floats (``math``) rather than numpy for the 2- and
3-vectors, with the same arithmetic in the same order, so its outputs are those of the
straightforward numpy formulation bit for bit (``tests/test_controller_speed.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from follow_env.controller.config import ControllerConfig
from follow_env.controller.curves import GainCurves, default_curves
from follow_env.controller.follow_path import FollowPath, _camera_to_robot
from follow_env.controller.motion import (
    PID,
    HeadController,
    Kinematics,
    Odometry,
    _check_dt,
    _limit_twist,
    _saturate_in_place,
    make_kinematics,
    saturate_wheels,
)
from follow_env.controller.obstacle import (
    NO_OBSTACLE,
    ObstacleReading,
    clusters,
    detect,
    exclude_person,
    nearest_obstacle,
    sensor_points,
)
from follow_env.controller.potential import _offset, _offset_sum, check_dofs, check_form
from follow_env.controller.readings import Command, Observation
from follow_env.controller.synthesis import synthesize

_FLOAT = np.dtype(float)


@dataclass(frozen=True, eq=False)
class Perception:
    """What one tick's readings tell the controller (:meth:`PatentController.perceive`).

    Everything here depends on the readings and the controller's estimators (odometry,
    follow-path target), not on the gain curves or the position loops.

    Attributes:
        t: time of the readings [s].
        dt: time since the previous perception [s] (the configured period on the first one
            or when time did not advance).
        pose: (3,) odometry pose ``pr`` (x [m], y [m], yaw [rad]) in the odometry frame.
        twist: (3,) body twist from the encoders (vx [m/s], vy [m/s], wz [rad/s]), robot
            frame (``odometry.twist``).
        person_fix: (2,) this tick's camera detection of the person (X, Y) in the robot frame
            [m], or ``None`` when the camera missed the person.
        person: (2,) the smoothed / held person estimate (X, Y) in the robot frame [m] (module
            1001, the target of ``p1``), or ``None`` when never seen or timed out.
        person_z: height of the last detection in the robot frame [m] (``nan`` before the
            first; the head pitch loop aims at it).
        obstacle: module 1002's nearest obstacle, range points within ``person_gate`` of
            ``person`` excluded.
        head_yaw: measured head yaw joint angle [rad], positive left.
        head_pitch: measured head pitch joint angle [rad], positive up.
        observation: the readings themselves (the avoidance law may look at them again).
    """

    t: float
    dt: float
    pose: np.ndarray
    twist: np.ndarray
    person_fix: np.ndarray | None
    person: np.ndarray | None
    person_z: float
    obstacle: ObstacleReading
    head_yaw: float
    head_pitch: float
    observation: Observation

    @property
    def person_visible(self) -> bool:
        """A person estimate exists (fresh or held): ``person is not None``."""
        return self.person is not None


def _new(cls, **fields):
    """An instance of frozen dataclass ``cls`` from all its ``fields`` (no ``__post_init__``),
    without the per-field ``object.__setattr__`` of the generated ``__init__``."""
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj


class PatentController:
    """The person-following, obstacle-avoiding controller of CN 113485362 A.

    Args:
        config: the validated controller configuration.
        curves: the gain curves ``k_x, k_y, k_rz``; defaults to :func:`default_curves`.

    Example:
        >>> ctrl = PatentController(ControllerConfig(), default_curves())
        >>> command = ctrl.step(observation)          # doctest: +SKIP
        >>> command.wheel_speeds, command.p12         # doctest: +SKIP
        >>> perception = ctrl.perceive(observation)   # doctest: +SKIP
        >>> command = ctrl.act(perception)            # the same command  # doctest: +SKIP
    """

    def __init__(self, config: ControllerConfig | None = None,
                 curves: GainCurves | None = None) -> None:
        self.config = config or ControllerConfig()
        self.curves = curves if curves is not None else default_curves()
        cfg = self.config
        self.kinematics = make_kinematics(cfg.robot.base)
        self.odometry = Odometry(self.kinematics, cfg.motion.odometry)
        self.follow = FollowPath(cfg.follow, cfg.robot.base.omnidirectional)
        self.pid_x = PID(cfg.motion.pid_x)
        self.pid_y = PID(cfg.motion.pid_y)
        self.pid_rz = PID(cfg.motion.pid_rz)
        self.head = HeadController(cfg.robot.head, kp=cfg.motion.head_kp)
        self._v_max = np.asarray(cfg.motion.v_max, dtype=float)
        self._a_max = np.asarray(cfg.motion.a_max, dtype=float)
        # config-derived constants of the per-tick path (the config is frozen)
        self._dt0 = cfg.dt
        self._omni = cfg.robot.base.omnidirectional
        self._dofs = cfg.dofs
        self._multi = cfg.avoidance.multi_obstacle
        self._own_detect = type(self).detect_obstacle is PatentController.detect_obstacle
        self._outline = cfg.robot.outline
        self._sensors = cfg.avoidance.sensors
        self._person_gate = cfg.avoidance.person_gate
        self._two_d = self._dofs in ("xy", "xrz")
        self._v_max_l = self._v_max.tolist()
        self._a_max_l = self._a_max.tolist()
        self._max_wheel_speed = cfg.robot.base.max_wheel_speed
        self._head_cfg = cfg.robot.head
        self._pivot = tuple(float(v) for v in cfg.robot.head.pivot)
        self.reset()

    # ------------------------------------------------------------------ set-up
    @classmethod
    def from_yaml(cls, config_path: str | Path,
                  curves_path: str | Path | None = None) -> PatentController:
        """Build from a controller YAML and (optionally) a curve file."""
        curves = GainCurves.from_yaml(curves_path) if curves_path is not None else None
        return cls(ControllerConfig.from_yaml(config_path), curves)

    @property
    def dofs(self) -> str:
        """Potential-field DOFs of this configuration (``"xy"``, ``"xrz"``, ``"y"``, ``"rz"``)."""
        return self.config.dofs

    def set_curves(self, curves: GainCurves) -> None:
        """Replace the gain curves (the env does this every step for gain scheduling); the
        next :meth:`act` uses them."""
        self.curves = curves

    def reset(self, pose: np.ndarray | None = None) -> None:
        """Forget the person, zero the loops and set the odometry pose (default: origin)."""
        self.odometry.reset(pose)
        self.follow.reset()
        for pid in (self.pid_x, self.pid_y, self.pid_rz):
            pid.reset()
        self._twist = np.zeros(3)
        self._t_last: float | None = None
        self._person_z = float("nan")
        self.last_command: Command | None = None
        self.last_obstacle: ObstacleReading = NO_OBSTACLE
        self.last_perception: Perception | None = None
        self._gated_points: tuple | None = None

    # ---------------------------------------------------------------- the tick
    def step(self, obs: Observation) -> Command:
        """Run one control tick: ``act(perceive(obs))``.

        Args:
            obs: the sensor readings of this tick (robot frame; see ``readings.py``).

        Returns:
            The wheel and head set-points with every intermediate (``p1``, ``p2``, ``p12``,
            ``d``, ``theta``) for logging and plotting.
        """
        return self.act(self.perceive(obs))

    def perceive(self, obs: Observation) -> Perception:
        """First half of a tick: what the readings say, independent of the curves and loops.

        Advances the clock (``dt`` from ``obs.t``) and the odometry, carries the camera fix
        into the robot frame, updates the follow-path target (module 1001) and runs the
        obstacle detection (1002) with the smoothed person estimate as the person gate.
        Call it once per set of readings; :meth:`act` then makes the command.

        Args:
            obs: the sensor readings of this tick (robot frame; see ``readings.py``).

        Returns:
            The :class:`Perception`; also kept as ``last_perception`` (what ``act()`` uses).
        """
        t = obs.t
        t_last = self._t_last
        if t_last is None or t <= t_last:
            dt = self._dt0
        else:
            dt = t - t_last
            if dt < 1e-6:  # max(dt, 1e-6), nan kept
                dt = 1e-6
        self._t_last = t

        odometry = self.odometry
        pose = odometry.step(obs.wheel_speeds, obs.imu_yaw, dt)
        head_angles = obs.head_angles
        if (type(head_angles) is np.ndarray and head_angles.shape == (2,)
                and head_angles.dtype is _FLOAT):
            head_yaw, head_pitch = head_angles.tolist()
        else:
            head_yaw, head_pitch = float(head_angles[0]), float(head_angles[1])

        # 1001: camera fix -> robot frame -> follow-path target
        fix = None
        person_fix = None
        if obs.camera is not None:
            x, y, z = _camera_to_robot(obs.camera.point, self._head_cfg, head_yaw, head_pitch)
            fix = (x, y)
            person_fix = np.array(fix)
            self._person_z = z
        x, y, yaw = pose.tolist()
        relative = self.follow._track(t, x, y, yaw, fix)
        person = None if relative is None else np.array(relative)

        # 1002: nearest obstacle, the person estimate gated out
        if not self._own_detect:  # a subclass's detection
            reading = self.detect_obstacle(obs, person)
        elif self._multi:
            # = detect_obstacle(); the multi-obstacle field needs the gated points again in
            # act(): keep them
            points = exclude_person(sensor_points(obs, self._outline, self._sensors), person,
                                    self._person_gate)
            reading = nearest_obstacle(points, self._outline)
            self._gated_points = (obs, person, points)
        else:  # detect_obstacle() without the method call
            reading = detect(obs, self._outline, self._sensors, person, self._person_gate)
        perception = _new(Perception, t=t, dt=dt, pose=pose, twist=odometry.twist,
                          person_fix=person_fix, person=person, person_z=self._person_z,
                          obstacle=reading, head_yaw=head_yaw, head_pitch=head_pitch,
                          observation=obs)
        self.last_perception = perception
        self.last_obstacle = reading
        return perception

    def act(self, perception: Perception | None = None) -> Command:
        """Second half of a tick: set-point, potential field, synthesis, loops, head.

        Uses the curves set *now* (so ``set_curves`` between :meth:`perceive` and ``act``
        takes effect this tick) and advances the position loops, the twist limiter and the
        head loop by ``perception.dt``: call it once per perception.

        Args:
            perception: from :meth:`perceive`; ``None`` takes the last one.

        Returns:
            The command (also ``last_command``).

        Raises:
            RuntimeError: no perception given and none since construction or ``reset()``.
        """
        if perception is None:
            perception = self.last_perception
            if perception is None:
                raise RuntimeError("PatentController.act(): no perception to act on; call "
                                   "perceive(obs) first (or step(obs)); reset() forgets the "
                                   "last one")
        cfg = self.config
        dt = perception.dt
        person = perception.person
        reading = perception.obstacle

        # 1001: follow set-point p1 relative to the robot
        if person is None:
            X = Y = 0.0
            (p1x, p1y), following = (0.0, 0.0), False
        else:
            X, Y = person.tolist()
            (p1x, p1y), following = self.follow._setpoint(X, Y)

        # 1003: avoidance offset p2 (overridable), 1004: synthesis
        p2 = self.avoidance_offset(perception.observation, reading, person)
        if type(p2) is np.ndarray and p2.shape == (2,) and p2.dtype is _FLOAT:
            p2x, p2y = p2.tolist()
            p12x, p12y = p1x + p2x, p1y + p2y
        else:  # any other array-like: the general synthesis (checks the DOFs)
            p12x, p12y = synthesize(np.array([p1x, p1y]), p2).tolist()

        # 1005: position loops -> twist -> wheels
        if not dt > 0.0:
            _check_dt(dt)
        twist = np.array(_limit_twist(self._position_loops(p12x, p12y, following, person, X, Y,
                                                           dt),
                                      self._twist.tolist(), self._v_max_l, self._a_max_l, dt))
        self._twist = twist
        kinematics = self.kinematics
        if type(kinematics).inverse is Kinematics.inverse:
            # saturate_wheels without its copy: the product is a new array
            wheels = kinematics._matrix @ twist
            _saturate_in_place(wheels, self._max_wheel_speed)
        else:
            wheels = saturate_wheels(kinematics.inverse(twist), self._max_wheel_speed)
        head_targets = self._head_targets(perception, X, Y)

        d = float(reading.d)
        command = _new(
            Command,
            wheel_speeds=wheels,
            body_velocity=twist,
            head_targets=head_targets,
            p1=np.array([p1x, p1y]),
            p2=p2,
            p12=np.array([p12x, p12y]),
            d=d,
            theta=float(reading.theta),
            avoiding=bool(d <= self.curves.d0) and cfg.avoidance.enabled,
            person_visible=person is not None,
            following=following,
            pose=perception.pose.copy(),
        )
        self.last_command = command
        self.last_obstacle = reading
        return command

    # ------------------------------------------------------------------ parts
    def detect_obstacle(self, obs: Observation,
                        person: np.ndarray | None = None) -> ObstacleReading:
        """Module 1002 on ``obs``, the followed person excluded (``avoidance.person_gate``)."""
        avoidance = self.config.avoidance
        return detect(obs, self.config.robot.outline, avoidance.sensors, person,
                      avoidance.person_gate)

    def avoidance_offset(self, obs: Observation, reading: ObstacleReading,
                         person: np.ndarray | None) -> np.ndarray:
        """Module 1003: the offset ``p2`` (2,) in the base DOFs from this tick's reading.

        The patent's field of the gain curves; a subclass may put another avoidance law here
        (``follow_env.baselines`` puts Khatib's) and keep everything else of the controller.
        """
        cfg = self.config
        avoidance = cfg.avoidance
        curves = self.curves
        if not avoidance.enabled or not reading.d <= curves.d0:
            return np.zeros(2)
        dofs = check_dofs(self._dofs)
        form = check_form(avoidance.form)
        if avoidance.multi_obstacle:
            outline = cfg.robot.outline
            memo = self._gated_points
            if memo is not None and memo[0] is obs and memo[1] is person:
                points = memo[2]  # perceive() gated these very readings
            else:
                points = exclude_person(sensor_points(obs, outline, avoidance.sensors), person,
                                        avoidance.person_gate)
            groups = clusters(points, outline, avoidance.cluster_gap)
            offset = _offset_sum(((g.d, g.theta) for g in groups), curves, None, dofs, form,
                                 avoidance.preferred_side)
        else:
            offset = _offset(reading.d, reading.theta, curves, None, dofs, form,
                             avoidance.preferred_side)
        if self._two_d:
            return np.array(offset)
        # 1-D: X untouched, the offset acts on the second DOF (Y or Rz)
        return np.array([0.0, offset[0]])

    def _position_loops(self, ex: float, e2: float, following: bool,
                        person: np.ndarray | None, X: float, Y: float,
                        dt: float) -> tuple[float, float, float]:
        """One PID per DOF on the set-point error (= ``p12`` in the robot frame) -> twist."""
        if not following:
            # No follow target ([0063]: inside Ds, or the person is lost): the translation
            # loops restart from rest so no integral keeps the base creeping on; only the
            # avoidance offset (if any) acts, through P and D.
            self.pid_x.reset()
            self.pid_y.reset()
        motion = self.config.motion
        if self._omni:
            vx = self.pid_x.step(ex, dt)
            vy = self.pid_y.step(e2, dt)
            wz = 0.0
            if motion.face_person and person is not None:
                wz = self.pid_rz.step(math.atan2(Y, X), dt)
            else:
                self.pid_rz.reset()
            return vx, vy, wz
        # p12_rz = p1_rz + f_rz is a heading set-point: p1_rz is in (-pi, pi] and f_rz grows
        # like 1/d, so saturate (never wrap, which would flip the turn) at +-pi.
        e_rz = -math.pi if -math.pi > e2 else e2  # min(max(e2, -pi), pi)
        e_rz = math.pi if math.pi < e_rz else e_rz
        vx = self.pid_x.step(ex, dt)
        if motion.heading_gate and vx > 0.0:
            gate = math.cos(e_rz)
            vx *= 0.0 if gate < 0.0 else gate  # max(cos, 0.0), nan and -0.0 alike
        wz = self.pid_rz.step(e_rz, dt)
        return vx, 0.0, wz

    def _head_targets(self, perception: Perception, X: float, Y: float) -> np.ndarray:
        """Head loop ([0108]-[0116]): yaw on ``atan2(Y, X)``, pitch on the person's height."""
        yaw, pitch = perception.head_yaw, perception.head_pitch
        yaw_target, pitch_target = yaw, pitch
        if perception.person is not None:
            # bearing from the head pivot, not the base centre (they differ on some robots)
            bx, by, bz = self._pivot
            yaw_target = math.atan2(Y - by, X - bx)
            z = perception.person_z
            if self._head_cfg.dof == 2 and math.isfinite(z):
                horizontal = max(math.hypot(X - bx, Y - by), 1e-3)
                pitch_target = math.atan2(z - bz, horizontal)
        return self.head.step(yaw_target, pitch_target, yaw, pitch, perception.dt)
