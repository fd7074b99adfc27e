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

from follow_env.controller.robot import BaseConfig, HeadConfig
from follow_env.controller.schema import choice, require

__all__ = [
    "KINEMATICS",
    "PID",
    "Differential",
    "FirstOrderMotor",
    "HeadController",
    "Kinematics",
    "Mecanum",
    "Odometry",
    "OdometryConfig",
    "OmniThree",
    "PIDConfig",
    "WheelDrive",
    "WheelLoopConfig",
    "limit_twist",
    "make_kinematics",
    "saturate_wheels",
]

_TWO_PI = 2.0 * math.pi


def _wrap(angle: float) -> float:
    """Wrap an angle to [-pi, pi) [rad]."""
    return (angle + math.pi) % _TWO_PI - math.pi


def _check_dt(dt: float) -> None:
    if not dt > 0.0:
        raise ValueError(f"dt: must be > 0 [s], got {dt}")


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
    """Discrete PID with output saturation, integral limit and clamping anti-windup.

    ``u = kp * e + I + D``, with ``I += ki * e * dt`` (clamped to ``±i_limit``) and
    ``D = kd * de/dt`` passed through a first-order low-pass of time constant
    ``d_filter_tau``. The first step after construction or :meth:`reset` has no derivative
    (no previous error, so no derivative kick). Anti-windup by clamping: the integral grows
    only until ``P + I + D`` reaches ``±out_limit`` and is frozen while the output is
    saturated in the direction of the error, so it never grows while saturated and the
    output still settles exactly on the limit.

    Attributes:
        integral: current integral term ``I`` [output unit].
        derivative: current (filtered) derivative term ``D`` [output unit].
    """

    def __init__(self, config: PIDConfig) -> None:
        self.config = config
        self._kp = config.kp
        self._ki = config.ki
        self._kd = config.kd
        self._out_limit = config.out_limit
        self._i_limit = config.i_limit
        self._tau = config.d_filter_tau
        self.integral = 0.0
        self.derivative = 0.0
        self._prev_error: float | None = None

    def reset(self) -> None:
        """Clear the integral, the derivative filter and the previous error."""
        self.integral = 0.0
        self.derivative = 0.0
        self._prev_error = None

    def step(self, error: float, dt: float) -> float:
        """Advance the controller by one tick.

        Args:
            error: set-point minus feedback [error unit].
            dt: time since the previous step [s], > 0.

        Returns:
            The saturated output ``u``, ``|u| <= out_limit``.
        """
        if not dt > 0.0:
            _check_dt(dt)
        kd = self._kd
        if kd > 0.0 and self._prev_error is not None:
            raw = kd * (error - self._prev_error) / dt
            tau = self._tau
            if tau > 0.0:
                alpha = dt / (tau + dt)
                self.derivative += alpha * (raw - self.derivative)
            else:
                self.derivative = raw
        self._prev_error = error
        proportional = self._kp * error
        out_limit = self._out_limit
        integral = self.integral
        derivative = self.derivative
        # Clamping anti-windup: integrate at most up to the output limit; an integral already
        # beyond it (P or D grew) is held, never pushed further out.
        # (``b if b > a else a`` is ``max(a, b)`` and ``b if b < a else a`` is ``min(a, b)``,
        # nan included, without the builtin-call overhead.)
        hi = out_limit - proportional - derivative
        headroom_hi = hi if hi > integral else integral
        lo = -out_limit - proportional - derivative
        headroom_lo = lo if lo < integral else integral
        v = integral + self._ki * error * dt
        v = headroom_lo if headroom_lo > v else v
        v = headroom_hi if headroom_hi < v else v
        i_limit = self._i_limit
        v = -i_limit if -i_limit > v else v
        v = i_limit if i_limit < v else v
        self.integral = v
        u = proportional + v + derivative
        u = -out_limit if -out_limit > u else u
        return out_limit if out_limit < u else u


