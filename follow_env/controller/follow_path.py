"""Module 1001, follow-path generation ("decision planning"), patent [0057]-[0063].

The head camera reports the person in its optical frame (z forward, x right, y down, [0057]);
the mount offsets and the head joint angles ([0058]) carry that point into the robot frame
(X forward, Y left, Z up, [0071]). Planar motion ignores Z ([0060]): the person is
``p = (X, Y)``, a stream of points updated at every detection, not a closed-form curve ([0062]).

The target ``pd = pr + p`` ([0063]) is kept in the odometry frame (``pr`` is the odometry pose),
smoothed there by an exponential moving average and held through short detection gaps; the
set-point ``p1 = pd - Ds`` ([0061]) is re-expressed relative to the robot at every tick:
``(X, Y)`` for an omnidirectional base, ``(X, Rz)`` with ``X = sqrt(X^2 + Y^2)``,
``Rz = atan2(Y, X)`` for a differential one ([0060], [0063]). Closer than ``Ds`` the robot does
not follow ([0063]).

An option beyond the patent, ``target: trail`` (default ``person``, the patent's rule): the
set-point is the point ``Ds`` behind the person along the way the person walked, kept in the
odometry frame (:mod:`follow_env.controller.trail`, docs/design.md §3.3).

Batching (``docs/batching.md``): the frame transforms take ``(3,)`` or ``(N, 3)`` points and
:class:`FollowPath` keeps one target per robot (state ``(N,)``, the trail ``(N, K, 2)``); a
missed detection or an unknown person is a ``nan`` row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from follow_env.config import choice, require, require_positive
from follow_env.controller.robot import HeadConfig
from follow_env.controller.trail import point_at_arc, polyline, prune, push

FOLLOW_TARGETS = ("person", "trail")
"""What ``follow.target`` may name: the person's current position (the patent, [0061]) or the
person's trail (:mod:`follow_env.controller.trail`)."""


def _points(*coordinates: np.ndarray) -> np.ndarray:
    """The points ``(..., k)`` with these ``k`` coordinates (arrays of one shape ``(...)``):
    ``np.stack(coordinates, axis=-1)``, written into one new float64 array (the frame changes
    and the set-points below run every tick; this is a third of np.stack's cost)."""
    out = np.empty((*np.shape(coordinates[0]), len(coordinates)))
    for k, coordinate in enumerate(coordinates):
        out[..., k] = coordinate
    return out


def camera_to_robot(
    point_cam: np.ndarray, head: HeadConfig, yaw: np.ndarray | float, pitch: np.ndarray | float
) -> np.ndarray:
    """Carry points from the camera optical frame into the robot frame (patent [0057]-[0058]).

    Chain: optical (x right, y down, z forward) -> head frame (X = z, Y = -x, Z = -y)
    -> ``+ head.camera_offset`` -> rotate by ``pitch`` about the head Y axis (positive pitch
    looks up: +X turns toward +Z) -> rotate by ``yaw`` about Z (positive turns left)
    -> ``+ head.pivot``.

    Args:
        point_cam: (3,) or (N, 3) points in the camera optical frame [m] (a ``nan`` row stays
            ``nan``).
        head: head geometry (pivot and camera offset) [m].
        yaw: head yaw joint angle(s) [rad], positive to the left: scalar or (N,).
        pitch: head pitch joint angle(s) [rad], positive looking up: scalar or (N,).

    Returns:
        (3,) or (N, 3): the points (X, Y, Z) in the robot frame [m]; one (3,) point with (N,)
        angles gives its (N, 3) places, e.g. the lens (the optical origin) of N heads.
    """
    q = np.asarray(point_cam, dtype=float)
    ox, oy, oz = head.camera_offset
    hx = q[..., 2] + ox
    hy = -q[..., 0] + oy
    hz = -q[..., 1] + oz
    cp, sp = np.cos(pitch), np.sin(pitch)
    px = cp * hx - sp * hz
    pz = sp * hx + cp * hz
    cy, sy = np.cos(yaw), np.sin(yaw)
    bx, by, bz = head.pivot
    return _points(cy * px - sy * hy + bx, sy * px + cy * hy + by, pz + bz)


