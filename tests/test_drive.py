"""Tests of the simulated drive modules: wheel velocity loops and motors (patent [0096],
modules 621-624), batched over worlds (``docs/batching.md``).

Every expected number is worked out by hand in the comment next to it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.config import ConfigError, from_mapping
from follow_env.controller.robot import BaseConfig
from follow_env.world.drive import FirstOrderMotor, WheelDrive, WheelLoopConfig


def test_wheel_loop_config_rejects_bad_values_naming_the_field() -> None:
    with pytest.raises(ConfigError, match="u_limit"):
        WheelLoopConfig(u_limit=1.5)
    with pytest.raises(ConfigError, match="motor_tau"):
        WheelLoopConfig(motor_tau=0.0)
    with pytest.raises(ConfigError, match="kp"):
        WheelLoopConfig(kp=-1.0)
    assert from_mapping(WheelLoopConfig, {"motor_tau": 0.1}).motor_tau == 0.1


def test_first_order_motor_reaches_63_percent_at_tau() -> None:
    """[0096]: wheel drive; a first-order motor reaches 1 - e^-1 = 63.2% after tau."""
    motor = FirstOrderMotor(tau=0.05, gain=25.0)
    for _ in range(50):
        motor.step(1.0, 0.001)  # 50 * 1 ms = tau
    # 25 * (1 - e^-1) = 25 * 0.6321206 = 15.803
    assert motor.omega == pytest.approx(15.803014, rel=1e-6)
    # exact discretisation: one step of tau gives the same
    one = FirstOrderMotor(tau=0.05, gain=25.0)
    assert one.step(1.0, 0.05) == pytest.approx(15.803014, rel=1e-6)
    # decay from 10 with u = 0 over 0.1 s: 10 * e^-2 = 1.353353
    one.omega = 10.0
    assert one.step(0.0, 0.1) == pytest.approx(1.3533528)


def test_wheel_drive_first_step_hand_value() -> None:
    """[0096]: PI on the normalised encoder error, then the motor."""
    drive = WheelDrive(1, 1, BaseConfig(max_wheel_speed=25.0, motor_tau=0.05),
                       WheelLoopConfig())
    # e = 10 / 25 = 0.4; P = 0.8 * 0.4 = 0.32; I = 12 * 0.01 * 0.4 = 0.048; u = 0.368
    # a = e^(-0.01 / 0.05) = 0.8187308; omega = (1 - a) * 25 * 0.368 = 0.1812692 * 9.2
    #   = 1.667677
    out = drive.step(np.array([[10.0]]), 0.01)
    np.testing.assert_allclose(out, [[1.667677]], rtol=1e-6)
    np.testing.assert_allclose(drive.integral, [[0.048]])
    assert drive.wheel_speeds is out


@pytest.mark.parametrize("dt", [0.001, 0.005])
def test_wheel_drive_tracks_a_constant_setpoint(dt: float) -> None:
    """[0096]: each wheel velocity loop reaches its set-point within 2% after 0.5 s."""
    drive = WheelDrive(2, 3, BaseConfig(), WheelLoopConfig())
    setpoints = np.array([[10.0, -15.0, 3.0], [-4.0, 0.0, 20.0]])
    for _ in range(round(0.5 / dt)):
        out = drive.step(setpoints, dt)
    np.testing.assert_allclose(out, setpoints, rtol=0.02, atol=1e-9)


def test_wheel_drive_is_vectorised_and_wheels_are_independent() -> None:
    base = BaseConfig()
    both = WheelDrive(1, 2, base, WheelLoopConfig())
    left = WheelDrive(1, 1, base, WheelLoopConfig())
    right = WheelDrive(1, 1, base, WheelLoopConfig())
    for k in range(100):
        sp = np.array([[8.0 * math.sin(0.1 * k), -30.0]])
        out = both.step(sp, 0.005)
        np.testing.assert_array_equal(out, np.concatenate([left.step(sp[:, :1], 0.005),
                                                           right.step(sp[:, 1:], 0.005)],
                                                          axis=1))
    assert both.wheel_speeds.shape == (1, 2)


def test_wheel_drive_saturates_without_windup() -> None:
    """[0096]: a wheel asked beyond max_wheel_speed holds the limit and does not wind up."""
    base = BaseConfig(max_wheel_speed=25.0)
    drive = WheelDrive(1, 1, base, WheelLoopConfig())
    for _ in range(400):
        drive.step(np.array([[40.0]]), 0.005)
    # u -> 1 -> omega -> 25 * 1 = 25. The integral only fills the headroom 1 - P: at the end
    # e = (40 - 25) / 25 = 0.6, P = 0.8 * 0.6 = 0.48, I = 1 - 0.48 = 0.52 (unclamped it would
    # have grown by 12 * 0.6 * 2 s = 14.4)
    assert drive.wheel_speeds[0, 0] == pytest.approx(25.0, rel=1e-6)
    assert drive.integral[0, 0] == pytest.approx(0.52, rel=1e-6)
    for _ in range(100):
        drive.step(np.array([[10.0]]), 0.005)
    np.testing.assert_allclose(drive.wheel_speeds, [[10.0]], rtol=0.02)
    drive.reset()
    np.testing.assert_array_equal(drive.wheel_speeds, [[0.0]])
    np.testing.assert_array_equal(drive.integral, [[0.0]])


def test_wheel_drive_integral_held_when_p_alone_saturates() -> None:
    """[0096]: from rest, 0.8 * 40 / 25 = 1.28 > 1 already saturates: the integral stays 0."""
    drive = WheelDrive(1, 2, BaseConfig(max_wheel_speed=25.0), WheelLoopConfig())
    drive.step(np.array([[40.0, -40.0]]), 0.005)
    np.testing.assert_array_equal(drive.integral, [[0.0, 0.0]])


@settings(max_examples=50, deadline=None)
@given(setpoints=st.lists(st.tuples(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0)),
                          min_size=1, max_size=30),
       u_limit=st.floats(0.2, 1.0))
def test_wheel_drive_bounds_property(setpoints: list[tuple[float, float]],
                                     u_limit: float) -> None:
    """[0096]: |I| <= u_limit and, from rest, |omega| <= u_limit * max_wheel_speed."""
    drive = WheelDrive(1, 2, BaseConfig(max_wheel_speed=25.0),
                       WheelLoopConfig(u_limit=u_limit))
    for sp in setpoints:
        out = drive.step_many(np.array([sp]), 0.005, 10)
        assert np.all(np.abs(drive.integral) <= u_limit + 1e-12)
        assert np.all(np.abs(out) <= 25.0 * u_limit + 1e-9)


def test_wheel_loop_motor_tau_override() -> None:
    base = BaseConfig(motor_tau=0.05)
    assert WheelDrive(1, 2, base, WheelLoopConfig()).tau == 0.05
    assert WheelDrive(3, 2, base, WheelLoopConfig(motor_tau=0.1)).tau == 0.1


def test_wheel_drive_rejects_bad_shapes_and_sizes() -> None:
    drive = WheelDrive(3, 2, BaseConfig(), WheelLoopConfig())
    with pytest.raises(ConfigError, match="setpoints"):
        drive.step(np.zeros(2), 0.01)
    with pytest.raises(ConfigError, match="dt"):
        drive.step(np.zeros((3, 2)), 0.0)
    with pytest.raises(ConfigError, match="n_worlds"):
        WheelDrive(0, 2, BaseConfig(), WheelLoopConfig())


# ------------------------------------------------------------------------------------------
# step_many: the linear plan and the stepwise path, per world
# ------------------------------------------------------------------------------------------


def test_step_many_matches_repeated_steps_linear_and_saturated() -> None:
    """Unsaturated worlds take the linear plan (equal to ``step`` up to rounding), saturated
    ones the stepwise path (equal to ``step`` exactly)."""
    base = BaseConfig(max_wheel_speed=25.0)
    # world 0 gentle (0.8 * 2 / 25 = 0.064, far from 1), world 1 saturates (0.8 * 40 / 25)
    setpoints = np.array([[2.0, -1.0], [40.0, -3.0]])
    many = WheelDrive(2, 2, base, WheelLoopConfig())
    one = WheelDrive(2, 2, base, WheelLoopConfig())
    speeds = many.step_many(setpoints, 0.005, 20)
    steps = np.stack([one.step(setpoints, 0.005) for _ in range(20)])
    assert speeds.shape == (20, 2, 2)
    np.testing.assert_allclose(speeds[:, 0], steps[:, 0], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(speeds[:, 1], steps[:, 1])
    np.testing.assert_array_equal(many.wheel_speeds, speeds[-1])
    np.testing.assert_allclose(many.integral, one.integral, rtol=1e-12, atol=1e-12)


def test_a_world_does_not_depend_on_the_other_worlds() -> None:
    """World i's wheel speeds are bit-identical alone and in batches of 7 and 64 whatever the
    other rows do (saturating, nan, masked out)."""
    base, loop = BaseConfig(), WheelLoopConfig()
    rng = np.random.default_rng(5)
    for n in (7, 64):
        batch = WheelDrive(n, 2, base, loop)
        alone = [WheelDrive(1, 2, base, loop) for _ in range(n)]
        for period in range(40):
            setpoints = rng.uniform(-60.0, 60.0, size=(n, 2)) * rng.uniform(0, 1, (n, 1)) ** 3
            setpoints[period % n] = math.nan  # a broken world in the batch
            mask = rng.uniform(size=n) < 0.8
            speeds = batch.step_many(setpoints, 0.002, 25, mask)
            for i in np.flatnonzero(mask).tolist():
                if i == period % n:
                    continue
                expected = alone[i].step_many(setpoints[i:i + 1], 0.002, 25)
                np.testing.assert_array_equal(speeds[:, i], expected[:, 0])
                np.testing.assert_array_equal(batch.integral[i], alone[i].integral[0])
            batch.reset(np.arange(n) == period % n)  # the broken world starts over
            alone[period % n].reset()


def test_masked_out_worlds_hold_their_state() -> None:
    drive = WheelDrive(3, 2, BaseConfig(), WheelLoopConfig())
    drive.step_many(np.full((3, 2), 5.0), 0.01, 5)
    before = drive.wheel_speeds.copy(), drive.integral.copy()
    mask = np.array([True, False, True])
    speeds = drive.step_many(np.full((3, 2), 20.0), 0.01, 5, mask)
    np.testing.assert_array_equal(speeds[:, 1], np.repeat(before[0][1:2], 5, axis=0))
    np.testing.assert_array_equal(drive.wheel_speeds[1], before[0][1])
    np.testing.assert_array_equal(drive.integral[1], before[1][1])
    assert (drive.wheel_speeds[[0, 2]] > before[0][[0, 2]]).all()
    drive.reset(np.array([False, True, False]))
    np.testing.assert_array_equal(drive.wheel_speeds[1], [0.0, 0.0])
    assert (drive.wheel_speeds[[0, 2]] > 0.0).all()
