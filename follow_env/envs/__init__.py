"""The Gymnasium environment: action = gain curves, observation = what the robot senses."""

from follow_env.envs.config import EnvConfig, RenderConfig, RewardConfig
from follow_env.envs.person_follow import PersonFollowEnv
from follow_env.registration import register_envs

register_envs()

__all__ = ["EnvConfig", "PersonFollowEnv", "RenderConfig", "RewardConfig"]
