"""Module 1005, "motion control": position loops, kinematics, wheel loops, odometry, head.

Patent [0094]-[0098] (Fig. 4) splits motion control into three parts:

1. the **position-loop controller**: one axis controller per base DOF (a PID, [0095]-[0096]),
   whose set-point is ``p12`` and whose output is a body velocity, followed by the
   **kinematic decomposition** of the body velocity into wheel speeds ([0097]; 4-wheel
   mecanum and 3-wheel omni [0102], 2-wheel differential [0107]);
2. the **drive modules**: one wheel velocity loop per wheel with motor-encoder feedback
   ([0096], modules 621-624);
3. the **position feedback**: sensor acquisition (wheel encoders and the body IMU) and the
   **kinematic synthesis** that turns them into the body position and attitude ([0097],
   modules 631-632, fused with the IMU "for a more stable pose" [0107]).

The head has 0, 1 (yaw, Rz) or 2 (yaw and pitch, Rz and Ry) joints, each a position loop on
the follow angle ([0110], [0115]).

Batching (``docs/batching.md``): every state and every argument may carry a leading robot
axis ``(N, ...)``; :class:`PID`, :class:`Odometry` and :class:`HeadController` take ``n``
(``None`` = one robot, state of shape ``()``, which is the same code on 0-d arrays). Each
formula is written once with numpy ufuncs (``np.minimum`` / ``np.maximum`` for the limits).
``PatentController`` may run a tick's position loops, twist limits, decomposition and head
loop as one compiled call (``follow_env/controller/motion_native.c``) doing the same
arithmetic in the same order; the functions here stay the reference.

Conventions: body twist ``(vx [m/s], vy [m/s], wz [rad/s])`` in the robot frame (X forward,
Y left, Z up); wheel speeds are wheel angular speeds [rad/s], positive when the wheel drives
its contact point forward (differential, mecanum) or counter-clockwise around the centre
(omni). Pure numpy and the standard library, so the same code runs on a robot.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from follow_env.config import choice, require
from follow_env.controller.robot import BaseConfig, HeadConfig

__all__ = [
    "KINEMATICS",
    "PID",
    "Differential",
    "HeadController",
    "Kinematics",
    "Mecanum",
    "Odometry",
    "OdometryConfig",
    "OmniThree",
    "PIDConfig",
    "limit_twist",
    "make_kinematics",
    "saturate_wheels",
]

_TWO_PI = 2.0 * math.pi


def _wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi) [rad] (any shape)."""
    return (angle + math.pi) % _TWO_PI - math.pi


def _check_dt(dt: np.ndarray | float) -> None:
    """Raise ``ValueError`` unless every ``dt`` [s] is > 0 (nan included)."""
    if not np.greater(dt, 0.0).all():  # an array or a numpy bool: both have all()
        raise ValueError(f"dt: must be > 0 [s], got {dt}")


def _state(n: int | None) -> np.ndarray:
    """A zero state: shape ``()`` for one robot (``n is None``), else ``(n,)``."""
    if n is None:
        return np.zeros(())
    require(n >= 1, "n", f"must be >= 1, got {n}")
    return np.zeros(n)


def _where(mask: np.ndarray | None, new: np.ndarray | float, old: np.ndarray) -> np.ndarray:
    """``new`` where ``mask`` (broadcast over trailing axes), else ``old``; ``None`` = all."""
    if mask is None:
        return np.broadcast_to(np.asarray(new, dtype=float), old.shape).copy()
    mask = np.asarray(mask, dtype=bool)
    mask = mask.reshape(mask.shape + (1,) * (old.ndim - mask.ndim))
    return np.where(mask, new, old)


