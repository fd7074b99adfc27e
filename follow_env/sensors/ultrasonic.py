"""Simulated ring of ultrasonic range sensors (patent [0065]: a ring of ultrasonic sensors).

Each sensor has a cone of half-angle ``half_angle`` around its axis and reports the nearest
echo anywhere in the cone, without telling where in the cone it came from. The cone is
sampled with ``n_subrays`` rays evenly spread over ``[-half_angle, +half_angle]`` (the rays
of all N robots cast in one call) and the reading is the minimum over them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.config import require
from follow_env.controller.readings import RangeRing
from follow_env.geometry import ray_cast_batch
from follow_env.sensors.common import (
    Device,
    check_noise,
    check_range_limits,
    measure_ranges,
    ring_mounts,
    robot_to_world,
)
from follow_env.sensors.snapshot import SnapshotBatch


@dataclass(frozen=True)
class UltrasonicConfig:
    """A ring of ultrasonic sensors with conical beams.

    Attributes:
        n: number of sensors (>= 1), evenly spaced in bearing, the first straight ahead.
        half_angle: cone half-angle [rad], in [0, pi/2); 0.26 rad is about 15 degrees.
        n_subrays: rays sampling each cone (>= 1; 1 casts the axis only).
        range_min: closer echoes are dropped [m] (> 0).
        range_max: farther echoes are dropped [m] (> range_min).
        noise_std: standard deviation of the Gaussian range noise [m] (>= 0).
        dropout: probability that a sensor returns nothing, in [0, 1).
    """

    n: int = 8
    half_angle: float = 0.26
    n_subrays: int = 5
    range_min: float = 0.02
    range_max: float = 2.5
    noise_std: float = 0.01
    dropout: float = 0.02

    def __post_init__(self) -> None:
        require(self.n >= 1, "n", f"must be >= 1, got {self.n}")
        require(0.0 <= self.half_angle < 0.5 * math.pi, "half_angle",
                f"must be in [0, pi/2) [rad], got {self.half_angle}")
        require(self.n_subrays >= 1, "n_subrays", f"must be >= 1, got {self.n_subrays}")
        check_range_limits(self.range_min, self.range_max)
        check_noise(self.noise_std, self.dropout)

    @property
    def subray_offsets(self) -> np.ndarray:
        """(n_subrays,) sub-ray directions relative to the cone axis [rad]."""
        if self.n_subrays == 1:
            return np.zeros(1)
        return np.linspace(-self.half_angle, self.half_angle, self.n_subrays)


class UltrasonicRing(Device):
    """Reads the ultrasonic ring of N robots as a :class:`RangeRing` (``kind="ultrasonic"``)."""

    name = "ultrasonic"

    def __init__(self, config: UltrasonicConfig) -> None:
        self.config = config
        self.offsets = config.subray_offsets

    def n_draws(self, snapshot: SnapshotBatch) -> tuple[int, int]:
        """One noise and one dropout sample per sensor (not per sub-ray)."""
        return self.config.n, self.config.n

    def measure(self, snapshot: SnapshotBatch, normals: np.ndarray, uniforms: np.ndarray,
                mask: np.ndarray | None = None) -> RangeRing:
        """One reading of every cone of every robot: the nearest echo within each cone.

        Args:
            snapshot: the true state of the N worlds (the person is an obstacle to the cones).
            normals, uniforms: (N, n) each: range noise and dropout samples.

        Returns:
            Mounts (n, 2) and axis directions (n,) in the robot frame (shared); ``ranges``
            (N, n) [m], ``nan`` = no echo.
        """
        cfg = self.config
        positions, directions = ring_mounts(snapshot.robot.outline, cfg.n)
        n_robots, k = snapshot.n, self.offsets.shape[0]
        origins = np.repeat(robot_to_world(snapshot.pose, positions), k, axis=1)
        axes = snapshot.pose[:, 2:3] + directions
        rays = (axes[:, :, None] + self.offsets).reshape(n_robots, cfg.n * k)
        true_ranges = ray_cast_batch(origins, rays, cfg.range_max, snapshot.geometry,
                                     snapshot.range_circles)
        true_ranges = true_ranges.reshape(n_robots, cfg.n, k).min(axis=2)
        ranges = measure_ranges(true_ranges, cfg.range_min, cfg.range_max, cfg.noise_std,
                                cfg.dropout, normals, uniforms)
        return RangeRing(positions=positions, directions=directions, ranges=ranges,
                         half_angle=cfg.half_angle, range_max=cfg.range_max,
                         kind="ultrasonic")
