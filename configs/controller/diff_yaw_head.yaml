# Patent configuration 3 [0108]-[0112]: head with yaw + differential base; the head keeps facing the person, the base turns to avoid.
# Every key is shown with its value; units: m, s, rad, Hz. Load with
# ControllerConfig.from_yaml(path) or
# PatentController.from_yaml(path, curves_path).
robot:
  outline: {shape: circle, radius: 0.25, length: 0.55, width: 0.45}
  base: {kind: differential, wheel_radius: 0.06, track_width: 0.4, half_length: 0.18,
    half_width: 0.2, omni_radius: 0.2, max_wheel_speed: 25.0, mass: 25.0, friction: 0.6,
    motor_tau: 0.05}
  head:
    dof: 1
    pivot: [0.0, 0.0, 1.1]
    camera_offset: [0.06, 0.0, 0.08]
    yaw_limits: [-2.5, 2.5]
    pitch_limits: [-0.6, 0.6]
    max_rate: 2.5
    fixed_pitch: 0.0
    pitch_rule: elevation
follow: {Ds: 1.0, smoothing: 0.5, hold_timeout: 1.0, stop_inside_Ds: true, target: person,
  trail_spacing: 0.2, trail_length: 64}
avoidance:
  enabled: true
  mode: 2d
  form: patent
  preferred_side: 1.0
  sensors: [lidar, ir, ultrasonic, line_laser]
  multi_obstacle: false
  cluster_gap: 0.3
  person_gate: 0.5
  law: patent
  khatib: {eta: 0.05, rho0: 0.8, d_min: 0.05, max_offset: 1.5}
motion:
  pid_x: {kp: 1.2, ki: 0.05, kd: 0.1, out_limit: 1.5, i_limit: 0.15000000000000002,
    d_filter_tau: 0.05}
  pid_y: {kp: 1.2, ki: 0.05, kd: 0.1, out_limit: 1.0, i_limit: 0.1, d_filter_tau: 0.05}
  pid_rz: {kp: 2.5, ki: 0.0, kd: 0.1, out_limit: 2.0, i_limit: 0.2, d_filter_tau: 0.05}
  v_max: [1.5, 1.0, 2.0]
  a_max: [1.5, 1.5, 5.0]
  heading_gate: true
  face_person: true
  odometry: {imu_weight: 0.98}
  head_kp: 4.0
control_rate: 20.0
name: diff_yaw_head
