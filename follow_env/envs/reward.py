"""Reward as named terms times named weights (each term is logged in ``info``)."""

from __future__ import annotations

import math

from follow_env.envs.config import RewardConfig

TERMS = ("tracking", "lost", "clearance", "smoothness", "collision", "alive")


def reward_terms(
    config: RewardConfig,
    distance_to_person: float,
    Ds: float,
    seen: bool,
    clearance: float,
    accel: float,
    a_max: float,
    new_collisions: int,
) -> dict[str, float]:
    """The weighted terms of one control step (see :class:`RewardConfig`); sum = reward.

    Args:
        config: the weights.
        distance_to_person: true robot-person centre distance [m].
        Ds: safety distance [m].
        seen: the camera detected the person this step.
        clearance: exact outline distance to the nearest obstacle [m].
        accel: magnitude of the body's linear acceleration this step [m/s^2].
        a_max: the acceleration limit used to normalise it [m/s^2].
        new_collisions: contact begin events this step.
    """
    tracking_error = min(abs(distance_to_person - Ds), 2.0)
    intrusion = max(0.0, 1.0 - clearance / config.clearance_margin) if math.isfinite(
        clearance) else 0.0
    return {
        "tracking": -config.tracking * tracking_error,
        "lost": -config.lost * (0.0 if seen else 1.0),
        "clearance": -config.clearance * intrusion,
        "smoothness": -config.smoothness * min(accel / a_max, 4.0),
        "collision": -config.collision * float(new_collisions),
        "alive": config.alive,
    }
