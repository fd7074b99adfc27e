"""The simulated robot's drive modules: wheel velocity loops and motors (patent [0096]).

Patent [0096] gives every wheel its own drive module (modules 621-624): a velocity loop on the
motor encoder's speed driving the wheel motor. On a real robot these run in the motor drivers,
below the controller; in this package they are part of the simulated robot, so they live in
the world, not in :mod:`follow_env.controller` (``docs/batching.md``). The controller only
sends wheel speed set-points [rad/s] and reads the encoder speeds back.

One :class:`WheelDrive` holds the loops of ``N`` worlds stepped in lockstep: its state has a
leading world axis, ``(N, n_wheels)``; a single world is ``N = 1`` of the same code. Every
operation is elementwise per wheel (no matrix products, whose rounding can depend on the
array's size), so a world's wheel speeds are bit-identical whatever batch it is in.

Conventions: wheel speeds are wheel angular speeds [rad/s]; the PI loop acts on the error
normalised by the motor's ``max_wheel_speed``, so its command ``u`` is dimensionless.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.config import require
from follow_env.controller.robot import BaseConfig

__all__ = ["FirstOrderMotor", "WheelDrive", "WheelLoopConfig"]


def _check_dt(dt: float) -> None:
    require(math.isfinite(dt) and dt > 0.0, "dt", f"must be > 0 [s], got {dt}")


@dataclass(frozen=True)
class WheelLoopConfig:
    """PI wheel velocity loop of one drive module (patent [0096], modules 621-624).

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
    ``omega <- a * omega + (1 - a) * gain * u`` with ``a = exp(-dt / tau)``. This is the motor
    model :class:`WheelDrive` uses, for one wheel.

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
    """The wheels of ``N`` simulated robots: per wheel a PI velocity loop on its encoder speed
    driving a first-order motor (patent [0096], modules 621-624).

    All wheels of all worlds are stepped together, elementwise, so world ``i``'s result does
    not depend on the other rows. Anti-windup by clamping: each integral grows only until its
    command reaches ``±u_limit`` and is frozen while the command is saturated in the direction
    of the error, so a wheel held at its limit does not wind up.

    Args:
        n_worlds: number of worlds (rows) ``N``, >= 1.
        n_wheels: wheels per robot, >= 1.
        base: supplies ``max_wheel_speed`` (motor gain at ``u = 1``) and ``motor_tau``.
        loop: loop gains; ``loop.motor_tau`` overrides ``base.motor_tau`` when set.

    Attributes:
        wheel_speeds: (N, n_wheels) actual wheel speeds [rad/s]; a new array after each step.
        integral: (N, n_wheels) integral terms of the PI loops [normalised command].
        tau: the motor time constant in use [s].
    """

    def __init__(self, n_worlds: int, n_wheels: int, base: BaseConfig,
                 loop: WheelLoopConfig) -> None:
        require(n_worlds >= 1, "n_worlds", f"must be >= 1, got {n_worlds}")
        require(n_wheels >= 1, "n_wheels", f"must be >= 1, got {n_wheels}")
        self.n_worlds = n_worlds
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
        self.wheel_speeds = np.zeros((n_worlds, n_wheels))
        self.integral = np.zeros((n_worlds, n_wheels))
        self._plans: dict[tuple[float, int], tuple[np.ndarray, ...]] = {}

    # ---------------------------------------------------------------------------------------
    # state
    # ---------------------------------------------------------------------------------------

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Stop the wheels and clear the integrals of the worlds in ``mask``.

        Args:
            mask: (N,) bool, or row indices; ``None`` = every world. The others keep their
                state.
        """
        if mask is None:
            self.wheel_speeds = np.zeros((self.n_worlds, self.n_wheels))
            self.integral = np.zeros((self.n_worlds, self.n_wheels))
            return
        self.wheel_speeds = self.wheel_speeds.copy()
        self.integral = self.integral.copy()
        self.wheel_speeds[mask] = 0.0
        self.integral[mask] = 0.0

    def _rows(self, mask: np.ndarray | None) -> np.ndarray | None:
        """Row indices of ``mask`` (``None`` = all rows)."""
        if mask is None:
            return None
        mask = np.asarray(mask)
        if mask.dtype == bool:
            require(mask.shape == (self.n_worlds,), "mask",
                    f"must have shape ({self.n_worlds},), got {mask.shape}")
            if mask.all():
                return None
            return np.flatnonzero(mask)
        return mask.astype(np.intp).reshape(-1)

    def _setpoints(self, setpoints: np.ndarray) -> np.ndarray:
        setpoints = np.asarray(setpoints, dtype=float)
        shape = (self.n_worlds, self.n_wheels)
        if setpoints.shape != shape:
            require(False, "setpoints", f"must have shape {shape}, got {setpoints.shape}")
        return setpoints

    # ---------------------------------------------------------------------------------------
    # stepping
    # ---------------------------------------------------------------------------------------

    def _set_dt(self, dt: float) -> None:
        if dt != self._dt:
            _check_dt(dt)
            self._dt = dt
            self._a = math.exp(-dt / self.tau)
            self._b = (1.0 - self._a) * self._gain
            self._ki_dt = self._ki * dt

    def _advance(self, speeds: np.ndarray, integral: np.ndarray,
                 setpoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step of the PI loops and motors on rows of the state (``_set_dt`` done).

        Returns:
            ``(speeds, integral)`` after the step, new arrays.
        """
        limit = self._u_limit
        error = (setpoints - speeds) * self._inv_gain
        proportional = self._kp * error
        new_integral = integral + self._ki_dt * error
        # Clamping anti-windup: not beyond the headroom left by P and never further out than
        # it already was. Since kp >= 0, I only grows with e > 0, i.e. P >= 0, so this also
        # keeps |I| <= u_limit.
        headroom = limit - proportional
        np.minimum(new_integral, np.maximum(integral, headroom), out=new_integral)
        headroom -= 2.0 * limit
        np.maximum(new_integral, np.minimum(integral, headroom), out=new_integral)
        u = proportional + new_integral
        np.minimum(np.maximum(u, -limit, out=u), limit, out=u)
        return self._a * speeds + self._b * u, new_integral

    def step(self, setpoints: np.ndarray, dt: float,
             mask: np.ndarray | None = None) -> np.ndarray:
        """Run the wheel loops and motors for ``dt`` [s].

        Args:
            setpoints: (N, n_wheels) wheel speed set-points [rad/s].
            dt: step [s], > 0.
            mask: (N,) bool of the worlds to step (``None`` = all); the others hold.

        Returns:
            (N, n_wheels) actual wheel speeds after the step [rad/s] (also ``wheel_speeds``).
        """
        setpoints = self._setpoints(setpoints)
        self._set_dt(dt)
        rows = self._rows(mask)
        if rows is None:
            self.wheel_speeds, self.integral = self._advance(self.wheel_speeds, self.integral,
                                                             setpoints)
            return self.wheel_speeds
        speeds, integral = self.wheel_speeds.copy(), self.integral.copy()
        speeds[rows], integral[rows] = self._advance(speeds[rows], integral[rows],
                                                     setpoints[rows])
        self.wheel_speeds, self.integral = speeds, integral
        return speeds

    def step_many(self, setpoints: np.ndarray, dt: float, n: int,
                  mask: np.ndarray | None = None) -> np.ndarray:
        """Run the wheel loops and motors for ``n`` steps of ``dt`` [s], set-points held.

        Between saturations the PI loop and the motor are linear: with ``g`` the motor gain,
        ``e = (s - omega) / g``, ``c = (kp + ki dt) / g`` and ``q = ki dt / g``, one step of
        :meth:`step` is ``x <- A x + B s`` on the state ``x = (omega, I)`` with
        ``A = [[a - b c, b], [-q, 1]]``, ``B = (b c, q)``, ``a = exp(-dt / tau)``,
        ``b = (1 - a) g``, and the command is ``u = c (s - omega) + I``. So every step's speed,
        the last integral and every step's command are fixed linear combinations of
        ``(omega_0, I_0, s)`` per wheel, whose ``(2n + 1, 3)`` coefficients are precomputed
        (``A^k``, ``sum A^j B``; cached per ``(dt, n)``). A world none of whose commands
        reaches ``|u| = u_limit`` sees neither the anti-windup clamp nor the output limit, and
        for it this is exactly :meth:`step` repeated (up to rounding); a world whose commands
        saturate (or are not finite) is run step by step with :meth:`step`'s formula instead.
        The choice is made per world, so a world's result does not depend on the others.

        Args:
            setpoints: (N, n_wheels) wheel speed set-points [rad/s].
            dt: step [s], > 0.
            n: number of steps, >= 1.
            mask: (N,) bool of the worlds to step (``None`` = all); the others hold their
                speeds (their rows of the result repeat them) and integrals.

        Returns:
            (n, N, n_wheels) actual wheel speeds after each step [rad/s]; ``wheel_speeds`` and
            ``integral`` end at the last step.
        """
        setpoints = self._setpoints(setpoints)
        omega0, integral0 = self.wheel_speeds, self.integral
        rows = self._rows(mask)
        if rows is not None:
            omega0, integral0, setpoints = omega0[rows], integral0[rows], setpoints[rows]
        speeds, integral = self._propagate(omega0, integral0, setpoints, dt, n)
        if rows is None:
            self.wheel_speeds = speeds[n - 1].copy()
            self.integral = integral
            return speeds
        out = np.empty((n, self.n_worlds, self.n_wheels))
        out[:] = self.wheel_speeds
        out[:, rows] = speeds
        self.wheel_speeds = out[n - 1].copy()
        new_integral = self.integral.copy()
        new_integral[rows] = integral
        self.integral = new_integral
        return out

    def _propagate(self, omega0: np.ndarray, integral0: np.ndarray, setpoints: np.ndarray,
                   dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` held steps of the rows ``(omega0, integral0, setpoints)``, each ``(M, n_w)``.

        Returns:
            ``(speeds (n, M, n_w), integral (M, n_w))``.
        """
        c_omega, c_integral, c_set = self._plan(dt, n)
        # (2n + 1, M, n_w): rows 0..n-1 omega_k, row n I_n, rows n+1..2n the commands u_k,
        # c_omega omega_0 + c_integral I_0 + c_set s summed in that order
        rows = c_omega * omega0
        term = c_integral * integral0
        rows += term
        np.multiply(c_set, setpoints, out=term)
        rows += term
        limit = self._u_limit
        magnitude = np.abs(rows[n + 1:])  # (n, M, n_w) |u_k|
        if float(magnitude.max()) <= limit:  # nan when a command is nan
            return rows[:n], rows[n]
        peak = magnitude.max(axis=0).max(axis=1)  # (M,) per world; nan when one is nan
        linear = peak <= limit
        speeds = rows[:n].copy()
        integral = rows[n].copy()
        stepwise = np.flatnonzero(~linear)
        omega, held = omega0[stepwise], integral0[stepwise]
        s = setpoints[stepwise]
        self._set_dt(dt)
        for k in range(n):
            omega, held = self._advance(omega, held, s)
            speeds[k, stepwise] = omega
        integral[stepwise] = held
        return speeds, integral

    def _plan(self, dt: float, n: int) -> tuple[np.ndarray, ...]:
        """The cached coefficients of :meth:`step_many` for ``(dt, n)``.

        Returns:
            three ``(2n + 1, 1, 1)`` arrays: the coefficients of ``omega_0``, ``I_0`` and
            ``s`` in rows ``0..n-1`` ``omega_k`` (k = 1..n), row ``n`` ``I_n`` and rows
            ``n+1..2n`` the command ``u_k`` (k = 0..n-1).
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
        matrix = np.empty((2 * n + 1, 3))
        power = np.eye(3)  # maps (omega_0, I_0, s) to (omega_k, I_k, s)
        for k in range(n):
            matrix[n + 1 + k] = (-c * power[0] + power[1]) + np.array([0.0, 0.0, c])
            power = step @ power
            matrix[k] = power[0]
        matrix[n] = power[1]
        plan = tuple(matrix[:, j].reshape(-1, 1, 1).copy() for j in range(3))
        self._plans[key] = plan
        return plan
