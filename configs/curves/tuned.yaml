# Tuned curves: the best_curves.yaml of the README's main command, `follow-tune` with no
# argument (configs/tune/default.yaml: 80 trials, 2 workers, all nine families of the train
# split, racing over common episodes, the small space), run on 2026-12-21. The guard shipped
# trial #40: on 207 fresh training episodes +0.048 success over configs/curves/default.yaml
# (11 episodes won, 1 lost, McNemar p = 0.006); on the unseen splits the gain is smaller and
# not significant (validation +0.042, test +0.022 success over 90 episodes; README).
# follow-tune best curves: study 'follow-tune', trial 40, paired difference to the template +0.0723 over 72 episodes
# load with GainCurves.from_yaml(PATH) or gym.make(..., curves=PATH)
version: 1
d0: 0.8
d_min: 0.05
vanish_at_d0: true
vanish_width: 0.2
curves:
  k_x:
    family: constant
    value: -0.007910523835745142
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
    a: 0.1136553598240399
    b: 1.1259096116720309
    bounds:
      a: [0.0, 2.0]
      b: [0.5, 4.0]