# --------------------------------------------------------------------------------------------
# Position loop (patent [0095]-[0096], modules 611/612)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PIDConfig:
    """Gains and limits of one axis controller.

    Attributes:
        kp: proportional gain [output unit / error unit], >= 0.
        ki: integral gain [output unit / (error unit * s)], >= 0.
        kd: derivative gain [output unit * s / error unit], >= 0.
        out_limit: symmetric limit on the output ``|u| <= out_limit``, > 0 (``inf`` = none).
        i_limit: limit on the integral term ``|ki * integral(e dt)| <= i_limit``, >= 0.
        d_filter_tau: time constant of the first-order filter on the derivative [s], >= 0
            (0 = unfiltered).
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    out_limit: float = math.inf
    i_limit: float = math.inf
    d_filter_tau: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, name,
                    f"must be a finite number >= 0, got {value}")
        require(self.out_limit > 0.0, "out_limit", f"must be > 0, got {self.out_limit}")
        require(self.i_limit >= 0.0, "i_limit", f"must be >= 0, got {self.i_limit}")
        require(math.isfinite(self.d_filter_tau) and self.d_filter_tau >= 0.0, "d_filter_tau",
                f"must be >= 0 [s], got {self.d_filter_tau}")


class PID:
    """Discrete PID with output saturation, integral limit and clamping anti-windup, for one
    loop per robot of a batch.

    ``u = kp * e + I + D``, with ``I += ki * e * dt`` (clamped to ``±i_limit``) and
    ``D = kd * de/dt`` passed through a first-order low-pass of time constant
    ``d_filter_tau``. The first step after construction or :meth:`reset` has no derivative
    (no previous error, so no derivative kick). Anti-windup by clamping: the integral grows
    only until ``P + I + D`` reaches ``±out_limit`` and is frozen while the output is
    saturated in the direction of the error, so it never grows while saturated and the
    output still settles exactly on the limit.

    Args:
        config: gains and limits (shared by every robot).
        n: number of robots (state ``(n,)``); ``None`` = one loop (state of shape ``()``).

    Attributes:
        integral: current integral terms ``I`` [output unit], ``(n,)`` or ``()``.
        derivative: current (filtered) derivative terms ``D`` [output unit].

    :meth:`step` and :meth:`reset` replace the state arrays; the controller's compiled module
    1005 (``PatentController._motion``) writes them in place: copy one to keep its values.
    """

    def __init__(self, config: PIDConfig, n: int | None = None) -> None:
        self.config = config
        self.n = n
        self.integral = _state(n)
        self.derivative = _state(n)
        self._prev_error = _state(n)
        self._has_prev = np.zeros(self.integral.shape, dtype=bool)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Clear the integral, the derivative filter and the previous error of the loops in
        ``mask`` (``(n,)`` bool; ``None`` = all)."""
        if mask is not None and not np.any(mask):
            return  # no loop to clear (most ticks of a batch)
        self.integral = _where(mask, 0.0, self.integral)
        self.derivative = _where(mask, 0.0, self.derivative)
        self._prev_error = _where(mask, 0.0, self._prev_error)
        self._has_prev = _where(mask, False, self._has_prev).astype(bool)

    def step(self, error: np.ndarray | float, dt: np.ndarray | float) -> np.ndarray:
        """Advance the loops by one tick.

        Args:
            error: set-point minus feedback [error unit], ``(n,)`` (or a scalar for one loop).
            dt: time since the previous step [s], > 0, scalar or ``(n,)``.

        Returns:
            The saturated outputs ``u``, ``|u| <= out_limit``, shape of the state.
        """
        _check_dt(dt)
        cfg = self.config
        error = np.asarray(error, dtype=float)
        if cfg.kd > 0.0:
            raw = cfg.kd * (error - self._prev_error) / dt
            if cfg.d_filter_tau > 0.0:
                alpha = dt / (cfg.d_filter_tau + dt)
                new = self.derivative + alpha * (raw - self.derivative)
            else:
                new = raw
            self.derivative = np.where(self._has_prev, new, self.derivative)
        self._prev_error = error + np.zeros_like(self._prev_error)
        self._has_prev = np.ones_like(self._has_prev)
        proportional = cfg.kp * error
        out_limit = cfg.out_limit
        integral = self.integral
        derivative = self.derivative
        # Clamping anti-windup: integrate at most up to the output limit; an integral already
        # beyond it (P or D grew) is held, never pushed further out.
        headroom_hi = np.maximum(integral, out_limit - proportional - derivative)
        headroom_lo = np.minimum(integral, -out_limit - proportional - derivative)
        v = np.minimum(np.maximum(integral + cfg.ki * error * dt, headroom_lo), headroom_hi)
        self.integral = v = np.minimum(np.maximum(v, -cfg.i_limit), cfg.i_limit)
        u = proportional + v + derivative
        return np.minimum(np.maximum(u, -out_limit), out_limit)


