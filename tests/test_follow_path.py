"""Tests of module 1001, follow-path generation (patent [0057]-[0063], docs/design.md §2-3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.config import ConfigError, from_mapping
from follow_env.controller.follow_path import (
    FollowConfig,
    FollowPath,
    camera_to_robot,
    robot_to_camera,
)
from follow_env.controller.robot import HeadConfig

BARE_HEAD = HeadConfig(dof=2, pivot=(0.0, 0.0, 0.0), camera_offset=(0.0, 0.0, 0.0))
HEAD = HeadConfig(dof=2, pivot=(0.1, 0.0, 1.0), camera_offset=(0.05, 0.0, 0.1))
ORIGIN = np.zeros(3)


def _path(omni: bool = True, **kwargs: float | bool) -> FollowPath:
    return FollowPath(FollowConfig(**kwargs), omnidirectional=omni)


# ----------------------------------------------------------------- camera -> robot frame
@pytest.mark.parametrize(
    ("optical", "robot"),
    [
        ((0.0, 0.0, 2.0), (2.0, 0.0, 0.0)),  # optical z forward -> robot +X
        ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0)),  # optical x right -> robot -Y
        ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),  # optical y down -> robot -Z
    ],
)
def test_optical_axes_map_to_robot_axes(optical, robot):
    """[0057]: camera z horizontal forward, x/y the lens plane (x right, y down); [0071]:
    robot X forward, Y left, Z up. Head at the origin, no offset, joints at zero."""
    got = camera_to_robot(np.array(optical), BARE_HEAD, 0.0, 0.0)
    np.testing.assert_allclose(got, robot, atol=1e-12)


def test_yaw_turns_the_view_left():
    """[0058]: head yaw +pi/2 (left): the optical axis (0, 0, 1) points along robot +Y."""
    got = camera_to_robot(np.array([0.0, 0.0, 1.0]), BARE_HEAD, math.pi / 2, 0.0)
    np.testing.assert_allclose(got, [0.0, 1.0, 0.0], atol=1e-12)


def test_positive_pitch_looks_up():
    """[0058]: pitch +pi/2 looks straight up: the optical axis points along robot +Z."""
    got = camera_to_robot(np.array([0.0, 0.0, 1.0]), BARE_HEAD, 0.0, math.pi / 2)
    np.testing.assert_allclose(got, [0.0, 0.0, 1.0], atol=1e-12)


def test_camera_transform_yaw_and_pitch_by_hand():
    """[0057]-[0058]: mount offsets plus head yaw AND pitch, computed by hand.

    optical (0.2, -0.1, 2.0) -> head (X=z, Y=-x, Z=-y) = (2.0, -0.2, 0.1)
    + camera_offset (0.05, 0, 0.1)                       = (2.05, -0.2, 0.2)
    pitch pi/6 (cos = 0.8660254, sin = 0.5):
        X' = 0.8660254*2.05 - 0.5*0.2 = 1.7753521 - 0.1 = 1.6753521
        Z' = 0.5*2.05 + 0.8660254*0.2 = 1.025 + 0.1732051 = 1.1982051
    yaw pi/2 (cos = 0, sin = 1): X'' = -Y = 0.2, Y'' = X' = 1.6753521
    + pivot (0.1, 0, 1.0): (0.3, 1.6753521, 2.1982051)
    """
    expected = [0.3, 1.6753521, 2.1982051]
    got = camera_to_robot(np.array([0.2, -0.1, 2.0]), HEAD, math.pi / 2, math.pi / 6)
    np.testing.assert_allclose(got, expected, atol=1e-7)
    back = robot_to_camera(np.array(expected), HEAD, math.pi / 2, math.pi / 6)
    np.testing.assert_allclose(back, [0.2, -0.1, 2.0], atol=1e-6)


def test_camera_transform_negative_yaw_and_pitch_by_hand():
    """[0058]: head turned right (yaw -pi/6) and looking down (pitch -pi/4), by hand.

    optical (0, 0, 1) -> head (1, 0, 0) + offset (0.05, 0, 0.1) = (1.05, 0, 0.1)
    pitch -pi/4 (cos = 0.7071068, sin = -0.7071068):
        X' = 0.7071068*1.05 + 0.7071068*0.1 = 0.7071068*1.15 = 0.8131728
        Z' = -0.7071068*1.05 + 0.7071068*0.1 = -0.7071068*0.95 = -0.6717514
    yaw -pi/6 (cos = 0.8660254, sin = -0.5): X'' = 0.8660254*0.8131728 = 0.7042283,
        Y'' = -0.5*0.8131728 = -0.4065864
    + pivot (0.1, 0, 1.0): (0.8042283, -0.4065864, 0.3282486)
    """
    got = camera_to_robot(np.array([0.0, 0.0, 1.0]), HEAD, -math.pi / 6, -math.pi / 4)
    np.testing.assert_allclose(got, [0.8042283, -0.4065864, 0.3282486], atol=1e-7)


def test_default_head_camera_position():
    """[0058] design values: the default head puts the optical centre at pivot + offset
    = (0, 0, 1.1) + (0.06, 0, 0.08) = (0.06, 0, 1.18) with the joints at zero."""
    got = camera_to_robot(np.zeros(3), HeadConfig(), 0.0, 0.0)
    np.testing.assert_allclose(got, [0.06, 0.0, 1.18], atol=1e-12)


_coord = st.floats(-10.0, 10.0, allow_nan=False)
_offset = st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.3, 1.5))
_angle = st.floats(-math.pi, math.pi)


@settings(max_examples=200, deadline=None)
@given(st.tuples(_coord, _coord, _coord), _offset, _offset, _angle, _angle)
def test_robot_to_camera_inverts_camera_to_robot(point, pivot, offset, yaw, pitch):
    """[0058]: the transform is rigid, and robot_to_camera is its exact inverse, both ways."""
    head = HeadConfig(dof=2, pivot=pivot, camera_offset=offset)
    p = np.array(point)
    np.testing.assert_allclose(
        robot_to_camera(camera_to_robot(p, head, yaw, pitch), head, yaw, pitch), p, atol=1e-9
    )
    np.testing.assert_allclose(
        camera_to_robot(robot_to_camera(p, head, yaw, pitch), head, yaw, pitch), p, atol=1e-9
    )
    # rigid: the distance from the optical centre is kept
    centre = camera_to_robot(np.zeros(3), head, yaw, pitch)
    dist = np.linalg.norm(camera_to_robot(p, head, yaw, pitch) - centre)
    assert dist == pytest.approx(np.linalg.norm(p), abs=1e-9)


# ----------------------------------------------------------------------- FollowConfig
@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"Ds": 0.0}, "Ds"),
        ({"Ds": -1.0}, "Ds"),
        ({"smoothing": 0.0}, "smoothing"),
        ({"smoothing": 1.5}, "smoothing"),
        ({"hold_timeout": -0.1}, "hold_timeout"),
    ],
)
def test_follow_config_rejects_out_of_range(kwargs, field):
    """The config names the bad field."""
    with pytest.raises(ConfigError, match=field):
        FollowConfig(**kwargs)


def test_follow_config_from_mapping():
    """Built from YAML-like mappings; unknown keys are rejected with the allowed keys."""
    cfg = from_mapping(FollowConfig, {"Ds": 1.5, "stop_inside_Ds": False}, "follow")
    assert cfg == FollowConfig(Ds=1.5, stop_inside_Ds=False)
    with pytest.raises(ConfigError, match="follow: unknown key 'ds'"):
        from_mapping(FollowConfig, {"ds": 1.0}, "follow")
    with pytest.raises(ConfigError, match=r"follow\.Ds"):
        from_mapping(FollowConfig, {"Ds": -2.0}, "follow")


# ------------------------------------------------------------------------ setpoint p1
def test_omni_setpoint_stops_ds_short_along_line_of_sight():
    """[0061], [0063] omni base, DOFs (X, Y): p1 = pd - Ds along the line of sight.

    p = (3, 4), |p| = 5, Ds = 1: p1 = (3, 4) * (1 - 1/5) = (2.4, 3.2).
    """
    path = _path(omni=True, Ds=1.0)
    path.update(0.0, ORIGIN, np.array([3.0, 4.0]))
    p1, following = path.setpoint(0.0, ORIGIN)
    np.testing.assert_allclose(p1, [2.4, 3.2], atol=1e-12)
    assert following


def test_differential_setpoint_is_distance_and_bearing():
    """[0060], [0063] differential base, DOFs (X, Rz): X = sqrt(X^2+Y^2) - Ds, Rz = atan2(Y, X).

    p = (3, 4): X = 5 - 1 = 4, Rz = atan2(4, 3) = 0.9272952 [rad].
    """
    path = _path(omni=False, Ds=1.0)
    path.update(0.0, ORIGIN, np.array([3.0, 4.0]))
    p1, following = path.setpoint(0.0, ORIGIN)
    np.testing.assert_allclose(p1, [4.0, 0.9272952], atol=1e-7)
    assert following


def test_differential_person_behind_turns_around():
    """[0063] with atan2 instead of arctan(Y/X): a person behind gives Rz = pi, not 0.

    p = (-2, 0): X = 2 - 1 = 1, Rz = atan2(0, -2) = pi.
    """
    path = _path(omni=False, Ds=1.0)
    path.update(0.0, ORIGIN, np.array([-2.0, 0.0]))
    p1, _ = path.setpoint(0.0, ORIGIN)
    np.testing.assert_allclose(p1, [1.0, math.pi], atol=1e-12)


def test_ds_dead_zone_omni_and_differential():
    """[0063]: closer than Ds the robot does not follow.

    p = (0.3, 0.4), |p| = 0.5 < Ds = 1: omni p1 = (0, 0); differential keeps facing the
    person without moving: p1 = (0, atan2(0.4, 0.3)) = (0, 0.9272952); following False.
    """
    omni = _path(omni=True, Ds=1.0)
    omni.update(0.0, ORIGIN, np.array([0.3, 0.4]))
    p1, following = omni.setpoint(0.0, ORIGIN)
    np.testing.assert_array_equal(p1, [0.0, 0.0])
    assert not following
    assert omni.visible  # the person is known, just too close

    diff = _path(omni=False, Ds=1.0)
    diff.update(0.0, ORIGIN, np.array([0.3, 0.4]))
    p1, following = diff.setpoint(0.0, ORIGIN)
    np.testing.assert_allclose(p1, [0.0, 0.9272952], atol=1e-7)
    assert not following


def test_exactly_at_ds_follows_with_zero_setpoint():
    """[0063]: "actual distance below Ds -> no following"; at |p| = Ds exactly it follows.

    p = (0.6, 0.8), |p| = 1 = Ds: omni p1 = (0.6, 0.8) * (1 - 1/1) = (0, 0);
    differential p1 = (1 - 1, atan2(0.8, 0.6)) = (0, 0.9272952).
    """
    omni = _path(omni=True, Ds=1.0)
    omni.update(0.0, ORIGIN, np.array([0.6, 0.8]))
    p1, following = omni.setpoint(0.0, ORIGIN)
    np.testing.assert_allclose(p1, [0.0, 0.0], atol=1e-12)
    assert following
    diff = _path(omni=False, Ds=1.0)
    diff.update(0.0, ORIGIN, np.array([0.6, 0.8]))
    p1, following = diff.setpoint(0.0, ORIGIN)
    np.testing.assert_allclose(p1, [0.0, 0.9272952], atol=1e-7)
    assert following


def test_without_stop_inside_ds_the_robot_backs_off():
    """stop_inside_Ds=False: p1 = pd - Ds holds inside Ds too, so the robot backs off.

    p = (0.3, 0.4), |p| = 0.5, Ds = 1: omni p1 = (0.3, 0.4) * (1 - 1/0.5) = (-0.3, -0.4);
    differential p1 = (0.5 - 1, 0.9272952) = (-0.5, 0.9272952).
    """
    omni = _path(omni=True, Ds=1.0, stop_inside_Ds=False)
    omni.update(0.0, ORIGIN, np.array([0.3, 0.4]))
    p1, following = omni.setpoint(0.0, ORIGIN)
    np.testing.assert_allclose(p1, [-0.3, -0.4], atol=1e-12)
    assert following
    diff = _path(omni=False, Ds=1.0, stop_inside_Ds=False)
    diff.update(0.0, ORIGIN, np.array([0.3, 0.4]))
    p1, _ = diff.setpoint(0.0, ORIGIN)
    np.testing.assert_allclose(p1, [-0.5, 0.9272952], atol=1e-7)


def test_unknown_person_gives_zero_setpoint():
    """[0060] function 1 (start/stop): never seen -> p1 = 0, not following, not visible."""
    for omni in (True, False):
        path = _path(omni=omni)
        p1, following = path.setpoint(0.0, ORIGIN)
        np.testing.assert_array_equal(p1, [0.0, 0.0])
        assert not following
        assert not path.visible
        assert np.isnan(path.person_relative(ORIGIN)).all()
        path.update(0.0, ORIGIN, None)
        assert not path.visible


# ------------------------------------------------------------- hold through gaps, timeout
def test_hold_through_gap_then_time_out():
    """docs/design.md §3: hold the last estimate through short gaps, up to hold_timeout = 1 s.

    Seen at t = 0 at (3, 0); misses at t = 0.5 and 1.0 (age 1.0 <= 1.0: held), t = 1.01
    (age 1.01 > 1.0: timed out).
    """
    path = _path(omni=True, Ds=1.0, hold_timeout=1.0)
    path.update(0.0, ORIGIN, np.array([3.0, 0.0]))
    for t in (0.5, 1.0):
        path.update(t, ORIGIN, None)
        assert path.visible
        np.testing.assert_allclose(path.person_relative(ORIGIN), [3.0, 0.0])
        p1, following = path.setpoint(t, ORIGIN)
        np.testing.assert_allclose(p1, [2.0, 0.0])  # 3 * (1 - 1/3) = 2
        assert following
    path.update(1.01, ORIGIN, None)
    assert not path.visible
    assert np.isnan(path.person_relative(ORIGIN)).all()
    p1, following = path.setpoint(1.01, ORIGIN)
    np.testing.assert_array_equal(p1, [0.0, 0.0])
    assert not following


def test_zero_hold_timeout_keeps_only_fresh_detections():
    """hold_timeout = 0: the estimate is valid only at the tick of the detection."""
    path = _path(hold_timeout=0.0)
    path.update(0.0, ORIGIN, np.array([3.0, 0.0]))
    assert path.visible
    path.update(0.05, ORIGIN, None)
    assert not path.visible


def test_new_detection_after_timeout_is_not_smoothed():
    """After a timeout the old estimate is stale: a new detection replaces it.

    smoothing 0.5, seen (2, 0) at t = 0, timed out at t = 2 > 1, seen (4, 0) at t = 2:
    estimate (4, 0), not the blend 2 + 0.5*(4 - 2) = 3.
    """
    path = _path(smoothing=0.5, hold_timeout=1.0)
    path.update(0.0, ORIGIN, np.array([2.0, 0.0]))
    path.update(2.0, ORIGIN, np.array([4.0, 0.0]))
    np.testing.assert_allclose(path.person_relative(ORIGIN), [4.0, 0.0])


# -------------------------------------------------------- smoothing in the odometry frame
def test_smoothing_is_an_ema_of_detections():
    """docs/design.md §3 "plan a smooth follow path": EMA with weight 0.5 on a new detection.

    (2, 0) -> pd = (2, 0); (4, 0) -> 2 + 0.5*(4 - 2) = 3; (4, 2) -> (3 + 0.5*(4 - 3),
    0 + 0.5*(2 - 0)) = (3.5, 1.0).
    """
    path = _path(smoothing=0.5)
    path.update(0.0, ORIGIN, np.array([2.0, 0.0]))
    np.testing.assert_allclose(path.person_relative(ORIGIN), [2.0, 0.0])
    path.update(0.1, ORIGIN, np.array([4.0, 0.0]))
    np.testing.assert_allclose(path.person_relative(ORIGIN), [3.0, 0.0])
    path.update(0.2, ORIGIN, np.array([4.0, 2.0]))
    np.testing.assert_allclose(path.person_relative(ORIGIN), [3.5, 1.0])


def test_one_point_with_a_batch_of_head_angles_is_the_batch_of_that_point():
    """camera_to_robot((3,) point, (N,) yaw, (N,) pitch) is bit for bit the (N, 3) batch of
    that point (the simulated camera places its N lenses so)."""
    rng = np.random.default_rng(5)
    head = HeadConfig(pivot=(0.02, -0.01, 1.1), camera_offset=(0.06, 0.01, 0.08))
    yaw, pitch = rng.uniform(-2.5, 2.5, 7), rng.uniform(-0.6, 0.6, 7)
    for point in (np.zeros(3), np.array([0.3, -0.2, 2.0])):
        one = camera_to_robot(point, head, yaw, pitch)
        assert one.shape == (7, 3)
        batch = camera_to_robot(np.tile(point, (7, 1)), head, yaw, pitch)
        assert one.tobytes() == batch.tobytes()


def test_pd_is_a_read_only_view_of_the_targets_of_every_robot():
    """``pd`` (n, 2): row i is robot i's smoothed target, each axis blended by the same EMA;
    a view of the state that cannot be written, and a later update does not change it."""
    path = FollowPath(FollowConfig(smoothing=0.5), omnidirectional=True, n=3)
    pose = np.zeros((3, 3))
    path.update(np.zeros(3), pose, np.array([[2.0, 0.0], [np.nan, np.nan], [1.0, -1.0]]))
    path.update(np.full(3, 0.1), pose, np.array([[4.0, 2.0], [3.0, 1.0], [np.nan, 5.0]]))
    pd = path.pd
    np.testing.assert_array_equal(pd, [[3.0, 1.0], [3.0, 1.0], [1.0, -1.0]])
    with pytest.raises(ValueError):
        pd[0, 0] = 0.0
    path.update(np.full(3, 0.2), pose, np.array([[6.0, 2.0], [3.0, 1.0], [1.0, -1.0]]))
    np.testing.assert_array_equal(pd, [[3.0, 1.0], [3.0, 1.0], [1.0, -1.0]])
    np.testing.assert_array_equal(path.pd[0], [4.5, 1.5])


def test_smoothing_one_is_no_smoothing():
    """smoothing = 1: the estimate is the newest detection."""
    path = _path(smoothing=1.0)
    path.update(0.0, ORIGIN, np.array([2.0, 0.0]))
    path.update(0.1, ORIGIN, np.array([4.0, 1.0]))
    np.testing.assert_allclose(path.person_relative(ORIGIN), [4.0, 1.0])


def test_target_is_kept_in_the_odometry_frame():
    """[0063] pd = pr + p: the target is fixed in the odometry frame while the robot moves.

    pose pr = (1, 2, pi/2), p = (2, 0): pd = (1 + 0*2 - 1*0, 2 + 1*2 + 0*0) = (1, 4).
    Robot moves to (1, 3, 0) with no detection: p = R(0)^T ((1, 4) - (1, 3)) = (0, 1).
    Detection (0, 3) there: pd_new = (1, 6); EMA 0.5: pd = (1, 4 + 0.5*(6 - 4)) = (1, 5);
    relative to (1, 3, 0): (0, 2). Differential p1 = (2 - 1, atan2(2, 0)) = (1, pi/2).
    """
    path = _path(omni=False, Ds=1.0, smoothing=0.5)
    path.update(0.0, np.array([1.0, 2.0, math.pi / 2]), np.array([2.0, 0.0]))
    moved = np.array([1.0, 3.0, 0.0])
    path.update(0.1, moved, None)
    np.testing.assert_allclose(path.person_relative(moved), [0.0, 1.0], atol=1e-12)
    path.update(0.2, moved, np.array([0.0, 3.0]))
    np.testing.assert_allclose(path.person_relative(moved), [0.0, 2.0], atol=1e-12)
    p1, following = path.setpoint(0.2, moved)
    np.testing.assert_allclose(p1, [1.0, math.pi / 2], atol=1e-12)
    assert following


def test_update_ignores_z_and_reset_forgets():
    """[0060]: planar motion ignores Z; reset() forgets the person."""
    path = _path()
    path.update(0.0, ORIGIN, np.array([3.0, 1.0, 1.2]))
    np.testing.assert_allclose(path.person_relative(ORIGIN), [3.0, 1.0])
    path.reset()
    assert not path.visible
    assert np.isnan(path.person_relative(ORIGIN)).all()


_pose = st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-math.pi, math.pi))
_person = st.tuples(st.floats(-8, 8), st.floats(-8, 8))


@settings(max_examples=200, deadline=None)
@given(_pose, _person, st.floats(0.2, 3.0))
def test_omni_setpoint_is_ds_short_of_the_person(pose, person, Ds):
    """[0061] for any pose: p1 lies on the line of sight with |p| - |p1| = Ds (outside Ds),
    and a first sighting seen from any pose comes back as the same relative point."""
    path = _path(omni=True, Ds=Ds)
    pose_a, p = np.array(pose), np.array(person)
    path.update(0.0, pose_a, p)
    rel = path.person_relative(pose_a)
    np.testing.assert_allclose(rel, p, atol=1e-9)
    p1, following = path.setpoint(0.0, pose_a)
    dist = math.hypot(*rel)  # the round trip through the odometry frame rounds at 1e-16
    if dist < Ds:
        np.testing.assert_array_equal(p1, [0.0, 0.0])
        assert not following
    else:
        assert following
        assert dist - math.hypot(*p1) == pytest.approx(Ds, abs=1e-9)
        assert p1[0] * p[1] - p1[1] * p[0] == pytest.approx(0.0, abs=1e-9)  # collinear
        assert p1 @ p >= -1e-12  # same direction


# ---------------------------------------------------------------- batches (docs/batching.md)
def test_camera_transforms_on_batches():
    """[0057]-[0058]: (N, 3) points with one head pose per robot; a nan row stays nan."""
    points = np.array([[0.2, -0.1, 2.0], [0.0, 0.0, 1.0], [np.nan, np.nan, np.nan]])
    yaw = np.array([math.pi / 2, -math.pi / 6, 0.0])
    pitch = np.array([math.pi / 6, -math.pi / 4, 0.0])
    got = camera_to_robot(points, HEAD, yaw, pitch)
    # rows 0 and 1: the two hand-computed cases above
    np.testing.assert_allclose(got[:2], [[0.3, 1.6753521, 2.1982051],
                                         [0.8042283, -0.4065864, 0.3282486]], atol=1e-7)
    assert np.isnan(got[2]).all()
    for i in range(2):
        np.testing.assert_array_equal(got[i], camera_to_robot(points[i], HEAD, yaw[i], pitch[i]))
    np.testing.assert_allclose(robot_to_camera(got[:2], HEAD, yaw[:2], pitch[:2]), points[:2],
                               atol=1e-12)


@pytest.mark.parametrize("omni", [True, False])
def test_batch_rows_equal_single_follow_paths(omni):
    """Module 1001 for N robots: row i of a batch is robot i's FollowPath alone, bit for bit
    (detections, misses, timeouts and a masked reset)."""
    n = 7
    cfg = FollowConfig(Ds=1.0, smoothing=0.6, hold_timeout=0.3)
    batch = FollowPath(cfg, omni, n)
    singles = [FollowPath(cfg, omni) for _ in range(n)]
    rng = np.random.default_rng(2)
    for k in range(50):
        t = np.full(n, 0.05 * k)
        pose = np.column_stack([rng.normal(0, 2, n), rng.normal(0, 2, n),
                                rng.uniform(-math.pi, math.pi, n)])
        p = rng.normal(0.0, 2.0, (n, 2))
        p[rng.random(n) < 0.4] = np.nan  # misses
        if k == 25:
            mask = rng.random(n) < 0.5
            batch.reset(mask)
            for i in np.flatnonzero(mask):
                singles[i].reset()
        batch.update(t, pose, p)
        rel = batch.person_relative(pose)
        p1, following = batch.setpoint(t, pose)
        for i, path in enumerate(singles):
            path.update(t[i], pose[i], None if np.isnan(p[i]).any() else p[i])
            np.testing.assert_array_equal(path.person_relative(pose[i]), rel[i])
            q1, f = path.setpoint(t[i], pose[i])
            np.testing.assert_array_equal(q1, p1[i])
            assert f == following[i] and path.visible == batch.visible[i]


def test_setpoint_of_rule_by_hand_on_a_batch():
    """[0061]-[0063] written once: rows far / inside Ds / unknown in one call.

    omni: (3, 4) -> (2.4, 3.2) following; (0.3, 0.4) -> (0, 0) not; nan -> (0, 0) not.
    differential: (3, 4) -> (4, 0.9272952); (0.3, 0.4) -> (0, 0.9272952); nan -> (0, 0).
    """
    person = np.array([[3.0, 4.0], [0.3, 0.4], [np.nan, np.nan]])
    p1, following = _path(omni=True).setpoint_of(person)
    np.testing.assert_allclose(p1, [[2.4, 3.2], [0.0, 0.0], [0.0, 0.0]], atol=1e-12)
    np.testing.assert_array_equal(following, [True, False, False])
    p1, following = _path(omni=False).setpoint_of(person)
    np.testing.assert_allclose(p1, [[4.0, 0.9272952], [0.0, 0.9272952], [0.0, 0.0]], atol=1e-7)
    np.testing.assert_array_equal(following, [True, False, False])
