# follow-tune default config: the values built into tuning.tune.TuneConfig, written out.
# Every key can be changed here, in a copy passed with --config, or on the command line
# (--trials, --workers, ... or --set KEY=VALUE for any key, e.g. --set objective.w_tracking=0.1).
# Rerunning the same command resumes the study (same storage, same study_name).

env_id: FollowEnv/PersonFollow-v0   # differential base, yaw head, lidar
env_kwargs: {}                      # gym.make kwargs, deep-merged into the env defaults

curves:
  template: null          # curve file (families, knots, bounds, start values); null = the
                          # hand-set defaults of configs/curves/default.yaml
  active: null            # curves a trial changes; null = the env's (k_x, k_rz on this base)
  parameterisation: {}    # replace a template curve before the search, e.g.
                          # k_rz: {family: piecewise_linear, knots: 4, bounds: [-3.0, 3.0]}

# Each trial: `episodes` scenarios of every family from the `split` seeds; the batch is a
# function of the trial's slot (trial number) modulo `batches`, so it can be replayed exactly.
families: [pillars, corridor, slalom, clutter]
split: train
difficulty: null          # [0, 1]; null = drawn per scenario from its seed
episodes: 2               # per family per trial
chunk: null               # episodes between two pruning points; null = one per family
batches: 1                # distinct batches the trials cycle through: 1 = every trial on the
                          # same scenarios (common random numbers, fair comparisons and
                          # pruning); null = a new batch for every trial

trials: 100               # total finished (complete + pruned) trials of the study
timeout: null             # [s] stop starting new trials after this long; null = no limit
workers: 2                # worker processes (1 = run in this process)
storage: null             # null = OUT/study.db (1 worker) or journal:OUT/study.journal (more)
study_name: follow-tune

sampler: auto             # auto (tpe; nsga2 with multi_objective), tpe, cmaes, random, nsga2
sampler_options: {}       # kwargs of the sampler class (tpe defaults: multivariate, 10 startup)
pruner: auto              # auto (median; none with multi_objective), median, halving, none
pruner_options: {}        # kwargs of the pruner class (steps are episodes played)
seed: 0                   # sampler seed and env-seed offset

out: runs/tune            # results: best_curves.yaml, summary.json, validation.*, plots/

multi_objective: false    # true: minimise (collision_rate, tracking_error_m, rms_jerk)

# score = success_rate - w_tracking * min(tracking_error_m / tracking_ref, 1)
#                      - w_jerk * min(rms_jerk / jerk_ref, 1)
objective:
  w_tracking: 0.06
  tracking_ref: 2.0       # [m]
  w_jerk: 0.03
  jerk_ref: 20.0          # [m/s^3]

selection:                # choosing best_curves.yaml: re-score the best trials on one
  candidates: 4           # common batch of other training scenarios (1 = best trial as is)
  episodes: 3             # per family

validation:               # best vs template curves, same scenarios and env seeds for both
  split: validation       # never searched on
  episodes: 8             # per family; 0 = skip
  families: null          # null = the search families
  difficulty: null

warm_start: true          # run the template curves as the first trial
heartbeat_interval: 10    # [s] database storages
grace_period: null        # [s] no heartbeat this long = dead worker; null = 2 x interval
max_retry: 3              # re-runs of a trial whose worker died
progress: true
plots: true
