"""The reference driver: a privileged follower that gives each scenario family its ceiling.

It is not the patent's controller and could not run on a robot: it reads the true state of
the world (``SnapshotBatch``), not the sensors. It answers "could any controller have
succeeded here?": a family where even this driver fails is unsolvable as drawn, and the gap
between it and a curve controller is what tuning can win (README, "Comparing controllers").

The rule, per robot, every control period (world frame, SI units):

1. **Trail.** The route the robot may take is the one the scenario checks feasible
   (:mod:`follow_env.scenarios.feasibility`, check 3): from the robot's start straight to the
   person's start, then the person's own path, recorded from the person's true position as it
   walks (a point every ``trail_spacing``). Every point of it keeps the robot's radius plus a
   margin from every static obstacle.
2. **Progress.** ``s_robot``, the arc length of the trail point nearest the robot (searched
   forward from the last one, never backward); ``s_goal = s_person - Ds``, ``Ds`` behind the
   person along the trail.
3. **Pure pursuit.** The look-ahead point at ``min(s_robot + lookahead, s_goal)``; the speed
   ``min(v_max, gain * (s_goal - s_robot))``, zero once the person is within ``Ds`` in a
   straight line. A differential base turns toward the look-ahead point
   (``wz = turn_gain * e``) and drives at ``speed * max(cos e, 0)``; an omnidirectional base
   moves straight at it and turns to face the person.
4. **Yield.** A pedestrian in the robot's lane (ahead of it, its centre within robot radius +
   its radius + ``lane_margin`` of the robot's axis of motion) caps the speed at
   ``gain * (gap - stand_off)``, ``gap`` its distance along the lane minus both radii: the
   robot waits for it rather than pushing through.
5. **Head.** The head's yaw joint points at the true person; the pitch joint keeps the
   controller's target.

The twist goes to the wheels through the base's kinematic decomposition, scaled together
under the wheel limit, as the patent's motion control does ([0097], [0102], [0107]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.config import require_positive
from follow_env.controller.config import ControllerConfig
from follow_env.controller.motion import make_kinematics, saturate_wheels
from follow_env.sensors.snapshot import SnapshotBatch

__all__ = ["DRIVERS", "ReferenceConfig", "ReferenceDriver"]

DRIVERS = ("patent", "reference")
"""``EnvConfig.driver``: the patent controller's wheel commands, or :class:`ReferenceDriver`."""

_SEARCH = 40  # trail segments searched ahead of the last progress point


@dataclass(frozen=True)
class ReferenceConfig:
    """Gains of :class:`ReferenceDriver` (``EnvConfig.reference``).

    Attributes:
        lookahead: pure-pursuit look-ahead along the trail [m], > 0.
        gain: speed per metre of trail between the robot and its goal [1/s], > 0.
        turn_gain: turn rate per radian of heading error [1/s], > 0.
        trail_spacing: a trail point is recorded when the person has moved this far [m], > 0.
        lane_margin: half-width added to the lane a pedestrian blocks [m], >= 0.
        stand_off: distance kept to a pedestrian in the lane [m], >= 0.
    """

    lookahead: float = 0.35
    gain: float = 1.5
    turn_gain: float = 3.0
    trail_spacing: float = 0.05
    lane_margin: float = 0.15
    stand_off: float = 0.25

    def __post_init__(self) -> None:
        require_positive(self, ("lookahead", "gain", "turn_gain", "trail_spacing"))
        require_positive(self, ("lane_margin", "stand_off"), allow_zero=True)


class _Trail:
    """One robot's trail: points [m], their arc lengths [m] and the robot's progress."""

    def __init__(self, start: tuple[float, float], person: tuple[float, float]) -> None:
        self.points = [start, person]
        self.arcs = [0.0, math.dist(start, person)]
        self.index = 0  # segment the robot was last nearest to
        self.s_robot = 0.0

    def record(self, person: tuple[float, float], spacing: float) -> None:
        if math.dist(self.points[-1], person) >= spacing:
            self.arcs.append(self.arcs[-1] + math.dist(self.points[-1], person))
            self.points.append(person)

    def progress(self, x: float, y: float) -> float:
        """Arc length of the trail point nearest ``(x, y)``, searched forward only."""
        best, best_s, best_i = math.inf, self.s_robot, self.index
        stop = min(len(self.points) - 1, self.index + _SEARCH)
        for i in range(self.index, stop):
            (ax, ay), (bx, by) = self.points[i], self.points[i + 1]
            dx, dy = bx - ax, by - ay
            length2 = dx * dx + dy * dy
            u = 0.0 if length2 == 0.0 else min(1.0, max(0.0, ((x - ax) * dx + (y - ay) * dy)
                                                         / length2))
            d = math.hypot(ax + u * dx - x, ay + u * dy - y)
            if d < best:
                best, best_i = d, i
                best_s = self.arcs[i] + u * (self.arcs[i + 1] - self.arcs[i])
        self.index = best_i
        self.s_robot = max(self.s_robot, best_s)
        return self.s_robot

    def point(self, s: float) -> tuple[float, float]:
        """The trail point at arc length ``s`` [m] (clamped to the trail)."""
        i = max(0, min(len(self.arcs) - 2, int(np.searchsorted(self.arcs, s)) - 1))
        a, b = self.arcs[i], self.arcs[i + 1]
        u = 0.0 if b == a else min(1.0, max(0.0, (s - a) / (b - a)))
        (ax, ay), (bx, by) = self.points[i], self.points[i + 1]
        return ax + u * (bx - ax), ay + u * (by - ay)