def robot_to_camera(
    point_robot: np.ndarray, head: HeadConfig, yaw: np.ndarray | float,
    pitch: np.ndarray | float
) -> np.ndarray:
    """Carry robot-frame points into the camera optical frame: the exact inverse of
    :func:`camera_to_robot` (the simulated camera uses it).

    Args:
        point_robot: (3,) or (N, 3) points (X, Y, Z) in the robot frame [m].
        head: head geometry (pivot and camera offset) [m].
        yaw: head yaw joint angle(s) [rad], positive to the left: scalar or (N,).
        pitch: head pitch joint angle(s) [rad], positive looking up: scalar or (N,).

    Returns:
        (3,) or (N, 3): the points (x right, y down, z forward) in the camera optical
        frame [m].
    """
    q = np.asarray(point_robot, dtype=float)
    bx, by, bz = head.pivot
    qx = q[..., 0] - bx
    qy = q[..., 1] - by
    qz = q[..., 2] - bz
    cy, sy = np.cos(yaw), np.sin(yaw)
    px = cy * qx + sy * qy
    hy = -sy * qx + cy * qy
    cp, sp = np.cos(pitch), np.sin(pitch)
    hx = cp * px + sp * qz
    hz = -sp * px + cp * qz
    ox, oy, oz = head.camera_offset
    return _points(-(hy - oy), -(hz - oz), hx - ox)


