"""Simulated head camera with a person detector (patent [0057]-[0058]).

The detector reports the person's torso point in the camera optical frame (x right, y down,
z forward). The point is carried from the world into the robot frame and then into the
optical frame with :func:`follow_env.controller.follow_path.robot_to_camera`, the exact
inverse of the transform the controller applies, so the only errors are the simulated ones:

* field of view: the point must lie within ``+-hfov/2`` horizontally and ``+-vfov/2``
  vertically of the optical axis, in front of the lens, and between ``range_min`` and
  ``range_max`` from it;
* occlusion: the floor-plane line from the camera to the person's centre must not touch a
  static obstacle or a pedestrian (:func:`follow_env.geometry.segment_blocked_batch`, all N
  robots in one call; obstacles are taller than the camera);
* missed detections with probability ``miss_prob``;
* isotropic Gaussian noise on the point whose standard deviation grows linearly with the
  distance: ``noise_std_per_m * |point|``.

Why a frame has no detection: :attr:`Camera.reason` holds, after each :meth:`Camera.measure`,
one :class:`Sight` code per robot, the first that applies in the order ``OUT_OF_RANGE``
(lens distance outside ``[range_min, range_max]``), ``OUT_OF_VIEW`` (behind the lens or outside
the angular field of view), ``OCCLUDED`` (line of sight blocked), ``MISSED`` (the random
detector miss); ``SEEN`` when detected. It is computed from the same quantities the detection
uses and draws nothing, so it changes no random draw and no reading (the failure causes of
docs/design.md §7 read it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from follow_env.config import require
from follow_env.controller.follow_path import camera_to_robot, robot_to_camera
from follow_env.controller.readings import CameraDetection
from follow_env.geometry import segment_blocked_batch
from follow_env.sensors.common import Device
from follow_env.sensors.snapshot import SnapshotBatch

_LENS = np.zeros(3)
"""The lens, the origin of the optical frame [m] (read-only): ``camera_to_robot(_LENS, head,
yaw, pitch)`` is each robot's lens position in its robot frame."""
_LENS.setflags(write=False)


@dataclass(frozen=True)
class CameraConfig:
    """The head camera and its person detector.

    Attributes:
        hfov: horizontal field of view [rad], in (0, pi).
        vfov: vertical field of view [rad], in (0, pi).
        range_min: closer than this the detector fails (the person fills the image) [m] (> 0).
        range_max: farther than this the detector fails [m] (> range_min).
        noise_std_per_m: noise standard deviation per metre of distance [m/m] (>= 0).
        miss_prob: probability of missing a visible person, in [0, 1).
    """

    hfov: float = 1.2
    vfov: float = 0.9
    range_min: float = 0.2
    range_max: float = 8.0
    noise_std_per_m: float = 0.02
    miss_prob: float = 0.05

    def __post_init__(self) -> None:
        require(0.0 < self.hfov < math.pi, "hfov", f"must be in (0, pi) [rad], got {self.hfov}")
        require(0.0 < self.vfov < math.pi, "vfov", f"must be in (0, pi) [rad], got {self.vfov}")
        require(math.isfinite(self.range_min) and self.range_min > 0.0, "range_min",
                f"must be > 0 [m], got {self.range_min}")
        require(math.isfinite(self.range_max) and self.range_max > self.range_min, "range_max",
                f"must be finite and > range_min ({self.range_min}) [m], got {self.range_max}")
        require(math.isfinite(self.noise_std_per_m) and self.noise_std_per_m >= 0.0,
                "noise_std_per_m", f"must be >= 0, got {self.noise_std_per_m}")
        require(0.0 <= self.miss_prob < 1.0, "miss_prob",
                f"must be in [0, 1), got {self.miss_prob}")


class Sight(IntEnum):
    """Why the camera did or did not detect the person in one frame (module docstring)."""

    SEEN = 0
    MISSED = 1
    OUT_OF_VIEW = 2
    OUT_OF_RANGE = 3
    OCCLUDED = 4


