# Hand-set default gain curves: what an engineer would start from before any tuning.
# k_x < 0: in the literal "patent" form f_x = k_x (d0 - |d cos theta|) pulls the X set-point back
# near an obstacle; k_y and k_rz fall with distance and the taper makes them vanish at d0.
version: 1
d0: 0.8
d_min: 0.05
vanish_at_d0: true
vanish_width: 0.2
curves:
  k_x:
    family: constant
    value: -0.6
    bounds:
      value: [-5.0, 5.0]
  k_y:
    family: piecewise_linear
    knots: [0.1, 0.3, 0.6]
    values: [3.0, 1.5, 0.5]
    bounds:
      values: [-5.0, 5.0]
  k_rz:
    family: power
    a: 0.4
    b: 1.0
    bounds:
      a: [-5.0, 5.0]
      b: [0.25, 4.0]