def robot_to_odometry(p: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Carry robot-frame points into the odometry frame: ``pr + R(yaw) p`` ([0063]).

    Args:
        p: (..., 2) points (X, Y) in the robot frame [m] (further columns are ignored).
        pose: (..., 3) odometry poses (x [m], y [m], yaw [rad]).

    Returns:
        (..., 2) the points (x, y) in the odometry frame [m].
    """
    px, py = p[..., 0], p[..., 1]
    x, y, yaw = pose[..., 0], pose[..., 1], pose[..., 2]
    c, s = np.cos(yaw), np.sin(yaw)
    return _points(x + c * px - s * py, y + s * px + c * py)


def odometry_to_robot(q: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Carry odometry-frame points into the robot frame: ``R(yaw)^T (q - pr)``, the inverse
    of :func:`robot_to_odometry`.

    Args:
        q: (..., 2) points (x, y) in the odometry frame [m].
        pose: (..., 3) odometry poses (x [m], y [m], yaw [rad]).

    Returns:
        (..., 2) the points (X, Y) in the robot frame [m].
    """
    dx = q[..., 0] - pose[..., 0]
    dy = q[..., 1] - pose[..., 1]
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    return _points(c * dx + s * dy, -s * dx + c * dy)


@dataclass(frozen=True)
class FollowConfig:
    """Settings of module 1001 (patent [0060]-[0063]).

    Attributes:
        Ds: safety distance between robot and person [m] (> 0); the set-point ``p1`` is
            ``Ds`` short of the person along the line of sight.
        smoothing: weight of a new detection in the exponential moving average of the target
            ``pd`` in the odometry frame, in (0, 1]; 1 = no smoothing.
        hold_timeout: how long the last estimate is held through detection gaps [s] (>= 0).
        stop_inside_Ds: when the person is closer than ``Ds`` the robot does not follow
            (``p1`` keeps it where it is, [0063]); False lets ``p1`` back the robot off to
            ``Ds``.
        target: ``"person"`` (the patent: ``Ds`` short of the person along the line of
            sight) or ``"trail"`` (beyond the patent: ``Ds`` behind the person along the
            person's trail, :mod:`follow_env.controller.trail`).
        trail_spacing: ``trail`` only: least distance between consecutive stored trail
            points [m] (> 0).
        trail_length: ``trail`` only: capacity of the trail, in points (2 to 4096); the oldest
            point falls off a full trail.
    """

    Ds: float = 1.0
    smoothing: float = 0.5
    hold_timeout: float = 1.0
    stop_inside_Ds: bool = True
    target: Literal["person", "trail"] = "person"
    trail_spacing: float = 0.2
    trail_length: int = 64

    def __post_init__(self) -> None:
        require(math.isfinite(self.Ds) and self.Ds > 0.0, "Ds", f"must be > 0 [m], got {self.Ds}")
        require(
            0.0 < self.smoothing <= 1.0,
            "smoothing",
            f"must be in (0, 1] (1 = no smoothing), got {self.smoothing}",
        )
        require(
            math.isfinite(self.hold_timeout) and self.hold_timeout >= 0.0,
            "hold_timeout",
            f"must be >= 0 [s], got {self.hold_timeout}",
        )
        choice(self.target, "target", FOLLOW_TARGETS)
        require_positive(self, ("trail_spacing",), unit=" [m]")
        require(2 <= self.trail_length <= 4096, "trail_length",
                f"must be an integer in [2, 4096] (points), got {self.trail_length}")


class FollowPath:
    """Module 1001 for N robots. Keeps each person target ``pd = pr + R(yaw) p`` in the
    odometry frame, so a held estimate stays where the person was while the robot moves
    (patent [0063]: ``pd = pr + p``).

    Each detection ``p`` (robot frame) is carried into the odometry frame with the pose ``pr``
    at that tick and blended into ``pd`` by an exponential moving average; :meth:`setpoint`
    re-expresses ``pd`` in the robot frame of the current tick and stops ``Ds`` short of it:
    ``p1 = pd - Ds`` ([0061]).

    Args:
        config: the follow settings (shared by every robot).
        omnidirectional: True for a base with DOFs (X, Y) (mecanum, omni3); False for a
            differential base with DOFs (X, Rz) ([0060], [0063]).
        n: number of robots (state ``(n,)``); ``None`` = one robot (state of shape ``()``,
            the same code on 0-d arrays).
    """

    def __init__(self, config: FollowConfig, omnidirectional: bool, n: int | None = None) -> None:
        self.config = config
        self.omnidirectional = bool(omnidirectional)
        self.n = n
        shape = () if n is None else (int(n),)
        self._pd = np.zeros((*shape, 2))  # pd (x, y), odometry frame [m]
        self._seen = np.zeros(shape, dtype=bool)
        self._t_seen = np.full(shape, -np.inf)  # time of the last detection [s]
        self._t_now = np.full(shape, -np.inf)  # time of the last update [s]
        # target "trail": stored pd, newest first, odometry frame [m], and how many are valid
        self._trail = np.zeros((*shape, config.trail_length, 2))
        self._trail_count = np.zeros(shape, dtype=int)

    STATE = ("_pd", "_seen", "_t_seen", "_t_now", "_trail", "_trail_count")
    """The per-robot state arrays :meth:`update` advances (leading axis: the robot)."""

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the person of the robots in ``mask`` (``(n,)`` bool; ``None`` = all)."""
        keep = np.zeros(self._seen.shape, dtype=bool) if mask is None else ~np.asarray(mask)
        self._pd = np.where(keep[..., None], self._pd, 0.0)
        self._seen = keep & self._seen
        self._t_seen = np.where(keep, self._t_seen, -np.inf)
        self._t_now = np.where(keep, self._t_now, -np.inf)
        self._trail = np.where(keep[..., None, None], self._trail, 0.0)
        self._trail_count = np.where(keep, self._trail_count, 0)

    def _fresh(self, t: np.ndarray | float) -> np.ndarray:
        """A person estimate exists and is not older than ``hold_timeout`` at time ``t``."""
        age = t - np.where(self._seen, self._t_seen, 0.0)  # no inf - inf before a sighting
        return self._seen & (age <= self.config.hold_timeout)

    @property
    def visible(self) -> np.ndarray:
        """(n,) the estimate is fresh or held (not timed out) as of the last update."""
        return self._fresh(self._t_now)

    def update(self, t: np.ndarray | float, pose: np.ndarray, p: np.ndarray | None) -> None:
        """Take in this tick's detections.

        Args:
            t: (n,) time [s] (or a scalar).
            pose: (n, 3) odometry poses ``pr`` (x [m], y [m], yaw [rad]), odometry frame.
            p: (n, 2) person (X, Y) in the robot frame [m] (further columns, e.g. Z, are
                ignored); a ``nan`` row (or ``None`` for all) = the camera missed the person.
        """
        t = np.asarray(t, dtype=float) + np.zeros(self._seen.shape)
        pose = np.asarray(pose, dtype=float)
        if p is None:
            p = np.full((*self._seen.shape, 2), np.nan)
        p = np.asarray(p, dtype=float)
        target = robot_to_odometry(p, pose)
        xd, yd = target[..., 0], target[..., 1]
        got = np.isfinite(xd) & np.isfinite(yd)
        fresh = self._fresh(t)  # fresh: smooth, else start anew
        w = self.config.smoothing
        pd = self._pd
        self._pd = np.where(got[..., None],
                            np.where(fresh[..., None], pd + w * (target - pd), target), pd)
        self._seen = self._seen | got
        self._t_seen = np.where(got, t, self._t_seen)
        self._t_now = t
        if self.config.target == "trail":
            # a target started anew (first fix, or after a timeout) starts a new trail
            count = np.where(got & ~fresh, 0, self._trail_count)
            head = self._pd
            self._trail, count = push(self._trail, count, head, got, self.config.trail_spacing)
            self._trail_count = prune(self._trail, count, head, pose[..., :2])

    @property
    def pd(self) -> np.ndarray:
        """(n, 2) the targets ``pd`` (x, y) in the odometry frame [m] ([0063]; meaningful
        where :attr:`visible`), a read-only view of the state."""
        pd = self._pd.view()
        pd.setflags(write=False)
        return pd

    @property
    def trail(self) -> tuple[np.ndarray, np.ndarray]:
        """``target: trail``: ``(points (n, K, 2), count (n,))``, the stored targets, newest
        first, odometry frame [m] (``count`` of them valid; empty with ``target: person``)."""
        return self._trail, self._trail_count

    def person_relative(self, pose: np.ndarray) -> np.ndarray:
        """The current person estimates relative to the robots: ``R(yaw)^T (pd - pr)``.

        Args:
            pose: (n, 3) odometry poses (x [m], y [m], yaw [rad]).

        Returns:
            (n, 2) person (X, Y) in the robot frame [m]; a ``nan`` row where never seen or
            held longer than ``hold_timeout`` (as of the last :meth:`update`).
        """
        rel = odometry_to_robot(self._pd, np.asarray(pose, dtype=float))
        return np.where(self.visible[..., None], rel, np.nan)

    def setpoint(self, t: np.ndarray | float, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The follow set-points ``p1`` relative to the robots at time ``t`` and ``pose``:
        :meth:`setpoint_of` the estimates that are fresh or held at ``t``.

        Returns:
            ``(p1 (n, 2), following (n,))``, see :meth:`setpoint_of`.
        """
        pose = np.asarray(pose, dtype=float)
        rel = odometry_to_robot(self._pd, pose)
        return self.setpoint_of(np.where(self._fresh(t)[..., None], rel, np.nan), pose)

    def setpoint_of(self, person: np.ndarray,
                    pose: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The follow set-points ``p1`` for persons at ``person`` (patent [0061]-[0063]).

        * Omni base, DOFs (X, Y): ``p1 = (X, Y) * (1 - Ds/|p|)``, the point ``Ds`` short of
          the person along the line of sight ([0061]).
        * Differential base, DOFs (X, Rz): ``p1 = (sqrt(X^2 + Y^2) - Ds, atan2(Y, X))``
          ([0060], [0063]; ``atan2`` so a person behind gives ``Rz = pi``).
        * Inside ``Ds`` (``|p| < Ds``) with ``stop_inside_Ds``: no following ([0063]);
          ``p1 = (0, 0)`` (omni) or ``(0, atan2(Y, X))`` (differential: keep facing, do not
          move).
        * Person unknown (a ``nan`` row): ``p1 = (0, 0)``.
        * ``target: trail`` (beyond the patent): where the robot follows and a trail is
          stored, ``p1`` is the point ``q`` at arc length ``Ds`` behind the person along the
          trail (:func:`~follow_env.controller.trail.point_at_arc`), relative to the robot,
          ``(X, Y) = R(yaw)^T (q - pr)``: ``p1 = (X, Y)`` (omni) or
          ``(sqrt(X^2 + Y^2), atan2(Y, X))`` (differential). An empty trail, the dead zone
          and an unknown person keep the rules above.

        Args:
            person: (n, 2) person (X, Y) in the robot frame [m]; ``nan`` rows = unknown.
            pose: (n, 3) odometry poses ``pr`` (x [m], y [m], yaw [rad]) the person is
                relative to; needed by ``target: trail`` only (the trail is kept in the
                odometry frame).

        Returns:
            ``(p1, following)``: p1 (n, 2) in [m, m] or [m, rad]; ``following`` (n,) bool,
            True where ``p1`` is an active follow set-point (person known and not in the
            ``Ds`` dead zone).
        """
        person = np.asarray(person, dtype=float)
        X, Y = person[..., 0], person[..., 1]
        known = np.isfinite(X) & np.isfinite(Y)
        Ds = self.config.Ds
        dist = np.hypot(X, Y)
        inside = (dist < Ds) & self.config.stop_inside_Ds
        if self.omnidirectional:
            scale = np.where(dist > 0.0, 1.0 - Ds / np.where(dist > 0.0, dist, 1.0), 0.0)
            first, second = X * scale, Y * scale
            second = np.where(inside, 0.0, second)
        else:
            first, second = dist - Ds, np.arctan2(Y, X)
        first = np.where(inside, 0.0, first)
        p1 = np.where(known[..., None], _points(first, second), 0.0)
        following = known & ~inside
        if self.config.target == "trail":
            if pose is None:
                raise ValueError("FollowPath.setpoint_of: follow.target 'trail' needs the "
                                 "odometry pose")
            on_trail, ok = self._trail_setpoint(person, np.asarray(pose, dtype=float))
            use = following & (self._trail_count > 0) & ok
            p1 = np.where(use[..., None], on_trail, p1)
        return p1, following

    def _trail_setpoint(self, person: np.ndarray,
                        pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(p1 (n, 2), ok (n,))`` from the trail point ``Ds`` behind the person (see
        :meth:`setpoint_of`); ``ok`` is False where the trail is shorter than ``Ds``."""
        head = robot_to_odometry(person, pose)  # pd, odometry frame
        vertices = polyline(head, self._trail, self._trail_count, pose[..., :2])
        q, ok = point_at_arc(vertices, self.config.Ds)
        rel = odometry_to_robot(q, pose)
        X, Y = rel[..., 0], rel[..., 1]
        if self.omnidirectional:
            return rel, ok
        return _points(np.hypot(X, Y), np.arctan2(Y, X)), ok
