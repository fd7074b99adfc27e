"""Episode metrics (docs/design.md §7) against hand-computed values."""

from __future__ import annotations

import math

import pytest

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
    # omni: both DOFs are metres; largest jump |(-0.5) - 0.5| ... = |4.0 - (-0.5)| = 4.5
    assert m["setpoint_jump"] == pytest.approx(4.5)
    assert m["setpoint_jump_rz"] == 0.0
    # p2 lateral 0.2, -0.1, 0.3 (the 0 is skipped): 2 sign changes over max(0.3 m, 1 m)
    assert m["oscillation_per_m"] == pytest.approx(2.0)
    assert m["episode_length_s"] == pytest.approx(0.4)


def test_differential_base_splits_metres_and_radians():
    m = episode_metrics(straight_log(rz_dof=True))
    assert m["setpoint_jump"] == pytest.approx(0.2)  # X: 1.0 -> 1.2
    # Rz saturated at +-pi: 0.5 -> -0.5 is 1.0; -0.5 -> min(4, pi) is pi + 0.5
    assert m["setpoint_jump_rz"] == pytest.approx(math.pi + 0.5)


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
