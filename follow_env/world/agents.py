"""The person and the pedestrians: kinematic circles that walk their trajectories.

A kinematic body is moved by the world, not by forces: it pushes the robot out of its way
but is never pushed back (people do not yield to a robot bumping into them). At each key
time (every ``WorldConfig.agent_key_dt``, by default once per 20 Hz control period) the body
is put exactly on its trajectory point and given the velocity that carries it to the point
of the next key time; pymunk then moves it along that chord, physics step by physics step,
so contacts see the true motion and the body never drifts from its path (at a corner of
the walk the chord cuts it by at most ``speed * agent_key_dt / 2``). The velocity is clamped
to ``max_speed``; a trajectory faster than that is still followed exactly at the key times,
the excess showing up as a jump at the next key rather than as contact speed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import numpy as np
import pymunk

from follow_env.world.config import CollisionType

__all__ = ["WALKER_COLUMNS", "KinematicAgent", "Trajectory"]

WALKER_COLUMNS = 4
"""Columns of a walker's state row: x [m], y [m], path length [m], max speed [m/s]."""


class Trajectory(Protocol):
    """Anything with ``state(t) -> (position (2,) [m], velocity (2,) [m/s])``, world frame.

    Optional, used instead of ``state`` when present (``PersonTrajectory`` has both):
    ``point(t) -> (x, y)`` of floats, and ``positions(times (n,)) -> (n, 2)``, which the world
    calls for the key times of many periods ahead (:meth:`KinematicAgent.positions_at`); a
    trajectory with a true ``live`` attribute (changed while the episode runs) is read one
    control period ahead only.
    """

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]: ...


class _WalkerColumn:
    """A float of a walker's state row (column ``column`` of its row of the walkers array)."""

    def __init__(self, column: int, doc: str) -> None:
        self.column = column
        self.__doc__ = doc

    def __get__(self, agent: KinematicAgent | None, owner: type | None = None):
        if agent is None:
            return self
        return float(agent._walkers[agent._index, self.column])

    def __set__(self, agent: KinematicAgent, value: float) -> None:
        agent._walkers[agent._index, self.column] = value


class KinematicAgent:
    """A walking circle (the person or a pedestrian) in the pymunk space.

    Args:
        space: the space to add the body and shape to.
        trajectory: the walk; queried at ``t + time_offset``.
        radius: circle radius [m], > 0.
        collision_type: ``CollisionType.PERSON`` or ``CollisionType.PEDESTRIAN``.
        max_speed: clamp on the contact velocity [m/s], > 0.
        time_offset: trajectory time at world time 0 [s] (spawn re-sampling moves it on).
        on_change: called whenever ``trajectory`` or ``time_offset`` is set (the world's
            count of its walkers' revisions).
        walkers: the array the walker's state lives in, row ``index``
            (:data:`WALKER_COLUMNS`: x, y, path length, max speed), shared with the other
            walkers of its world (what the compiled period loop reads and writes); ``None``:
            an array of its own.

    Attributes:
        body: the kinematic body; ``shape``: its circle.
        x, y: current position on the trajectory [m], world frame.
        path_length: distance walked since the start [m].
        revision: grows whenever ``trajectory`` or ``time_offset`` is set, so the world knows
            to recompute the key points it took from them.
    """

    def __init__(self, space: pymunk.Space, trajectory: Trajectory, radius: float,
                 collision_type: CollisionType, max_speed: float,
                 time_offset: float = 0.0, on_change: Callable[[], None] | None = None,
                 walkers: np.ndarray | None = None, index: int = 0) -> None:
        self.revision = 0
        self._on_change = on_change
        if walkers is None:
            walkers, index = np.zeros((1, WALKER_COLUMNS)), 0
        self._walkers, self._index = walkers, index  # the same array object when pickled
        self.trajectory = trajectory
        self.radius = float(radius)
        self.max_speed = float(max_speed)
        self.time_offset = float(time_offset)
        self.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.shape = pymunk.Circle(self.body, self.radius)
        self.shape.collision_type = collision_type
        space.add(self.body, self.shape)
        self.path_length = 0.0
        self.x = 0.0
        self.y = 0.0
        self.place(0.0)

    x = _WalkerColumn(0, "Current x on the trajectory [m], world frame.")
    y = _WalkerColumn(1, "Current y on the trajectory [m], world frame.")
    path_length = _WalkerColumn(2, "Distance walked since the start [m].")
    max_speed = _WalkerColumn(3, "Clamp on the contact velocity [m/s].")

    @property
    def trajectory(self) -> Trajectory:
        """The walk, queried at ``t + time_offset``."""
        return self._trajectory

    @trajectory.setter
    def trajectory(self, trajectory: Trajectory) -> None:
        self._trajectory = trajectory
        self._changed()

    @property
    def time_offset(self) -> float:
        """Trajectory time at world time 0 [s]."""
        return self._time_offset

    @time_offset.setter
    def time_offset(self, offset: float) -> None:
        self._time_offset = float(offset)
        self._changed()

    def _changed(self) -> None:
        self.revision += 1
        if self._on_change is not None:
            self._on_change()

    def positions_at(self, times: np.ndarray) -> np.ndarray:
        """Trajectory positions at the world times ``times`` (n,) [s] -> (n, 2) [m].

        The same values as :meth:`position_at` at each time, in one call of the trajectory's
        ``positions`` when it has one.
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        positions = getattr(self.trajectory, "positions", None)
        if positions is not None:
            return np.asarray(positions(times + self.time_offset), dtype=float).reshape(-1, 2)
        out = np.empty((times.size, 2))
        for k, t in enumerate(times.tolist()):
            out[k] = self.position_at(t)
        return out

    def position_at(self, t: float) -> tuple[float, float]:
        """Trajectory position at world time ``t`` [s] -> (x [m], y [m])."""
        point = getattr(self.trajectory, "point", None)
        if point is not None:
            return point(t + self.time_offset)
        position, _ = self.trajectory.state(t + self.time_offset)
        return float(position[0]), float(position[1])

    def place(self, t: float) -> None:
        """Put the body at rest on its trajectory point of world time ``t`` [s]."""
        self.x, self.y = self.position_at(t)
        self.body.position = (self.x, self.y)
        self.body.velocity = (0.0, 0.0)
        if self.body.space is not None:
            self.body.space.reindex_shapes_for_body(self.body)

    def move_to(self, x1: float, y1: float, dt: float) -> None:
        """Set up the next ``dt`` [s] of physics steps to carry the body to ``(x1, y1)`` [m].

        The body is put on the current point and given the (clamped) velocity to the new
        point, which becomes the current point. ``(x1, y1)`` must be finite.
        """
        dx, dy = x1 - self.x, y1 - self.y
        step = math.sqrt(dx * dx + dy * dy)  # not math.hypot: the compiled loop's formula
        scale = 1.0 / dt
        if step * scale > self.max_speed:
            scale = self.max_speed / step
        self.body.position = (self.x, self.y)
        self.body.velocity = (dx * scale, dy * scale)
        self.path_length += step
        self.x, self.y = x1, y1

    def circle(self) -> tuple[float, float, float]:
        """``(x, y, radius)`` [m] of the current trajectory point."""
        return self.x, self.y, self.radius
