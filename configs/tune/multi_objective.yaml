# follow-tune multi-objective run: minimise (collision_rate, tracking_error_m, rms_jerk) with
# NSGA-II and keep the Pareto front. Merged over the defaults (configs/tune/default.yaml):
#   follow-tune --config configs/tune/multi_objective.yaml
# With racing (the default) a trial the race stops is complete with its values at that rung,
# so every trial fills its generation; parents are chosen by the rung reached first. The
# Pareto front of the trials that played every rung is re-scored with the template on common
# fresh training scenarios, the best score difference goes through the template guard to
# best_curves.yaml; plots/pareto_front.png shows the whole front.

multi_objective: true
sampler: nsga2
sampler_options:
  population_size: 16     # trials per generation (stopped ones included)
pruner: none              # Optuna cannot prune multi-objective trials; the race stops them
trials: 64                # four generations
study_name: follow-tune-mo
out: runs/tune-mo
