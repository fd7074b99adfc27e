# follow-train default config (PPO): the values built into tuning.train.TrainConfig, written out.
# Every key can be changed here, in a copy passed with --config, or on the command line
# (--timesteps, --n-envs, ... or --set KEY=VALUE for any key, e.g. --set ppo.learning_rate=3e-4).
# The policy outputs the normalised gain-curve parameters at every control step (gain
# scheduling); a run folder gets model.zip, vecnormalize.pkl, best/, checkpoints/, logs.

algo: ppo                           # ppo or sac (configs/train/sac.yaml)
env_id: FollowEnv/PersonFollow-v0   # differential base, yaw head, lidar, scenario mix
env_kwargs:                         # gym.make kwargs, deep-merged into the env defaults
  reward:
    alive: 1.0          # every other reward term is a penalty: without a bonus for staying
                        # in the episode, crashing early (-20) beats following to the end
                        # (about -250 with the default curves) and PPO learns to crash
n_envs: 2               # sub-envs stepped together
vec_env: auto           # auto (= native: one process, lockstep), native, subproc or dummy
processes: 1            # native: worker processes, each stepping a block of the sub-envs
total_timesteps: 200000 # environment steps of the whole run (20 Hz control: 10 000 s)
seed: 0                 # torch, numpy, action space; env i gets seed + i
policy: MlpPolicy
init_action: template   # template: the policy starts from the env's template (default)
                        # curves; zero: SB3's init (the middle of every parameter's bounds)
device: cpu
torch_threads: 1        # torch threads of the training process; the envs use the other cores
deterministic_torch: false

normalize:              # VecNormalize, saved as vecnormalize.pkl beside the model
  enabled: true
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
  clip_reward: 10.0

ppo:                    # stable_baselines3.PPO keyword arguments
  learning_rate: 3.0e-4
  n_steps: 1024         # per env: one rollout = n_steps * n_envs = 2048 transitions
  batch_size: 128
  n_epochs: 10
  gamma: 0.99           # horizon ~ 100 control steps = 5 s
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh # tanh, relu, elu or leaky_relu
    log_std_init: -1.0  # initial action std exp(-1) = 0.37 of the normalised range

sac:                    # stable_baselines3.SAC keyword arguments (used with --algo sac)
  learning_rate: 3.0e-4
  buffer_size: 200000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu
    log_std_init: -1.0

eval:                   # periodic validation (run_episodes) during training; best model in OUT/best/
  split: validation     # never the training split
  families: [open, pillars, corridor, doorway, u_trap, clutter, crossing, slalom, crowd]
  episodes: 1           # per family; the same scenarios and env seeds at every evaluation
  start: 100            # first scenario index: apart from the final evaluation's scenarios
  difficulty: null      # [0, 1]; null = drawn per scenario from its seed
  freq: 20000           # [steps] all envs together; 0 = never

checkpoint:             # OUT/checkpoints/step_NNNNNNNNN/, written atomically
  freq: 20000           # [steps]; 0 = only the final and an interrupted state
  keep: 3               # newest kept; 0 = all
  replay_buffer: true   # SAC: include the replay buffer

final_eval:             # after training: OUT/evaluation.json, same scenarios for every policy
  split: validation
  families: [open, pillars, corridor, doorway, u_trap, clutter, crossing, slalom, crowd]
  episodes: 3           # per family; 0 = skip
  start: 0              # the scenarios follow-tune validates on
  difficulty: null
  baseline: true        # also play the template (default) curves
  compare_curves: []    # curve files to play too, e.g. [runs/tune/best_curves.yaml]

out: runs/train         # the run folder
tensorboard: true       # OUT/tb
progress: true
plots: true             # OUT/learning_curve.png
verbose: 0              # SB3 verbosity: 1 prints the training tables
