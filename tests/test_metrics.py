"""Episode metrics (docs/design.md §7) against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from follow_env.metrics import METRIC_NAMES, EpisodeLog, episode_metrics, sign_changes


def straight_log(rz_dof: bool = False) -> EpisodeLog:
    """4 steps of 0.1 s: the robot drives 0.1 m per step along x, the person 2 m ahead."""
    log = EpisodeLog(dt=0.1, Ds=1.0, allowed_gap=0.25, rz_dof=rz_dof)
    p12 = [(1.0, 0.0), (1.2, 0.5), (1.1, -0.5), (1.1, 4.0)]
    p2y = [0.0, 0.2, -0.1, 0.3]
    seen = [True, False, False, True]
    for k in range(4):
        log.record((0.1 * k, 0.0), (2.0 + 0.1 * k, 0.0), (1.0, 0.0), 0.5 - 0.1 * k, seen[k],
                   p12[k], p2y[k])
    log.truncated = True
    return log


def test_every_metric_by_hand():
    m = episode_metrics(straight_log())
    assert set(METRIC_NAMES) <= set(m)
    assert m["success"] == 1.0  # no collision, longest gap 2 * 0.1 = 0.2 s <= 0.25 s, ran to end
    assert m["collisions"] == 0.0
    assert m["tracking_error_m"] == pytest.approx(1.0)  # |2 - 1| at every step
    assert m["min_clearance_m"] == pytest.approx(0.2)  # 0.5 - 0.3
    assert m["seen_fraction"] == pytest.approx(0.5)
    assert m["longest_lost_s"] == pytest.approx(0.2)
    assert m["path_efficiency"] == pytest.approx(1.0)  # 0.3 m each
    assert m["rms_accel"] == 0.0 and m["rms_jerk"] == 0.0  # constant velocity
    # omni, yaw 0: world goal (0.1 k + X, Y) = (1, 0), (1.3, 0.5), (1.3, -0.5), (1.4, 4.0); the
    # largest move is the last, (0.1, 4.5)
    assert m["setpoint_jump"] == pytest.approx(math.hypot(0.1, 4.5))
    assert m["setpoint_jump_rz"] == 0.0
    # p2 lateral 0.2, -0.1, 0.3 (the 0 is skipped): 2 sign changes over max(0.3 m, 1 m)
    assert m["oscillation_per_m"] == pytest.approx(2.0)
    assert m["episode_length_s"] == pytest.approx(0.4)


def test_differential_base_splits_metres_and_radians():
    m = episode_metrics(straight_log(rz_dof=True))
    # yaw 0, so the goal heading is Rz saturated at +-pi: 0, 0.5, -0.5, pi; the goal point is
    # (0.1 k, 0) + X (cos, sin)(heading): step 2 -> 3 goes from
    # (0.2 + 1.1 cos 0.5, -1.1 sin 0.5) to (0.3 - 1.1, 0)
    assert m["setpoint_jump"] == pytest.approx(math.hypot(1.0 + 1.1 * math.cos(0.5),
                                                          1.1 * math.sin(0.5)))
    # 0.5 -> -0.5 is 1.0; -0.5 -> min(4, pi) is pi + 0.5
    assert m["setpoint_jump_rz"] == pytest.approx(math.pi + 0.5)


def turning_in_place_log(rz_dof: bool, p12: tuple[float, float]) -> EpisodeLog:
    """5 steps of a robot at (1, 2) turning at 0.1 rad per step, p12 constant in its frame."""
    log = EpisodeLog(dt=0.1, Ds=1.0, allowed_gap=1.0, rz_dof=rz_dof)
    for k in range(5):
        log.record((1.0, 2.0), (3.0, 2.0), (0.0, 0.0), 1.0, True, p12, 0.0,
                   robot_yaw=0.3 + 0.1 * k)
    return log


def test_turning_in_place_under_a_constant_setpoint_moves_it_in_the_world():
    # omni: the goal (1, 2) + R(yaw) (1.5, 0) is on a circle of radius 1.5; a 0.1 rad turn
    # moves it by the chord 2 * 1.5 * sin(0.05)
    m = episode_metrics(turning_in_place_log(False, (1.5, 0.0)))
    assert m["setpoint_jump"] == pytest.approx(2 * 1.5 * math.sin(0.05))
    assert m["setpoint_jump_rz"] == 0.0
    # differential: goal heading yaw + 0.2 turns by 0.1 rad per step, the goal point at 1.5 m
    # along it by the same chord
    m = episode_metrics(turning_in_place_log(True, (1.5, 0.2)))
    assert m["setpoint_jump"] == pytest.approx(2 * 1.5 * math.sin(0.05))
    assert m["setpoint_jump_rz"] == pytest.approx(0.1)


def test_a_setpoint_still_in_the_world_seen_from_a_moving_robot_does_not_jump():
    goal = (-4.0, 1.0)  # ahead of the robot, whose heading crosses +-pi
    poses = [(0.0, 0.0, 2.8), (0.3, 0.1, 2.95), (0.5, 0.4, 3.1), (0.6, 0.2, -3.1),
             (0.7, 0.0, -2.9)]  # the heading crosses +-pi
    for rz_dof in (False, True):
        log = EpisodeLog(dt=0.1, Ds=1.0, allowed_gap=1.0, rz_dof=rz_dof)
        for x, y, yaw in poses:
            dx, dy = goal[0] - x, goal[1] - y
            X = math.cos(yaw) * dx + math.sin(yaw) * dy  # the goal in the robot frame
            Y = -math.sin(yaw) * dx + math.cos(yaw) * dy
            p12 = (math.hypot(X, Y), math.atan2(Y, X)) if rz_dof else (X, Y)
            log.record((x, y), (5.0, 0.0), (0.0, 0.0), 1.0, True, p12, 0.0, robot_yaw=yaw)
        m = episode_metrics(log)
        assert m["setpoint_jump"] == pytest.approx(0.0, abs=1e-12), rz_dof
        if rz_dof:
            # the world heading of a still goal point is its bearing from the robot, which
            # the robot's translation does change (bearings near pi: compared unwrapped)
            bearings = np.unwrap([math.atan2(goal[1] - y, goal[0] - x) for x, y, _ in poses])
            expected = float(np.max(np.abs(np.diff(bearings))))
            assert 0.01 < expected < 0.2
            assert m["setpoint_jump_rz"] == pytest.approx(expected)

    # a still world heading H: Rz = H - yaw wrapped into (-pi, pi]; yaw crossing +-pi is no jump
    H = 1.0
    log = EpisodeLog(dt=0.1, Ds=1.0, allowed_gap=1.0, rz_dof=True)
    for x, y, yaw in poses:
        rz = math.atan2(math.sin(H - yaw), math.cos(H - yaw))
        log.record((x, y), (5.0, 0.0), (0.0, 0.0), 1.0, True, (0.0, rz), 0.0, robot_yaw=yaw)
    assert episode_metrics(log)["setpoint_jump_rz"] == pytest.approx(0.0, abs=1e-12)


def test_success_needs_no_collision_short_gaps_and_the_full_episode():
    log = straight_log()
    log.collisions = 1
    assert episode_metrics(log)["success"] == 0.0
    log = straight_log()
    log.allowed_gap = 0.15  # the 0.2 s gap is now too long
    assert episode_metrics(log)["success"] == 0.0
    log = straight_log()
    log.terminated, log.truncated = True, False
    assert episode_metrics(log)["success"] == 0.0


def test_acceleration_and_jerk():
    log = EpisodeLog(dt=0.5, Ds=1.0, allowed_gap=1.0)
    for vx in (0.0, 1.0, 3.0):  # accelerations 2 and 4 m/s^2, jerk 4 m/s^3
        log.record((0, 0), (1, 0), (vx, 0.0), 1.0, True, (0, 0), 0.0)
    m = episode_metrics(log)
    assert m["rms_accel"] == pytest.approx(math.sqrt((4 + 16) / 2))
    assert m["rms_jerk"] == pytest.approx(4.0)


def test_sign_changes_skip_zeros():
    import numpy as np

    assert sign_changes(np.array([0.0, 1.0, 0.0, -1.0, -2.0, 3.0])) == 2
    assert sign_changes(np.array([0.0, 0.0])) == 0


def test_empty_log():
    m = episode_metrics(EpisodeLog(dt=0.05, Ds=1.0, allowed_gap=1.0))
    assert m["success"] == 0.0 and math.isnan(m["tracking_error_m"])


@given(st.lists(st.booleans(), max_size=80))
def test_longest_run_is_the_longest_stretch_of_true(flags):
    """The longest lost stretch: against a step-by-step count."""
    from follow_env.metrics import _longest_run

    best = run = 0
    for flag in flags:
        run = run + 1 if flag else 0
        best = max(best, run)
    assert _longest_run(np.array(flags, dtype=bool)) == best