class Camera(Device):
    """Detects the person for N robots: a batched :class:`CameraDetection` or ``None``.

    Attributes:
        reason: (N,) int8 :class:`Sight` code of each robot's last frame (empty before the
            first :meth:`measure`).
    """

    name = "camera"

    def __init__(self, config: CameraConfig) -> None:
        self.config = config
        self.reason = np.zeros(0, dtype=np.int8)

    def n_draws(self, snapshot: SnapshotBatch) -> tuple[int, int]:
        """Three noise samples (one per axis) and one miss sample per frame."""
        return 3, 1

    def in_view(self, point_cam: np.ndarray) -> np.ndarray:
        """Which optical-frame points are inside the field of view and the range limits?

        Args:
            point_cam: (..., 3) points (x right, y down, z forward) [m].

        Returns:
            (...,) bool.
        """
        return self._in_view(point_cam, self._in_range(_norm(point_cam)))

    def _in_range(self, distance: np.ndarray) -> np.ndarray:
        """Which distances from the lens [m] lie within ``[range_min, range_max]``?"""
        cfg = self.config
        return (distance >= cfg.range_min) & (distance <= cfg.range_max)

    def _in_view(self, point_cam: np.ndarray, in_range: np.ndarray) -> np.ndarray:
        """:meth:`in_view` given which of the points are within the range limits."""
        cfg = self.config
        x, y, z = point_cam[..., 0], point_cam[..., 1], point_cam[..., 2]
        return (in_range & (z > 0.0)
                & (np.abs(np.arctan2(x, z)) <= 0.5 * cfg.hfov)
                & (np.abs(np.arctan2(y, z)) <= 0.5 * cfg.vfov))

    def measure(self, snapshot: SnapshotBatch, normals: np.ndarray, uniforms: np.ndarray,
                mask: np.ndarray | None = None) -> CameraDetection | None:
        """One frame of every robot.

        Args:
            snapshot: the true state of the N worlds; ``head_angles`` are the joint angles.
            normals: (N, 3) point noise samples; uniforms: (N, 1) miss samples.

        Returns:
            ``point`` (N, 3): each person's torso point in the optical frame [m], a row of
            ``nan`` where out of view, occluded or missed; ``stamp`` (N,): ``snapshot.t``
            (``nan`` where missed). ``None`` when every robot missed.
        """
        cfg = self.config
        head = snapshot.robot.head
        yaw, pitch = snapshot.head_angles[:, 0], snapshot.head_angles[:, 1]
        x, y, heading = snapshot.pose[:, 0], snapshot.pose[:, 1], snapshot.pose[:, 2]
        c, s = np.cos(heading), np.sin(heading)
        dx = snapshot.person_position[:, 0] - x
        dy = snapshot.person_position[:, 1] - y
        person_robot = np.empty((snapshot.n, 3))  # robot frame [m], column by column
        person_robot[:, 0] = c * dx + s * dy
        person_robot[:, 1] = -s * dx + c * dy
        person_robot[:, 2] = snapshot.person_height
        point = robot_to_camera(person_robot, head, yaw, pitch)
        distance = _norm(point)
        in_range = self._in_range(distance)
        in_view = self._in_view(point, in_range)
        detected = uniforms[:, 0] >= cfg.miss_prob
        seen = detected & in_view
        blocked = np.zeros(snapshot.n, dtype=bool)
        if in_view.any():
            lens = camera_to_robot(_LENS, head, yaw, pitch)  # (N, 3), robot frames
            lx, ly = lens[:, 0], lens[:, 1]
            lens_world = np.empty((snapshot.n, 2))  # world frame [m]
            lens_world[:, 0] = x + c * lx - s * ly
            lens_world[:, 1] = y + s * lx + c * ly
            blocked = segment_blocked_batch(lens_world, snapshot.person_position,
                                            snapshot.geometry, snapshot.pedestrians)
            seen &= ~blocked
        # the first that holds of: seen, out of range, out of view, occluded; else missed
        # (written last-first, so that an earlier one overwrites a later one; the codes as
        # plain ints, which numpy stores without converting an enum member each time)
        reason = np.full(snapshot.n, Sight.MISSED.value, dtype=np.int8)
        reason[blocked] = Sight.OCCLUDED.value
        reason[~in_view] = Sight.OUT_OF_VIEW.value
        reason[~in_range] = Sight.OUT_OF_RANGE.value
        reason[seen] = Sight.SEEN.value
        self.reason = reason
        if not seen.any():
            return None
        measured = point + (cfg.noise_std_per_m * distance)[:, None] * normals
        measured[~seen] = np.nan
        stamp = np.where(seen, snapshot.t, np.nan)
        return CameraDetection(point=measured, stamp=stamp)


def _norm(point: np.ndarray) -> np.ndarray:
    """(...,) length of (..., 3) points [m]."""
    x, y, z = point[..., 0], point[..., 1], point[..., 2]
    return np.sqrt(x * x + y * y + z * z)
