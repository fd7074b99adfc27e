"""Simulated head camera with a person detector (patent [0057]-[0058]).

The detector reports the person's torso point in the camera optical frame (x right, y down,
z forward). The point is carried from the world into the robot frame and then into the
optical frame with :func:`follow_env.controller.follow_path.robot_to_camera`, the exact
inverse of the transform the controller applies, so the only errors are the simulated ones:

* field of view: the point must lie within ``+-hfov/2`` horizontally and ``+-vfov/2``
  vertically of the optical axis, in front of the lens, and between ``range_min`` and
  ``range_max`` from it;
* occlusion: the floor-plane line from the camera to the person's centre must not touch a
  static obstacle or a pedestrian (:func:`follow_env.geometry.segment_blocked`; obstacles are
  taller than the camera);
* missed detections with probability ``miss_prob``;
* isotropic Gaussian noise on the point whose standard deviation grows linearly with the
  distance: ``noise_std_per_m * |point|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.controller.follow_path import camera_to_robot, robot_to_camera
from follow_env.controller.readings import CameraDetection
from follow_env.controller.schema import require
from follow_env.geometry import segment_blocked
from follow_env.sensors.snapshot import WorldSnapshot

_ORIGIN = np.zeros(3)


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


class Camera:
    """Detects the person: a :class:`CameraDetection` or ``None``."""

    name = "camera"

    def __init__(self, config: CameraConfig) -> None:
        self.config = config

    def reset(self) -> None:
        """The camera keeps no state between frames."""

    def in_view(self, point_cam: np.ndarray) -> bool:
        """Is an optical-frame point inside the field of view and the range limits?

        Args:
            point_cam: (3,) point (x right, y down, z forward) [m].
        """
        cfg = self.config
        x, y, z = float(point_cam[0]), float(point_cam[1]), float(point_cam[2])
        distance = math.sqrt(x * x + y * y + z * z)
        return (z > 0.0 and cfg.range_min <= distance <= cfg.range_max
                and abs(math.atan2(x, z)) <= 0.5 * cfg.hfov
                and abs(math.atan2(y, z)) <= 0.5 * cfg.vfov)

    def read(self, snapshot: WorldSnapshot, rng: np.random.Generator) -> CameraDetection | None:
        """One frame.

        Args:
            snapshot: the true world state; ``head_angles`` are the joint angles used.
            rng: random generator for the miss and the noise (4 draws every frame).

        Returns:
            The person's torso point in the optical frame [m] with ``stamp = snapshot.t``,
            or ``None`` when out of view, occluded or missed.
        """
        cfg = self.config
        noise = rng.standard_normal(3)
        missed = rng.random() < cfg.miss_prob
        head = snapshot.robot.head
        yaw, pitch = float(snapshot.head_angles[0]), float(snapshot.head_angles[1])
        x, y, heading = (float(v) for v in snapshot.pose)
        c, s = math.cos(heading), math.sin(heading)
        dx = float(snapshot.person_position[0]) - x
        dy = float(snapshot.person_position[1]) - y
        person_robot = np.array((c * dx + s * dy, -s * dx + c * dy, snapshot.person_height))
        point = robot_to_camera(person_robot, head, yaw, pitch)
        if missed or not self.in_view(point):
            return None
        lens = camera_to_robot(_ORIGIN, head, yaw, pitch)
        lens_world = np.array((x + c * lens[0] - s * lens[1], y + s * lens[0] + c * lens[1]))
        if segment_blocked(lens_world, snapshot.person_position, snapshot.static,
                           snapshot.dynamic_circles):
            return None
        px, py, pz = float(point[0]), float(point[1]), float(point[2])
        sigma = cfg.noise_std_per_m * math.sqrt(px * px + py * py + pz * pz)
        return CameraDetection(point=point + sigma * noise, stamp=float(snapshot.t))
