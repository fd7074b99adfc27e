"""follow-env: the patent person-following controller, its pymunk world and Gymnasium env.

``pip install follow-env`` alone gives the controller (numpy and PyYAML only): importing
``follow_env`` or ``follow_env.controller`` never imports gymnasium or pymunk. The env ids are
registered with gymnasium when it is imported, before or after ``follow_env`` (see
:mod:`follow_env.registration`), so ``import follow_env`` then ``gym.make(id)`` works with the
``sim`` extra installed:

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

from follow_env.registration import ENV_IDS, register_envs, register_when_gymnasium_is_imported

__version__ = "0.1.0"
__all__ = ["ENV_IDS", "__version__", "register_envs"]

register_when_gymnasium_is_imported()
