"""Simulated ring of infrared range sensors (patent [0065]: a ring of IR sensors on the body).

``n`` narrow beams sit on the robot outline and point outward (see
:func:`follow_env.sensors.common.ring_mounts`); each reports the range along its single ray.
"""

from __future__ import annotations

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
class IRConfig:
    """A ring of IR range sensors.

    Attributes:
        n: number of beams (>= 1), evenly spaced in bearing, the first straight ahead.
        range_min: closer returns are dropped [m] (> 0).
        range_max: farther returns are dropped [m] (> range_min).
        noise_std: standard deviation of the Gaussian range noise [m] (>= 0).
        dropout: probability that a beam returns nothing, in [0, 1).
    """

    n: int = 12
    range_min: float = 0.02
    range_max: float = 1.0
    noise_std: float = 0.01
    dropout: float = 0.02

    def __post_init__(self) -> None:
        require(self.n >= 1, "n", f"must be >= 1, got {self.n}")
        check_range_limits(self.range_min, self.range_max)
        check_noise(self.noise_std, self.dropout)


class IRRing(Device):
    """Reads the IR ring of N robots as a :class:`RangeRing` (``kind="ir"``, ``half_angle=0``)."""

    name = "ir"

    def __init__(self, config: IRConfig) -> None:
        self.config = config

    def n_draws(self, snapshot: SnapshotBatch) -> tuple[int, int]:
        """One noise and one dropout sample per beam."""
        return self.config.n, self.config.n

    def measure(self, snapshot: SnapshotBatch, normals: np.ndarray, uniforms: np.ndarray,
                mask: np.ndarray | None = None) -> RangeRing:
        """One reading of every beam of every robot.

        Args:
            snapshot: the true state of the N worlds (the person is an obstacle to the beams).
            normals, uniforms: (N, n) each: range noise and dropout samples.

        Returns:
            Mounts (n, 2) and directions (n,) in the robot frame (shared); ``ranges`` (N, n)
            [m], ``nan`` = no echo.
        """
        cfg = self.config
        positions, directions = ring_mounts(snapshot.robot.outline, cfg.n)
        true_ranges = ray_cast_batch(robot_to_world(snapshot.pose, positions),
                                     snapshot.pose[:, 2:3] + directions, cfg.range_max,
                                     snapshot.geometry, snapshot.range_circles)
        ranges = measure_ranges(true_ranges, cfg.range_min, cfg.range_max, cfg.noise_std,
                                cfg.dropout, normals, uniforms)
        return RangeRing(positions=positions, directions=directions, ranges=ranges,
                         half_angle=0.0, range_max=cfg.range_max, kind="ir")
