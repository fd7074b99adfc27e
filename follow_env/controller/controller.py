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

All set-points are expressed relative to the robot at the current tick (robot frame), so the
position-loop error of each DOF is the set-point itself: ``e = p12 - pr`` with ``pr = 0``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from follow_env.controller.config import ControllerConfig
from follow_env.controller.curves import GainCurves, default_curves
from follow_env.controller.follow_path import FollowPath, camera_to_robot
from follow_env.controller.motion import (
    PID,
    HeadController,
    Odometry,
    limit_twist,
    make_kinematics,
    saturate_wheels,
)
from follow_env.controller.obstacle import (
    NO_OBSTACLE,
    ObstacleReading,
    clusters,
    detect,
    exclude_person,
    sensor_points,
)
from follow_env.controller.potential import potential_field, potential_field_sum
from follow_env.controller.readings import Command, Observation
from follow_env.controller.synthesis import synthesize


class PatentController:
    """The person-following, obstacle-avoiding controller of CN 113485362 A.

    Args:
        config: the validated controller configuration.
        curves: the gain curves ``k_x, k_y, k_rz``; defaults to :func:`default_curves`.

    Example:
        >>> ctrl = PatentController(ControllerConfig(), default_curves())
        >>> command = ctrl.step(observation)          # doctest: +SKIP
        >>> command.wheel_speeds, command.p12         # doctest: +SKIP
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
        """Replace the gain curves (the env does this every step for gain scheduling)."""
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

    # ---------------------------------------------------------------- the tick
    def step(self, obs: Observation) -> Command:
        """Run one control tick.

        Args:
            obs: the sensor readings of this tick (robot frame; see ``readings.py``).

        Returns:
            The wheel and head set-points with every intermediate (``p1``, ``p2``, ``p12``,
            ``d``, ``theta``) for logging and plotting.
        """
        cfg = self.config
        dt = cfg.dt if self._t_last is None else max(obs.t - self._t_last, 1e-6)
        if self._t_last is not None and obs.t <= self._t_last:
            dt = cfg.dt
        self._t_last = obs.t

        pose = self.odometry.step(obs.wheel_speeds, obs.imu_yaw, dt)
        head_yaw, head_pitch = float(obs.head_angles[0]), float(obs.head_angles[1])

        # 1001: follow path
        person = None
        if obs.camera is not None:
            xyz = camera_to_robot(obs.camera.point, cfg.robot.head, head_yaw, head_pitch)
            person = xyz[:2]
            self._person_z = float(xyz[2])
        self.follow.update(obs.t, pose, person)
        p1, following = self.follow.setpoint(obs.t, pose)

        # 1002 + 1003: obstacle and potential field
        reading, p2 = self._avoidance(obs, self.follow.person_relative(pose))

        # 1004: synthesis
        p12 = synthesize(p1, p2)

        # 1005: position loops -> twist -> wheels
        twist = self._position_loops(p12, following, dt)
        twist = limit_twist(twist, self._twist, self._v_max, self._a_max, dt)
        self._twist = twist
        wheels = saturate_wheels(self.kinematics.inverse(twist), cfg.robot.base.max_wheel_speed)
        head_targets = self._head_targets(pose, head_yaw, head_pitch, dt)

        avoiding = bool(reading.d <= self.curves.d0) and cfg.avoidance.enabled
        command = Command(
            wheel_speeds=wheels,
            body_velocity=twist,
            head_targets=head_targets,
            p1=p1,
            p2=p2,
            p12=p12,
            d=float(reading.d),
            theta=float(reading.theta),
            avoiding=avoiding,
            person_visible=self.follow.visible,
            following=following,
            pose=pose.copy(),
        )
        self.last_command = command
        self.last_obstacle = reading
        return command

    # ------------------------------------------------------------------ parts
    def detect_obstacle(self, obs: Observation,
                        person: np.ndarray | None = None) -> ObstacleReading:
        """Module 1002 on ``obs``, the followed person excluded (``avoidance.person_gate``)."""
        cfg = self.config
        return detect(obs, cfg.robot.outline, cfg.avoidance.sensors, person,
                      cfg.avoidance.person_gate)

    def _avoidance(self, obs: Observation,
                   person: np.ndarray | None) -> tuple[ObstacleReading, np.ndarray]:
        """Modules 1002 and 1003: nearest obstacle and the offset ``p2`` in the base DOFs."""
        reading = self.detect_obstacle(obs, person)
        return reading, self.avoidance_offset(obs, reading, person)

    def avoidance_offset(self, obs: Observation, reading: ObstacleReading,
                         person: np.ndarray | None) -> np.ndarray:
        """Module 1003: the offset ``p2`` (2,) in the base DOFs from this tick's reading.

        The patent's field of the gain curves; a subclass may put another avoidance law here
        (``follow_env.baselines`` puts Khatib's) and keep everything else of the controller.
        """
        cfg = self.config
        p2 = np.zeros(2)
        if not cfg.avoidance.enabled or not reading.d <= self.curves.d0:
            return p2
        dofs = cfg.dofs
        if cfg.avoidance.multi_obstacle:
            outline = cfg.robot.outline
            points = exclude_person(sensor_points(obs, outline, cfg.avoidance.sensors), person,
                                    cfg.avoidance.person_gate)
            groups = clusters(points, outline, cfg.avoidance.cluster_gap)
            offset = potential_field_sum(((g.d, g.theta) for g in groups), self.curves,
                                         dofs=dofs, form=cfg.avoidance.form,
                                         preferred_side=cfg.avoidance.preferred_side)
        else:
            offset = potential_field(reading.d, reading.theta, self.curves, dofs=dofs,
                                     form=cfg.avoidance.form,
                                     preferred_side=cfg.avoidance.preferred_side)
        if dofs in ("xy", "xrz"):
            p2[:] = offset
        else:  # 1-D: X untouched, the offset acts on the second DOF (Y or Rz)
            p2[1] = offset[0]
        return p2

    def _position_loops(self, p12: np.ndarray, following: bool, dt: float) -> np.ndarray:
        """One PID per DOF on the set-point error (= ``p12`` in the robot frame) -> twist."""
        cfg = self.config
        ex, e2 = float(p12[0]), float(p12[1])
        if not following:
            # No follow target ([0063]: inside Ds, or the person is lost): the translation
            # loops restart from rest so no integral keeps the base creeping on; only the
            # avoidance offset (if any) acts, through P and D.
            self.pid_x.reset()
            self.pid_y.reset()
        if cfg.robot.base.omnidirectional:
            vx = self.pid_x.step(ex, dt)
            vy = self.pid_y.step(e2, dt)
            wz = 0.0
            person = self.follow.person_relative(self.odometry.pose)
            if cfg.motion.face_person and person is not None:
                wz = self.pid_rz.step(math.atan2(person[1], person[0]), dt)
            else:
                self.pid_rz.reset()
            return np.array([vx, vy, wz])
        # p12_rz = p1_rz + f_rz is a heading set-point: p1_rz is in (-pi, pi] and f_rz grows
        # like 1/d, so saturate (never wrap, which would flip the turn) at +-pi.
        e_rz = min(max(e2, -math.pi), math.pi)
        vx = self.pid_x.step(ex, dt)
        if cfg.motion.heading_gate and vx > 0.0:
            vx *= max(math.cos(e_rz), 0.0)
        wz = self.pid_rz.step(e_rz, dt)
        return np.array([vx, 0.0, wz])

    def _head_targets(self, pose: np.ndarray, yaw: float, pitch: float, dt: float) -> np.ndarray:
        """Head loop ([0108]-[0116]): yaw on ``atan2(Y, X)``, pitch on the person's height."""
        head = self.config.robot.head
        person = self.follow.person_relative(pose)
        yaw_target, pitch_target = yaw, pitch
        if person is not None:
            # bearing from the head pivot, not the base centre (they differ on some robots)
            yaw_target = math.atan2(person[1] - head.pivot[1], person[0] - head.pivot[0])
            if head.dof == 2 and math.isfinite(self._person_z):
                horizontal = max(math.hypot(person[0] - head.pivot[0], person[1] - head.pivot[1]),
                                 1e-3)
                pitch_target = math.atan2(self._person_z - head.pivot[2], horizontal)
        return self.head.step(yaw_target, pitch_target, yaw, pitch, dt)
