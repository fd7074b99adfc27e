"""``PatentController``: the patent's five modules composed, one tick for N robots at once.

Data flow (patent Fig. 3, claim 11, docs/design.md §1), every step on arrays with a leading
robot axis
(``docs/batching.md``):

* 1005 feedback, "kinematic synthesis" [0097]-[0098]: encoder wheel speeds + IMU yaw ->
  odometry pose ``pr`` (:class:`~follow_env.controller.motion.Odometry`);
* 1001 follow path [0057]-[0063]: camera detection -> robot frame -> smoothed target
  ``pd = pr + p`` -> set-point ``p1`` (``Ds`` short of the person);
* 1002 obstacle detection [0064]-[0071]: range readings -> ``d``, ``theta`` (the followed
  person gated out);
* 1003 avoidance [0072]-[0086]: ``p2`` from the configured avoidance law (the patent's field
  of ``k_x(d), k_y(d), k_rz(d)``, or Khatib's for the baseline), on for ``d <= d0`` [0081];
* 1004 synthesis [0087]-[0091]: ``p12 = p1 + p2``;
* 1005 motion control [0092]-[0116]: one PID position loop per DOF on ``p12`` -> body twist,
  speed and acceleration limits -> inverse kinematics -> wheel speed set-points for the wheel
  velocity loops (which are the robot's: ``follow_env.world.drive``); the head loop keeps the
  camera on the person.

A tick is two halves: :meth:`PatentController.perceive` (1005 feedback, 1001's estimate and
1002: everything that depends only on the readings) returns a :class:`Perception`;
:meth:`PatentController.act` (1001's set-point, 1003, 1004, 1005 with the *current* curves)
turns it into a :class:`~follow_env.controller.readings.Command`. ``step(obs)`` is
``act(perceive(obs))``.

All set-points are expressed relative to the robot at the current tick (robot frame), so the
position-loop error of each DOF is the set-point itself: ``e = p12 - pr`` with ``pr = 0``.

Single robot (``n_robots=None``, as on a real robot): unbatched readings in, unbatched
:class:`Perception` and ``Command`` out; internally the same code on a batch of one.

Module 1005 of a tick (the position loops with their resets, the twist limits, the kinematic
decomposition with the wheel saturation, the head loop) is many small numpy calls. The
optional extension ``follow_env.controller.motion_native``
(``follow_env/controller/motion_native.c``) does it for all N robots in one call, bit for
bit, the numpy code staying the reference (:meth:`PatentController._motion`). At import it is
checked against numpy on a few hand-made ticks, and :data:`MOTION_NATIVE` says whether it is
used (``FOLLOW_ENV_NATIVE``: :mod:`follow_env.native`; :data:`use_native_motion` switches
inside a block).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from follow_env.controller.apf import khatib_offset
from follow_env.controller.config import ControllerConfig
from follow_env.controller.curves import CurveBatch, GainCurves, MixedCurveBatch, default_curves
from follow_env.controller.follow_path import FollowPath, camera_to_robot
from follow_env.controller.motion import (
    PID,
    HeadController,
    Kinematics,
    Odometry,
    PIDConfig,
    limit_twist,
    make_kinematics,
    saturate_wheels,
)
from follow_env.controller.obstacle import ObstacleReading, clusters, detect_points
from follow_env.controller.potential import check_dofs, check_form, potential_field
from follow_env.controller.readings import Command, Readings, is_batch, stack
from follow_env.controller.robot import HeadConfig
from follow_env.controller.synthesis import synthesize
from follow_env.native import Switch, Unsupported, libm_differs, load_extension, same_numbers


@dataclass(frozen=True, eq=False)
class Perception:
    """What one tick's readings tell the controller (:meth:`PatentController.perceive`).

    Everything here depends on the readings and the controller's estimators (odometry,
    follow-path target), not on the gain curves or the position loops. Batched, every field
    has a leading robot axis ``(N, ...)``; a single robot's perception (``row(i)``, or what
    single-robot mode returns) has the same fields without it.

    Attributes:
        t: (N,) time of the readings [s].
        dt: (N,) time since the previous perception [s] (the configured period on the first
            one or when time did not advance).
        pose: (N, 3) odometry pose ``pr`` (x [m], y [m], yaw [rad]) in the odometry frame.
        twist: (N, 3) body twist from the encoders (vx [m/s], vy [m/s], wz [rad/s]), robot
            frame.
        person_fix: (N, 2) this tick's camera detection of the person (X, Y) in the robot
            frame [m]; a ``nan`` row where the camera missed the person.
        person: (N, 2) the smoothed / held person estimate (X, Y) in the robot frame [m]
            (module 1001, the target of ``p1``); ``nan`` where never seen or timed out.
        person_visible: (N,) a person estimate exists (fresh or held).
        person_z: (N,) height of the last detection in the robot frame [m] (``nan`` before
            the first; the head pitch loop aims at it).
        obstacle: module 1002's nearest obstacle (``d (N,)``, ``inf`` = nothing; ``theta``,
            ``r (N, 2)``, ``point (N, 2)``), range points within ``person_gate`` of
            ``person`` excluded.
        head_yaw: (N,) measured head yaw joint angle [rad], positive left.
        head_pitch: (N,) measured head pitch joint angle [rad], positive up.
        points: (N, m, 2) the pooled robot-frame obstacle points of the configured sensors,
            the person's gated out (``nan`` rows = no return or gated) [m].
        points_d: (N, m) their outline distances [m] (``nan`` where the point is ``nan``).
        observation: the readings themselves (the avoidance law may look at them again).
    """

    t: Any
    dt: Any
    pose: np.ndarray
    twist: np.ndarray
    person_fix: np.ndarray
    person: np.ndarray
    person_visible: Any
    person_z: Any
    obstacle: ObstacleReading
    head_yaw: Any
    head_pitch: Any
    points: np.ndarray
    points_d: np.ndarray
    observation: Readings

    def row(self, i: int, observation: Readings | None = None) -> Perception:
        """Robot ``i``'s perception (scalars as Python ``float`` / ``bool``); ``observation``
        replaces the batched readings (single-robot mode passes the robot's own)."""
        ob = self.obstacle
        return Perception(
            t=float(self.t[i]), dt=float(self.dt[i]), pose=self.pose[i], twist=self.twist[i],
            person_fix=self.person_fix[i], person=self.person[i],
            person_visible=bool(self.person_visible[i]), person_z=float(self.person_z[i]),
            obstacle=ObstacleReading(d=float(ob.d[i]), theta=float(ob.theta[i]),
                                     r=ob.r[i].copy(), point=ob.point[i].copy()),
            head_yaw=float(self.head_yaw[i]), head_pitch=float(self.head_pitch[i]),
            points=self.points[i], points_d=self.points_d[i],
            observation=self.observation if observation is None else observation)

    def merged(self, other: Perception, keep: np.ndarray) -> Perception:
        """This batched perception with the rows of ``keep`` ((N,) bool) taken from ``other``
        (the readings stay this one's)."""
        def pick(a: Any, b: Any) -> Any:
            a, b = np.asarray(a), np.asarray(b)
            return np.where(keep.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)

        values = {f.name: pick(getattr(self, f.name), getattr(other, f.name))
                  for f in fields(self) if f.name not in ("obstacle", "observation")}
        ob, old = self.obstacle, other.obstacle
        reading = ObstacleReading(d=pick(ob.d, old.d), theta=pick(ob.theta, old.theta),
                                  r=pick(ob.r, old.r), point=pick(ob.point, old.point))
        return Perception(obstacle=reading, observation=self.observation, **values)

    def batched(self) -> Perception:
        """This single-robot perception as a batch of one (the inverse of ``row(0)``)."""
        ob = self.obstacle
        values = {f.name: np.asarray(getattr(self, f.name))[None]
                  for f in fields(self) if f.name not in ("obstacle", "observation")}
        reading = ObstacleReading(d=np.asarray(ob.d, dtype=float)[None],
                                  theta=np.asarray(ob.theta, dtype=float)[None],
                                  r=np.asarray(ob.r, dtype=float)[None],
                                  point=np.asarray(ob.point, dtype=float)[None])
        return Perception(obstacle=reading, observation=self.observation, **values)


# ----------------------------------------------------------------- avoidance laws (1003)
class AvoidanceLaw(NamedTuple):
    """One avoidance law of module 1003.

    Attributes:
        offset: ``(controller, perception) -> p2 (N, 2)`` in the base DOFs (zero where off).
        active: ``(controller, d (N,)) -> (N,) bool``, where the law acts (the
            ``Command.avoiding`` flag, with ``avoidance.enabled``).
    """

    offset: Callable[[PatentController, Perception], np.ndarray]
    active: Callable[[PatentController, np.ndarray], np.ndarray]


def _patent_active(ctrl: PatentController, d: np.ndarray) -> np.ndarray:
    """[0081]: ``d > d0`` -> no avoidance; ``d <= d0`` -> avoidance on."""
    return np.asarray(d) <= ctrl.curve_batch.d0


def _patent_offset(ctrl: PatentController, perception: Perception) -> np.ndarray:
    """The patent's field [0072]-[0086] of the nearest obstacle (or, with the
    ``multi_obstacle`` extension, summed over each robot's obstacle clusters)."""
    cfg = ctrl.config.avoidance
    reading = perception.obstacle
    dofs = ctrl.dofs
    n = reading.d.shape[0]
    if cfg.multi_obstacle:  # extension, not in the patent: one loop over the robots
        field = np.zeros((n, 1 if dofs in ("y", "rz") else 2))
        outline = ctrl.config.robot.outline
        for i in range(n):
            groups = clusters(perception.points[i], outline, cfg.cluster_gap)
            if groups:
                d = np.array([float(g.d) for g in groups])
                theta = np.array([float(g.theta) for g in groups])
                field[i] = potential_field(d, theta, ctrl.curve_batch.row(i), None, dofs,
                                           ctrl.forms[i], cfg.preferred_side).sum(axis=0)
    else:
        field = potential_field(reading.d, reading.theta, ctrl.curve_batch, None, dofs,
                                ctrl.forms, cfg.preferred_side)
    if field.shape[1] == 2:
        return field
    # 1-D [0083]-[0086]: X untouched, the offset acts on the second DOF (Y or Rz)
    return np.column_stack((np.zeros(n), field[:, 0]))


def _khatib_active(ctrl: PatentController, d: np.ndarray) -> np.ndarray:
    """Khatib's field acts inside the influence distance: ``d < rho0``."""
    return np.asarray(d) < ctrl.config.avoidance.khatib.rho0


def _khatib_offset(ctrl: PatentController, perception: Perception) -> np.ndarray:
    """Khatib's repulsive field (``follow_env.controller.apf``), not the patent's."""
    cfg = ctrl.config
    reading = perception.obstacle
    return khatib_offset(reading.d, reading.theta, perception.person, cfg.avoidance.khatib,
                         cfg.dofs, cfg.follow.Ds)


AVOIDANCE_LAWS: dict[str, AvoidanceLaw] = {
    "patent": AvoidanceLaw(_patent_offset, _patent_active),
    "khatib": AvoidanceLaw(_khatib_offset, _khatib_active),
}
"""``avoidance.law`` -> the law (keys: ``config.AVOIDANCE_LAW_NAMES``, which the config
validates against)."""


class PatentController:
    """The person-following, obstacle-avoiding controller of CN 113485362 A, for one robot or
    N robots in lockstep.

    Args:
        config: the validated controller configuration (default: ``ControllerConfig()``).
        curves: the gain curves ``k_x, k_y, k_rz`` of every robot; defaults to
            :func:`default_curves`.
        n_robots: ``None`` = single-robot mode (unbatched readings in, unbatched perception
            and command out); ``N`` = batch mode (every field with a leading robot axis).

    Attributes:
        following_enabled: (N,) bool, following started ([0060] function 1, start / stop):
            :meth:`start` / :meth:`stop`. A stopped robot has ``p1 = 0`` and its position
            loops are reset every tick; the avoidance offset still acts.

    Example:
        >>> ctrl = PatentController(ControllerConfig(), default_curves())
        >>> command = ctrl.step(observation)          # doctest: +SKIP
        >>> command.wheel_speeds, command.p12         # doctest: +SKIP
        >>> batch = PatentController(config, curves, n_robots=8)
        >>> batch.step(stack(observations)).p12.shape  # doctest: +SKIP
        (8, 2)
    """

    def __init__(self, config: ControllerConfig | None = None, curves: GainCurves | None = None,
                 n_robots: int | None = None) -> None:
        cfg = ControllerConfig() if config is None else config
        if n_robots is not None and not (isinstance(n_robots, int) and n_robots >= 1):
            raise ValueError(f"n_robots: must be None or an int >= 1, got {n_robots!r}")
        self.config = cfg
        self.single = n_robots is None
        self.n = 1 if n_robots is None else n_robots
        n = self.n
        self.kinematics = make_kinematics(cfg.robot.base)
        self.odometry = Odometry(self.kinematics, cfg.motion.odometry, n)
        self.follow = FollowPath(cfg.follow, cfg.robot.base.omnidirectional, n)
        self.pid_x = PID(cfg.motion.pid_x, n)
        self.pid_y = PID(cfg.motion.pid_y, n)
        self.pid_rz = PID(cfg.motion.pid_rz, n)
        self.head = HeadController(cfg.robot.head, kp=cfg.motion.head_kp)
        self._v_max = np.asarray(cfg.motion.v_max, dtype=float)
        self._a_max = np.asarray(cfg.motion.a_max, dtype=float)
        self._omni = cfg.robot.base.omnidirectional
        self.law = AVOIDANCE_LAWS[cfg.avoidance.law]
        check_dofs(cfg.dofs)
        check_form(cfg.avoidance.form)
        # A subclass overriding the old hook avoidance_offset(obs, reading, person) (one
        # robot, unbatched arguments) still works in single-robot mode.
        hook = type(self).avoidance_offset
        self._legacy_hook = (hook is not PatentController.avoidance_offset
                             and len(inspect.signature(hook).parameters) == 4)
        if self._legacy_hook and not self.single:
            raise TypeError(f"{type(self).__name__}.avoidance_offset(obs, reading, person) is "
                            "the single-robot hook; batch mode calls avoidance_offset("
                            "perception) -> (N, 2) (or set avoidance.law)")
        self.following_enabled = np.ones(n, dtype=bool)
        # (N,) the field's form of each robot (avoidance.form unless set_robot_form changed it)
        self.forms = np.full(n, cfg.avoidance.form, dtype=object)
        self._own: list[GainCurves | None] = [None] * n  # set_robot_curves
        self._curves: GainCurves | None = None
        # the compiled module 1005's parameters and the objects they were packed from
        self._motion_key: tuple | None = None
        self._motion_pack: np.ndarray | None = None
        self.set_curves(default_curves() if curves is None else curves)
        self.reset()

    # ------------------------------------------------------------------ set-up
    @classmethod
    def from_yaml(cls, config_path: str | Path, curves_path: str | Path | None = None,
                  n_robots: int | None = None) -> PatentController:
        """Build from a controller YAML and (optionally) a curve file."""
        curves = GainCurves.from_yaml(curves_path) if curves_path is not None else None
        return cls(ControllerConfig.from_yaml(config_path), curves, n_robots)

    @property
    def dofs(self) -> str:
        """Potential-field DOFs of this configuration (``"xy"``, ``"xrz"``, ``"y"``, ``"rz"``)."""
        return self.config.dofs

    @property
    def curve_batch(self) -> CurveBatch | MixedCurveBatch:
        """The curves in use, one row per robot: a :class:`CurveBatch`, or a
        :class:`MixedCurveBatch` while some robots run their own curves
        (:meth:`set_robot_curves`)."""
        return self._curve_batch

    @property
    def curves(self) -> GainCurves | CurveBatch | MixedCurveBatch:
        """Batch mode: :attr:`curve_batch`. Single-robot mode: the :class:`GainCurves` in
        use (those last given to :meth:`set_curves`, or row 0 of the parameters set by
        :meth:`set_curve_params`, or the robot's own)."""
        if not self.single:
            return self._curve_batch
        if self._curves is None:
            self._curves = self._curve_batch.row(0)
        return self._curves

    def set_curves(self, curves: GainCurves) -> None:
        """Give every robot the gain curves ``curves`` (the env does this every step for gain
        scheduling) as its parameter row; the next :meth:`act` uses them (robots with their
        own curves keep those)."""
        self._shared = CurveBatch.of(curves, self.n)
        self._use_curves()
        if self.single and self._own[0] is None:
            self._curves = curves

    def set_curve_params(self, params: np.ndarray) -> None:
        """Give each robot its own curve parameters: ``params`` (N, P) in real units, vector
        order of ``GainCurves.param_names()`` (rows of a :class:`CurveBatch` on the structure
        of the curves in use; the rows of robots with their own curves are kept for when they
        return to the shared structure)."""
        params = np.asarray(params, dtype=float)
        if params.shape != self._shared.params.shape:
            raise ValueError(f"set_curve_params: expected shape "
                             f"{self._shared.params.shape}, got {params.shape}")
        if np.array_equal(params, self._shared.params):
            return  # the curves in use already (a fixed-curve controller, every tick)
        self._shared = CurveBatch(self._shared.template, params)
        self._use_curves()

    def set_robot_curves(self, mask: np.ndarray, curves: GainCurves | None) -> None:
        """The robots of ``mask`` ((N,) bool) run ``curves``, of any structure (families,
        knots, ``d0``, taper), instead of their parameter rows, until this is called again;
        ``None`` returns them to their rows. Each robot evaluates its own curves exactly as a
        controller built with them does."""
        mask = np.asarray(mask, dtype=bool).reshape(self.n)
        if curves is not None and not isinstance(curves, GainCurves):
            raise TypeError(f"curves: must be GainCurves or None, got {type(curves).__name__}")
        for i in np.flatnonzero(mask).tolist():
            self._own[i] = curves
        self._use_curves()

    def set_robot_form(self, mask: np.ndarray, form: str | None) -> None:
        """The robots of ``mask`` ((N,) bool) use the field's ``form`` (``"patent"`` or
        ``"directional"``); ``None``: the configured ``avoidance.form``."""
        form = self.config.avoidance.form if form is None else check_form(form)
        self.forms[np.asarray(mask, dtype=bool).reshape(self.n)] = form

    def _use_curves(self) -> None:
        """The curves in use: the parameter rows, with each robot's own curves in place."""
        self._curve_batch = MixedCurveBatch.combine(self._shared, self._own)
        self._curves = None

    def reset(self, mask: np.ndarray | None = None, pose: np.ndarray | None = None) -> None:
        """Forget the person, zero the loops and set the odometry pose of the robots in
        ``mask`` (``(N,)`` bool; ``None`` = all); the others keep their state.

        Args:
            mask: which robots to reset.
            pose: (N, 3) or (3,) odometry pose (x [m], y [m], yaw [rad]); default the origin.

        ``following_enabled`` (start / stop) is an operator command, not an estimate: a reset
        keeps it. The last perception and command are forgotten (perceive before acting).
        """
        m = None if mask is None else np.asarray(mask, dtype=bool).reshape(self.n)
        self.odometry.reset(m, pose)
        self.follow.reset(m)
        for pid in (self.pid_x, self.pid_y, self.pid_rz):
            pid.reset(m)
        keep = np.zeros(self.n, dtype=bool) if m is None else ~m
        if mask is None:
            self._twist = np.zeros((self.n, 3))
            self._t_last = np.full(self.n, np.nan)
            self._person_z = np.full(self.n, np.nan)
        else:
            self._twist = np.where(keep[:, None], self._twist, 0.0)
            self._t_last = np.where(keep, self._t_last, np.nan)
            self._person_z = np.where(keep, self._person_z, np.nan)
        if mask is None:  # a partial reset keeps the other robots' last perception
            self.last_command: Command | None = None
            self.last_perception: Perception | None = None
            self.last_obstacle: ObstacleReading | None = None
            self._batch_perception: Perception | None = None

    def start(self, mask: np.ndarray | None = None) -> None:
        """Start following ([0060] function 1) for the robots in ``mask`` (``None`` = all)."""
        self.following_enabled = np.where(_mask(mask, self.n), True, self.following_enabled)

    def stop(self, mask: np.ndarray | None = None) -> None:
        """Stop following ([0060] function 1): ``p1 = 0`` and the position loops reset every
        tick until :meth:`start`; the avoidance offset still acts."""
        self.following_enabled = np.where(_mask(mask, self.n), False, self.following_enabled)

    # ---------------------------------------------------------------- the tick
    def step(self, obs: Readings) -> Command:
        """Run one control tick: ``act(perceive(obs))``.

        Args:
            obs: the sensor readings of this tick (robot frame; see ``readings.py``):
                unbatched in single-robot mode, batched (N robots) in batch mode.

        Returns:
            The wheel and head set-points with every intermediate (``p1``, ``p2``, ``p12``,
            ``d``, ``theta``) for logging and plotting.
        """
        return self.act(self.perceive(obs))

    def perceive(self, obs: Readings, mask: np.ndarray | None = None) -> Perception:
        """First half of a tick: what the readings say, independent of the curves and loops.

        Advances the clock (``dt`` from ``obs.t``) and the odometry (1005 feedback), carries
        the camera fix into the robot frame and updates the follow-path target (1001), then
        runs the obstacle detection (1002) with the smoothed person estimate as the person
        gate. Call it once per set of readings; :meth:`act` then makes the command.

        Args:
            obs: the sensor readings of this tick (unbatched in single-robot mode).
            mask: (N,) bool, batch mode only: only these robots perceive (a simulator that
                restarts some episodes mid-batch); the others' estimators are left as they
                were and their rows of the result are their last perception. ``None`` = all.

        Returns:
            The :class:`Perception` (unbatched in single-robot mode); also kept as
            ``last_perception`` (what ``act()`` uses).
        """
        if mask is not None:
            keep = ~np.asarray(mask, dtype=bool).reshape(self.n)
            if keep.any():
                return self._perceive_some(obs, keep)
        batch = self._as_batch(obs)
        cfg = self.config
        t = np.asarray(batch.t, dtype=float)
        t_last = self._t_last
        fresh_clock = np.isnan(t_last) | (t <= t_last)
        dt = np.where(fresh_clock, cfg.dt, np.maximum(t - np.where(fresh_clock, 0.0, t_last),
                                                      1e-6))
        self._t_last = t

        # 1005 feedback: kinematic synthesis of the encoder speeds, fused with the IMU
        pose = self.odometry.step(batch.wheel_speeds, batch.imu_yaw, dt)
        head_angles = np.asarray(batch.head_angles, dtype=float)
        head_yaw, head_pitch = head_angles[:, 0], head_angles[:, 1]

        # 1001: camera fix -> robot frame -> follow-path target pd = pr + p
        if batch.camera is None:
            fix = np.full((self.n, 3), np.nan)
        else:
            fix = camera_to_robot(batch.camera.point, cfg.robot.head, head_yaw, head_pitch)
        person_fix = fix[:, :2]
        self._person_z = np.where(np.isfinite(fix).all(axis=1), fix[:, 2], self._person_z)
        self.follow.update(t, pose, person_fix)
        person = self.follow.person_relative(pose)

        # 1002: nearest obstacle over the pooled sensors, the person estimate gated out
        avoidance = cfg.avoidance
        reading, points, points_d = detect_points(batch, cfg.robot.outline, avoidance.sensors,
                                                  person, avoidance.person_gate)
        perception = Perception(
            t=t, dt=dt, pose=pose, twist=self.odometry.twist, person_fix=person_fix,
            person=person, person_visible=np.isfinite(person).all(axis=1),
            person_z=self._person_z, obstacle=reading, head_yaw=head_yaw, head_pitch=head_pitch,
            points=points, points_d=points_d, observation=batch)
        self._batch_perception = perception
        if self.single:
            perception = perception.row(0, observation=obs)
        self.last_perception = perception
        self.last_obstacle = perception.obstacle
        return perception

    def _estimators(self) -> list[tuple[Any, str]]:
        """The per-robot state that :meth:`perceive` advances: ``(owner, attribute)``."""
        return [(self, "_t_last"), (self, "_person_z"), (self.odometry, "pose"),
                (self.odometry, "twist"), (self.odometry, "_imu_offset"),
                *((self.follow, name) for name in self.follow.STATE)]

    def _perceive_some(self, obs: Readings, keep: np.ndarray) -> Perception:
        """:meth:`perceive` of the robots outside ``keep``; the robots of ``keep`` keep their
        estimator state and their last perception."""
        if self.single:
            raise ValueError("perceive(mask=...): batch mode only (n_robots=N)")
        before = [(owner, name, np.copy(getattr(owner, name)))
                  for owner, name in self._estimators()]
        previous = self._batch_perception
        perception = self.perceive(obs)
        for owner, name, old in before:
            new = getattr(owner, name)
            setattr(owner, name, np.where(keep.reshape((-1,) + (1,) * (new.ndim - 1)), old,
                                          new))
        if previous is not None:
            perception = perception.merged(previous, keep)
        self._batch_perception = self.last_perception = perception
        self.last_obstacle = perception.obstacle
        return perception

    def act(self, perception: Perception | None = None) -> Command:
        """Second half of a tick: set-point (1001), avoidance (1003), synthesis (1004), loops
        and head (1005).

        Uses the curves set *now* (so ``set_curves`` between :meth:`perceive` and ``act``
        takes effect this tick) and advances the position loops, the twist limiter and the
        head loop by ``perception.dt``: call it once per perception.

        Args:
            perception: from :meth:`perceive`; ``None`` takes the last one.

        Returns:
            The command (unbatched in single-robot mode; also ``last_command``).

        Raises:
            RuntimeError: no perception given and none since construction or ``reset()``.
        """
        if perception is None:
            perception = self.last_perception
            if perception is None:
                raise RuntimeError("PatentController.act(): no perception to act on; call "
                                   "perceive(obs) first (or step(obs)); reset() forgets the "
                                   "last one")
        single = perception
        if self.single:
            if perception is self.last_perception and self._batch_perception is not None:
                perception = self._batch_perception
            else:
                perception = perception.batched()
        cfg = self.config
        reading = perception.obstacle
        enabled = self.following_enabled

        # 1001: follow set-point p1 relative to the robot ([0061]-[0063]); a stopped robot
        # has none ([0060])
        p1, following = self.follow.setpoint_of(perception.person, perception.pose)
        p1 = np.where(enabled[:, None], p1, 0.0)
        following = following & enabled

        # 1003: avoidance offset p2 ([0081]: on for d <= d0), 1004: p12 = p1 + p2 ([0089])
        avoiding = self.law.active(self, reading.d) & cfg.avoidance.enabled
        if self._legacy_hook:
            person = single.person if bool(single.person_visible) else None
            p2 = np.asarray(self.avoidance_offset(single.observation, single.obstacle, person),
                            dtype=float)[None]
        else:
            p2 = self.avoidance_offset(perception)
        p12 = synthesize(p1, p2)

        # 1005: position loops -> twist limits -> kinematic decomposition -> wheels; head
        twist, wheels, head_targets = self._motion(p12, following, perception)
        command = Command(
            wheel_speeds=wheels, body_velocity=twist, head_targets=head_targets,
            p1=p1, p2=p2, p12=p12, d=np.asarray(reading.d, dtype=float),
            theta=np.asarray(reading.theta, dtype=float), avoiding=avoiding,
            person_visible=np.asarray(perception.person_visible, dtype=bool),
            following=following, pose=perception.pose.copy())
        if self.single:
            command = command.row(0)
        self.last_command = command
        return command

    # ------------------------------------------------------------------ parts
    def _motion(self, p12: np.ndarray, following: np.ndarray, perception: Perception
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Module 1005 of one tick ([0092]-[0116]): the compiled tick (``motion_native``)
        when it is on and stands for this controller's numpy path (:meth:`_motion_native`),
        else :meth:`_motion_numpy`; the same numbers either way.

        Returns:
            ``(twist (N, 3), wheel_speeds (N, n_wheels), head_targets (N, 2))``.
        """
        kernel = _MOTION.active
        if kernel is not None:
            compiled = self._motion_native(kernel, p12, following, perception)
            if compiled is not None:
                return compiled
        return self._motion_numpy(p12, following, perception)

    def _motion_numpy(self, p12: np.ndarray, following: np.ndarray, perception: Perception
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Module 1005 in numpy, the reference: position loops on ``p12`` (N, 2) [m, m or
        rad] (:meth:`_position_loops`) -> speed and acceleration limits ([0096]) ->
        kinematic decomposition ([0097]) -> wheel speed set-points [rad/s] under the wheel
        limit; the head loop (:meth:`_head_targets`). Advances the loops and the twist sent
        by ``perception.dt``.

        Returns:
            ``(twist (N, 3), wheel_speeds (N, n_wheels), head_targets (N, 2))``: body twists
            (vx [m/s], vy [m/s], wz [rad/s], robot frame), wheel angular speeds and head
            joint set-points (yaw, pitch) [rad].
        """
        dt = perception.dt
        twist = limit_twist(self._position_loops(p12, following, perception.person, dt),
                            self._twist, self._v_max, self._a_max, dt)
        self._twist = twist
        wheels = saturate_wheels(self.kinematics.inverse(twist),
                                 self.config.robot.base.max_wheel_speed)
        return twist, wheels, self._head_targets(perception)

    def _motion_native(self, kernel: ModuleType, p12: np.ndarray, following: np.ndarray,
                       perception: Perception
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """:meth:`_motion_numpy` as one call of the compiled ``kernel`` for all N robots, bit
        for bit: the PID states are updated in place, the twist sent is replaced as numpy
        replaces it.

        Returns:
            What :meth:`_motion_numpy` returns, or None (nothing changed) where the numpy path
            must run: a part the kernel stands for has its own code (a subclass overriding
            :meth:`_position_loops`, :meth:`_loop_twist`, :meth:`_head_targets` or a step of
            the PIDs, the head or the kinematics), or an input is not an array it takes
            (another dtype, shape or layout).

        Raises:
            ValueError: a ``perception.dt`` is not > 0 (as the numpy path; nothing changed).
        """
        params = self._motion_params()
        if params is None:
            return None
        n = self.n
        twist = np.empty((n, 3))
        wheels = np.empty((n, self.kinematics.n_wheels))
        head = np.empty((n, 2))
        x, y, rz = self.pid_x, self.pid_y, self.pid_rz
        try:
            kernel.tick(params, self.kinematics._matrix_t, self._v_max, self._a_max, p12,
                        following, self.following_enabled, perception.person,
                        perception.person_z, perception.head_yaw, perception.head_pitch,
                        perception.dt, self._twist,
                        x.integral, x.derivative, x._prev_error, x._has_prev,
                        y.integral, y.derivative, y._prev_error, y._has_prev,
                        rz.integral, rz.derivative, rz._prev_error, rz._has_prev,
                        twist, wheels, head)
        except TypeError:  # an input outside the kernel's arrays (nothing was written)
            return None
        self._twist = twist
        return twist, wheels, head

    def _motion_params(self) -> np.ndarray | None:
        """The parameters of the compiled module 1005, in the layout of ``motion_native.c``,
        packed from the objects the numpy path reads (packed again when one of them is
        replaced); None when a part it stands for has its own code."""
        pids = (self.pid_x, self.pid_y, self.pid_rz)
        key = (type(self), self.config, self._omni, self.kinematics, self.head, self.head.head,
               self.head.kp, *pids, *(pid.config for pid in pids))
        if key != self._motion_key:
            self._motion_key = key
            self._motion_pack = self._pack_motion()
        return self._motion_pack

    def _pack_motion(self) -> np.ndarray | None:
        """:meth:`_motion_params` computed now."""
        cls = type(self)
        own = any(getattr(cls, name) is not getattr(PatentController, name)
                  for name in ("_position_loops", "_loop_twist", "_head_targets"))
        own |= any(type(pid).step is not PID.step or type(pid).reset is not PID.reset
                   for pid in (self.pid_x, self.pid_y, self.pid_rz))
        own |= (type(self.head).step is not HeadController.step
                or type(self.head)._joint is not HeadController._joint
                or type(self.kinematics).inverse is not Kinematics.inverse)
        if own:
            return None
        cfg = self.config
        motion, targets, head = cfg.motion, cfg.robot.head, self.head.head
        gains = [getattr(pid.config, name) for pid in (self.pid_x, self.pid_y, self.pid_rz)
                 for name in ("kp", "ki", "kd", "out_limit", "i_limit", "d_filter_tau")]
        return np.array([self._omni, motion.face_person, motion.heading_gate,
                         cfg.robot.base.max_wheel_speed, *gains,
                         targets.dof, targets.pitch_rule == "patent", *targets.pivot,
                         head.dof, self.head.kp, head.max_rate, head.fixed_pitch,
                         *head.yaw_limits, *head.pitch_limits], dtype=float)

    def avoidance_offset(self, perception: Perception) -> np.ndarray:
        """Module 1003: the offsets ``p2`` (N, 2) in the base DOFs from this tick's
        (batched) perception: the configured ``avoidance.law`` (:data:`AVOIDANCE_LAWS`),
        zero where it is off (``d > d0`` for the patent's field, [0081]) or avoidance is
        disabled.

        A subclass may put another law here and keep everything else of the controller.
        """
        active = self.law.active(self, perception.obstacle.d) & self.config.avoidance.enabled
        if not active.any():
            return np.zeros((self.n, 2))
        return np.where(active[:, None], self.law.offset(self, perception), 0.0)

    def _position_loops(self, p12: np.ndarray, following: np.ndarray, person: np.ndarray,
                        dt: np.ndarray) -> np.ndarray:
        """One PID per DOF on the set-point error (= ``p12`` in the robot frame) -> (N, 3)
        twist."""
        # No follow target ([0063]: inside Ds, the person lost, or following stopped): the
        # translation loops restart from rest so no integral keeps the base creeping on;
        # only the avoidance offset (if any) acts, through P. They are reset before and after
        # the step, so the tick a target appears again is the loop's first from rest (no
        # derivative of the jump from the resting error).
        rest = ~following
        stopped = ~self.following_enabled
        twist = self._loop_twist(p12, person, dt, rest, stopped)
        self.pid_x.reset(rest)
        self.pid_y.reset(rest)
        self.pid_rz.reset(stopped)
        return twist

    def _loop_twist(self, p12: np.ndarray, person: np.ndarray, dt: np.ndarray,
                    rest: np.ndarray, stopped: np.ndarray) -> np.ndarray:
        """The PID step of :meth:`_position_loops` from loops reset where ``rest`` (X, Y)
        and ``stopped`` (Rz)."""
        self.pid_x.reset(rest)
        self.pid_y.reset(rest)
        self.pid_rz.reset(stopped)
        motion = self.config.motion
        twist = np.zeros((self.n, 3))
        if self._omni:
            twist[:, 0] = self.pid_x.step(p12[:, 0], dt)
            twist[:, 1] = self.pid_y.step(p12[:, 1], dt)
            if motion.face_person:
                # not in Example 1 [0102] (which does not turn the omni base): an option
                face = np.isfinite(person).all(axis=1) & self.following_enabled
                bearing = np.arctan2(np.where(face, person[:, 1], 0.0),
                                     np.where(face, person[:, 0], 1.0))
                twist[:, 2] = np.where(face, self.pid_rz.step(bearing, dt), 0.0)
                self.pid_rz.reset(~face)
            return twist
        # p12_rz = p1_rz + f_rz is a heading set-point: p1_rz is in (-pi, pi] and f_rz grows
        # like 1/d, so saturate (never wrap, which would flip the turn) at +-pi.
        e_rz = np.minimum(np.maximum(p12[:, 1], -math.pi), math.pi)
        vx = self.pid_x.step(p12[:, 0], dt)
        if motion.heading_gate:  # turn toward the set-point before driving forward
            vx = np.where(vx > 0.0, vx * np.maximum(np.cos(e_rz), 0.0), vx)
        twist[:, 0] = vx
        twist[:, 2] = self.pid_rz.step(e_rz, dt)
        return twist

    def _head_targets(self, perception: Perception) -> np.ndarray:
        """Head loop ([0108]-[0116]): yaw on ``atan2(Y, X)`` [0110], pitch on the person's
        height (``robot.head.pitch_rule``, [0115]); a joint holds without a person."""
        head = self.config.robot.head
        yaw, pitch = perception.head_yaw, perception.head_pitch
        person = perception.person
        known = np.isfinite(person).all(axis=1)
        X = np.where(known, person[:, 0], 1.0)
        Y = np.where(known, person[:, 1], 0.0)
        # bearing from the head pivot, not the base centre (they differ on some robots)
        bx, by, bz = head.pivot
        yaw_target = np.where(known, np.arctan2(Y - by, X - bx), yaw)
        pitch_target = pitch
        if head.dof == 2:
            z = perception.person_z
            has_z = known & np.isfinite(z)
            z = np.where(has_z, z, bz + 1.0)
            if head.pitch_rule == "patent":  # [0115] Ry = arctan(X / Z), literally
                rule = np.arctan2(X, z)  # = arctan(X / Z) for Z > 0, and defined at Z = 0
            else:
                horizontal = np.maximum(np.hypot(X - bx, Y - by), 1e-3)
                rule = np.arctan2(z - bz, horizontal)
            pitch_target = np.where(has_z, rule, pitch)
        return self.head.step(yaw_target, pitch_target, yaw, pitch, perception.dt)

    def _as_batch(self, obs: Readings) -> Readings:
        """The readings as a batch of ``n`` robots (single-robot mode stacks one)."""
        if self.single:
            if is_batch(obs):
                raise ValueError("single-robot PatentController: expects unbatched readings "
                                 "(build it with n_robots=N for a batch)")
            return stack([obs])
        if not is_batch(obs) or np.shape(obs.t) != (self.n,):
            raise ValueError(f"PatentController(n_robots={self.n}): expects readings batched "
                             f"over {self.n} robots (readings.stack), got t of shape "
                             f"{np.shape(obs.t)}")
        return obs


def _mask(mask: np.ndarray | None, n: int) -> np.ndarray:
    """``mask`` as an (n,) bool array; ``None`` = all."""
    return np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool).reshape(n)


# --------------------------------------------------- the compiled module 1005 (motion_native)
_MOTION_ABI = 1
"""Version of the ``tick`` call and its parameter layout; the extension must report the same
(``ABI``)."""


def _check_perception(n: int, rng: np.random.Generator) -> Perception:
    """A hand-made perception of ``n`` robots for the import check: a person (and a height)
    unknown to some, the head angles strided as ``perceive`` gives them."""
    person = rng.uniform(-3.0, 4.0, (n, 2))
    person[1] = np.nan
    person[3, 0] = np.inf
    person_z = rng.uniform(0.5, 2.0, n)
    person_z[4] = np.nan
    head = rng.uniform(-2.0, 2.0, (n, 2))
    obstacle = ObstacleReading(d=np.full(n, np.inf), theta=np.full(n, np.nan),
                               r=np.full((n, 2), np.nan), point=np.full((n, 2), np.nan))
    return Perception(t=np.zeros(n), dt=rng.uniform(0.01, 0.1, n), pose=np.zeros((n, 3)),
                      twist=np.zeros((n, 3)), person_fix=person, person=person,
                      person_visible=np.isfinite(person).all(axis=1), person_z=person_z,
                      obstacle=obstacle, head_yaw=head[:, 0], head_pitch=head[:, 1],
                      points=np.zeros((n, 0, 2)), points_d=np.zeros((n, 0)),
                      observation=None)


def _tick_numbers(out: tuple[np.ndarray, ...], ctrl: PatentController) -> np.ndarray:
    """A module 1005 tick's outputs and the loop states after it, as one float64 vector."""
    loops = (getattr(pid, name) for pid in (ctrl.pid_x, ctrl.pid_y, ctrl.pid_rz)
             for name in ("integral", "derivative", "_prev_error", "_has_prev"))
    return np.concatenate([np.asarray(a, dtype=float).ravel() for a in (*out, *loops)])


def _motion_problem(extension: ModuleType) -> str | None:
    """Why the compiled module 1005 cannot be used (a stale build, this CPU's numpy cos or
    arctan2 not the C library's: :class:`~follow_env.native.Unsupported`, or other numbers than
    the numpy path on a few hand-made ticks), or None."""
    abi = getattr(extension, "ABI", None)
    if abi != _MOTION_ABI:
        return (f"follow_env.controller.motion_native is stale (ABI {abi}, need "
                f"{_MOTION_ABI}); rebuild it with pip install -e .")
    differs = libm_differs(("cos", "arctan2"))  # the tick calls cos, atan2 (and hypot)
    if differs is not None:
        return Unsupported(f"follow_env.controller.motion_native is not used on this CPU: "
                           f"numpy's float64 {differs} is not the C library's, which it calls")
    base = ControllerConfig()
    robot = base.robot
    differential = replace(base, robot=replace(robot, head=HeadConfig(
        dof=2, pivot=(0.05, -0.02, 1.1))))
    omni = replace(base, robot=replace(
        robot, base=replace(robot.base, kind="mecanum"),
        head=HeadConfig(dof=2, pitch_rule="patent", pivot=(0.03, 0.01, 1.0))),
        motion=replace(base.motion, pid_rz=PIDConfig(kp=2.5, ki=0.4, kd=0.2, out_limit=2.0)))
    n = 8
    for config in (differential, omni):
        rng = np.random.default_rng(8)
        compiled, reference = (PatentController(config, n_robots=n) for _ in range(2))
        for ctrl in (compiled, reference):
            ctrl.stop(np.arange(n) == 5)
        for _ in range(3):
            perception = _check_perception(n, rng)
            p12 = rng.uniform(-4.0, 4.0, (n, 2))
            p12[6] = np.nan
            following = rng.uniform(size=n) < 0.75
            try:
                got = compiled._motion_native(extension, p12, following, perception)
            except Exception as error:  # a broken build: the numpy path is used
                return f"follow_env.controller.motion_native fails its check: {error!r}"
            want = reference._motion_numpy(p12, following, perception)
            if got is None or not same_numbers(_tick_numbers(got, compiled),
                                                _tick_numbers(want, reference)):
                return ("follow_env.controller.motion_native computes other numbers than the "
                        "numpy module 1005 (a C library whose cos, atan2 or hypot are not "
                        "numpy's?)")
    return None


_MOTION_EXTENSION = load_extension("follow_env.controller.motion_native", _motion_problem,
                                   "running module 1005 in numpy")
MOTION_NATIVE: bool = _MOTION_EXTENSION is not None
"""True when the compiled module 1005 ``follow_env.controller.motion_native`` loaded (and is
used by default)."""

_MOTION = Switch(_MOTION_EXTENSION, "follow_env.controller.motion_native")  # .active: the tick
use_native_motion = _MOTION.use
"""``with use_native_motion(False):`` module 1005 in numpy inside the block (``True``: the
compiled tick; RuntimeError when it is not loaded)."""