def limit_twist(v_cmd: np.ndarray, v_prev: np.ndarray, v_max: np.ndarray,
                a_max: np.ndarray, dt: np.ndarray | float) -> np.ndarray:
    """Acceleration then speed limit of body twists, axis by axis.

    Args:
        v_cmd: (N, 3) (or (3,)) commanded twists (vx [m/s], vy [m/s], wz [rad/s]), robot
            frame.
        v_prev: (N, 3) twists sent the previous tick.
        v_max: (3,) speed limits (> 0) [m/s, m/s, rad/s].
        a_max: (3,) acceleration limits (> 0) [m/s^2, m/s^2, rad/s^2].
        dt: control period [s], > 0: a scalar or (N,).

    Returns:
        (N, 3) twists with ``|v - v_prev| <= a_max * dt`` and then ``|v| <= v_max``.
    """
    _check_dt(dt)
    v_prev = np.asarray(v_prev, dtype=float)
    v_max = np.asarray(v_max, dtype=float)
    step = np.asarray(a_max, dtype=float) * np.expand_dims(np.asarray(dt, dtype=float), -1)
    dv = np.minimum(np.maximum(np.asarray(v_cmd, dtype=float) - v_prev, -step), step)
    return np.minimum(np.maximum(v_prev + dv, -v_max), v_max)


# --------------------------------------------------------------------------------------------
# Kinematic decomposition / synthesis (patent [0097], [0102], [0107], module 613 / 632)
# --------------------------------------------------------------------------------------------


class Kinematics(ABC):
    """Linear map between the body twist (vx, vy, wz) and the n wheel angular speeds.

    A subclass stores its dimensions, then calls ``super().__init__()``, which builds the
    (n, 3) wheel matrix ``J`` (``wheels = J @ twist``) from :meth:`_build_matrix` and the
    forward map as its least-squares inverse ``pinv(J)``; for a differential base, whose
    ``vy`` column is zero, the forward map returns ``vy = 0``. Both maps act on the last axis,
    so any leading (robot) axes pass through.

    Attributes:
        n_wheels: number of wheels ``n``.
    """

    n_wheels: int

    def __init__(self) -> None:
        self._matrix = np.asarray(self._build_matrix(), dtype=float)
        self._forward = np.linalg.pinv(self._matrix)
        self._matrix_t = np.ascontiguousarray(self._matrix.T)
        self._forward_t = np.ascontiguousarray(self._forward.T)
        self.n_wheels = self._matrix.shape[0]

    @abstractmethod
    def _build_matrix(self) -> np.ndarray:
        """The (n_wheels, 3) wheel matrix ``J`` from the stored dimensions [1/m, 1, 1]."""

    def inverse(self, twist: np.ndarray) -> np.ndarray:
        """Kinematic decomposition: body twists -> wheel speeds.

        Args:
            twist: (..., 3) (vx [m/s], vy [m/s], wz [rad/s]), robot frame.

        Returns:
            (..., n_wheels) wheel angular speeds [rad/s].
        """
        return _rows_times(np.asarray(twist, dtype=float), self._matrix_t)

    def forward(self, wheel_speeds: np.ndarray) -> np.ndarray:
        """Kinematic synthesis: wheel speeds -> body twists (least squares).

        Args:
            wheel_speeds: (..., n_wheels) wheel angular speeds [rad/s].

        Returns:
            (..., 3) (vx [m/s], vy [m/s], wz [rad/s]), robot frame.
        """
        return _rows_times(np.asarray(wheel_speeds, dtype=float), self._forward_t)

    def wheel_matrix(self) -> np.ndarray:
        """The (n_wheels, 3) matrix ``J`` with ``inverse(twist) == J @ twist``."""
        return self._matrix.copy()


