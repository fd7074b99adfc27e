# PPO hyperparameters of the follow-env ids for rl-baselines3-zoo (rl_zoo3), the same values as
# configs/train/ppo.yaml (tests/test_train.py checks they agree). Usage:
#
#   python -m rl_zoo3.train --algo ppo --env FollowEnv/PersonFollow-v0 \
#       --gym-packages follow_env --conf-file configs/rl_zoo3/follow_env.yaml --vec-env subproc
#
# `--gym-packages follow_env` imports the package, which registers the ids. The zoo trains on
# the train split (the env's default); its own --eval-freq evaluation uses the same kwargs.
# Evaluate a zoo model like a follow-train one: tuning.policies.load_policy(
# "logs/ppo/FollowEnv-PersonFollow-v0_1/FollowEnv-PersonFollow-v0.zip") finds its
# vecnormalize.pkl. This file is for --algo ppo (the zoo reads one file per algorithm).

FollowEnv/PersonFollow-v0: &follow-ppo
  n_envs: 2
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0, clip_reward: 10.0}
  env_kwargs:
    reward:
      alive: 1.0        # staying in the episode must pay; see configs/train/ppo.yaml
  learning_rate: !!float 3e-4
  n_steps: 1024
  batch_size: 128
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-1.0)"

FollowEnv/OmniFixedHead-v0:
  <<: *follow-ppo

FollowEnv/DiffFixedHead-v0:
  <<: *follow-ppo

FollowEnv/DiffYawHead-v0:
  <<: *follow-ppo

FollowEnv/DiffYawPitchHead-v0:
  <<: *follow-ppo

FollowEnv/PersonFollowTrail-v0:
  <<: *follow-ppo