def limit_twist(v_cmd: np.ndarray, v_prev: np.ndarray, v_max: np.ndarray,
                a_max: np.ndarray, dt: float) -> np.ndarray:
    """Acceleration then speed limit of a body twist, axis by axis.

    Args:
        v_cmd: (3,) commanded twist (vx [m/s], vy [m/s], wz [rad/s]), robot frame.
        v_prev: (3,) twist sent the previous tick.
        v_max: (3,) speed limits (> 0) [m/s, m/s, rad/s].
        a_max: (3,) acceleration limits (> 0) [m/s^2, m/s^2, rad/s^2].
        dt: control period [s], > 0.

    Returns:
        (3,) twist with ``|v - v_prev| <= a_max * dt`` and then ``|v| <= v_max``.
    """
    _check_dt(dt)
    return np.array(_limit_twist(np.asarray(v_cmd, dtype=float).tolist(),
                                 np.asarray(v_prev, dtype=float).tolist(),
                                 np.asarray(v_max, dtype=float).tolist(),
                                 np.asarray(a_max, dtype=float).tolist(), dt))


def _limit_twist(v_cmd: Sequence[float], v_prev: Sequence[float], v_max: Sequence[float],
                 a_max: Sequence[float], dt: float) -> list[float]:
    """:func:`limit_twist` on sequences of floats, ``dt`` already checked."""
    if len(v_cmd) == 3 and len(v_prev) == 3 and len(v_max) == 3 and len(a_max) == 3:
        (c0, c1, c2), (p0, p1, p2) = v_cmd, v_prev
        (t0, t1, t2), (s0, s1, s2) = v_max, a_max
        s0 *= dt
        s1 *= dt
        s2 *= dt
        # the loop below, unrolled for the 3 axes
        c0 -= p0
        c0 = -s0 if -s0 > c0 else c0
        c0 = p0 + (s0 if s0 < c0 else c0)
        c0 = -t0 if -t0 > c0 else c0
        c1 -= p1
        c1 = -s1 if -s1 > c1 else c1
        c1 = p1 + (s1 if s1 < c1 else c1)
        c1 = -t1 if -t1 > c1 else c1
        c2 -= p2
        c2 = -s2 if -s2 > c2 else c2
        c2 = p2 + (s2 if s2 < c2 else c2)
        c2 = -t2 if -t2 > c2 else c2
        return [t0 if t0 < c0 else c0, t1 if t1 < c1 else c1, t2 if t2 < c2 else c2]
    out = []
    for cmd, prev, top, acc in zip(v_cmd, v_prev, v_max, a_max):
        step = acc * dt
        dv = cmd - prev  # min(max(dv, -step), step), then min(max(v, -top), top)
        dv = -step if -step > dv else dv
        v = prev + (step if step < dv else dv)
        v = -top if -top > v else v
        out.append(top if top < v else v)
    return out


# --------------------------------------------------------------------------------------------
# Kinematic decomposition / synthesis (patent [0097], [0102], [0107], module 613 / 632)
# --------------------------------------------------------------------------------------------


class Kinematics(ABC):
    """Linear map between the body twist (vx, vy, wz) and the n wheel angular speeds.

    A subclass stores its dimensions, then calls ``super().__init__()``, which builds the
    (n, 3) wheel matrix ``J`` (``wheels = J @ twist``) from :meth:`_build_matrix` and the
    forward map as its least-squares inverse ``pinv(J)``; for a differential base, whose
    ``vy`` column is zero, the forward map returns ``vy = 0``.

    Attributes:
        n_wheels: number of wheels ``n``.
    """

    n_wheels: int

    def __init__(self) -> None:
        self._matrix = np.asarray(self._build_matrix(), dtype=float)
        self._forward = np.linalg.pinv(self._matrix)
        self.n_wheels = self._matrix.shape[0]

    @abstractmethod
    def _build_matrix(self) -> np.ndarray:
        """The (n_wheels, 3) wheel matrix ``J`` from the stored dimensions [1/m, 1, 1]."""

    def inverse(self, twist: np.ndarray) -> np.ndarray:
        """Kinematic decomposition: body twist -> wheel speeds.

        Args:
            twist: (3,) (vx [m/s], vy [m/s], wz [rad/s]), robot frame.

        Returns:
            (n_wheels,) wheel angular speeds [rad/s].
        """
        return self._matrix @ np.asarray(twist, dtype=float)

    def forward(self, wheel_speeds: np.ndarray) -> np.ndarray:
        """Kinematic synthesis: wheel speeds -> body twist (least squares).

        Args:
            wheel_speeds: (n_wheels,) wheel angular speeds [rad/s].

        Returns:
            (3,) (vx [m/s], vy [m/s], wz [rad/s]), robot frame.
        """
        return self._forward @ np.asarray(wheel_speeds, dtype=float)

    def wheel_matrix(self) -> np.ndarray:
        """The (n_wheels, 3) matrix ``J`` with ``inverse(twist) == J @ twist``."""
        return self._matrix.copy()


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
    """Scale all wheel speeds down by one common factor so none exceeds the limit.

    Scaling every wheel together keeps the direction of the body twist (the map is linear),
    only slowing it, instead of clipping wheels one by one, which would bend the path.

    Args:
        wheel_speeds: (n,) wheel angular speeds [rad/s].
        max_wheel_speed: limit on ``|omega|`` [rad/s], > 0.

    Returns:
        (n,) new array with ``max |omega| <= max_wheel_speed``.
    """
    wheel_speeds = np.array(wheel_speeds, dtype=float)
    _saturate_in_place(wheel_speeds, max_wheel_speed)
    return wheel_speeds


