# Tuned curves for the README results table (issue 6), made by a small follow-tune run on the
# train split (all eight families, 2 episodes each per trial, 60 trials, TPE + median pruner):
#   follow-tune --trials 60 --episodes 2 --families open pillars corridor doorway u_trap clutter \
#     crossing slalom --workers 2 --validation-episodes 5 --out runs/tune_for_eval
# best trial #43 (score 0.9106 on its training batch); validation (5 per family): success 0.750
# vs 0.750 for default.yaml, tracking error 0.455 vs 0.510 m. Replace it with a longer study.
version: 1
d0: 0.8
d_min: 0.05
vanish_at_d0: true
vanish_width: 0.2
curves:
  k_x:
    family: constant
    value: -0.06872366988752332
    bounds:
      value: [-2.0, 2.0]
  k_y:
    family: piecewise_linear
    knots: [0.1, 0.3, 0.6]
    values: [4.0, 2.0, 0.5]
    bounds:
      values: [0.0, 6.0]
  k_rz:
    family: power
    a: 0.11997726830232092
    b: 1.2614524606167432
    bounds:
      a: [0.0, 2.0]
      b: [0.5, 4.0]
