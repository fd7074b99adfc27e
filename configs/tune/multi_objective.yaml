# follow-tune multi-objective run: minimise (collision_rate, tracking_error_m, rms_jerk) with
# NSGA-II and keep the Pareto front. Merged over the defaults (configs/tune/default.yaml):
#   follow-tune --config configs/tune/multi_objective.yaml
# best_curves.yaml: the first selection.candidates Pareto members (by collision rate, then
# tracking error) are re-scored on common training scenarios, the best score wins;
# plots/pareto_front.png shows the whole front.

multi_objective: true
sampler: nsga2
sampler_options:
  population_size: 16     # trials per generation
pruner: none              # Optuna cannot prune multi-objective trials
trials: 64                # four generations
study_name: follow-tune-mo
out: runs/tune-mo
