"""The true world state one control tick sees: what every simulated sensor reads from.

The world (``follow_env.world``) fills a :class:`WorldSnapshot` once per control tick; the
sensors turn it into the controller's :class:`~follow_env.controller.readings.Observation`
and the oracle turns it into the exact clearance for metrics. Nothing here imports pymunk.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from follow_env.controller.robot import RobotConfig
from follow_env.geometry import StaticGeometry


@dataclass(frozen=True, eq=False)
class WorldSnapshot:
    """True state of the world at time ``t`` (world frame, SI units).

    Attributes:
        t: simulation time [s].
        pose: (3,) true robot pose ``(x [m], y [m], yaw [rad])``.
        twist_world: (3,) true robot velocity ``(vx [m/s], vy [m/s], wz [rad/s])``, world frame.
        wheel_speeds: (n_wheels,) true wheel angular speeds [rad/s].
        head_angles: (2,) true head joint angles ``(yaw, pitch)`` [rad].
        person_position: (2,) the person's centre [m].
        person_height: height of the person's torso point the camera looks at [m].
        person_radius: radius of the person's footprint circle [m].
        static: the static obstacles.
        dynamic_circles: (m, 3) pedestrians ``(cx, cy, radius)`` [m], NOT the person.
        robot: the robot's outline, base and head.
    """

    t: float
    pose: np.ndarray
    twist_world: np.ndarray
    wheel_speeds: np.ndarray
    head_angles: np.ndarray
    person_position: np.ndarray
    person_height: float
    person_radius: float
    static: StaticGeometry
    dynamic_circles: np.ndarray
    robot: RobotConfig

    @cached_property
    def person_circle(self) -> np.ndarray:
        """(1, 3) the person's footprint ``(cx, cy, radius)`` [m]."""
        return np.array([[self.person_position[0], self.person_position[1],
                          self.person_radius]], dtype=float)

    @cached_property
    def range_circles(self) -> np.ndarray:
        """(m + 1, 3) every moving circle a range sensor sees: pedestrians and the person [m].

        The person is an obstacle for the lidar, IR and ultrasonic sensors (a real scanner
        cannot tell a leg from a pillar), but not for the oracle, which reports obstacles only.
        Computed once per snapshot and shared by the range sensors (do not modify it).
        """
        dynamic = np.asarray(self.dynamic_circles, dtype=float).reshape(-1, 3)
        return np.concatenate((dynamic, self.person_circle))
