"""Simulated 2-D lidar (patent [0065]: the robot's 2-D laser radar finds the nearest obstacle).

One scan casts ``n_rays`` rays from the mount point against the static obstacles, the
pedestrians and the person (the scanner cannot tell the person from an obstacle); the scans of
all N robots are one call (:func:`follow_env.geometry.ray_cast_batch`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.config import require
from follow_env.controller.readings import LidarScan
from follow_env.geometry import ray_cast_batch
from follow_env.sensors.common import (
    Device,
    check_noise,
    check_range_limits,
    measure_ranges,
    robot_to_world,
)
from follow_env.sensors.snapshot import SnapshotBatch

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class LidarConfig:
    """A planar scanning lidar.

    Attributes:
        n_rays: beams per scan (>= 1).
        fov: angular field of view [rad], in (0, 2 pi]; 2 pi is a full turn.
        range_min: returns closer than this are dropped [m] (> 0).
        range_max: returns farther than this are dropped [m] (> range_min).
        noise_std: standard deviation of the Gaussian range noise [m] (>= 0).
        dropout: probability that a beam returns nothing, in [0, 1).
        mount: (2,) sensor position in the robot frame [m].
    """

    n_rays: int = 36
    fov: float = TWO_PI
    range_min: float = 0.05
    range_max: float = 8.0
    noise_std: float = 0.01
    dropout: float = 0.02
    mount: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        require(self.n_rays >= 1, "n_rays", f"must be >= 1, got {self.n_rays}")
        require(0.0 < self.fov <= TWO_PI + 1e-9, "fov",
                f"must be in (0, 2 pi] [rad], got {self.fov}")
        check_range_limits(self.range_min, self.range_max)
        check_noise(self.noise_std, self.dropout)

    @property
    def angles(self) -> np.ndarray:
        """(n_rays,) beam directions in the robot frame [rad], ascending.

        Full turn: ``2 pi k / n`` wrapped into ``(-pi, pi]`` (a beam straight ahead, no beam
        doubled at the seam). Partial field of view: evenly from ``-fov/2`` to ``+fov/2``
        (one beam straight ahead when ``n_rays == 1``).
        """
        n = self.n_rays
        if self.fov >= TWO_PI - 1e-9:
            angles = TWO_PI * np.arange(n) / n
            return np.sort(np.where(angles > math.pi, angles - TWO_PI, angles))
        if n == 1:
            return np.zeros(1)
        return np.linspace(-0.5 * self.fov, 0.5 * self.fov, n)


class Lidar(Device):
    """Reads a :class:`LidarScan` of N robots from a :class:`SnapshotBatch`."""

    name = "lidar"

    def __init__(self, config: LidarConfig) -> None:
        self.config = config
        self.angles = config.angles
        self.angles.setflags(write=False)
        self.mount = np.array(config.mount, dtype=float)
        self.mount.setflags(write=False)
        self._centred = not self.mount.any()

    def n_draws(self, snapshot: SnapshotBatch) -> tuple[int, int]:
        """One noise and one dropout sample per beam."""
        return self.config.n_rays, self.config.n_rays

    def measure(self, snapshot: SnapshotBatch, normals: np.ndarray, uniforms: np.ndarray,
                mask: np.ndarray | None = None) -> LidarScan:
        """One scan of every robot.

        Args:
            snapshot: the true state of the N worlds.
            normals, uniforms: (N, n_rays) each: range noise and dropout samples.

        Returns:
            The scans: ``ranges`` (N, n_rays) [m] from the mount along each beam, ``nan`` = no
            return; ``angles``, ``origin`` (the mount, robot frame) and ``range_max`` shared.
        """
        cfg = self.config
        if self._centred:  # x + (c 0 - s 0) is x: the same numbers, fewer operations
            origins = snapshot.pose[:, :2]
        else:
            origins = robot_to_world(snapshot.pose, self.mount[None, :])[:, 0, :]
        yaw = snapshot.pose[:, 2:3]
        true_ranges = ray_cast_batch(origins, yaw + self.angles, cfg.range_max,
                                     snapshot.geometry, snapshot.range_circles)
        ranges = measure_ranges(true_ranges, cfg.range_min, cfg.range_max, cfg.noise_std,
                                cfg.dropout, normals, uniforms)
        ranges.setflags(write=False)  # our own new array: LidarScan keeps it without a copy
        return LidarScan(angles=self.angles, ranges=ranges, origin=self.mount,
                         range_max=cfg.range_max)