def _saturate_in_place(wheel_speeds: np.ndarray, max_wheel_speed: float) -> None:
    """:func:`saturate_wheels` on a float array of our own, in place."""
    if wheel_speeds.ndim == 1 and wheel_speeds.shape[0] <= 8:
        # a handful of wheels: a Python loop beats np.max(np.abs(...)) (nan propagates alike)
        peak = 0.0
        for v in wheel_speeds.tolist():
            a = abs(v)
            if a > peak or a != a:
                peak = a
                if a != a:
                    break
    else:
        peak = float(np.max(np.abs(wheel_speeds))) if wheel_speeds.size else 0.0
    if peak > max_wheel_speed:
        wheel_speeds *= max_wheel_speed / peak


# --------------------------------------------------------------------------------------------
# Drive modules: wheel velocity loops (patent [0096], modules 621-624)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WheelLoopConfig:
    """PI wheel velocity loop.

    The loop acts on the speed error normalised by the motor's ``max_wheel_speed``
    (``e = (omega_set - omega) / max_wheel_speed``), so its gains are dimensionless and the
    same values suit any motor.

    Attributes:
        kp: proportional gain [1], >= 0.
        ki: integral gain [1/s], >= 0.
        u_limit: limit of the normalised motor command ``|u| <= u_limit``, in (0, 1].
        motor_tau: motor time constant [s], > 0; ``None`` takes ``BaseConfig.motor_tau``.
    """

    kp: float = 0.8
    ki: float = 12.0
    u_limit: float = 1.0
    motor_tau: float | None = None

    def __post_init__(self) -> None:
        require(math.isfinite(self.kp) and self.kp >= 0.0, "kp", f"must be >= 0, got {self.kp}")
        require(math.isfinite(self.ki) and self.ki >= 0.0, "ki", f"must be >= 0, got {self.ki}")
        require(0.0 < self.u_limit <= 1.0, "u_limit", f"must be in (0, 1], got {self.u_limit}")
        require(self.motor_tau is None or (math.isfinite(self.motor_tau) and self.motor_tau > 0),
                "motor_tau", f"must be > 0 [s] or null, got {self.motor_tau}")


class FirstOrderMotor:
    """A wheel motor ``tau * d(omega)/dt = gain * u - omega``, discretised exactly.

    With ``u`` held over the step (zero-order hold),
    ``omega <- a * omega + (1 - a) * gain * u`` with ``a = exp(-dt / tau)``.

    Args:
        tau: time constant [s], > 0.
        gain: steady-state wheel speed at ``u = 1`` [rad/s], > 0 (the max wheel speed).

    Attributes:
        omega: current wheel angular speed [rad/s].
    """

    def __init__(self, tau: float, gain: float) -> None:
        require(math.isfinite(tau) and tau > 0.0, "tau", f"must be > 0 [s], got {tau}")
        require(math.isfinite(gain) and gain > 0.0, "gain", f"must be > 0 [rad/s], got {gain}")
        self.tau = tau
        self.gain = gain
        self.omega = 0.0
        self._dt = -1.0
        self._a = 0.0

    def step(self, u: float, dt: float) -> float:
        """Hold the command ``u`` for ``dt`` [s] and return the new speed [rad/s]."""
        if dt != self._dt:
            _check_dt(dt)
            self._dt = dt
            self._a = math.exp(-dt / self.tau)
        a = self._a
        self.omega = a * self.omega + (1.0 - a) * self.gain * u
        return self.omega


