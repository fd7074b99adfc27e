"""Tests of module 1005, motion control (patent [0092]-[0116], Fig. 4).

Every expected number is worked out by hand in the comment next to it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.config import ConfigError, from_mapping
from follow_env.controller.motion import (
    KINEMATICS,
    PID,
    Differential,
    HeadController,
    Mecanum,
    Odometry,
    OdometryConfig,
    OmniThree,
    PIDConfig,
    limit_twist,
    make_kinematics,
    saturate_wheels,
)
from follow_env.controller.robot import BASE_KINDS, BaseConfig, HeadConfig

SQRT3_2 = math.sqrt(3.0) / 2.0

finite = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False, allow_infinity=False)
twists = st.tuples(finite, finite, finite).map(np.array)
lengths = st.floats(min_value=0.02, max_value=1.0)


# --------------------------------------------------------------------------------------------
# Configs
# --------------------------------------------------------------------------------------------


def test_configs_reject_bad_values_naming_the_field() -> None:
    """[0095]: the axis controllers are configured PIDs; bad values name their field."""
    with pytest.raises(ConfigError, match="kp"):
        PIDConfig(kp=-1.0)
    with pytest.raises(ConfigError, match="out_limit"):
        PIDConfig(kp=1.0, out_limit=0.0)
    with pytest.raises(ConfigError, match="d_filter_tau"):
        PIDConfig(kp=1.0, d_filter_tau=-0.1)
    with pytest.raises(ConfigError, match="imu_weight"):
        OdometryConfig(imu_weight=1.2)
    with pytest.raises(ConfigError, match="allowed keys"):
        from_mapping(PIDConfig, {"kp": 1.0, "kq": 2.0})
    assert from_mapping(PIDConfig, {"kp": 2, "out_limit": 0.8}) == PIDConfig(kp=2.0, out_limit=0.8)


# --------------------------------------------------------------------------------------------
# PID position loop
# --------------------------------------------------------------------------------------------


def test_pid_proportional_integral_hand_values() -> None:
    """[0095]-[0096]: axis controller, PI part."""
    pid = PID(PIDConfig(kp=1.0, ki=2.0))
    # I = 2 * 1 * 0.1 = 0.2; u = 1 * 1 + 0.2 = 1.2
    assert pid.step(1.0, 0.1) == pytest.approx(1.2)
    # I = 0.2 + 0.2 = 0.4; u = 1 + 0.4 = 1.4
    assert pid.step(1.0, 0.1) == pytest.approx(1.4)
    # I = 0.4 + 2 * (-0.5) * 0.1 = 0.3; u = -0.5 + 0.3 = -0.2
    assert pid.step(-0.5, 0.1) == pytest.approx(-0.2)
    pid.reset()
    assert pid.integral == 0.0
    # after reset the integral starts from 0 again: u = 1 + 2 * 1 * 0.1 = 1.2
    assert pid.step(1.0, 0.1) == pytest.approx(1.2)


def test_pid_derivative_without_kick_and_filtered() -> None:
    """[0095]: the D part; no derivative on the first step, first-order filter on D."""
    pid = PID(PIDConfig(kp=1.0, kd=0.5))
    # first step: no previous error -> D = 0; u = 1
    assert pid.step(1.0, 0.1) == pytest.approx(1.0)
    # D = 0.5 * (1.2 - 1.0) / 0.1 = 1.0; u = 1.2 + 1.0 = 2.2
    assert pid.step(1.2, 0.1) == pytest.approx(2.2)

    filtered = PID(PIDConfig(kp=1.0, kd=0.5, d_filter_tau=0.1))
    filtered.step(1.0, 0.1)
    # raw D = 1.0; alpha = dt / (tau + dt) = 0.1 / 0.2 = 0.5; D = 0 + 0.5 * (1.0 - 0) = 0.5
    # u = 1.2 + 0.5 = 1.7
    assert filtered.step(1.2, 0.1) == pytest.approx(1.7)
    # raw D = 0.5 * (1.2 - 1.2) / 0.1 = 0; D = 0.5 + 0.5 * (0 - 0.5) = 0.25; u = 1.2 + 0.25
    assert filtered.step(1.2, 0.1) == pytest.approx(1.45)


def test_pid_output_saturation() -> None:
    """[0096]: the position-loop output is a bounded body velocity."""
    pid = PID(PIDConfig(kp=1.0, out_limit=0.5))
    assert pid.step(2.0, 0.1) == 0.5    # 1 * 2 = 2 -> clipped to 0.5
    assert pid.step(-2.0, 0.1) == -0.5  # -2 -> clipped to -0.5
    assert pid.step(0.3, 0.1) == pytest.approx(0.3)


def test_pid_anti_windup_integral_frozen_while_saturated() -> None:
    """[0095]: anti-windup, the integral does not grow while the output is saturated."""
    pid = PID(PIDConfig(kp=1.0, ki=1.0, out_limit=1.0))
    for _ in range(10):
        # candidate I = 0 + 1 * 2 * 0.1 = 0.2, u = 2 + 0.2 = 2.2 > 1 in the error's direction
        # -> I stays 0, u = 1
        assert pid.step(2.0, 0.1) == 1.0
        assert pid.integral == 0.0
    # recovery at once: I = 1 * 0.5 * 0.1 = 0.05, u = 0.5 + 0.05 = 0.55 (a wound-up integral
    # of 10 * 0.2 = 2.0 would still saturate here)
    assert pid.step(0.5, 0.1) == pytest.approx(0.55)


def test_pid_anti_windup_integral_stops_at_the_limit() -> None:
    """[0095]: pure integrator climbing into saturation stops there and unwinds at once."""
    pid = PID(PIDConfig(kp=0.0, ki=1.0, out_limit=1.0))
    # I: 0.25, 0.5, 0.75, 1.0 (|u| = 1.0 is not above the limit, accepted)
    for expected in (0.25, 0.5, 0.75, 1.0):
        assert pid.step(1.0, 0.25) == pytest.approx(expected)
    for _ in range(5):
        # candidate 1.25 -> u = 1.25 > 1 -> frozen at 1.0
        assert pid.step(1.0, 0.25) == pytest.approx(1.0)
        assert pid.integral == pytest.approx(1.0)
    # I = 1.0 - 0.25 = 0.75
    assert pid.step(-1.0, 0.25) == pytest.approx(0.75)


def test_pid_integral_limit() -> None:
    """[0095]: the integral term is clamped to i_limit."""
    pid = PID(PIDConfig(kp=0.0, ki=1.0, i_limit=0.3))
    # I: 0.25, min(0.5, 0.3) = 0.3, 0.3
    assert [pid.step(1.0, 0.25) for _ in range(3)] == pytest.approx([0.25, 0.3, 0.3])


def test_pid_rejects_non_positive_dt() -> None:
    with pytest.raises(ValueError, match="dt"):
        PID(PIDConfig(kp=1.0)).step(1.0, 0.0)


@settings(max_examples=60, deadline=None)
@given(errors=st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=40),
       kp=st.floats(0.0, 3.0), ki=st.floats(0.0, 5.0), out_limit=st.floats(0.1, 2.0),
       i_limit=st.floats(0.0, 3.0))
def test_pid_bounds_and_no_windup_property(errors: list[float], kp: float, ki: float,
                                           out_limit: float, i_limit: float) -> None:
    """[0095]: |u| <= out_limit, |I| <= i_limit, and I never moves further into saturation."""
    pid = PID(PIDConfig(kp=kp, ki=ki, out_limit=out_limit, i_limit=i_limit))
    for error in errors:
        before = pid.integral
        u = pid.step(error, 0.05)
        assert abs(u) <= out_limit + 1e-12
        assert abs(pid.integral) <= i_limit + 1e-12
        if pid.integral != before:
            unsaturated = kp * error + pid.integral
            assert abs(unsaturated) <= out_limit + 1e-12 or error * unsaturated <= 0.0


# --------------------------------------------------------------------------------------------
# Twist limits
# --------------------------------------------------------------------------------------------


def test_limit_twist_hand_values() -> None:
    """docs/design.md §5 / [0096]: body velocity saturated in acceleration, then speed, per axis."""
    v = limit_twist(np.array([1.0, -1.0, 2.0]), np.zeros(3), np.array([0.5, 0.5, 0.3]),
                    np.array([2.0, 2.0, 4.0]), 0.1)
    # steps a*dt = (0.2, 0.2, 0.4) -> (0.2, -0.2, 0.4); speed limit -> (0.2, -0.2, 0.3)
    np.testing.assert_allclose(v, [0.2, -0.2, 0.3])
    v = limit_twist(np.array([1.0, 0.0, 0.0]), np.array([0.45, 0.1, 0.0]),
                    np.array([0.5, 0.5, 1.0]), np.array([2.0, 2.0, 4.0]), 0.1)
    # x: 0.45 + 0.2 = 0.65 -> 0.5; y: 0.1 - min(0.1, 0.2) = 0; z: 0
    np.testing.assert_allclose(v, [0.5, 0.0, 0.0])


@given(cmd=twists, prev=twists)
def test_limit_twist_property(cmd: np.ndarray, prev: np.ndarray) -> None:
    """[0096]: the limited twist respects both limits whenever the previous one did."""
    v_max = np.array([1.0, 0.8, 2.0])
    a_max = np.array([1.5, 1.5, 3.0])
    prev = np.clip(prev, -v_max, v_max)
    v = limit_twist(cmd, prev, v_max, a_max, 0.05)
    assert np.all(np.abs(v) <= v_max + 1e-12)
    assert np.all(np.abs(v - prev) <= a_max * 0.05 + 1e-12)


# --------------------------------------------------------------------------------------------
# Kinematic decomposition and synthesis
# --------------------------------------------------------------------------------------------


def test_differential_hand_values() -> None:
    """[0107]: differential decomposition, wheels [left, right]."""
    kin = Differential(wheel_radius=0.1, track_width=0.4)
    # left = (1 - 1 * 0.2) / 0.1 = 8; right = (1 + 1 * 0.2) / 0.1 = 12
    np.testing.assert_allclose(kin.inverse(np.array([1.0, 0.0, 1.0])), [8.0, 12.0])
    # vy cannot be produced: ignored
    np.testing.assert_allclose(kin.inverse(np.array([1.0, 5.0, 1.0])), [8.0, 12.0])
    # vx = 0.1 * (8 + 12) / 2 = 1; vy = 0; wz = 0.1 * (12 - 8) / 0.4 = 1
    np.testing.assert_allclose(kin.forward(np.array([8.0, 12.0])), [1.0, 0.0, 1.0], atol=1e-12)
    assert kin.n_wheels == 2


def test_mecanum_hand_values() -> None:
    """[0102]: 4-wheel mecanum decomposition, wheels [FL, FR, RL, RR]."""
    kin = Mecanum(wheel_radius=0.05, half_length=0.2, half_width=0.15)
    # l = 0.35; twist (1, 0.5, 2): l * wz = 0.7
    # FL = (1 - 0.5 - 0.7) / 0.05 = -4; FR = (1 + 0.5 + 0.7) / 0.05 = 44
    # RL = (1 + 0.5 - 0.7) / 0.05 = 16; RR = (1 - 0.5 + 0.7) / 0.05 = 24
    np.testing.assert_allclose(kin.inverse(np.array([1.0, 0.5, 2.0])), [-4.0, 44.0, 16.0, 24.0])
    # strafe left (0, 1, 0): FL, RR backwards, FR, RL forwards, 1 / 0.05 = 20
    np.testing.assert_allclose(kin.inverse(np.array([0.0, 1.0, 0.0])), [-20, 20, 20, -20])
    # vx = r/4 * (-4 + 44 + 16 + 24) = 0.0125 * 80 = 1
    # vy = r/4 * (4 + 44 + 16 - 24) = 0.0125 * 40 = 0.5
    # wz = r/(4 l) * (4 + 44 - 16 + 24) = 0.05 / 1.4 * 56 = 2
    np.testing.assert_allclose(kin.forward(np.array([-4.0, 44.0, 16.0, 24.0])), [1.0, 0.5, 2.0])
    assert kin.n_wheels == 4


def test_omni_three_hand_values() -> None:
    """[0102]: 3-wheel omni decomposition, wheels at 0, 120, 240 degrees."""
    kin = OmniThree(wheel_radius=0.05, omni_radius=0.2)
    # (1, 0, 0): -sin(a) / 0.05 = (0, -0.8660 / 0.05, 0.8660 / 0.05) = (0, -17.3205, 17.3205)
    np.testing.assert_allclose(kin.inverse(np.array([1.0, 0.0, 0.0])),
                               [0.0, -SQRT3_2 / 0.05, SQRT3_2 / 0.05], atol=1e-12)
    # (0, 1, 0): cos(a) / 0.05 = (20, -10, -10)
    np.testing.assert_allclose(kin.inverse(np.array([0.0, 1.0, 0.0])), [20.0, -10.0, -10.0])
    # (0, 0, 1): R / r = 0.2 / 0.05 = 4 on every wheel
    np.testing.assert_allclose(kin.inverse(np.array([0.0, 0.0, 1.0])), [4.0, 4.0, 4.0])
    # forward of (4, 4, 4) is pure rotation: wz = 4 * 0.05 / 0.2 = 1
    np.testing.assert_allclose(kin.forward(np.full(3, 4.0)), [0.0, 0.0, 1.0], atol=1e-12)
    assert kin.n_wheels == 3


def test_omni_rejects_degenerate_wheel_layouts() -> None:
    with pytest.raises(ConfigError, match="angles"):
        OmniThree(0.05, 0.2, angles=(0.0, math.pi))
    with pytest.raises(ConfigError, match="angles"):
        OmniThree(0.05, 0.2, angles=(0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="wheel_radius"):
        Mecanum(0.0, 0.2, 0.2)


def test_wheel_matrix_matches_inverse_and_is_a_copy() -> None:
    kin = Mecanum(0.05, 0.2, 0.15)
    twist = np.array([0.3, -0.2, 0.7])
    matrix = kin.wheel_matrix()
    assert matrix.shape == (4, 3)
    np.testing.assert_allclose(matrix @ twist, kin.inverse(twist))
    matrix[:] = 0.0
    assert np.any(kin.wheel_matrix() != 0.0)


def test_make_kinematics_registry() -> None:
    """[0098]: the base kinds of the patent, chosen by BaseConfig.kind."""
    assert set(KINEMATICS) == set(BASE_KINDS)
    expected = {"differential": Differential, "mecanum": Mecanum, "omni3": OmniThree}
    for kind in BASE_KINDS:
        base = BaseConfig(kind=kind)
        kin = make_kinematics(base)
        assert isinstance(kin, expected[kind])
        assert kin.n_wheels == base.n_wheels
    diff = make_kinematics(BaseConfig(kind="differential", wheel_radius=0.1, track_width=0.4))
    np.testing.assert_allclose(diff.inverse(np.array([1.0, 0.0, 1.0])), [8.0, 12.0])
    with pytest.raises(ConfigError, match=r"kind.*choose from"):
        make_kinematics(BaseConfig(kind="tank"))  # type: ignore[arg-type]


@given(twist=twists, r=lengths, lx=lengths, ly=lengths)
def test_mecanum_inverse_then_forward_is_identity(twist: np.ndarray, r: float, lx: float,
                                                  ly: float) -> None:
    """[0097]: synthesis undoes decomposition for an omnidirectional base."""
    kin = Mecanum(r, lx, ly)
    np.testing.assert_allclose(kin.forward(kin.inverse(twist)), twist, atol=1e-9)


@given(twist=twists, r=lengths, big_r=lengths, offset=st.floats(-math.pi, math.pi))
def test_omni_inverse_then_forward_is_identity(twist: np.ndarray, r: float, big_r: float,
                                               offset: float) -> None:
    """[0097]: synthesis undoes decomposition for a 3-wheel omni base, any mounting angle."""
    kin = OmniThree(r, big_r, angles=(offset, offset + 2.0, offset + 4.0))
    np.testing.assert_allclose(kin.forward(kin.inverse(twist)), twist, atol=1e-9)


@given(twist=twists, r=lengths, b=lengths)
def test_differential_inverse_then_forward_is_identity_for_vy_zero(
        twist: np.ndarray, r: float, b: float) -> None:
    """[0105]: a differential base has 2 DOFs (X, Rz); vy comes back 0."""
    kin = Differential(r, b)
    back = kin.forward(kin.inverse(twist))
    np.testing.assert_allclose(back, [twist[0], 0.0, twist[2]], atol=1e-9)


# --------------------------------------------------------------------------------------------
# Wheel saturation
# --------------------------------------------------------------------------------------------


def test_saturate_wheels_hand_values() -> None:
    wheels = np.array([10.0, -30.0, 20.0])
    # peak 30 > 15 -> scale 15 / 30 = 0.5 -> (5, -15, 10)
    np.testing.assert_allclose(saturate_wheels(wheels, 15.0), [5.0, -15.0, 10.0])
    np.testing.assert_allclose(wheels, [10.0, -30.0, 20.0])  # input untouched
    np.testing.assert_allclose(saturate_wheels(wheels, 40.0), wheels)


@given(twist=twists, limit=st.floats(0.5, 30.0))
def test_saturate_wheels_keeps_the_twist_direction(twist: np.ndarray, limit: float) -> None:
    """[0097]: scaling all wheels together slows the twist without turning it."""
    kin = Mecanum(0.05, 0.2, 0.15)
    wheels = saturate_wheels(kin.inverse(twist), limit)
    assert np.max(np.abs(wheels)) <= limit * (1 + 1e-12)
    back = kin.forward(wheels)
    scale = float(np.dot(back, twist) / max(np.dot(twist, twist), 1e-300))
    assert 0.0 <= scale <= 1.0 + 1e-9
    np.testing.assert_allclose(back, scale * twist, atol=1e-9)


# --------------------------------------------------------------------------------------------
# Odometry (kinematic synthesis)
# --------------------------------------------------------------------------------------------


def _diff_odometry(imu_weight: float = 0.98) -> Odometry:
    return Odometry(Differential(0.1, 0.4), OdometryConfig(imu_weight=imu_weight))


def test_odometry_straight_line() -> None:
    """[0097], [0107]: encoders -> body pose; 0.5 m/s for 1 s."""
    odom = _diff_odometry()
    wheels = np.array([5.0, 5.0])  # vx = 0.1 * 5 = 0.5 m/s, wz = 0
    for _ in range(100):
        pose = odom.step(wheels, None, 0.01)
    np.testing.assert_allclose(pose, [0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(odom.twist, [0.5, 0.0, 0.0], atol=1e-12)
    # from (1, 2) heading +y: 1 s at 0.5 m/s ends at (1, 2.5)
    odom.reset(pose=np.array([1.0, 2.0, math.pi / 2]))
    for _ in range(100):
        pose = odom.step(wheels, None, 0.01)
    np.testing.assert_allclose(pose, [1.0, 2.5, math.pi / 2], atol=1e-12)


def test_odometry_one_midpoint_step_by_hand() -> None:
    """[0097]: midpoint integration of the twist (1, 0, 1) over 0.1 s."""
    odom = _diff_odometry()
    # wheels (8, 12) -> twist (1, 0, 1); yaw1 = 0.1, mid = 0.05
    # x = 0.1 * cos(0.05) = 0.0998750, y = 0.1 * sin(0.05) = 0.0049979
    pose = odom.step(np.array([8.0, 12.0]), None, 0.1)
    np.testing.assert_allclose(pose, [0.0998750, 0.0049979, 0.1], atol=1e-7)


def test_odometry_quarter_circle_arc() -> None:
    """[0097]: twist (1, 0, 1) is a circle of radius 1; after pi/2 s the pose is (1, 1, pi/2)."""
    odom = _diff_odometry()
    n = 1000
    dt = (math.pi / 2) / n
    for _ in range(n):
        pose = odom.step(np.array([8.0, 12.0]), None, dt)
    # arc centre (0, 1), radius 1: (sin t, 1 - cos t) at t = pi/2 is (1, 1). Midpoint error
    # per step dt - 2 sin(dt/2) ~ dt^3/24, total ~ (pi/2) dt^2 / 24 = 1.6e-7
    np.testing.assert_allclose(pose, [1.0, 1.0, math.pi / 2], atol=1e-6)


def test_odometry_omnidirectional_sideways_move_rotated() -> None:
    """[0102]: mecanum synthesis; vy = 0.5 for 1 s while facing +y moves the robot to -x."""
    kin = Mecanum(0.05, 0.2, 0.15)
    odom = Odometry(kin, OdometryConfig())
    odom.reset(pose=np.array([0.0, 0.0, math.pi / 2]))
    wheels = kin.inverse(np.array([0.0, 0.5, 0.0]))
    for _ in range(10):
        pose = odom.step(wheels, None, 0.1)
    # world velocity = R(pi/2) (0, 0.5) = (-0.5, 0)
    np.testing.assert_allclose(pose, [-0.5, 0.0, math.pi / 2], atol=1e-12)


def test_odometry_imu_fusion_by_hand() -> None:
    """[0107]: encoder pose fused with the IMU (complementary filter on yaw)."""
    odom = _diff_odometry(imu_weight=0.5)
    # first IMU sample fixes the offset: wheels still, yaw1 = 0 -> offset = 0.3 - 0 = 0.3
    odom.step(np.zeros(2), 0.3, 0.1)
    assert odom.pose[2] == pytest.approx(0.0)
    # wheels (8, 12): wz = 1, wheel yaw 0 + 0.1 = 0.1; IMU 0.6 - 0.3 = 0.3
    # fused = 0.1 + 0.5 * (0.3 - 0.1) = 0.2; mid = 0.1
    # x = 0.1 * cos(0.1) = 0.0995004, y = 0.1 * sin(0.1) = 0.0099833
    pose = odom.step(np.array([8.0, 12.0]), 0.6, 0.1)
    np.testing.assert_allclose(pose, [0.0995004, 0.0099833, 0.2], atol=1e-7)


def test_odometry_imu_weight_extremes_and_missing_imu() -> None:
    """[0107]: weight 1 takes the IMU yaw, weight 0 or no IMU the wheel yaw."""
    trust = _diff_odometry(imu_weight=1.0)
    trust.step(np.zeros(2), -1.0, 0.1)          # offset = -1.0
    trust.step(np.array([8.0, 12.0]), -0.5, 0.1)
    assert trust.pose[2] == pytest.approx(0.5)  # -0.5 - (-1.0), wheels ignored
    ignore = _diff_odometry(imu_weight=0.0)
    ignore.step(np.zeros(2), -1.0, 0.1)
    ignore.step(np.array([8.0, 12.0]), 2.0, 0.1)
    assert ignore.pose[2] == pytest.approx(0.1)  # wheels only: 1 rad/s * 0.1 s
    missing = _diff_odometry(imu_weight=1.0)
    missing.step(np.array([8.0, 12.0]), float("nan"), 0.1)
    assert missing.pose[2] == pytest.approx(0.1)


def test_odometry_yaw_is_wrapped() -> None:
    odom = _diff_odometry()
    odom.reset(pose=np.array([0.0, 0.0, math.pi - 0.05]))
    pose = odom.step(np.array([-2.0, 2.0]), None, 0.1)  # wz = 0.1 * 4 / 0.4 = 1 rad/s
    # pi - 0.05 + 0.1 = pi + 0.05 -> -pi + 0.05
    assert pose[2] == pytest.approx(-math.pi + 0.05)
    odom.reset()
    np.testing.assert_array_equal(odom.pose, np.zeros(3))


# --------------------------------------------------------------------------------------------
# Head
# --------------------------------------------------------------------------------------------


def test_head_yaw_proportional_and_rate_limited() -> None:
    """[0110]: the head Rz loop follows the target angle, at most max_rate."""
    head = HeadController(HeadConfig(dof=1, max_rate=2.5, fixed_pitch=-0.1), kp=4.0)
    # move = 4 * 0.1 * (0.5 - 0) = 0.2 <= 2.5 * 0.1 = 0.25; pitch stays fixed at -0.1
    np.testing.assert_allclose(head.step(0.5, 0.4, 0.0, 0.0, 0.1), [0.2, -0.1])
    # move = 4 * 0.1 * 2.0 = 0.8 > 0.25 -> 0.25
    np.testing.assert_allclose(head.step(2.0, 0.0, 0.0, 0.0, 0.1), [0.25, -0.1])
    # kp * dt = 2 > 1: never past the target; 0.3 < 2.5 * 0.5 = 1.25 -> exactly 0.3
    np.testing.assert_allclose(head.step(0.3, 0.0, 0.0, 0.0, 0.5), [0.3, -0.1])


def test_head_joint_limits() -> None:
    """[0110]: the yaw joint stops at its limit whatever the target."""
    head = HeadController(HeadConfig(dof=1, yaw_limits=(-2.5, 2.5)), kp=4.0)
    # target 3.0 -> clipped 2.5; move = 0.4 * (2.5 - 2.4) = 0.04 -> 2.44
    assert head.step(3.0, 0.0, 2.4, 0.0, 0.1)[0] == pytest.approx(2.44)
    yaw = 0.0
    for _ in range(100):
        yaw = float(head.step(-4.0, 0.0, yaw, 0.0, 0.1)[0])
        assert yaw >= -2.5
    assert yaw == pytest.approx(-2.5)


def test_head_two_dof_and_zero_dof() -> None:
    """[0115]: 2 DOF head moves yaw and pitch; [0099] fixed head stays put."""
    two = HeadController(HeadConfig(dof=2), kp=4.0)
    # yaw 0.4 * 0.5 = 0.2; pitch 0.4 * 0.4 = 0.16
    np.testing.assert_allclose(two.step(0.5, 0.4, 0.0, 0.0, 0.1), [0.2, 0.16])
    # pitch target 1.0 beyond the limit 0.6 from 0.55: 0.4 * 0.05 = 0.02 -> 0.57
    assert two.step(0.0, 1.0, 0.0, 0.55, 0.1)[1] == pytest.approx(0.57)
    fixed = HeadController(HeadConfig(dof=0, fixed_pitch=0.2))
    np.testing.assert_allclose(fixed.step(1.0, 1.0, 0.0, 0.0, 0.1), [0.0, 0.2])


def test_head_holds_on_missing_target() -> None:
    head = HeadController(HeadConfig(dof=2))
    np.testing.assert_allclose(head.step(float("nan"), float("nan"), 0.3, -0.2, 0.1),
                               [0.3, -0.2])
    with pytest.raises(ConfigError, match="kp"):
        HeadController(HeadConfig(), kp=0.0)


@given(target=st.tuples(st.floats(-4.0, 4.0), st.floats(-2.0, 2.0)),
       start=st.tuples(st.floats(-2.5, 2.5), st.floats(-0.6, 0.6)),
       dt=st.floats(0.001, 0.2))
def test_head_limits_and_rate_property(target: tuple[float, float],
                                       start: tuple[float, float], dt: float) -> None:
    """[0110], [0115]: every step stays within the joint limits and the rate limit."""
    config = HeadConfig(dof=2, yaw_limits=(-2.5, 2.5), pitch_limits=(-0.6, 0.6), max_rate=2.5)
    head = HeadController(config, kp=4.0)
    angles = np.array(start)
    for _ in range(5):
        nxt = head.step(target[0], target[1], angles[0], angles[1], dt)
        assert np.all(np.abs(nxt - angles) <= 2.5 * dt + 1e-12)
        assert -2.5 <= nxt[0] <= 2.5 and -0.6 <= nxt[1] <= 0.6
        angles = nxt


# --------------------------------------------------------------------------------------------
# Batches (docs/batching.md): N loops in lockstep, row i == the same loop alone
# --------------------------------------------------------------------------------------------


def test_pid_batch_rows_equal_single_loops() -> None:
    """[0095]: a PID over (N,) errors is N independent loops, bit for bit."""
    cfg = PIDConfig(kp=1.2, ki=0.8, kd=0.1, out_limit=1.0, i_limit=0.3, d_filter_tau=0.05)
    rng = np.random.default_rng(0)
    n = 7
    batch = PID(cfg, n)
    singles = [PID(cfg) for _ in range(n)]
    for k in range(60):
        errors = rng.normal(0.0, 1.5, n)
        dt = rng.uniform(0.02, 0.08, n)
        if k == 30:  # reset a few loops only
            mask = np.arange(n) % 3 == 0
            batch.reset(mask)
            for i in np.flatnonzero(mask):
                singles[i].reset()
        u = batch.step(errors, dt)
        assert u.shape == (n,)
        for i, pid in enumerate(singles):
            assert pid.step(float(errors[i]), float(dt[i])) == u[i]
            assert pid.integral == batch.integral[i] and pid.derivative == batch.derivative[i]


def test_pid_reset_mask_keeps_the_others() -> None:
    """reset(mask) clears only the masked loops: integral, derivative and the previous error
    (no derivative kick on their next step)."""
    pid = PID(PIDConfig(kp=0.0, ki=1.0, kd=1.0), 3)
    pid.step(np.array([1.0, 1.0, 1.0]), 0.5)   # I = 0.5 each, no D on the first step
    pid.reset(np.array([False, True, False]))
    np.testing.assert_array_equal(pid.integral, [0.5, 0.0, 0.5])
    # second step, error 2: kept loops D = 1 * (2 - 1) / 0.5 = 2, I = 0.5 + 1 = 1.5 -> 3.5;
    # the reset loop has no previous error: D = 0, I = 1 -> 1
    np.testing.assert_allclose(pid.step(np.full(3, 2.0), 0.5), [3.5, 1.0, 3.5])


def test_limit_twist_batched_rows_and_dt_per_robot() -> None:
    """[0096]: (N, 3) twists, dt per robot: each row as limit_twist of that row alone."""
    v_max, a_max = np.array([0.5, 0.5, 0.3]), np.array([2.0, 2.0, 4.0])
    cmd = np.array([[1.0, -1.0, 2.0], [1.0, 0.0, 0.0]])
    prev = np.array([[0.0, 0.0, 0.0], [0.45, 0.1, 0.0]])
    dt = np.array([0.1, 0.05])
    got = limit_twist(cmd, prev, v_max, a_max, dt)
    # row 0 as the hand values above; row 1: steps (0.1, 0.1, 0.2): x 0.45 + 0.1 -> 0.5,
    # y 0.1 - 0.1 = 0
    np.testing.assert_allclose(got, [[0.2, -0.2, 0.3], [0.5, 0.0, 0.0]])
    for i in range(2):
        np.testing.assert_array_equal(got[i], limit_twist(cmd[i], prev[i], v_max, a_max, dt[i]))


def test_kinematics_and_saturation_on_batches() -> None:
    """[0097]: inverse/forward act on the last axis; saturate_wheels scales each robot alone."""
    kin = Differential(wheel_radius=0.1, track_width=0.4)
    twists = np.array([[1.0, 0.0, 1.0], [0.5, 0.0, -1.0]])
    wheels = kin.inverse(twists)
    np.testing.assert_allclose(wheels, [[8.0, 12.0], [7.0, 3.0]])
    np.testing.assert_allclose(kin.forward(wheels), twists, atol=1e-12)
    # robot 0 peak 12 > 10 -> x 10/12; robot 1 untouched
    np.testing.assert_allclose(saturate_wheels(wheels, 10.0),
                               [[8.0 * 10 / 12, 10.0], [7.0, 3.0]])


def test_odometry_batch_rows_equal_single_odometries_and_masked_reset() -> None:
    """[0097], [0107]: N odometries in one (N, 3) state; a masked reset moves only its rows."""
    kin = Differential(0.1, 0.4)
    n = 4
    batch = Odometry(kin, OdometryConfig(imu_weight=0.7), n)
    singles = [Odometry(kin, OdometryConfig(imu_weight=0.7)) for _ in range(n)]
    rng = np.random.default_rng(1)
    for k in range(40):
        wheels = rng.normal(5.0, 3.0, (n, 2))
        imu = np.where(rng.random(n) < 0.3, np.nan, rng.uniform(-3, 3, n))
        dt = rng.uniform(0.02, 0.1, n)
        if k == 20:
            mask = np.array([True, False, True, False])
            start = np.array([1.0, 2.0, 3.0])
            batch.reset(mask, pose=start)
            singles[0].reset(pose=start)
            singles[2].reset(pose=start)
            np.testing.assert_array_equal(batch.pose[0], [1.0, 2.0, 3.0])
        poses = batch.step(wheels, imu, dt)
        for i, odom in enumerate(singles):
            np.testing.assert_array_equal(odom.step(wheels[i], imu[i], dt[i]), poses[i])
            np.testing.assert_array_equal(odom.twist, batch.twist[i])


def test_head_batch_rows_equal_single_steps() -> None:
    """[0110], [0115]: the head loops are stateless; (N,) arguments give (N, 2)."""
    head = HeadController(HeadConfig(dof=2), kp=4.0)
    yaw_t = np.array([0.5, 3.0, np.nan])
    pitch_t = np.array([0.4, 1.0, np.nan])
    yaw = np.array([0.0, 2.4, 0.3])
    pitch = np.array([0.0, 0.55, -0.2])
    got = head.step(yaw_t, pitch_t, yaw, pitch, 0.1)
    assert got.shape == (3, 2)
    for i in range(3):
        np.testing.assert_array_equal(got[i], head.step(yaw_t[i], pitch_t[i], yaw[i], pitch[i],
                                                        0.1))
    np.testing.assert_allclose(got[2], [0.3, -0.2])  # nan targets hold
