"""Walking along waypoints with a speed profile: the person's and the pedestrians' motion.

Path. The waypoint polyline with every corner rounded by a circular arc tangent to both
segments (radius ``turn_radius``, shrunk so the arc uses at most half of each adjacent
segment), so the heading is continuous. A corner is not rounded, and the walker stops on it,
when it is a pause waypoint, a reversal (turn of 180 degrees) or ``turn_radius`` is 0.

Speed. Each piece of the path (a straight part or an arc) has a speed cap: the segment's
cruising speed on a straight part; on an arc of radius ``R`` turning by ``phi``
``min(v * (1 - turn_slowdown * phi / pi), sqrt(lateral_accel * R))``. The walker starts and
ends at rest and stops at pauses; between those it accelerates and brakes at ``accel``
(a forward and a backward pass over the junction speeds, then a trapezoidal profile on each
piece). Position and velocity are therefore continuous in time; the acceleration is bounded
by ``accel`` along the path and ``lateral_accel`` across it.

Time. The person walks once and then stands at the last waypoint. A pedestrian waits
``delay`` seconds and then repeats its cycle forever (there and back, or round the loop).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from follow_env.scenarios.spec import Pedestrian, PersonSpec, Point

__all__ = ["PEDESTRIAN_PROFILE", "PersonTrajectory"]

PEDESTRIAN_PROFILE = {"turn_radius": 0.5, "turn_slowdown": 0.3, "lateral_accel": 1.0,
                      "accel": 1.0}
"""Speed-profile knobs of every pedestrian (same meaning as PersonSpec's): [m], [-],
[m/s^2], [m/s^2]."""

_ANGLE_EPS = 1e-9  # [rad] turns below this are straight
_REVERSAL = math.pi - 1e-6  # [rad] turns above this are reversals (no arc, stop)
_LENGTH_EPS = 1e-12  # [m] pieces shorter than this are dropped


class _Line:
    """A straight piece from (x0, y0) along the unit vector (ux, uy)."""

    __slots__ = ("length", "ux", "uy", "x0", "y0")

    def __init__(self, start: Point, u: Point, length: float) -> None:
        self.x0, self.y0 = start
        self.ux, self.uy = u
        self.length = length


class _Arc:
    """A circular piece around (cx, cy); ``sign`` +1 turns left (counter-clockwise)."""

    __slots__ = ("alpha0", "cx", "cy", "length", "radius", "sign")

    def __init__(self, start: Point, u_in: Point, radius: float, phi: float) -> None:
        self.sign = 1.0 if phi > 0.0 else -1.0
        self.radius = radius
        self.cx = start[0] - self.sign * radius * u_in[1]
        self.cy = start[1] + self.sign * radius * u_in[0]
        self.alpha0 = math.atan2(start[1] - self.cy, start[0] - self.cx)
        self.length = radius * abs(phi)


class _PieceArrays:
    """The pieces of a path as arrays (one entry per piece), evaluated for many points at once.

    A line starts at ``(px, py)`` and runs along ``(ux, uy)``; an arc (``arc``) has its centre
    at ``(px, py)``, start angle ``alpha0`` [rad], ``radius`` [m] and turns left when ``sign``
    is +1. ``length``: piece lengths [m].
    """

    def __init__(self, pieces: Sequence[_Line | _Arc]) -> None:
        rows = [(False, p.x0, p.y0, p.ux, p.uy, 0.0, 0.0, 1.0, p.length)
                if isinstance(p, _Line) else
                (True, p.cx, p.cy, 0.0, 0.0, p.alpha0, p.sign, p.radius, p.length)
                for p in pieces]
        table = np.array(rows, dtype=float).reshape(len(rows), 9)
        self.arc = table[:, 0] == 1.0
        (self.px, self.py, self.ux, self.uy, self.alpha0, self.sign, self.radius,
         self.length) = (np.ascontiguousarray(table[:, k]) for k in range(1, 9))

    def at(self, k: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """Points and unit tangents ``(x, y, tx, ty)`` (each (n,)) at arc lengths ``s`` (n,)
        [m] into the pieces ``k`` (n,) int: ``(px + ux s, py + uy s)`` on a line, ``(px + R
        cos a, py + R sin a)`` with ``a = alpha0 + sign s / R`` and tangent ``sign (-sin a,
        cos a)`` on an arc."""
        x = self.px[k] + self.ux[k] * s
        y = self.py[k] + self.uy[k] * s
        tx, ty = self.ux[k], self.uy[k]
        arc = self.arc[k]
        if arc.any():
            ka, sa = k[arc], s[arc]
            sign, radius = self.sign[ka], self.radius[ka]
            alpha = self.alpha0[ka] + sign * sa / radius
            c, sn = np.cos(alpha), np.sin(alpha)
            x[arc] = self.px[ka] + radius * c
            y[arc] = self.py[ka] + radius * sn
            tx[arc] = -sign * sn
            ty[arc] = sign * c
        return x, y, tx, ty


def _turn(u_in: Point, u_out: Point) -> float:
    """Signed turn angle from direction u_in to u_out [rad], in (-pi, pi]; left positive."""
    return math.atan2(u_in[0] * u_out[1] - u_in[1] * u_out[0],
                      u_in[0] * u_out[0] + u_in[1] * u_out[1])


def _build_pieces(points: Sequence[Point], cruise: Sequence[float], pauses: dict[int, float],
                  turn_radius: float, turn_slowdown: float, lateral_accel: float
                  ) -> tuple[list[_Line | _Arc], list[float], dict[int, float]]:
    """Cut the rounded polyline into pieces.

    Returns:
        ``(pieces, caps, stops)``: the pieces in order; each piece's speed cap [m/s]; the
        junctions where the walker stops (junction k is the start of piece k, junction
        len(pieces) the end) with the pause there [s].
    """
    n = len(points)
    lengths = [math.dist(points[i], points[i + 1]) for i in range(n - 1)]
    units = [((points[i + 1][0] - points[i][0]) / lengths[i],
              (points[i + 1][1] - points[i][1]) / lengths[i]) for i in range(n - 1)]
    cut = [0.0] * n  # how far each corner's arc reaches back/forward along its segments [m]
    radius = [0.0] * n
    phis = [0.0] * n
    stop_corner = [False] * n
    for j in range(1, n - 1):
        phi = _turn(units[j - 1], units[j])
        phis[j] = phi
        turning = abs(phi) > _ANGLE_EPS
        if j in pauses or abs(phi) >= _REVERSAL or (turning and turn_radius == 0.0):
            stop_corner[j] = True
        elif turning:
            half = math.tan(0.5 * abs(phi))
            cut[j] = min(turn_radius * half, 0.5 * lengths[j - 1], 0.5 * lengths[j])
            radius[j] = cut[j] / half

    pieces: list[_Line | _Arc] = []
    caps: list[float] = []
    stops = {0: pauses.get(0, 0.0)}
    for i in range(n - 1):
        ux, uy = units[i]
        start = (points[i][0] + ux * cut[i], points[i][1] + uy * cut[i])
        line_length = lengths[i] - cut[i] - cut[i + 1]
        if line_length > _LENGTH_EPS:
            pieces.append(_Line(start, units[i], line_length))
            caps.append(cruise[i])
        j = i + 1
        if j == n - 1:
            continue
        if stop_corner[j]:
            stops[len(pieces)] = pauses.get(j, 0.0)
        elif radius[j] > 0.0:
            arc_start = (points[j][0] - ux * cut[j], points[j][1] - uy * cut[j])
            pieces.append(_Arc(arc_start, units[i], radius[j], phis[j]))
            slowed = min(cruise[i], cruise[j]) * (1.0 - turn_slowdown * abs(phis[j]) / math.pi)
            caps.append(min(slowed, math.sqrt(lateral_accel * radius[j])))
    stops[len(pieces)] = pauses.get(n - 1, 0.0)
    return pieces, caps, stops


def _junction_speeds(lengths: Sequence[float], caps: Sequence[float], stops: dict[int, float],
                     accel: float) -> list[float]:
    """Speed at each junction [m/s]: the caps, then reachable forward and backward at accel."""
    n = len(lengths)
    u = [0.0] * (n + 1)
    for k in range(1, n):
        u[k] = 0.0 if k in stops else min(caps[k - 1], caps[k])
    for k in range(n):
        u[k + 1] = min(u[k + 1], math.sqrt(u[k] ** 2 + 2.0 * accel * lengths[k]))
    for k in range(n - 1, -1, -1):
        u[k] = min(u[k], math.sqrt(u[k + 1] ** 2 + 2.0 * accel * lengths[k]))
    return u


class _Timeline:
    """Phases of constant acceleration: start time, duration, start arc length, start speed,
    acceleration and the piece they run on."""

    def __init__(self) -> None:
        self.t0: list[float] = []
        self.dur: list[float] = []
        self.s0: list[float] = []
        self.v0: list[float] = []
        self.acc: list[float] = []
        self.piece: list[int] = []
        self.end = 0.0

    def add(self, duration: float, s0: float, v0: float, acc: float, piece: int) -> None:
        if duration <= 0.0:
            return
        self.t0.append(self.end)
        self.dur.append(duration)
        self.s0.append(s0)
        self.v0.append(v0)
        self.acc.append(acc)
        self.piece.append(piece)
        self.end += duration

    def add_trapezoid(self, s0: float, length: float, u0: float, u1: float, v_cap: float,
                      accel: float, piece: int) -> None:
        """Accelerate from u0, cruise at the peak, brake to u1 over ``length`` [m]."""
        peak = min(v_cap, math.sqrt(accel * length + 0.5 * (u0 * u0 + u1 * u1)))
        peak = max(peak, u0, u1)
        d_up = max(0.0, (peak * peak - u0 * u0) / (2.0 * accel))
        d_down = max(0.0, (peak * peak - u1 * u1) / (2.0 * accel))
        d_cruise = max(0.0, length - d_up - d_down)
        self.add((peak - u0) / accel, s0, u0, accel, piece)
        if peak > 0.0:
            self.add(d_cruise / peak, s0 + d_up, peak, 0.0, piece)
        self.add((peak - u1) / accel, s0 + d_up + d_cruise, peak, -accel, piece)


class _Walk:
    """One pass along a polyline with the speed profile of the module docstring."""

    def __init__(self, points: Sequence[Point], cruise: Sequence[float],
                 pauses: dict[int, float], turn_radius: float, turn_slowdown: float,
                 lateral_accel: float, accel: float) -> None:
        self.pieces, caps, stops = _build_pieces(points, cruise, pauses, turn_radius,
                                                 turn_slowdown, lateral_accel)
        lengths = [p.length for p in self.pieces]
        self.piece_s0 = [0.0]
        for length in lengths:
            self.piece_s0.append(self.piece_s0[-1] + length)
        self.length = self.piece_s0[-1]
        speeds = _junction_speeds(lengths, caps, stops, accel)
        timeline = _Timeline()
        for k, piece_length in enumerate(lengths):
            timeline.add(stops.get(k, 0.0), self.piece_s0[k], 0.0, 0.0, k)
            timeline.add_trapezoid(self.piece_s0[k], piece_length, speeds[k], speeds[k + 1],
                                   caps[k], accel, k)
        timeline.add(stops.get(len(lengths), 0.0), self.length, 0.0, 0.0, len(lengths) - 1)
        self.timeline = timeline
        self.arrays = _PieceArrays(self.pieces)
        self._s0 = np.array(self.piece_s0)
        self._phases = tuple(np.array(v, dtype=float) for v in (
            timeline.t0, timeline.dur, timeline.s0, timeline.v0, timeline.acc))
        self._phase_piece = np.array(timeline.piece, dtype=np.intp)
        last = np.array([len(self.pieces) - 1])
        x, y, _, _ = self.arrays.at(last, self.arrays.length[last])
        self.end_point = (float(x[0]), float(y[0]))

    def points_at(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(x, y, tx, ty)``, each (n,), at arc lengths ``s`` (n,) [m] (clamped to the path)."""
        s = np.minimum(np.maximum(np.asarray(s, dtype=float), 0.0), self.length)
        k = np.minimum(np.searchsorted(self._s0, s, side="right") - 1, len(self.pieces) - 1)
        return self.arrays.at(k, s - self._s0[k])

    def point_at(self, s: float) -> tuple[float, float, float, float]:
        """``(x, y, tx, ty)`` at arc length ``s`` [m] (clamped to the path): :meth:`points_at`
        of one point."""
        return tuple(float(v[0]) for v in self.points_at(np.array([s], dtype=float)))

    def states(self, tau: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(x, y, vx, vy)``, each (n,) [m, m, m/s, m/s], at times ``tau`` (n,) [s] into the
        walk (at rest at the end point from the walk's end on).

        The phase of each time is found by binary search over the phase start times; within
        phase ``i`` (start ``t0``, start arc length ``s0``, start speed ``v0``, acceleration
        ``a``) at ``dt = clip(tau - t0, 0, dur)``: speed ``max(v0 + a dt, 0)``, arc length
        ``s0 + v0 dt + a dt^2 / 2`` (clipped to the phase's piece), then the point and tangent
        on the piece (:meth:`_PieceArrays.at`)."""
        tau = np.asarray(tau, dtype=float)
        t0, dur, s0, v0, acc = self._phases
        if t0.size == 0:
            zero = np.zeros_like(tau)
            return zero + self.end_point[0], zero + self.end_point[1], zero, zero.copy()
        i = np.maximum(np.searchsorted(t0, tau, side="right") - 1, 0)
        v0, acc = v0[i], acc[i]
        dt = np.minimum(np.maximum(tau - t0[i], 0.0), dur[i])
        v = np.maximum(v0 + acc * dt, 0.0)
        s = s0[i] + v0 * dt + 0.5 * acc * dt * dt
        k = self._phase_piece[i]
        x, y, tx, ty = self.arrays.at(
            k, np.minimum(np.maximum(s - self._s0[k], 0.0), self.arrays.length[k]))
        vx, vy = v * tx, v * ty
        done = tau >= self.timeline.end
        if done.any():
            x[done], y[done] = self.end_point
            vx[done] = 0.0
            vy[done] = 0.0
        return x, y, vx, vy

    def time_at(self, s: float) -> float:
        """First time [s] the walker has covered arc length ``s`` [m] (clamped to the path)."""
        s = min(max(s, 0.0), self.length)
        tl = self.timeline
        for i in range(len(tl.t0)):
            v0, acc, dur = tl.v0[i], tl.acc[i], tl.dur[i]
            covered = v0 * dur + 0.5 * acc * dur * dur
            if covered <= 0.0 or s > tl.s0[i] + covered:
                continue
            ds = max(s - tl.s0[i], 0.0)
            if acc == 0.0:
                return tl.t0[i] + ds / v0
            disc = max(v0 * v0 + 2.0 * acc * ds, 0.0)
            return tl.t0[i] + min((math.sqrt(disc) - v0) / acc, dur)
        return tl.end


class PersonTrajectory:
    """Position and velocity over time of the person or of a pedestrian.

    Args:
        spec: a :class:`PersonSpec` (walks once, then stands at the last waypoint) or a
            :class:`Pedestrian` (waits ``delay``, then repeats its cycle forever).

    Attributes:
        spec: the spec it was built from.
        cyclic: True for a pedestrian.
        length: path length of the walk (person) or of one cycle (pedestrian) [m].
        walk_time: time of the walk including pauses (person) or of one cycle (pedestrian) [s].
    """

    def __init__(self, spec: PersonSpec | Pedestrian) -> None:
        self.spec = spec
        if isinstance(spec, PersonSpec):
            n = len(spec.waypoints)
            self.cyclic, self._delay = False, 0.0
            self._walk = _Walk(spec.waypoints, [spec.segment_speed(i) for i in range(n - 1)],
                               dict(spec.pauses), spec.turn_radius, spec.turn_slowdown,
                               spec.lateral_accel, spec.accel)
        elif isinstance(spec, Pedestrian):
            points = self._cycle(spec)
            self.cyclic, self._delay = True, spec.delay
            self._walk = _Walk(points, [spec.speed] * (len(points) - 1), {},
                               **PEDESTRIAN_PROFILE)
        else:
            raise TypeError(f"expected a PersonSpec or a Pedestrian, got {type(spec).__name__}")
        self.length = self._walk.length
        self.walk_time = self._walk.timeline.end

    @staticmethod
    def _cycle(spec: Pedestrian) -> list[Point]:
        """Waypoints of one pedestrian cycle, ending where it starts."""
        points = list(spec.waypoints)
        if not spec.loop:
            return points + points[-2::-1]
        if math.dist(points[0], points[-1]) <= 1e-9:
            return points
        return [*points, points[0]]

    def _states(self, times: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(x, y, vx, vy)``, each (n,) [m, m, m/s, m/s], at world times ``times`` (n,) [s]:
        the walk's state at the time into the walk (a pedestrian: ``0`` until ``delay``, then
        ``fmod(t - delay, walk_time)``). Every query of the trajectory goes through here."""
        tau = np.asarray(times, dtype=float).reshape(-1)
        if self.cyclic:
            tau = tau - self._delay
            with np.errstate(invalid="ignore"):  # fmod(inf, T) is nan, a walker's fault
                tau = np.where(tau <= 0.0, 0.0, np.fmod(tau, self.walk_time))
        return self._walk.states(tau)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (2,) [m] and velocity (2,) [m/s] at time ``t`` [s], world frame."""
        x, y, vx, vy = self._states(np.array([t], dtype=float))
        return np.concatenate((x, y)), np.concatenate((vx, vy))

    def point(self, t: float) -> tuple[float, float]:
        """Position ``(x, y)`` [m] at time ``t`` [s] as two floats."""
        x, y, _, _ = self._states(np.array([t], dtype=float))
        return float(x[0]), float(y[0])

    def position(self, t: float) -> np.ndarray:
        """Position (2,) [m] at time ``t`` [s]."""
        return self.state(t)[0]

    def velocity(self, t: float) -> np.ndarray:
        """Velocity (2,) [m/s] at time ``t`` [s]."""
        return self.state(t)[1]

    def positions(self, times: Sequence[float] | np.ndarray) -> np.ndarray:
        """Positions (n, 2) [m] at the given (n,) times [s] (the values of :meth:`point`, in
        one vectorised evaluation)."""
        x, y, _, _ = self._states(times)
        return np.stack((x, y), axis=1)

    def states(self, times: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 2) [m] and velocities (n, 2) [m/s] at the given (n,) times [s] (the
        values of :meth:`state`, in one vectorised evaluation)."""
        x, y, vx, vy = self._states(times)
        return np.stack((x, y), axis=1), np.stack((vx, vy), axis=1)

    def point_at(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Point (2,) [m] and unit tangent (2,) at arc length ``s`` [m] along the path."""
        x, y, tx, ty = self._walk.point_at(float(s))
        return np.array([x, y]), np.array([tx, ty])

    def time_at(self, s: float) -> float:
        """First time [s] the walker has covered arc length ``s`` [m] (pedestrians: in the
        first cycle, ``delay`` included)."""
        return self._delay + self._walk.time_at(float(s))

    def path(self, spacing: float = 0.05) -> np.ndarray:
        """Points (k, 2) [m] along the path (arcs included), at most ``spacing`` [m] apart."""
        n = max(2, math.ceil(self.length / spacing) + 1)
        x, y, _, _ = self._walk.points_at(np.linspace(0.0, self.length, n))
        return np.stack((x, y), axis=1)
