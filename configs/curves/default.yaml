# Hand-set default gain curves: what an engineer would start from before any tuning.
# k_x small and negative: in the literal "patent" form f_x = k_x (d0 - |d cos theta|) pulls the
# X set-point back near an obstacle; k_y (omni) and k_rz (differential) push away and fall with
# distance; the taper makes every curve vanish at d0. The bounds are the tuner's search space.
version: 1
d0: 0.8
d_min: 0.05
vanish_at_d0: true
vanish_width: 0.2
curves:
  k_x:
    family: constant
    value: -0.1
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
    a: 0.3
    b: 2.5
    bounds:
      a: [0.0, 2.0]
      b: [0.5, 4.0]