class WheelDrive:
    """``n`` wheels, each a PI velocity loop on its encoder speed driving a first-order motor.

    All wheels are stepped together with numpy arrays. Anti-windup by clamping, as in
    :class:`PID`: each integral grows only until its command reaches ``±u_limit`` and is
    frozen while the command is saturated in the direction of the error, so a wheel held at
    its limit does not wind up.

    Args:
        n_wheels: number of wheels, >= 1.
        base: supplies ``max_wheel_speed`` (motor gain at ``u = 1``) and ``motor_tau``.
        loop: loop gains; ``loop.motor_tau`` overrides ``base.motor_tau`` when set.

    Attributes:
        wheel_speeds: (n_wheels,) current actual wheel speeds [rad/s]; a new array each step.
        integral: (n_wheels,) integral terms of the PI loops [normalised command].
    """

    def __init__(self, n_wheels: int, base: BaseConfig, loop: WheelLoopConfig) -> None:
        require(n_wheels >= 1, "n_wheels", f"must be >= 1, got {n_wheels}")
        self.n_wheels = n_wheels
        self.base = base
        self.loop = loop
        self.tau = loop.motor_tau if loop.motor_tau is not None else base.motor_tau
        self._gain = base.max_wheel_speed
        self._inv_gain = 1.0 / base.max_wheel_speed
        self._kp = loop.kp
        self._ki = loop.ki
        self._u_limit = loop.u_limit
        self._dt = -1.0
        self._a = 0.0
        self._b = 0.0
        self._ki_dt = 0.0
        self.wheel_speeds = np.zeros(n_wheels)
        self.integral = np.zeros(n_wheels)
        self._plans: dict[tuple[float, int], np.ndarray] = {}
        self._state = np.empty((3, n_wheels))  # (omega_0, I_0, s) rows for step_many

    def reset(self) -> None:
        """Stop all wheels and clear the integrals."""
        self.wheel_speeds = np.zeros(self.n_wheels)
        self.integral = np.zeros(self.n_wheels)

    def step(self, setpoints: np.ndarray, dt: float) -> np.ndarray:
        """Run the wheel loops and motors for ``dt`` [s].

        Args:
            setpoints: (n_wheels,) wheel speed set-points [rad/s].
            dt: step [s], > 0.

        Returns:
            (n_wheels,) actual wheel speeds after the step [rad/s] (also ``wheel_speeds``).
        """
        if dt != self._dt:
            _check_dt(dt)
            self._dt = dt
            self._a = math.exp(-dt / self.tau)
            self._b = (1.0 - self._a) * self._gain
            self._ki_dt = self._ki * dt
        limit = self._u_limit
        error = (np.asarray(setpoints, dtype=float) - self.wheel_speeds) * self._inv_gain
        proportional = self._kp * error
        integral = self.integral + self._ki_dt * error
        # Clamping anti-windup, as in PID.step: not beyond the headroom left by P and never
        # further out than it already was. Since kp >= 0, I only grows with e > 0, i.e.
        # P >= 0, so this also keeps |I| <= u_limit.
        headroom = limit - proportional
        np.minimum(integral, np.maximum(self.integral, headroom), out=integral)
        headroom -= 2.0 * limit
        np.maximum(integral, np.minimum(self.integral, headroom), out=integral)
        u = proportional + integral
        np.minimum(np.maximum(u, -limit, out=u), limit, out=u)
        self.integral = integral
        self.wheel_speeds = self._a * self.wheel_speeds + self._b * u
        return self.wheel_speeds

    def step_many(self, setpoints: np.ndarray, dt: float, n: int) -> np.ndarray:
        """Run the wheel loops and motors for ``n`` steps of ``dt`` [s], set-points held.

        Between saturations the PI loop and the motor are linear: with ``g`` the motor gain,
        ``e = (s - omega) / g``, ``c = (kp + ki dt) / g`` and ``q = ki dt / g``, one step of
        :meth:`step` is ``x <- A x + B s`` on the state ``x = (omega, I)`` with
        ``A = [[a - b c, b], [-q, 1]]``, ``B = (b c, q)``, ``a = exp(-dt / tau)``,
        ``b = (1 - a) g``, and the command is ``u = c (s - omega) + I``. So all ``n`` steps are
        one product of a precomputed ``(2n + 1, 3)`` matrix (rows ``A^k``, ``sum A^j B`` per
        step, cached per ``(dt, n)``) with ``(omega_0, I_0, s)`` per wheel. When no command
        reaches ``|u| = u_limit`` neither the anti-windup clamp nor the output limit acts and
        this is exactly :meth:`step` repeated (up to rounding); otherwise the steps are run one
        by one with :meth:`step`.

        Args:
            setpoints: (n_wheels,) wheel speed set-points [rad/s].
            dt: step [s], > 0.
            n: number of steps, >= 1.

        Returns:
            (n, n_wheels) actual wheel speeds after each step [rad/s]; ``wheel_speeds`` and
            ``integral`` end at the last step.
        """
        setpoints = np.asarray(setpoints, dtype=float)
        plan = self._plan(dt, n)
        state = self._state
        state[0] = self.wheel_speeds
        state[1] = self.integral
        state[2] = setpoints
        rows = plan @ state
        commands = rows[n + 1:]
        if commands.max() <= self._u_limit and commands.min() >= -self._u_limit:
            self.integral = rows[n].copy()
            self.wheel_speeds = rows[n - 1].copy()
            return rows[:n]
        speeds = np.empty((n, self.n_wheels))
        for k in range(n):
            speeds[k] = self.step(setpoints, dt)
        return speeds

    def _plan(self, dt: float, n: int) -> np.ndarray:
        """The cached ``(2n + 1, 3)`` matrix of :meth:`step_many` for ``(dt, n)``.

        Rows ``0..n-1``: ``omega_k`` (k = 1..n); row ``n``: ``I_n``; rows ``n+1..2n``: the
        command ``u_k`` (k = 0..n-1); columns: coefficients of ``omega_0``, ``I_0``, ``s``.
        """
        key = (dt, n)
        plan = self._plans.get(key)
        if plan is not None:
            return plan
        _check_dt(dt)
        require(n >= 1, "n", f"must be >= 1, got {n}")
        a = math.exp(-dt / self.tau)
        b = (1.0 - a) * self._gain
        c = (self._kp + self._ki * dt) * self._inv_gain
        q = self._ki * dt * self._inv_gain
        step = np.array([[a - b * c, b, b * c], [-q, 1.0, q], [0.0, 0.0, 1.0]])
        plan = np.empty((2 * n + 1, 3))
        power = np.eye(3)  # maps (omega_0, I_0, s) to (omega_k, I_k, s)
        for k in range(n):
            plan[n + 1 + k] = (-c * power[0] + power[1]) + np.array([0.0, 0.0, c])
            power = step @ power
            plan[k] = power[0]
        plan[n] = power[1]
        self._plans[key] = plan
        return plan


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
    """Kinematic synthesis: encoder wheel speeds (+ IMU yaw) -> pose ``pr`` in the odom frame.

    Each step the body twist is ``kinematics.forward(wheel_speeds)``; the yaw predicted from
    the wheels, ``yaw + wz * dt``, is pulled toward the IMU yaw by ``imu_weight``; the
    position is integrated with the body velocity rotated by the midpoint yaw.

    The odometry frame is the pose at :meth:`reset`. The IMU measures yaw in its own frame,
    so the first IMU reading after a reset fixes the offset between the two (against the
    wheel-predicted yaw of that sample); later readings are compared through that offset.

    Args:
        kinematics: the base's kinematics.
        config: fusion settings.

    Attributes:
        pose: (3,) (x [m], y [m], yaw [rad]) in the odometry frame, yaw in [-pi, pi).
        twist: (3,) last body twist (vx [m/s], vy [m/s], wz [rad/s]), robot frame.
    """

    def __init__(self, kinematics: Kinematics, config: OdometryConfig) -> None:
        self.kinematics = kinematics
        self.config = config
        self._w = config.imu_weight
        self._x = 0.0
        self._y = 0.0
        self._yaw = 0.0
        self._imu_offset: float | None = None
        self.pose = np.zeros(3)
        self.twist = np.zeros(3)

    def reset(self, pose: np.ndarray | None = None) -> None:
        """Restart at ``pose`` (3,) (x [m], y [m], yaw [rad]); default the origin."""
        x, y, yaw = (0.0, 0.0, 0.0) if pose is None else (float(v) for v in pose)
        self._x, self._y, self._yaw = x, y, _wrap(yaw)
        self._imu_offset = None
        self.pose = np.array([self._x, self._y, self._yaw])
        self.twist = np.zeros(3)

    def step(self, wheel_speeds: np.ndarray, imu_yaw: float | None, dt: float) -> np.ndarray:
        """Integrate one encoder sample.

        Args:
            wheel_speeds: (n_wheels,) measured wheel angular speeds [rad/s].
            imu_yaw: IMU yaw [rad] (its own frame), or ``None`` / nan when not available.
            dt: time since the previous sample [s], > 0.

        Returns:
            (3,) the new pose (x [m], y [m], yaw [rad]); also stored in ``pose``.
        """
        if not dt > 0.0:
            _check_dt(dt)
        twist = self.kinematics.forward(wheel_speeds)
        vx, vy, wz = (twist.tolist() if isinstance(twist, np.ndarray)
                      else [float(v) for v in twist])
        yaw0 = self._yaw
        yaw1 = yaw0 + wz * dt
        if imu_yaw is not None and math.isfinite(imu_yaw):
            if self._imu_offset is None:
                self._imu_offset = imu_yaw - yaw1
            yaw_imu = imu_yaw - self._imu_offset
            yaw1 += self._w * ((yaw_imu - yaw1 + math.pi) % _TWO_PI - math.pi)  # _wrap
        mid = yaw0 + 0.5 * (yaw1 - yaw0)
        c, s = math.cos(mid), math.sin(mid)
        x = self._x + (c * vx - s * vy) * dt
        y = self._y + (s * vx + c * vy) * dt
        yaw = (yaw1 + math.pi) % _TWO_PI - math.pi  # _wrap
        self._x, self._y, self._yaw = x, y, yaw
        self.twist = twist
        self.pose = pose = np.array([x, y, yaw])
        return pose


