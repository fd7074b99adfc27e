"""Reward as named terms times named weights (each term is logged in ``info``)."""

from __future__ import annotations

import numpy as np

from follow_env.envs.config import RewardConfig

TERMS = ("tracking", "lost", "clearance", "accel", "collision", "alive")


def reward_terms(
    config: RewardConfig,
    distance_to_person: np.ndarray,
    Ds: float,
    seen: np.ndarray,
    clearance: np.ndarray,
    accel: np.ndarray,
    a_max: float,
    new_collisions: np.ndarray,
) -> dict[str, np.ndarray]:
    """The weighted terms of one control step of N robots (see :class:`RewardConfig`);
    their sum is the reward.

    Args:
        config: the weights.
        distance_to_person: (N,) true robot-person centre distance [m].
        Ds: safety distance [m].
        seen: (N,) the camera detected the person this step.
        clearance: (N,) exact outline distance to the nearest obstacle [m] (``inf`` = none).
        accel: (N,) magnitude of the body's linear acceleration this step [m/s^2].
        a_max: the acceleration limit used to normalise it [m/s^2].
        new_collisions: (N,) contact begin events this step.

    Returns:
        term name -> (N,) weighted values.
    """
    tracking_error = np.minimum(np.abs(distance_to_person - Ds), 2.0)
    intrusion = np.where(np.isfinite(clearance),
                         np.maximum(0.0, 1.0 - clearance / config.clearance_margin), 0.0)
    n = tracking_error.shape[0]
    return {
        "tracking": -config.tracking * tracking_error,
        "lost": -config.lost * np.where(seen, 0.0, 1.0),
        "clearance": -config.clearance * intrusion,
        "accel": -config.accel * np.minimum(accel / a_max, 4.0),
        "collision": -config.collision * np.asarray(new_collisions, dtype=float),
        "alive": np.full(n, config.alive),
    }
