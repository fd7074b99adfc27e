"""The exact obstacle distance ``d`` and angle ``theta`` for tests and metrics (SPEC §2.1).

``d`` is the shortest distance between the robot outline and any obstacle outline, and
``theta`` the angle of ``r`` (pointing from the obstacle to the robot) to the robot X axis,
exactly as the patent defines them ([0064]-[0071]) but computed from the true geometry
instead of sensor readings. The person is not an obstacle here; her clearance is reported
apart by :func:`person_clearance`.
"""

from __future__ import annotations

import math

import numpy as np

from follow_env.geometry import StaticGeometry, outline_clearance
from follow_env.sensors.snapshot import WorldSnapshot

_EMPTY = StaticGeometry.empty()


def oracle(snapshot: WorldSnapshot) -> tuple[float, float]:
    """Exact ``(d, theta)`` of the nearest obstacle (static obstacles and pedestrians).

    When the robot touches an obstacle (``d == 0``) ``r`` has no length; ``theta`` is then the
    direction from the contact point to the robot centre.

    Args:
        snapshot: the true world state.

    Returns:
        ``(d, theta)``: ``d`` [m] (``inf`` when there is no obstacle) and ``theta`` [rad] in
        the robot frame (``nan`` when there is no obstacle, or the contact point is the robot
        centre itself).
    """
    pose = np.asarray(snapshot.pose, dtype=float)
    d, obstacle_point, robot_point = outline_clearance(
        snapshot.robot.outline, pose, snapshot.static, snapshot.dynamic_circles)
    if not math.isfinite(d):
        return math.inf, math.nan
    rx, ry = robot_point - obstacle_point
    if d == 0.0:
        rx, ry = pose[:2] - obstacle_point
        if rx == 0.0 and ry == 0.0:
            return 0.0, math.nan
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return d, math.atan2(-s * rx + c * ry, c * rx + s * ry)


def person_clearance(snapshot: WorldSnapshot) -> float:
    """Exact distance between the robot outline and the person's footprint circle [m].

    Args:
        snapshot: the true world state.

    Returns:
        The clearance [m], 0 when touching or overlapping.
    """
    d, _, _ = outline_clearance(snapshot.robot.outline, np.asarray(snapshot.pose, dtype=float),
                                _EMPTY, snapshot.person_circle)
    return d
