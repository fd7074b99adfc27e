"""The person and the pedestrians: kinematic circles that walk their trajectories.

A kinematic body is moved by the world, not by forces: it pushes the robot out of its way
but is never pushed back (people do not yield to a robot bumping into them). Each physics
step the body is put exactly on its trajectory at the step's start and given the velocity
that carries it to the trajectory point at the step's end, so contacts see the true motion
and the body never drifts from its path. The velocity is clamped to ``max_speed``; a
trajectory faster than that is still followed exactly, the excess showing up as a jump at
the next step rather than as contact speed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np
import pymunk

from follow_env.world.config import CollisionType

__all__ = ["KinematicAgent", "Trajectory"]


class Trajectory(Protocol):
    """Anything with ``state(t) -> (position (2,) [m], velocity (2,) [m/s])``, world frame.

    An optional ``positions(times) -> (n, 2)`` (as ``PersonTrajectory`` has) is used to get
    all the points of a control period in one call.
    """

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]: ...


class KinematicAgent:
    """A walking circle (the person or a pedestrian) in the pymunk space.

    Args:
        space: the space to add the body and shape to.
        trajectory: the walk; queried at ``t + time_offset``.
        radius: circle radius [m], > 0.
        collision_type: ``CollisionType.PERSON`` or ``CollisionType.PEDESTRIAN``.
        max_speed: clamp on the contact velocity [m/s], > 0.
        time_offset: trajectory time at world time 0 [s] (spawn re-sampling moves it on).

    Attributes:
        body: the kinematic body; ``shape``: its circle.
        x, y: current position on the trajectory [m], world frame.
        path_length: distance walked since the start [m].
    """

    def __init__(self, space: pymunk.Space, trajectory: Trajectory, radius: float,
                 collision_type: CollisionType, max_speed: float,
                 time_offset: float = 0.0) -> None:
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

    def position_at(self, t: float) -> tuple[float, float]:
        """Trajectory position at world time ``t`` [s] -> (x [m], y [m])."""
        position, _ = self.trajectory.state(t + self.time_offset)
        return float(position[0]), float(position[1])

    def place(self, t: float) -> None:
        """Put the body at rest on its trajectory point of world time ``t`` [s]."""
        self.x, self.y = self.position_at(t)
        self.body.position = (self.x, self.y)
        self.body.velocity = (0.0, 0.0)
        if self.body.space is not None:
            self.body.space.reindex_shapes_for_body(self.body)

    def begin_step(self, t_end: float, dt: float) -> bool:
        """Set up the physics step that ends at world time ``t_end`` [s] and lasts ``dt``.

        The body is put on the current trajectory point and given the (clamped) velocity to
        the point of ``t_end``, which becomes the current point.

        Returns:
            False if the trajectory point is not finite (the body is left untouched).
        """
        x1, y1 = self.position_at(t_end)
        if not (math.isfinite(x1) and math.isfinite(y1)):
            return False
        self.move_to(x1, y1, dt)
        return True

    def positions_at(self, times: Sequence[float]) -> list[list[float]]:
        """Trajectory points at the world times ``times`` (n floats) [s] -> n ``[x, y]`` [m].

        One call for all the physics steps of a control period (the same points as
        :meth:`position_at`, which may be non-finite: the caller checks).
        """
        shifted = [t + self.time_offset for t in times]
        positions = getattr(self.trajectory, "positions", None)
        if positions is None:  # a bare ``Trajectory``: one ``state`` call per time
            return [[float(v) for v in self.trajectory.state(t)[0]] for t in shifted]
        return positions(shifted).tolist()

    def move_to(self, x1: float, y1: float, dt: float) -> None:
        """Set up a physics step of ``dt`` [s] that carries the body to ``(x1, y1)`` [m].

        The body is put on the current point and given the (clamped) velocity to the new
        point, which becomes the current point. ``(x1, y1)`` must be finite.
        """
        dx, dy = x1 - self.x, y1 - self.y
        step = math.hypot(dx, dy)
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
