"""Reward as named terms times named weights (each term is logged in ``info``)."""

from __future__ import annotations

import numpy as np

from follow_env.envs.config import RewardConfig

TERMS = ("tracking", "lost", "clearance", "accel", "jerk", "action_change", "collision",
         "alive", "success")


def reward_terms(
    config: RewardConfig,
    distance_to_person: np.ndarray,
    Ds: float,
    seen: np.ndarray,
    clearance: np.ndarray,
    accel: np.ndarray,
    a_max: float,
    new_collisions: np.ndarray,
    jerk: np.ndarray | None = None,
    action_change: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The weighted per-step terms of one control step of N robots (see
    :class:`RewardConfig`; ``success`` is paid at an episode's end by :func:`success_bonus`);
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
        jerk: (N,) magnitude of the change of that acceleration per second [m/s^3]
            (``None`` = 0).
        action_change: (N,) mean square change of the applied action this step, in the
            normalised action units (``None`` = 0).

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
        "jerk": (np.zeros(n) if jerk is None
                 else -config.jerk * np.minimum(jerk / config.jerk_ref, 4.0)),
        "action_change": (np.zeros(n) if action_change is None
                          else -config.action_change * action_change),
        "collision": -config.collision * np.asarray(new_collisions, dtype=float),
        "alive": np.full(n, config.alive),
        "success": np.zeros(n),
    }


def success_bonus(config: RewardConfig, succeeded: np.ndarray) -> np.ndarray:
    """The ``success`` term: ``+success`` on the last step of an episode that succeeded
    (``episode_metrics``' ``success``: ran to its end with no contact and the person never
    lost too long), 0 on every other step.

    Args:
        config: the weights.
        succeeded: (N,) bool, the episodes that ended successfully this step.
    """
    return np.where(succeeded, config.success, 0.0)