def _rows_times(x: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``x @ matrix`` for ``x`` (..., k), ``matrix`` (k, m), summed in the fixed order
    ``j = 0..k-1``: a row's result does not depend on how many rows there are (a BLAS product
    may pick another kernel, and so another rounding, for another batch size)."""
    terms = x[..., :, None] * matrix  # (..., k, m): term j is x_j * matrix[j]
    out = terms[..., 0, :]
    for j in range(1, matrix.shape[0]):
        out = out + terms[..., j, :]
    return out


class Differential(Kinematics):
    """Two-wheel differential drive, wheels ``[left, right]`` (patent [0103]-[0107]).

    ``omega_left = (vx - wz * b / 2) / r``, ``omega_right = (vx + wz * b / 2) / r``; the
    base cannot move sideways, so ``vy`` is ignored by :meth:`inverse` and ``forward`` returns
    ``vy = 0``.

    Args:
        wheel_radius: ``r`` [m], > 0.
        track_width: distance ``b`` between the wheels [m], > 0.
    """

    def __init__(self, wheel_radius: float, track_width: float) -> None:
        require(wheel_radius > 0.0, "wheel_radius", f"must be > 0 [m], got {wheel_radius}")
        require(track_width > 0.0, "track_width", f"must be > 0 [m], got {track_width}")
        self.wheel_radius = wheel_radius
        self.track_width = track_width
        super().__init__()

    def _build_matrix(self) -> np.ndarray:
        half = 0.5 * self.track_width
        return np.array([[1.0, 0.0, -half],
                         [1.0, 0.0, half]]) / self.wheel_radius


class Mecanum(Kinematics):
    """Four mecanum wheels ``[FL, FR, RL, RR]``, rollers at 45° (patent [0100]-[0102]).

    X-configuration: a pure sideways move to the left (+vy) turns FL and RR backwards and FR
    and RL forwards. With ``l = lx + ly``::

        omega_FL = (vx - vy - l wz) / r      omega_FR = (vx + vy + l wz) / r
        omega_RL = (vx + vy - l wz) / r      omega_RR = (vx - vy + l wz) / r

    Args:
        wheel_radius: ``r`` [m], > 0.
        half_length: ``lx``, half the wheelbase along X [m], > 0.
        half_width: ``ly``, half the track along Y [m], > 0.
    """

    def __init__(self, wheel_radius: float, half_length: float, half_width: float) -> None:
        require(wheel_radius > 0.0, "wheel_radius", f"must be > 0 [m], got {wheel_radius}")
        require(half_length > 0.0, "half_length", f"must be > 0 [m], got {half_length}")
        require(half_width > 0.0, "half_width", f"must be > 0 [m], got {half_width}")
        self.wheel_radius = wheel_radius
        self.half_length = half_length
        self.half_width = half_width
        super().__init__()

    def _build_matrix(self) -> np.ndarray:
        lever = self.half_length + self.half_width
        return np.array([[1.0, -1.0, -lever],
                         [1.0, 1.0, lever],
                         [1.0, 1.0, -lever],
                         [1.0, -1.0, lever]]) / self.wheel_radius


class OmniThree(Kinematics):
    """Omni wheels on a circle, driving tangentially (patent [0100]-[0102]: 3-wheel omni).

    Wheel ``i`` sits at ``R (cos a_i, sin a_i)`` and drives along the counter-clockwise
    tangent ``(-sin a_i, cos a_i)``, so
    ``omega_i = (-sin a_i * vx + cos a_i * vy + R * wz) / r``.

    Args:
        wheel_radius: ``r`` [m], > 0.
        omni_radius: ``R``, distance of each wheel from the centre [m], > 0.
        angles: wheel angles ``a_i`` from +X, counter-clockwise [rad]; at least 3, and
            spread so that the twist is observable (the matrix has rank 3).
    """

    def __init__(self, wheel_radius: float, omni_radius: float,
                 angles: Sequence[float] = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)
                 ) -> None:
        require(wheel_radius > 0.0, "wheel_radius", f"must be > 0 [m], got {wheel_radius}")
        require(omni_radius > 0.0, "omni_radius", f"must be > 0 [m], got {omni_radius}")
        a = np.asarray(angles, dtype=float)
        require(a.ndim == 1 and a.size >= 3, "angles",
                f"must list at least 3 wheel angles [rad], got {tuple(angles)}")
        self.wheel_radius = wheel_radius
        self.omni_radius = omni_radius
        self.angles = tuple(float(x) for x in a)
        super().__init__()
        require(np.linalg.matrix_rank(self._matrix) == 3, "angles",
                f"wheel directions must span the plane and rotation, got {self.angles}")

    def _build_matrix(self) -> np.ndarray:
        a = np.asarray(self.angles)
        return np.column_stack([-np.sin(a), np.cos(a),
                                np.full_like(a, self.omni_radius)]) / self.wheel_radius


KINEMATICS: dict[str, Callable[[BaseConfig], Kinematics]] = {
    "differential": lambda base: Differential(base.wheel_radius, base.track_width),
    "mecanum": lambda base: Mecanum(base.wheel_radius, base.half_length, base.half_width),
    "omni3": lambda base: OmniThree(base.wheel_radius, base.omni_radius),
}


def make_kinematics(base: BaseConfig) -> Kinematics:
    """Kinematics of ``base.kind`` built from its dimensions.

    Raises:
        ConfigError: ``base.kind`` is not one of :data:`KINEMATICS`.
    """
    return KINEMATICS[choice(base.kind, "kind", KINEMATICS)](base)



def saturate_wheels(wheel_speeds: np.ndarray, max_wheel_speed: float) -> np.ndarray:
    """Scale each robot's wheel speeds down by one common factor so none exceeds the limit.

    Scaling every wheel together keeps the direction of the body twist (the map is linear),
    only slowing it, instead of clipping wheels one by one, which would bend the path. A
    ``nan`` wheel leaves its robot's wheels unscaled (the nan propagates).

    Args:
        wheel_speeds: (..., n) wheel angular speeds [rad/s] (a leading robot axis passes
            through: one factor per robot).
        max_wheel_speed: limit on ``|omega|`` [rad/s], > 0.

    Returns:
        (..., n) new array with ``max |omega| <= max_wheel_speed`` per robot.
    """
    wheel_speeds = np.asarray(wheel_speeds, dtype=float)
    peak = np.max(np.abs(wheel_speeds), axis=-1, keepdims=True, initial=0.0)
    over = peak > max_wheel_speed
    scale = np.where(over, max_wheel_speed / np.where(over, peak, 1.0), 1.0)
    return wheel_speeds * scale


# --------------------------------------------------------------------------------------------
# Kinematic synthesis: odometry fused with the IMU (patent [0097], [0102], [0107], module 632)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OdometryConfig:
    """Fusion of wheel odometry with the IMU yaw.

    Attributes:
        imu_weight: complementary-filter weight of the IMU yaw against the wheel-integrated
            yaw, in [0, 1]; 1 trusts the IMU fully, 0 ignores it.
    """

    imu_weight: float = 0.98

    def __post_init__(self) -> None:
        require(0.0 <= self.imu_weight <= 1.0, "imu_weight",
                f"must be in [0, 1], got {self.imu_weight}")


class Odometry:
    """Kinematic synthesis: encoder wheel speeds (+ IMU yaw) -> pose ``pr`` in the odom frame,
    for each robot of a batch.

    Each step the body twist is ``kinematics.forward(wheel_speeds)``; the yaw predicted from
    the wheels, ``yaw + wz * dt``, is pulled toward the IMU yaw by ``imu_weight``; the
    position is integrated with the body velocity rotated by the midpoint yaw.

    The odometry frame is the pose at :meth:`reset`. The IMU measures yaw in its own frame,
    so the first IMU reading after a reset fixes the offset between the two (against the
    wheel-predicted yaw of that sample); later readings are compared through that offset.

    Args:
        kinematics: the base's kinematics.
        config: fusion settings.
        n: number of robots (pose ``(n, 3)``); ``None`` = one robot (pose ``(3,)``).

    Attributes:
        pose: (n, 3) (or (3,)) (x [m], y [m], yaw [rad]) in the odometry frame, yaw in
            [-pi, pi).
        twist: (n, 3) last body twists (vx [m/s], vy [m/s], wz [rad/s]), robot frame.
    """

    def __init__(self, kinematics: Kinematics, config: OdometryConfig,
                 n: int | None = None) -> None:
        self.kinematics = kinematics
        self.config = config
        self.n = n
        shape = _state(n).shape
        self.pose = np.zeros((*shape, 3))
        self.twist = np.zeros((*shape, 3))
        self._imu_offset = np.full(shape, np.nan)  # nan = not fixed yet

    def reset(self, mask: np.ndarray | None = None, pose: np.ndarray | None = None) -> None:
        """Restart the robots in ``mask`` (``(n,)`` bool, ``None`` = all) at ``pose`` ((n, 3)
        or (3,), x [m], y [m], yaw [rad]; default the origin); the others keep their state."""
        new = np.zeros(3) if pose is None else np.array(pose, dtype=float)
        new = np.broadcast_to(new, self.pose.shape).copy()
        new[..., 2] = _wrap(new[..., 2])
        self.pose = _where(mask, new, self.pose)
        self.twist = _where(mask, 0.0, self.twist)
        self._imu_offset = _where(mask, np.nan, self._imu_offset)

    def step(self, wheel_speeds: np.ndarray, imu_yaw: np.ndarray | float | None,
             dt: np.ndarray | float) -> np.ndarray:
        """Integrate one encoder sample per robot.

        Args:
            wheel_speeds: (n, n_wheels) measured wheel angular speeds [rad/s].
            imu_yaw: (n,) IMU yaw [rad] (its own frame); ``nan`` (or ``None`` for all) when
                not available.
            dt: time since the previous sample [s], > 0, scalar or (n,).

        Returns:
            (n, 3) the new poses (x [m], y [m], yaw [rad]); also stored in ``pose``.
        """
        _check_dt(dt)
        twist = self.kinematics.forward(wheel_speeds) + np.zeros(self.twist.shape)
        vx, vy, wz = twist[..., 0], twist[..., 1], twist[..., 2]
        imu = np.asarray(np.nan if imu_yaw is None else imu_yaw, dtype=float)
        pose = self.pose
        yaw0 = pose[..., 2]
        yaw1 = yaw0 + wz * dt
        has_imu = np.isfinite(imu)
        offset = np.where(has_imu & np.isnan(self._imu_offset), imu - yaw1, self._imu_offset)
        self._imu_offset = offset
        fused = yaw1 + self.config.imu_weight * _wrap((imu - offset) - yaw1)
        yaw1 = np.where(has_imu, fused, yaw1)
        mid = yaw0 + 0.5 * (yaw1 - yaw0)
        c, s = np.cos(mid), np.sin(mid)
        new = np.empty_like(pose)
        new[..., 0] = pose[..., 0] + (c * vx - s * vy) * dt
        new[..., 1] = pose[..., 1] + (s * vx + c * vy) * dt
        new[..., 2] = _wrap(yaw1)
        self.twist = twist
        self.pose = new
        return new


# --------------------------------------------------------------------------------------------
# Head loops (patent [0110], [0115], modules 81-86)
# --------------------------------------------------------------------------------------------


class HeadController:
    """Position loops of the head joints: yaw (Rz) and pitch (Ry), as many as ``head.dof``.

    Each joint moves proportionally toward its target, ``kp * (target - angle) * dt`` (never
    past the target), clipped to ``±max_rate * dt`` and to the joint limits. A joint the head
    lacks stays at 0 (yaw) or ``head.fixed_pitch`` (pitch). A non-finite target holds the
    current angle. Stateless: every argument may carry a leading robot axis.

    Args:
        head: joint count, limits and rate.
        kp: proportional gain [1/s], > 0.
    """

    def __init__(self, head: HeadConfig, kp: float = 4.0) -> None:
        require(math.isfinite(kp) and kp > 0.0, "kp", f"must be > 0 [1/s], got {kp}")
        self.head = head
        self.kp = kp

    def _joint(self, target: np.ndarray, angle: np.ndarray, limits: tuple[float, float],
               dt: np.ndarray) -> np.ndarray:
        """One joint's next angle [rad] (any shape)."""
        lo, hi = limits
        target = np.asarray(target, dtype=float)
        angle = np.minimum(np.maximum(angle, lo), hi)
        error = np.minimum(np.maximum(target, lo), hi) - angle
        max_step = self.head.max_rate * dt
        move = error * np.minimum(self.kp * dt, 1.0)
        move = np.minimum(np.maximum(move, -max_step), max_step)
        moved = np.minimum(np.maximum(angle + move, lo), hi)
        return np.where(np.isfinite(target), moved, angle)

    def step(self, yaw_target: np.ndarray | float, pitch_target: np.ndarray | float,
             yaw: np.ndarray | float, pitch: np.ndarray | float,
             dt: np.ndarray | float) -> np.ndarray:
        """Joint set-points for the next tick.

        Args:
            yaw_target: (N,) desired yaw joint angles [rad], positive left.
            pitch_target: (N,) desired pitch joint angles [rad], positive up.
            yaw: (N,) current yaw joint angles [rad].
            pitch: (N,) current pitch joint angles [rad].
            dt: control period [s], > 0, scalar or (N,).

        Returns:
            (N, 2) (yaw, pitch) joint angle set-points [rad] ((2,) for scalar inputs).
        """
        _check_dt(dt)
        head = self.head
        dt = np.asarray(dt, dtype=float)
        shape = np.broadcast_shapes(np.shape(yaw_target), np.shape(pitch_target),
                                    np.shape(yaw), np.shape(pitch), dt.shape)
        out = np.empty((*shape, 2))
        if head.dof >= 1:
            out[..., 0] = self._joint(yaw_target, yaw, head.yaw_limits, dt)
        else:
            out[..., 0] = 0.0
        if head.dof >= 2:
            out[..., 1] = self._joint(pitch_target, pitch, head.pitch_limits, dt)
        else:
            out[..., 1] = head.fixed_pitch
        return out
