# Tuned curves: the best_curves.yaml of the README's main command, `follow-tune` on its
# built-in default (configs/tune/default.yaml: 100 trials, 2 workers, train split, families
# pillars, corridor, slalom, clutter). Validation (8 per family) against
# configs/curves/default.yaml: collisions 0.188 -> 0.125, tracking error 0.531 -> 0.482 m,
# success 0.812 both. A 100-trial study on all eight families found nothing better than the
# hand-set curves (its best trial was the warm-start default itself).
# follow-tune best curves: study 'follow-tune', trial 78, score 0.9744
# load with GainCurves.from_yaml(PATH) or gym.make(..., curves=PATH)
version: 1
d0: 0.8
d_min: 0.05
vanish_at_d0: true
vanish_width: 0.2
curves:
  k_x:
    family: constant
    value: 0.06893864705701436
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
    a: 0.23024253048700882
    b: 2.148501538378037
    bounds:
      a: [0.0, 2.0]
      b: [0.5, 4.0]
