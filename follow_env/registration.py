"""Gymnasium registration of the env ids (one per patent configuration plus a default)."""

from __future__ import annotations

ENTRY_POINT = "follow_env.envs.person_follow:PersonFollowEnv"
VECTOR_ENTRY_POINT = "follow_env.envs.vector:PersonFollowVectorEnv"

ENV_IDS: dict[str, str] = {
    "FollowEnv/PersonFollow-v0": "diff_yaw_head",
    "FollowEnv/OmniFixedHead-v0": "omni_fixed_head",
    "FollowEnv/DiffFixedHead-v0": "diff_fixed_head",
    "FollowEnv/DiffYawHead-v0": "diff_yaw_head",
    "FollowEnv/DiffYawPitchHead-v0": "diff_yaw_pitch_head",
}
"""env id -> controller preset."""


def register_envs() -> None:
    """Register every id with Gymnasium (idempotent)."""
    import gymnasium as gym

    for env_id, preset_name in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=ENTRY_POINT,
                     vector_entry_point=VECTOR_ENTRY_POINT, kwargs={"preset": preset_name},
                     disable_env_checker=False)