class ReferenceDriver:
    """The privileged follower of the module docstring, for N robots.

    Args:
        controller: the controller config (robot, ``Ds``, ``v_max``) the env runs.
        n: number of robots.
        config: the driver's gains.
    """

    def __init__(self, controller: ControllerConfig, n: int,
                 config: ReferenceConfig | None = None) -> None:
        self.config = config or ReferenceConfig()
        robot = controller.robot
        self.kinematics = make_kinematics(robot.base)
        self.max_wheel = robot.base.max_wheel_speed
        self.v_max = tuple(float(v) for v in controller.motion.v_max)
        self.Ds = float(controller.follow.Ds)
        self.omni = robot.base.omnidirectional
        self.radius = robot.outline.circumradius
        self.trails: list[_Trail | None] = [None] * n

    def reset(self, i: int, robot: tuple[float, float], person: tuple[float, float]) -> None:
        """Start robot ``i``'s trail at its start ``robot`` and the person's start [m]."""
        self.trails[i] = _Trail(robot, person)

    def command(self, snapshot: SnapshotBatch, head_targets: np.ndarray, mask: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Wheel speed set-points [rad/s] (N, n_wheels) and head targets [rad] (N, 2) of the
        robots of ``mask`` (the others: zeros and ``head_targets``)."""
        cfg = self.config
        twists = np.zeros((len(self.trails), 3))
        heads = np.array(head_targets, dtype=float, copy=True)
        for i in np.flatnonzero(mask).tolist():
            trail = self.trails[i]
            x, y, yaw = snapshot.pose[i].tolist()
            px, py = snapshot.person_position[i].tolist()
            trail.record((px, py), cfg.trail_spacing)
            c, s = math.cos(yaw), math.sin(yaw)
            bearing = math.atan2(-s * (px - x) + c * (py - y), c * (px - x) + s * (py - y))
            s_robot = trail.progress(x, y)
            s_goal = trail.arcs[-1] - self.Ds
            lx, ly = trail.point(min(s_robot + cfg.lookahead, max(s_goal, s_robot)))
            fx, fy = c * (lx - x) + s * (ly - y), -s * (lx - x) + c * (ly - y)  # robot frame
            speed = 0.0
            if math.hypot(px - x, py - y) > self.Ds and s_goal > s_robot:
                speed = min(self.v_max[0], cfg.gain * (s_goal - s_robot))
            heading = math.atan2(fy, fx) if math.hypot(fx, fy) > 1e-6 else 0.0
            speed = min(speed, self._yield(snapshot.dynamic_circles[i], x, y,
                                           yaw + (heading if self.omni else 0.0)))
            if self.omni:
                twists[i] = (speed * math.cos(heading), speed * math.sin(heading),
                             cfg.turn_gain * bearing)
            else:
                turn = heading if speed > 0.0 else bearing
                twists[i] = (speed * max(math.cos(turn), 0.0), 0.0, cfg.turn_gain * turn)
            heads[i, 0] = bearing
        limits = np.array(self.v_max)
        twists = np.clip(twists, -limits, limits)
        wheels = saturate_wheels(self.kinematics.inverse(twists), self.max_wheel)
        return wheels, heads

    def _yield(self, circles: np.ndarray, x: float, y: float, direction: float) -> float:
        """The speed cap from pedestrians in the lane along world angle ``direction``."""
        cfg, cap = self.config, math.inf
        c, s = math.cos(direction), math.sin(direction)
        for cx, cy, r in circles.tolist():
            ahead = c * (cx - x) + s * (cy - y)
            across = -s * (cx - x) + c * (cy - y)
            if ahead > 0.0 and abs(across) < self.radius + r + cfg.lane_margin:
                gap = ahead - self.radius - r
                cap = min(cap, max(0.0, cfg.gain * (gap - cfg.stand_off)))
        return cap
