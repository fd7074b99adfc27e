"""Simulated ring of line lasers (patent [0065]: "a ring of line lasers" among the sensors that
give the shortest distance to the nearest obstacle).

A line-laser unit projects a fan of light in a plane and a camera beside it reads, along the
laser line, the range to whatever the light falls on: one unit is a fan of ``rays_per_unit``
rays spread evenly over ``fan_angle``, all from the unit's mount. ``n_units`` units sit on the
robot outline at the bearings of :func:`follow_env.sensors.common.ring_mounts` (the first
straight ahead), each fan centred on its outward radial direction.

The plane is at ``mount_height`` above the floor, tilted down by ``tilt``. The world's
obstacles, pedestrians and the person are prisms standing on the floor, so every ray that
reaches one before the floor hits it: with a tilt the plane meets the floor at the horizontal
distance ``mount_height / tan(tilt)`` and the unit sees nothing beyond (its driver discards
floor returns), which is how a downward-looking line laser trades reach for seeing low
obstacles. Ranges are horizontal distances from the mount, as the driver reports them after
undoing the tilt.

The reading is a :class:`~follow_env.controller.readings.RangeRing` of ``kind="line_laser"``
with ``half_angle = 0`` and one entry per ray (``n_units * rays_per_unit``; a unit's rays share
its mount), so the controller turns it into points exactly like an IR ring
(:func:`follow_env.controller.obstacle.ring_points`). Off by default: fit it with
``sensors={"obstacle_sensors": ["lidar", "line_laser"]}``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.config import require
from follow_env.controller.readings import RangeRing
from follow_env.controller.robot import OutlineConfig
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
class LineLaserConfig:
    """A ring of line-laser units.

    Attributes:
        n_units: number of units (>= 1), evenly spaced in bearing round the outline.
        rays_per_unit: rays sampling each unit's fan (>= 1; 1 is a single ray on the axis).
        fan_angle: full opening of each fan [rad], in [0, pi); 1.05 rad is about 60 degrees.
        mount_height: height of the laser plane at the unit [m] (> 0).
        tilt: downward tilt of the plane [rad], in [0, pi/2); 0 is horizontal.
        range_min: closer returns are dropped [m] (> 0).
        range_max: farther returns are dropped [m] (> range_min), before the floor limit.
        noise_std: standard deviation of the Gaussian range noise [m] (>= 0).
        dropout: probability that a ray returns nothing, in [0, 1).
    """

    n_units: int = 4
    rays_per_unit: int = 15
    fan_angle: float = 1.05
    mount_height: float = 0.15
    tilt: float = 0.0
    range_min: float = 0.03
    range_max: float = 2.0
    noise_std: float = 0.005
    dropout: float = 0.02

    def __post_init__(self) -> None:
        require(self.n_units >= 1, "n_units", f"must be >= 1, got {self.n_units}")
        require(self.rays_per_unit >= 1, "rays_per_unit",
                f"must be >= 1, got {self.rays_per_unit}")
        require(math.isfinite(self.fan_angle) and 0.0 <= self.fan_angle < math.pi,
                "fan_angle", f"must be in [0, pi) [rad], got {self.fan_angle}")
        require(math.isfinite(self.mount_height) and self.mount_height > 0.0, "mount_height",
                f"must be > 0 [m], got {self.mount_height}")
        require(math.isfinite(self.tilt) and 0.0 <= self.tilt < 0.5 * math.pi, "tilt",
                f"must be in [0, pi/2) [rad], got {self.tilt}")
        check_range_limits(self.range_min, self.range_max)
        check_noise(self.noise_std, self.dropout)
        require(self.reach > self.range_min, "tilt",
                f"the plane meets the floor at {self.reach:.3g} m, not beyond range_min "
                f"({self.range_min} m): lower the tilt or raise mount_height")

    @property
    def reach(self) -> float:
        """Farthest horizontal range a ray can return [m]: ``range_max``, or nearer where the
        tilted plane meets the floor (``mount_height / tan(tilt)``)."""
        if self.tilt == 0.0:
            return self.range_max
        return min(self.range_max, self.mount_height / math.tan(self.tilt))

    @property
    def fan_offsets(self) -> np.ndarray:
        """(rays_per_unit,) ray directions relative to the unit's axis [rad], ascending."""
        if self.rays_per_unit == 1:
            return np.zeros(1)
        return np.linspace(-0.5 * self.fan_angle, 0.5 * self.fan_angle, self.rays_per_unit)

    def rays(self, outline: OutlineConfig) -> tuple[np.ndarray, np.ndarray]:
        """Mount and direction of every ray in the robot frame, unit by unit.

        Returns:
            ``(positions, directions)``: (n_units * rays_per_unit, 2) mounts [m] (a unit's
            rays share its mount) and (n_units * rays_per_unit,) directions [rad], read-only.
        """
        mounts, bearings = ring_mounts(outline, self.n_units)
        positions = np.repeat(mounts, self.rays_per_unit, axis=0)
        directions = (bearings[:, None] + self.fan_offsets[None, :]).reshape(-1)
        positions.setflags(write=False)
        directions.setflags(write=False)
        return positions, directions


class LineLaserRing(Device):
    """Reads the line-laser ring of N robots as a :class:`RangeRing` (``kind="line_laser"``)."""

    name = "line_laser"

    def __init__(self, config: LineLaserConfig) -> None:
        self.config = config
        self._rays: dict[OutlineConfig, tuple[np.ndarray, np.ndarray]] = {}

    def _rays_of(self, outline: OutlineConfig) -> tuple[np.ndarray, np.ndarray]:
        rays = self._rays.get(outline)
        if rays is None:
            rays = self._rays[outline] = self.config.rays(outline)
        return rays

    def n_draws(self, snapshot: SnapshotBatch) -> tuple[int, int]:
        """One noise and one dropout sample per ray."""
        n = self.config.n_units * self.config.rays_per_unit
        return n, n

    def measure(self, snapshot: SnapshotBatch, normals: np.ndarray, uniforms: np.ndarray,
                mask: np.ndarray | None = None) -> RangeRing:
        """One reading of every ray of every robot.

        Args:
            snapshot: the true state of the N worlds (the person is an obstacle to the light).
            normals, uniforms: (N, n_units * rays_per_unit) each: range noise and dropout.

        Returns:
            Mounts (m, 2) and directions (m,) in the robot frame (shared); ``ranges`` (N, m)
            [m], horizontal from the mount, ``nan`` = no return within
            :attr:`LineLaserConfig.reach`.
        """
        cfg = self.config
        positions, directions = self._rays_of(snapshot.robot.outline)
        reach = cfg.reach
        true_ranges = ray_cast_batch(robot_to_world(snapshot.pose, positions),
                                     snapshot.pose[:, 2:3] + directions, reach,
                                     snapshot.geometry, snapshot.range_circles)
        ranges = measure_ranges(true_ranges, cfg.range_min, reach, cfg.noise_std, cfg.dropout,
                                normals, uniforms)
        return RangeRing(positions=positions, directions=directions, ranges=ranges,
                         half_angle=0.0, range_max=reach, kind="line_laser")
