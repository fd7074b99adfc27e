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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.controller.robot import HeadConfig
from follow_env.controller.schema import require

_FLOAT = np.dtype(float)


def camera_to_robot(
    point_cam: np.ndarray, head: HeadConfig, yaw: float, pitch: float
) -> np.ndarray:
    """Carry a point from the camera optical frame into the robot frame (patent [0057]-[0058]).

    Chain: optical (x right, y down, z forward) -> head frame (X = z, Y = -x, Z = -y)
    -> ``+ head.camera_offset`` -> rotate by ``pitch`` about the head Y axis (positive pitch
    looks up: +X turns toward +Z) -> rotate by ``yaw`` about Z (positive turns left)
    -> ``+ head.pivot``.

    Args:
        point_cam: (3,) point in the camera optical frame [m].
        head: head geometry (pivot and camera offset) [m].
        yaw: head yaw joint angle [rad], positive to the left.
        pitch: head pitch joint angle [rad], positive looking up.

    Returns:
        (3,) the point (X, Y, Z) in the robot frame [m].
    """
    return np.array(_camera_to_robot(point_cam, head, yaw, pitch))


def _camera_to_robot(point_cam, head: HeadConfig, yaw: float,
                     pitch: float) -> tuple[float, float, float]:
    """:func:`camera_to_robot` as a tuple of floats (the controller's per-tick path)."""
    ox, oy, oz = head.camera_offset
    if (type(point_cam) is np.ndarray and point_cam.shape == (3,)
            and point_cam.dtype is _FLOAT):
        cx, cy_, cz = point_cam.tolist()
    else:
        cx, cy_, cz = float(point_cam[0]), float(point_cam[1]), float(point_cam[2])
    hx = cz + ox
    hy = -cx + oy
    hz = -cy_ + oz
    cp, sp = math.cos(pitch), math.sin(pitch)
    px = cp * hx - sp * hz
    pz = sp * hx + cp * hz
    cy, sy = math.cos(yaw), math.sin(yaw)
    bx, by, bz = head.pivot
    return cy * px - sy * hy + bx, sy * px + cy * hy + by, pz + bz


