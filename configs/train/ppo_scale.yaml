# follow-train at scale: PPO on 64 sub-envs of the native vector env in one process, a
# 5M-step budget, annealed learning rate and entropy, a reward that pays what the metrics
# measure (success, tracking, jerk) and low-passed curves so the schedule cannot chatter.
#   follow-train --config configs/train/ppo_scale.yaml                 # the whole budget
#   follow-train --config configs/train/ppo_scale.yaml --timesteps 3000000 --out runs/ppo_3m
# Keys not written here keep the defaults of configs/train/ppo.yaml.

algo: ppo
env_id: FollowEnv/PersonFollow-v0
env_kwargs:
  reward:
    alive: 1.0          # as in ppo.yaml: without it crashing early pays
    jerk: 0.05          # -0.05 * min(|jerk| / 20 m/s^3, 4) per step: the metric's jerk
    action_change: 0.1  # -0.1 * mean square change of the applied (normalised) curves
    success: 50.0       # once, at the end of an episode episode_metrics counts a success
  action_filter: 0.5    # curves applied = 0.5 * previous + 0.5 * action (observed)
n_envs: 64
vec_env: native
total_timesteps: 5000000
seed: 0
torch_threads: 1

ppo:
  learning_rate: {schedule: linear, start: 3.0e-4, end: 3.0e-5}
  n_steps: 128          # per sub-env: a rollout is 128 * 64 = 8192 transitions
  batch_size: 1024
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: {schedule: linear, start: 0.005, end: 0.0, end_fraction: 0.5}
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.0

eval:
  freq: 250000          # [steps] validation: 1 episode per family, best model kept
  episodes: 1

checkpoint:
  freq: 250000
  keep: 2

final_eval:             # the test split, the scenarios and env seeds follow-eval plays
  split: test
  episodes: 10          # per family
  baseline: true
  compare_curves: [configs/curves/tuned.yaml]

out: runs/ppo_scale
