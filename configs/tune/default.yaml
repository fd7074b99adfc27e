# follow-tune default config: the values built into tuning.tune.TuneConfig, written out.
# Every key can be changed here, in a copy passed with --config, or on the command line
# (--trials, --workers, ... or --set KEY=VALUE for any key, e.g. --set objective.w_tracking=0.1).
# Rerunning the same command resumes the study (same storage, same study_name).

env_id: FollowEnv/PersonFollow-v0   # differential base, yaw head, lidar
env_kwargs: {}                      # gym.make kwargs, deep-merged into the env defaults

space: large              # search-space preset (parameters a trial draws on this env):
                          #   small:  the template's families: k_x constant, k_rz power (3)
                          #   medium: + d0, vanish_width, each curve constant or power (6-8)
                          #   large:  + piecewise_linear / monotone curves with `knots` knots,
                          #           the field form patent / directional (7-13)
curves:
  template: null          # curve file (families, knots, bounds, start values); null = the
                          # hand-set defaults of configs/curves/default.yaml
  active: null            # curves a trial changes; null = the env's (k_x, k_rz on this base)
  parameterisation: {}    # replace a template curve before the search, e.g.
                          # k_rz: {family: piecewise_linear, knots: 4, bounds: [-3.0, 3.0]}
  field_params: {}        # {d0: [low, high], vanish_width: [low, high]} [m]; {} = the
                          # preset's (medium, large: d0 [0.6, 1.2], vanish_width [0.05, 0.4])
  knots: 4                # knots of the piecewise_linear / monotone curves of `large`

# Every trial plays the same episodes of every family from the `split` seeds (racing below).
families: [open, pillars, corridor, doorway, u_trap, clutter, crossing, slalom, crowd]
split: train
difficulty: null          # [0, 1]; null = drawn per scenario from its seed
episodes: 8               # per family per trial (with racing: of the last rung)
racing:                   # successive halving over common episodes (single objective)
  enabled: true
  min_episodes: 1         # per family at rung 0; rungs 1, 2, 4, 8 per family (9 ... 72 episodes)
  eta: 2                  # rung k+1 plays eta x rung k's episodes, keeps the best 1/eta
  min_difference: 0.0     # a trial below the template (paired difference < 0) at a rung
                          # stops there; null = by rank only
  concurrent: 4           # trials each worker races at once, their episodes in one batch
                          # (up to 2x while the batch has idle room; a trial's results are
                          # the same as raced alone; 1 = one at a time)
chunk: null               # without racing: episodes between two pruning points
batches: 1                # without racing: distinct batches the trials cycle through
                          # (1 = every trial on the same scenarios; null = a new one each)

trials: 200               # total finished (complete + pruned) trials of the study
timeout: 150              # [s] stop starting new trials after this long (the default's
                          # 5-minute budget on a slow machine; the queued rest runs on
                          # a rerun of the same command); null = no limit
workers: 2                # worker processes (1 = run in this process)
storage: null             # null = OUT/study.db (1 worker) or journal:OUT/study.journal (more)
study_name: follow-tune

sampler: auto             # auto (tpe; nsga2 with multi_objective), tpe, cmaes, random, nsga2
sampler_options: {}       # kwargs of the sampler class (tpe defaults: multivariate, group,
                          # 30 startup trials)
pruner: auto              # auto (racing; median without racing; none with multi_objective),
                          # racing, median, halving, none
pruner_options: {}        # kwargs of the pruner class (steps are episodes played; racing: none)
seed: 0                   # sampler seed and env-seed offset

out: runs/tune            # results: best_curves.yaml, summary.json, validation.*, plots/

multi_objective: false    # true: minimise (collision_rate, tracking_error_m, rms_jerk)

# episode score = success - w_tracking * min(tracking_error_m / tracking_ref, 1)
#                         - w_jerk * min(rms_jerk / jerk_ref, 1)
# racing value = paired difference to the template: per family the mean score difference,
# then `aggregate` over families: mean, or cvar (the mean of the worst cvar_alpha of them)
objective:
  w_tracking: 0.06
  tracking_ref: 2.0       # [m]
  w_jerk: 0.03
  jerk_ref: 20.0          # [m/s^3]
  aggregate: mean         # mean | cvar
  cvar_alpha: 0.25        # cvar: the worst fraction of families

selection:                # choosing best_curves.yaml: the best trials (highest rung, then
  candidates: 3           # value) and the template re-played on a fresh batch of training
  episodes: 23            # scenarios, per family (9 x 23 = 207); the template guard decides

validation:               # best vs template curves, same scenarios and env seeds for both
  split: validation       # never searched on
  episodes: 8             # per family; 0 = skip
  families: null          # null = the search families
  difficulty: null
  ceiling: false          # true: the privileged reference driver plays them too (below)

test:                     # the result vs the template on the test split, paired by episode
  split: test             # (a report only: nothing is chosen by it)
  episodes: 30            # per family (270: enough to see +0.05); 0 = skip (--test-episodes N)
  families: null
  difficulty: null
  ceiling: true           # the privileged reference driver on the same episodes: what each
                          # family allows, the gap the result closed, the family that blocks

warm_start: true          # run the template curves as the first trial
heartbeat_interval: 10    # [s] database storages
grace_period: null        # [s] no heartbeat this long = dead worker; null = 2 x interval
max_retry: 3              # re-runs of a trial whose worker died
progress: true
plots: true
