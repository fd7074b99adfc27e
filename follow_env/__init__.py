"""follow-env: the patent person-following controller, its pymunk world and Gymnasium env.

Importing the package registers the env ids (the env module itself is imported lazily by
``gym.make``, so ``import follow_env.controller`` never pulls in pymunk):

=================================  ==================================================
id                                  configuration (patent [0099]-[0116])
=================================  ==================================================
``FollowEnv/PersonFollow-v0``       default: differential base, yaw head, lidar, mix
``FollowEnv/OmniFixedHead-v0``      1. fixed head + mecanum base, avoid in (X, Y)
``FollowEnv/DiffFixedHead-v0``      2. fixed head + differential base, avoid in (X, Rz)
``FollowEnv/DiffYawHead-v0``        3. yaw head + differential base
``FollowEnv/DiffYawPitchHead-v0``   4. yaw + pitch head + differential base
=================================  ==================================================
"""

from follow_env.registration import ENV_IDS, register_envs

__version__ = "0.1.0"
__all__ = ["ENV_IDS", "__version__", "register_envs"]

register_envs()
