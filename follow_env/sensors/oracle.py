"""The exact obstacle distance ``d`` and angle ``theta`` for tests and metrics.

``d`` is the shortest distance between the robot outline and any obstacle outline, and
``theta`` the angle of ``r`` (pointing from the obstacle to the robot) to the robot X axis,
exactly as the patent defines them ([0064]-[0071]) but computed from the true geometry
instead of sensor readings, for N robots at once (one call of
:func:`follow_env.geometry.outline_clearance_batch`). The person is not an obstacle here; her
clearance is reported apart by :func:`person_clearance`.
"""

from __future__ import annotations

from typing import overload

import numpy as np

from follow_env.geometry import CircleBatch, GeometryBatch, outline_clearance_batch
from follow_env.sensors.snapshot import SnapshotBatch, WorldSnapshot


@overload
def oracle(snapshot: SnapshotBatch) -> tuple[np.ndarray, np.ndarray]: ...


@overload
def oracle(snapshot: WorldSnapshot) -> tuple[float, float]: ...


def oracle(snapshot):
    """Exact ``(d, theta)`` of each robot's nearest obstacle (static obstacles, pedestrians).

    When a robot touches an obstacle (``d == 0``) ``r`` has no length; ``theta`` is then the
    direction from the contact point to the robot centre.

    Args:
        snapshot: the true state of N worlds (a :class:`WorldSnapshot` is the batch of one and
            gets plain floats back).

    Returns:
        ``(d, theta)``: (N,) ``d`` [m] (``inf`` when there is no obstacle) and (N,) ``theta``
        [rad] in the robot frame (``nan`` when there is no obstacle, or the contact point is
        the robot centre itself).
    """
    if isinstance(snapshot, WorldSnapshot):
        d, theta = oracle(SnapshotBatch.stack([snapshot]))
        return float(d[0]), float(theta[0])
    pose = snapshot.pose
    d, obstacle_point, robot_point = outline_clearance_batch(
        snapshot.robot.outline, pose, snapshot.geometry, snapshot.pedestrians)
    r = robot_point - obstacle_point
    touching = d == 0.0
    if touching.any():  # r has no length there: from the contact point to the centre
        r[touching] = pose[touching, :2] - obstacle_point[touching]
    rx, ry = r[:, 0], r[:, 1]
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    theta = np.arctan2(-s * rx + c * ry, c * rx + s * ry)
    theta[~np.isfinite(d) | (touching & (rx == 0.0) & (ry == 0.0))] = np.nan
    return d, theta


@overload
def person_clearance(snapshot: SnapshotBatch) -> np.ndarray: ...


@overload
def person_clearance(snapshot: WorldSnapshot) -> float: ...


def person_clearance(snapshot):
    """Exact distance between each robot outline and its person's footprint circle [m].

    Args:
        snapshot: the true state of N worlds (a :class:`WorldSnapshot` gets a float back).

    Returns:
        (N,) clearances [m], 0 when touching or overlapping.
    """
    if isinstance(snapshot, WorldSnapshot):
        return float(person_clearance(SnapshotBatch.stack([snapshot]))[0])
    d, _, _ = outline_clearance_batch(snapshot.robot.outline, snapshot.pose,
                                      GeometryBatch.empty(snapshot.n),
                                      CircleBatch.one_each(snapshot.person_circles))
    return d
