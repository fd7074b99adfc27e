"""The person's trail and the trail-following set-point: an option of module 1001, beyond the
patent (``follow.target: trail``; docs/design.md §3.3).

The patent's set-point stops ``Ds`` short of the person's *current* position along the line
of sight (``p1 = pd - Ds``, [0061]-[0063]), so a follower cuts the corner the person walked
round. With ``follow.target: trail`` module 1001 also keeps the person's recent positions, the
smoothed target ``pd`` of :class:`~follow_env.controller.follow_path.FollowPath`, in the
odometry frame (``pr`` is the odometry pose, docs/design.md §2.3), and the set-point is the
point ``Ds`` behind the person measured *along* the way the person walked.

The trail of one robot is a polyline, newest vertex first::

    pd, q_0, q_1, ..., q_{c-1}, pr

``pd`` the current target, ``q_k`` the ``c`` stored points (``q_0`` the newest), ``pr`` the
robot's own position (x, y): the robot still has to go from where it is to the oldest point
it has not passed. The set-point is the point at arc length ``Ds`` from ``pd`` along this
polyline, interpolated inside a segment. With no stored point the polyline is ``pd, pr``, the
line of sight, and that point is the patent's ``p1``. Since an arc is never shorter than the
chord, the polyline is shorter than ``Ds`` only when the person is closer than ``Ds``, the
patent's dead zone ([0063]).

Storage: a fixed-capacity shift register per robot, ``points`` ``(..., K, 2)`` (odometry frame
[m], newest first) with a ``count`` ``(...,)`` of valid entries; a new ``pd`` enters at index 0
once it is ``trail_spacing`` from the newest stored point, and the oldest falls off a full
register. Pruning: a stored point is *passed* when the robot is beyond it in the direction the
person walked from it, ``(pr - q_k) . (q_{k-1} - q_k) > 0`` (``q_{-1} = pd``); passed points
are dropped from the old end up to the newest passed one, so the set-point never lies behind
the robot and the register holds only the way still ahead.

Every function takes any leading batch shape ``(...)``: ``()`` for one robot, ``(N,)`` for N.
"""

from __future__ import annotations

import numpy as np


def push(points: np.ndarray, count: np.ndarray, p: np.ndarray, add: np.ndarray,
         spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Store ``p`` as the newest trail point where ``add`` holds and ``p`` is at least
    ``spacing`` from the newest stored point (or nothing is stored yet).

    Args:
        points: (..., K, 2) stored points, newest first, odometry frame [m].
        count: (...,) number of valid entries of ``points``.
        p: (..., 2) the new point (the target ``pd``), odometry frame [m].
        add: (...,) bool, where a point may be stored (this tick's detections).
        spacing: least distance between consecutive stored points [m] (> 0).

    Returns:
        ``(points, count)`` after the push: the others shifted one place older, the oldest
        of a full register dropped.
    """
    gap = np.hypot(p[..., 0] - points[..., 0, 0], p[..., 1] - points[..., 0, 1])
    store = add & ((count == 0) | (gap >= spacing))
    shifted = np.concatenate((p[..., None, :], points[..., :-1, :]), axis=-2)
    capacity = points.shape[-2]
    return (np.where(store[..., None, None], shifted, points),
            np.where(store, np.minimum(count + 1, capacity), count))


def prune(points: np.ndarray, count: np.ndarray, head: np.ndarray,
          robot: np.ndarray) -> np.ndarray:
    """Drop the stored points the robot has passed: the new ``count``.

    ``q_k`` is passed when ``(pr - q_k) . (q_{k-1} - q_k) > 0`` with ``q_{-1} = head``; every
    point older than the newest passed one goes with it.

    Args:
        points: (..., K, 2) stored points, newest first, odometry frame [m].
        count: (...,) number of valid entries.
        head: (..., 2) the current target ``pd``, odometry frame [m].
        robot: (..., 2) robot position ``pr`` (x, y), odometry frame [m].

    Returns:
        (...,) the number of points kept (the newest ones).
    """
    newer = np.concatenate((head[..., None, :], points[..., :-1, :]), axis=-2)
    ahead = np.sum((robot[..., None, :] - points) * (newer - points), axis=-1)
    capacity = points.shape[-2]
    index = np.arange(capacity)
    passed = (ahead > 0.0) & (index < count[..., None])
    # newest passed index + 1 points go (none passed: all stay)
    newest_passed = np.where(passed.any(axis=-1), np.argmax(passed, axis=-1), count)
    return np.minimum(count, newest_passed)


def polyline(head: np.ndarray, points: np.ndarray, count: np.ndarray,
             tail: np.ndarray) -> np.ndarray:
    """The trail as a polyline of fixed length: ``head``, the ``count`` stored points, then
    ``tail`` repeated (zero-length segments) to fill the ``K + 2`` vertices.

    Args:
        head: (..., 2) the current target ``pd`` [m].
        points: (..., K, 2) stored points, newest first [m].
        count: (...,) number of valid entries.
        tail: (..., 2) the robot position ``pr`` [m] (all in the odometry frame).

    Returns:
        (..., K + 2, 2) vertices, newest first.
    """
    valid = np.arange(points.shape[-2]) < count[..., None]
    stored = np.where(valid[..., None], points, tail[..., None, :])
    return np.concatenate((head[..., None, :], stored, tail[..., None, :]), axis=-2)


def arc_lengths(vertices: np.ndarray) -> np.ndarray:
    """Arc length from the first vertex to each vertex [m].

    Args:
        vertices: (..., M, 2) polyline vertices [m].

    Returns:
        (..., M) cumulative lengths, 0 at the first vertex.
    """
    step = np.hypot(*np.moveaxis(np.diff(vertices, axis=-2), -1, 0))
    return np.concatenate((np.zeros((*vertices.shape[:-2], 1)), np.cumsum(step, axis=-1)),
                          axis=-1)


def point_at_arc(vertices: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """The point at arc length ``s`` from the first vertex along a polyline, linearly
    interpolated inside its segment.

    Args:
        vertices: (..., M, 2) polyline vertices, M >= 2 [m].
        s: arc length [m] (> 0).

    Returns:
        ``(point (..., 2), ok (...,))``: ``ok`` is False where the polyline is shorter than
        ``s`` (``point`` is then its last vertex).
    """
    arc = arc_lengths(vertices)
    ok = arc[..., -1] >= s
    # segment j runs from vertex j to j + 1: the first one whose end reaches s
    j = np.minimum(np.argmax(arc[..., 1:] >= s, axis=-1), vertices.shape[-2] - 2)
    j = np.where(ok, j, vertices.shape[-2] - 2)
    start = np.take_along_axis(vertices, j[..., None, None], axis=-2)[..., 0, :]
    end = np.take_along_axis(vertices, j[..., None, None] + 1, axis=-2)[..., 0, :]
    s0 = np.take_along_axis(arc, j[..., None], axis=-1)[..., 0]
    s1 = np.take_along_axis(arc, j[..., None] + 1, axis=-1)[..., 0]
    length = s1 - s0
    u = np.where(ok & (length > 0.0), (s - s0) / np.where(length > 0.0, length, 1.0), 1.0)
    return start + u[..., None] * (end - start), ok