# --------------------------------------------------------------------------------------------
# Head loops (patent [0110], [0115], modules 81-86)
# --------------------------------------------------------------------------------------------


class HeadController:
    """Position loops of the head joints: yaw (Rz) and pitch (Ry), as many as ``head.dof``.

    Each joint moves proportionally toward its target, ``kp * (target - angle) * dt`` (never
    past the target), clipped to ``±max_rate * dt`` and to the joint limits. A joint the head
    lacks stays at 0 (yaw) or ``head.fixed_pitch`` (pitch). A non-finite target holds the
    current angle.

    Args:
        head: joint count, limits and rate.
        kp: proportional gain [1/s], > 0.
    """

    def __init__(self, head: HeadConfig, kp: float = 4.0) -> None:
        require(math.isfinite(kp) and kp > 0.0, "kp", f"must be > 0 [1/s], got {kp}")
        self.head = head
        self.kp = kp

    def _joint(self, target: float, angle: float, limits: tuple[float, float],
               dt: float) -> float:
        # min(max(x, lo), hi) written as conditionals (same results, nan included)
        lo, hi = limits
        angle = lo if lo > angle else angle
        angle = hi if hi < angle else angle
        if not math.isfinite(target):
            return angle
        target = lo if lo > target else target
        error = (hi if hi < target else target) - angle
        max_step = self.head.max_rate * dt
        gain = self.kp * dt
        move = error * (1.0 if gain > 1.0 else gain)
        move = -max_step if -max_step > move else move
        move = max_step if max_step < move else move
        angle += move
        angle = lo if lo > angle else angle
        return hi if hi < angle else angle

    def step(self, yaw_target: float, pitch_target: float, yaw: float, pitch: float,
             dt: float) -> np.ndarray:
        """Joint set-points for the next tick.

        Args:
            yaw_target: desired yaw joint angle [rad], positive left.
            pitch_target: desired pitch joint angle [rad], positive up.
            yaw: current yaw joint angle [rad].
            pitch: current pitch joint angle [rad].
            dt: control period [s], > 0.

        Returns:
            (2,) (yaw, pitch) joint angle set-points [rad].
        """
        if not dt > 0.0:
            _check_dt(dt)
        head = self.head
        yaw_next = self._joint(yaw_target, yaw, head.yaw_limits, dt) if head.dof >= 1 else 0.0
        if head.dof >= 2:
            pitch_next = self._joint(pitch_target, pitch, head.pitch_limits, dt)
        else:
            pitch_next = head.fixed_pitch
        return np.array([yaw_next, pitch_next])