def robot_to_camera(
    point_robot: np.ndarray, head: HeadConfig, yaw: float, pitch: float
) -> np.ndarray:
    """Carry a robot-frame point into the camera optical frame: the exact inverse of
    :func:`camera_to_robot` (the simulated camera uses it).

    Args:
        point_robot: (3,) point (X, Y, Z) in the robot frame [m].
        head: head geometry (pivot and camera offset) [m].
        yaw: head yaw joint angle [rad], positive to the left.
        pitch: head pitch joint angle [rad], positive looking up.

    Returns:
        (3,) the point (x right, y down, z forward) in the camera optical frame [m].
    """
    bx, by, bz = head.pivot
    qx = float(point_robot[0]) - bx
    qy = float(point_robot[1]) - by
    qz = float(point_robot[2]) - bz
    cy, sy = math.cos(yaw), math.sin(yaw)
    px = cy * qx + sy * qy
    hy = -sy * qx + cy * qy
    cp, sp = math.cos(pitch), math.sin(pitch)
    hx = cp * px + sp * qz
    hz = -sp * px + cp * qz
    ox, oy, oz = head.camera_offset
    return np.array([-(hy - oy), -(hz - oz), hx - ox])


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
    """

    Ds: float = 1.0
    smoothing: float = 0.5
    hold_timeout: float = 1.0
    stop_inside_Ds: bool = True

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


class FollowPath:
    """Module 1001. Keeps the person target ``pd = pr + R(yaw) p`` in the odometry frame, so a
    held estimate stays where the person was while the robot moves (patent [0063]:
    ``pd = pr + p``).

    Each detection ``p`` (robot frame) is carried into the odometry frame with the pose ``pr``
    at that tick and blended into ``pd`` by an exponential moving average; the set-point
    :meth:`setpoint` re-expresses ``pd`` in the robot frame of the current tick and stops
    ``Ds`` short of it: ``p1 = pd - Ds`` ([0061]).

    Args:
        config: the follow settings.
        omnidirectional: True for a base with DOFs (X, Y) (mecanum, omni3); False for a
            differential base with DOFs (X, Rz) ([0060], [0063]).
    """

    def __init__(self, config: FollowConfig, omnidirectional: bool) -> None:
        self.config = config
        self.omnidirectional = bool(omnidirectional)
        self.reset()

    def reset(self) -> None:
        """Forget the person."""
        self._xd = 0.0  # pd, odometry frame [m]
        self._yd = 0.0
        self._seen = False
        self._t_seen = -math.inf  # time of the last detection [s]
        self._t_now = -math.inf  # time of the last update [s]

    def _fresh(self, t: float) -> bool:
        """A person estimate exists and is not older than ``hold_timeout`` at time ``t``."""
        return self._seen and t - self._t_seen <= self.config.hold_timeout

    @property
    def visible(self) -> bool:
        """The estimate is fresh or held (not timed out) at the time of the last update."""
        return self._fresh(self._t_now)

    def update(self, t: float, pose: np.ndarray, p: np.ndarray | None) -> None:
        """Take in this tick's detection.

        Args:
            t: time [s].
            pose: (3,) odometry pose ``pr`` (x [m], y [m], yaw [rad]) in the odometry frame.
            p: (2,) person (X, Y) in the robot frame [m] (further entries, e.g. Z, are
                ignored), or ``None`` when the camera missed the person.
        """
        point = None if p is None else (float(p[0]), float(p[1]))
        self._track(t, float(pose[0]), float(pose[1]), float(pose[2]), point)

    def _track(self, t: float, x: float, y: float, yaw: float,
               p: tuple[float, float] | None) -> tuple[float, float] | None:
        """Take in this tick's detection ``p`` (robot frame (X, Y) [m] or ``None``) at the
        odometry pose ``(x, y, yaw)``, then return :meth:`person_relative` (floats, no arrays:
        the controller's per-tick path; :meth:`update` calls it too).

        Returns:
            The person (X, Y) in the robot frame [m], or ``None`` when not visible.
        """
        self._t_now = t = float(t)
        c, s = math.cos(yaw), math.sin(yaw)
        hold = self.config.hold_timeout
        if p is not None:
            px, py = p
            xd = x + c * px - s * py
            yd = y + s * px + c * py
            if self._seen and t - self._t_seen <= hold:  # fresh: smooth, else start anew
                w = self.config.smoothing
                self._xd += w * (xd - self._xd)
                self._yd += w * (yd - self._yd)
            else:
                self._xd, self._yd = xd, yd
            self._seen = True
            self._t_seen = t
        if not (self._seen and t - self._t_seen <= hold):
            return None
        dx = self._xd - x
        dy = self._yd - y
        return c * dx + s * dy, -s * dx + c * dy

    def _relative(self, pose: np.ndarray) -> tuple[float, float]:
        """``pd`` in the robot frame of ``pose``: ``R(yaw)^T (pd - pr)`` [m]."""
        dx = self._xd - float(pose[0])
        dy = self._yd - float(pose[1])
        yaw = float(pose[2])
        c, s = math.cos(yaw), math.sin(yaw)
        return c * dx + s * dy, -s * dx + c * dy

    def person_relative(self, pose: np.ndarray) -> np.ndarray | None:
        """The current person estimate relative to the robot.

        Args:
            pose: (3,) odometry pose (x [m], y [m], yaw [rad]).

        Returns:
            (2,) person (X, Y) in the robot frame [m], or ``None`` if never seen or held
            longer than ``hold_timeout`` (as of the last :meth:`update`).
        """
        if not self.visible:
            return None
        return np.array(self._relative(pose))

    def setpoint(self, t: float, pose: np.ndarray) -> tuple[np.ndarray, bool]:
        """The follow set-point ``p1`` relative to the robot (patent [0061], [0063]).

        * Omni base, DOFs (X, Y): ``p1 = (X, Y) * (1 - Ds/|p|)``, the point ``Ds`` short of
          the person along the line of sight.
        * Differential base, DOFs (X, Rz): ``p1 = (sqrt(X^2 + Y^2) - Ds, atan2(Y, X))``.
        * Inside ``Ds`` (``|p| < Ds``) with ``stop_inside_Ds``: no following; ``p1 = (0, 0)``
          (omni) or ``(0, atan2(Y, X))`` (differential: keep facing, do not move).
        * Person unknown or timed out: ``p1 = (0, 0)``.

        Args:
            t: time [s].
            pose: (3,) odometry pose (x [m], y [m], yaw [rad]).

        Returns:
            ``(p1, following)``: p1 (2,) in [m, m] or [m, rad]; ``following`` is True when
            ``p1`` is an active follow set-point (person known and not in the ``Ds`` dead zone).
        """
        if not self._fresh(float(t)):
            return np.zeros(2), False
        p1, following = self._setpoint(*self._relative(pose))
        return np.array(p1), following

    def _setpoint(self, X: float, Y: float) -> tuple[tuple[float, float], bool]:
        """:meth:`setpoint` for a known person at (X, Y) in the robot frame [m], as floats."""
        dist = math.hypot(X, Y)
        Ds = self.config.Ds
        if dist < Ds and self.config.stop_inside_Ds:
            if self.omnidirectional:
                return (0.0, 0.0), False
            return (0.0, math.atan2(Y, X)), False
        if self.omnidirectional:
            scale = 1.0 - Ds / dist if dist > 0.0 else 0.0
            return (X * scale, Y * scale), True
        return (dist - Ds, math.atan2(Y, X)), True
