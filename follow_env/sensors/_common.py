"""Pieces shared by the range sensors: frame changes, ring mounts, the range noise model."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from follow_env.controller.robot import OutlineConfig
from follow_env.controller.schema import require


def check_range_limits(range_min: float, range_max: float) -> None:
    """Raise ConfigError unless ``range_max > range_min > 0`` (finite) [m]."""
    require(math.isfinite(range_min) and range_min > 0.0, "range_min",
            f"must be > 0 [m], got {range_min}")
    require(math.isfinite(range_max) and range_max > range_min, "range_max",
            f"must be finite and > range_min ({range_min}) [m], got {range_max}")


def check_noise(noise_std: float, dropout: float) -> None:
    """Raise ConfigError unless ``noise_std >= 0`` and ``0 <= dropout < 1``."""
    require(math.isfinite(noise_std) and noise_std >= 0.0, "noise_std",
            f"must be >= 0 [m], got {noise_std}")
    require(0.0 <= dropout < 1.0, "dropout", f"must be in [0, 1), got {dropout}")


def robot_to_world(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Carry robot-frame points into the world frame.

    Args:
        pose: (3,) robot pose ``(x, y, yaw)`` [m, m, rad].
        points: (n, 2) points in the robot frame [m].

    Returns:
        (n, 2) world-frame points [m].
    """
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return points @ np.array([[c, s], [-s, c]]) + pose[:2]


def measure_ranges(true_ranges: np.ndarray, range_min: float, range_max: float,
                   noise_std: float, dropout: float, rng: np.random.Generator) -> np.ndarray:
    """Turn exact ranges into sensor readings: Gaussian noise, limits, dropout.

    A true range outside ``[range_min, range_max]`` (``inf`` = nothing hit) gives no return;
    a noisy reading is clipped into the limits; each beam drops out with probability
    ``dropout``. The same number of random draws is made whatever the ranges are, so the
    random stream stays aligned between runs.

    Args:
        true_ranges: (n,) exact ranges [m] (``inf`` = no hit).
        range_min, range_max: sensor limits [m].
        noise_std: standard deviation of the additive range noise [m].
        dropout: probability that a beam returns nothing.
        rng: the random generator (all randomness comes from it).

    Returns:
        (n,) measured ranges [m]; ``nan`` = no return.
    """
    n = true_ranges.shape[0]
    noise = rng.standard_normal(n)
    valid = rng.random(n) >= dropout
    valid &= true_ranges >= range_min
    valid &= true_ranges <= range_max
    measured = true_ranges + noise_std * noise
    np.maximum(measured, range_min, out=measured)
    np.minimum(measured, range_max, out=measured)
    np.putmask(measured, ~valid, np.nan)
    return measured


@lru_cache(maxsize=64)
def ring_mounts(outline: OutlineConfig, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions and directions of ``n`` sensors spread around the robot outline.

    Sensor ``k`` sits where the ray from the robot centre at bearing ``2 pi k / n`` (0 =
    straight ahead, counter-clockwise) leaves the outline, and points outward along that same
    bearing (radially; on a rectangle this is not the face normal except at the face centres).

    Args:
        outline: the robot footprint.
        n: number of sensors.

    Returns:
        ``(positions, directions)``: (n, 2) robot-frame mount points [m] and (n,) beam
        directions [rad], both read-only.
    """
    bearings = 2.0 * math.pi * np.arange(n) / n
    bearings = np.where(bearings > math.pi, bearings - 2.0 * math.pi, bearings)
    c, s = np.cos(bearings), np.sin(bearings)
    if outline.shape == "circle":
        scale = np.full(n, outline.radius)
    else:
        hx, hy = 0.5 * outline.length, 0.5 * outline.width
        with np.errstate(divide="ignore"):
            scale = np.minimum(hx / np.abs(c), hy / np.abs(s))
    positions = np.column_stack((scale * c, scale * s))
    positions.setflags(write=False)
    bearings.setflags(write=False)
    return positions, bearings
