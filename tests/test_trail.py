"""Tests of the trail-following set-point, ``follow.target: trail`` (beyond the patent;
``follow_env/controller/trail.py``, docs/design.md §3.3).

The patent's ``p1`` stops ``Ds`` short of the person's current position ([0061]-[0063]); the
trail option stops ``Ds`` behind the person along the way the person walked. Hand-built trails
with hand-computed set-points, the fall-backs, batching, a property test, the config errors,
the env ids, and a closed loop round an L-shaped wall corner that the patent's set-point cuts.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from conftest import play_template
from hypothesis import given, settings
from hypothesis import strategies as st

import follow_env
from follow_env.config import ConfigError
from follow_env.controller import GainCurves, PatentController, default_curves, preset
from follow_env.controller.config import ControllerConfig
from follow_env.controller.follow_path import FollowConfig, FollowPath
from follow_env.controller.readings import CameraDetection, LidarScan, Readings, stack
from follow_env.controller.trail import arc_lengths, point_at_arc, polyline, prune, push
from follow_env.scenarios import PersonSpec, Scenario, WallObstacle

TRAIL_ID = "FollowEnv/PersonFollowTrail-v0"


def _trail_path(omni: bool = True, n: int | None = None, **kwargs) -> FollowPath:
    """A trail follower whose target is the last detection (no smoothing)."""
    config = FollowConfig(target="trail", smoothing=1.0, **kwargs)
    return FollowPath(config, omnidirectional=omni, n=n)


def _walk(path: FollowPath, points, pose=(0.0, 0.0, 0.0), dt: float = 0.05) -> float:
    """Feed the person positions ``points`` (robot frame of ``pose``) one per tick; returns
    the time of the last tick."""
    pose = np.asarray(pose, dtype=float)
    t = 0.0
    for k, p in enumerate(points):
        t = k * dt
        path.update(t, pose, np.asarray(p, dtype=float))
    return t


# An L: 2 m along +X from (2, 0), then 2 m along +Y, in steps of 0.1 m (spacing 0.15 m keeps
# every other point).
L_WALK = [(2.0 + 0.1 * i, 0.0) for i in range(21)] + [(4.0, 0.1 * i) for i in range(1, 21)]


# ------------------------------------------------------------------ the polyline maths
def test_point_at_arc_along_a_polyline_by_hand():
    """(0, 0) -> (3, 0) -> (3, 4): arc 1 and 3 on the first leg, 5 on the second, the end at
    7; beyond 7 the polyline is too short."""
    v = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    np.testing.assert_array_equal(arc_lengths(v), [0.0, 3.0, 7.0])
    for s, expected in [(1.0, (1.0, 0.0)), (3.0, (3.0, 0.0)), (5.0, (3.0, 2.0)),
                        (7.0, (3.0, 4.0))]:
        q, ok = point_at_arc(v, s)
        assert bool(ok)
        np.testing.assert_allclose(q, expected, atol=1e-12)
    _, ok = point_at_arc(v, 7.5)
    assert not bool(ok)


def test_point_at_arc_interpolates_inside_a_segment_and_skips_zero_length_ones():
    """A repeated vertex (a zero-length segment) changes nothing; 2.25 along a diagonal leg
    of length 5 is 45 % of the way."""
    v = np.array([[0.0, 0.0], [0.0, 0.0], [3.0, 4.0], [3.0, 4.0]])
    q, ok = point_at_arc(v, 2.25)
    assert bool(ok)
    np.testing.assert_allclose(q, [0.45 * 3.0, 0.45 * 4.0], atol=1e-12)


def test_push_keeps_the_spacing_and_the_capacity():
    """A point enters only ``spacing`` from the newest one; a full register drops the
    oldest."""
    points, count = np.zeros((3, 2)), np.array(0)
    for x in (0.0, 0.1, 0.25, 0.3, 0.5, 0.75):
        points, count = push(points, count, np.array([x, 0.0]), np.array(True), 0.2)
    assert int(count) == 3
    np.testing.assert_array_equal(points[:, 0], [0.75, 0.5, 0.25])  # 0.0 fell off
    same, c = push(points, count, np.array([9.0, 9.0]), np.array(False), 0.2)
    assert int(c) == 3 and np.array_equal(same, points)  # no detection: nothing stored


def test_prune_drops_the_points_the_robot_passed():
    """Stored (newest first) 3, 2, 1, 0 on the X axis, the person at 4: a robot at 1.5 has
    passed 1 and 0 (it is beyond them toward the newer points), not 2."""
    points = np.array([[3.0, 0.0], [2.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    head = np.array([4.0, 0.0])
    assert int(prune(points, np.array(4), head, np.array([1.5, 0.3]))) == 2
    assert int(prune(points, np.array(4), head, np.array([-1.0, 0.0]))) == 4
    assert int(prune(points, np.array(4), head, np.array([3.5, 0.0]))) == 0
    # entries beyond count are not looked at
    assert int(prune(points, np.array(1), head, np.array([1.5, 0.0]))) == 1


def test_polyline_runs_from_the_person_through_the_trail_to_the_robot():
    points = np.array([[3.0, 0.0], [2.0, 0.0], [7.0, 7.0]])
    v = polyline(np.array([4.0, 0.0]), points, np.array(2), np.array([0.0, 1.0]))
    np.testing.assert_array_equal(v, [[4.0, 0.0], [3.0, 0.0], [2.0, 0.0], [0.0, 1.0],
                                      [0.0, 1.0]])


# ------------------------------------------------------------- FollowPath, by hand
@pytest.mark.parametrize("yaw", [0.0, math.pi / 2])
def test_trail_setpoint_round_an_l_by_hand(yaw):
    """The person walked the L to (4, 2) (odometry frame); ``Ds = 1`` behind along the trail
    is (4, 1), where the patent's rule would be 1 m short of (4, 2) on the line of sight.
    Omni: ``p1 = R(yaw)^T (4, 1)``; differential: its length and bearing."""
    c, s = math.cos(yaw), math.sin(yaw)
    to_robot = np.array([[c, s], [-s, c]])  # odometry -> robot frame
    walk = [to_robot @ np.array(p) for p in L_WALK]
    pose = (0.0, 0.0, yaw)
    for omni in (True, False):
        path = _trail_path(omni, trail_spacing=0.15)
        t = _walk(path, walk, pose)
        points, count = path.trail
        assert int(count) == 21  # (2, 0), (2.2, 0), ..., (4, 2): every other point
        np.testing.assert_allclose(points[0], [4.0, 2.0], atol=1e-12)
        np.testing.assert_allclose(points[int(count) - 1], [2.0, 0.0], atol=1e-12)
        p1, following = path.setpoint(t, np.array(pose))
        assert bool(following)
        X, Y = to_robot @ np.array([4.0, 1.0])
        expected = (X, Y) if omni else (math.hypot(X, Y), math.atan2(Y, X))
        np.testing.assert_allclose(p1, expected, atol=1e-12)


def test_trail_inside_a_segment_interpolates():
    """Person at (4, 0.5) after the L's corner: 1 m back along the trail is 0.5 m before the
    corner, (3.5, 0), between two stored points."""
    path = _trail_path(True, trail_spacing=0.15)
    t = _walk(path, L_WALK[:26])  # up to (4, 0.5)
    p1, _ = path.setpoint(t, np.zeros(3))
    np.testing.assert_allclose(p1, [3.5, 0.0], atol=1e-12)


@pytest.mark.parametrize("omni", [True, False])
def test_empty_trail_is_the_patents_rule(omni):
    """No stored point (the person never seen by this follower): exactly the patent's p1."""
    patent = FollowPath(FollowConfig(), omnidirectional=omni)
    path = _trail_path(omni)
    person = np.array([2.5, -0.7])
    pose = np.array([0.3, 0.2, 0.4])
    got, following = path.setpoint_of(person, pose)
    want, want_following = patent.setpoint_of(person)
    np.testing.assert_array_equal(got, want)
    assert bool(following) == bool(want_following)


@pytest.mark.parametrize("omni", [True, False])
def test_straight_trail_gives_the_patents_setpoint(omni):
    """The robot behind a person who walked straight away from it: along the trail is the
    line of sight, so both rules agree."""
    patent = FollowPath(FollowConfig(smoothing=1.0), omnidirectional=omni)
    path = _trail_path(omni, trail_spacing=0.15)
    walk = [(1.0 + 0.1 * i, 0.0) for i in range(30)]
    t = _walk(path, walk)
    _walk(patent, walk)
    got, _ = path.setpoint(t, np.zeros(3))
    want, _ = patent.setpoint(t, np.zeros(3))
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_person_inside_Ds_and_lost_fall_back_to_the_patents_rule():
    """A trail shorter than ``Ds`` means the person is closer than ``Ds`` (an arc is never
    shorter than its chord): the dead zone of [0063]. A person lost beyond the hold: no
    set-point. Both as in the patent."""
    path = _trail_path(True, trail_spacing=0.05, hold_timeout=1.0)
    t = _walk(path, [(0.5 + 0.05 * i, 0.3) for i in range(6)])  # to (0.75, 0.3)
    assert int(path.trail[1]) > 0
    p1, following = path.setpoint(t, np.zeros(3))
    assert not bool(following)
    np.testing.assert_array_equal(p1, [0.0, 0.0])
    _walk(path, L_WALK)
    p1, following = path.setpoint(5.0, np.zeros(3))  # 3 s after the last fix
    assert not bool(following)
    np.testing.assert_array_equal(p1, [0.0, 0.0])


def test_a_new_target_after_a_timeout_starts_a_new_trail():
    path = _trail_path(True, trail_spacing=0.15, hold_timeout=0.5)
    _walk(path, L_WALK)
    assert int(path.trail[1]) == 21
    path.update(10.0, np.zeros(3), np.array([5.0, 5.0]))
    points, count = path.trail
    assert int(count) == 1
    np.testing.assert_array_equal(points[0], [5.0, 5.0])


def test_the_robot_prunes_the_trail_as_it_goes():
    """A robot that drove to (3, 0) has passed the stored points with X < 3."""
    path = _trail_path(True, trail_spacing=0.15)
    t = _walk(path, L_WALK)
    path.update(t + 0.05, np.array([3.0, 0.0, 0.0]), None)  # a tick without a detection
    points, count = path.trail
    kept = points[: int(count)]
    assert kept[:, 0].min() > 3.0 - 1e-12 and int(count) == 16


def test_setpoint_of_in_trail_mode_needs_the_pose():
    with pytest.raises(ValueError, match="needs the odometry pose"):
        _trail_path().setpoint_of(np.array([2.0, 0.0]))


# ------------------------------------------------------------------- batching
def _random_stream(rng: np.random.Generator, ticks: int):
    """Person detections (robot frame, ``nan`` = missed), poses and times of one robot."""
    heading = rng.uniform(-np.pi, np.pi)
    turn = rng.normal(0.0, 0.15, ticks).cumsum()
    steps = 0.06 * np.stack((np.cos(heading + turn), np.sin(heading + turn)), axis=-1)
    person = rng.uniform(1.5, 3.0, 2) + steps.cumsum(axis=0)
    pose = np.zeros((ticks, 3))
    pose[:, :2] = np.linspace(0.0, 1.0, ticks)[:, None] * person[-1] * 0.5
    pose[:, 2] = rng.normal(0.0, 0.3, ticks).cumsum() * 0.1
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    d = person - pose[:, :2]
    rel = np.stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]), axis=-1)
    rel[rng.random(ticks) < 0.15] = np.nan
    rel[ticks // 2: ticks // 2 + 30] = np.nan  # a gap longer than the hold
    return rel, pose, 0.05 * np.arange(ticks)


@pytest.mark.parametrize("omni", [True, False])
def test_batch_of_n_equals_n_single_robots(omni):
    rng = np.random.default_rng(3)
    n, ticks = 4, 160
    streams = [_random_stream(rng, ticks) for _ in range(n)]
    config = FollowConfig(target="trail", trail_length=16, trail_spacing=0.1)
    batch = FollowPath(config, omni, n)
    singles = [FollowPath(config, omni) for _ in range(n)]
    for k in range(ticks):
        person = np.stack([s[0][k] for s in streams])
        pose = np.stack([s[1][k] for s in streams])
        t = streams[0][2][k]
        batch.update(t, pose, person)
        got, got_following = batch.setpoint(t, pose)
        for i, single in enumerate(singles):
            single.update(t, pose[i], person[i])
            want, want_following = single.setpoint(t, pose[i])
            np.testing.assert_array_equal(got[i], want)
            assert bool(got_following[i]) == bool(want_following)
            np.testing.assert_array_equal(batch.trail[1][i], single.trail[1])
    assert (batch.trail[1] > 1).any()


def test_reset_mask_clears_only_the_chosen_rows():
    path = _trail_path(True, n=3, trail_spacing=0.15)
    for k, p in enumerate(L_WALK):
        path.update(0.05 * k, np.zeros((3, 3)), np.tile(p, (3, 1)))
    before = path.trail[0].copy()
    path.reset(np.array([False, True, False]))
    points, count = path.trail
    np.testing.assert_array_equal(count, [21, 0, 21])
    np.testing.assert_array_equal(points[[0, 2]], before[[0, 2]])
    np.testing.assert_array_equal(points[1], 0.0)
    assert list(path.visible) == [True, False, True]


def _readings(rng: np.random.Generator, ticks: int) -> list[Readings]:
    """A person wandering in front of a robot whose wheels turn at random, with gaps."""
    angles = np.linspace(-np.pi, np.pi, 36, endpoint=False)
    out = []
    person = np.array([2.5, 0.0])
    for k in range(ticks):
        person = person + rng.normal(0.0, 0.05, 2)
        camera = None
        if rng.random() > 0.1:
            camera = CameraDetection(point=np.array([-person[1], 0.3, person[0]]))
        ranges = rng.uniform(0.5, 4.0, 36)
        ranges[rng.random(36) < 0.5] = np.nan
        out.append(Readings(t=0.05 * k, camera=camera,
                            lidar=LidarScan(angles=angles, ranges=ranges),
                            wheel_speeds=rng.uniform(0.0, 6.0, 2), imu_yaw=math.nan,
                            head_angles=np.zeros(2)))
    return out


def test_controller_batch_equals_single_controllers_in_trail_mode():
    """PatentController(n_robots=N) with ``follow.target: trail``: every command row equals
    that of a single-robot controller fed the same readings."""
    rng = np.random.default_rng(5)
    config = preset("diff_yaw_head", {"follow": {"target": "trail", "trail_spacing": 0.05}})
    curves = default_curves()
    streams = [_readings(rng, 80) for _ in range(3)]
    batch = PatentController(config, curves, n_robots=3)
    singles = [PatentController(config, curves) for _ in streams]
    longest = np.zeros(3, dtype=int)
    for k in range(80):
        command = batch.step(stack([s[k] for s in streams]))
        longest = np.maximum(longest, batch.follow.trail[1])
        for i, single in enumerate(singles):
            one = single.step(streams[i][k])
            for key in ("p1", "p12", "wheel_speeds", "pose"):
                np.testing.assert_array_equal(getattr(command, key)[i], getattr(one, key))
    assert (longest > 1).all()


# ----------------------------------------------------------------- property test
@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)), min_size=2,
                max_size=25),
       st.floats(0.3, 2.0), st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0),
                                      st.floats(-math.pi, math.pi)))
def test_setpoint_lies_on_the_trail_ds_along_it(walk, Ds, pose):
    """Whatever the walk and the robot pose: where the robot follows, the set-point (carried
    back into the odometry frame) lies on the polyline person -> stored points -> robot, at
    arc length ``Ds`` from the person (1e-9)."""
    pose = np.array(pose)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    path = FollowPath(FollowConfig(target="trail", smoothing=1.0, Ds=Ds, trail_spacing=0.05,
                                   trail_length=32), omnidirectional=True)
    for k, (x, y) in enumerate(walk):  # the walk in the odometry frame
        dx, dy = x - pose[0], y - pose[1]
        path.update(0.05 * k, pose, np.array([c * dx + s * dy, -s * dx + c * dy]))
    p1, following = path.setpoint(0.05 * (len(walk) - 1), pose)
    points, count = path.trail
    if not following or count == 0:
        return
    q = pose[:2] + np.array([[c, -s], [s, c]]) @ p1  # set-point, odometry frame
    vertices = [path.pd, *points[: int(count)], pose[:2]]
    arc = 0.0
    for a, b in zip(vertices[:-1], vertices[1:]):
        length = math.dist(a, b)
        along = float(np.dot(q - a, b - a)) / length if length > 0.0 else 0.0
        off = np.linalg.norm(q - a - along * (b - a) / length) if length > 0.0 else 1.0
        if length > 0.0 and -1e-9 <= along <= length + 1e-9 and off <= 1e-9 \
                and abs(arc + along - Ds) <= 1e-9:
            return
        arc += length
    raise AssertionError(f"set-point {q} not at arc {Ds} on {vertices}")


# --------------------------------------------------------------------- config
@pytest.mark.parametrize(("follow", "message"), [
    ({"target": "path"}, "follow.target: unknown value 'path'; choose from ['person', 'trail']"),
    ({"trail_spacing": 0.0}, "follow.trail_spacing: must be > 0 [m], got 0.0"),
    ({"trail_spacing": -0.1}, "follow.trail_spacing: must be > 0 [m]"),
    ({"trail_length": 1}, "follow.trail_length: must be an integer in [2, 4096]"),
    ({"trail_length": 1.5}, "follow.trail_length: expected an integer, got 1.5"),
])
def test_config_errors_name_the_field(follow, message):
    with pytest.raises(ConfigError) as err:
        ControllerConfig.from_dict({"follow": follow})
    assert str(err.value).startswith(message)


def test_bad_target_in_the_env_names_the_field():
    with pytest.raises(ConfigError, match=r"follow\.target: unknown value 'x'"):
        gym.make("FollowEnv/PersonFollow-v0", controller={"follow": {"target": "x"}})


def test_default_is_the_patents_target():
    assert FollowConfig().target == "person"
    assert ControllerConfig().follow.target == "person"


def test_trail_settings_do_nothing_with_target_person():
    """``target: person`` with other trail settings: bit-identical commands to the default
    (the golden replay, tests/test_controller_speed.py, pins the default itself)."""
    rng = np.random.default_rng(11)
    stream = _readings(rng, 60)
    config = preset("diff_yaw_head")
    other = preset("diff_yaw_head", {"follow": {"trail_spacing": 0.01, "trail_length": 2}})
    a, b = PatentController(config, default_curves()), PatentController(other,
                                                                          default_curves())
    for obs in stream:
        ca, cb = a.step(obs), b.step(obs)
        for key in ("p1", "p2", "p12", "wheel_speeds", "body_velocity", "head_targets"):
            assert getattr(ca, key).tobytes() == getattr(cb, key).tobytes()
    assert not a.follow.trail[1].any()  # nothing stored


# ------------------------------------------------------------------- the env ids
def test_trail_id_is_registered_with_the_trail_target():
    assert TRAIL_ID in follow_env.ENV_IDS and TRAIL_ID in gym.registry
    env = gym.make(TRAIL_ID, controller={"follow": {"Ds": 1.2}})  # merged, not replaced
    follow = env.unwrapped.controller_config.follow
    assert (follow.target, follow.Ds) == ("trail", 1.2)
    env.close()
    env = gym.make("FollowEnv/PersonFollow-v0", controller={"follow": {"target": "trail"}})
    assert env.unwrapped.controller_config.follow.target == "trail"
    env.close()
    assert gym.make("FollowEnv/PersonFollow-v0").unwrapped.controller_config.follow.target \
        == "person"


# ------------------------------------------------------------------ closed loop
def l_corner() -> Scenario:
    """The person walks 3 m along +x, turns left round the outside corner of an L of walls
    at (4.5, 1.1) and walks 5 m along +y, 0.5 m past it. The line of sight from a follower
    still on the first leg to the person on the second runs over the corner."""
    t = 0.1
    walls = (WallObstacle(start=(1.0, 1.1), end=(4.5 + t / 2, 1.1), thickness=t),
             WallObstacle(start=(4.5, 1.1), end=(4.5, 5.0), thickness=t))
    person = PersonSpec(waypoints=((2.0, 0.0), (5.0, 0.0), (5.0, 6.0)), speed=1.0)
    return Scenario(name="l_corner", duration=20.0, person=person, obstacles=walls)


def play(env_id: str, target: str, scene: Scenario) -> dict:
    """One episode of ``scene`` with the default curves (the avoidance field on)."""
    return play_template(gym.make(env_id, controller={"follow": {"target": target}}), scene,
                         max_steps=1000)


def test_trail_goes_round_the_corner_the_patents_setpoint_cuts():
    """Default env (differential base, yaw head): with the patent's set-point the robot
    clips the wall corner; along the trail it keeps well clear and follows to the end."""
    person = play("FollowEnv/PersonFollow-v0", "person", l_corner())
    assert person["episode_metrics"]["collisions"] >= 1
    assert person["episode_metrics"]["failure"] == "hit_static"
    trail = play("FollowEnv/PersonFollow-v0", "trail", l_corner())
    metrics = trail["episode_metrics"]
    assert trail["is_success"] and metrics["collisions"] == 0
    assert metrics["min_clearance_m"] > 0.2


def test_trail_on_an_omni_base_keeps_more_clearance():
    """Omni base (fixed head, face_person): both reach the end; the trail keeps the robot
    several times further from the corner."""
    person = play("FollowEnv/OmniFixedHead-v0", "person", l_corner())["episode_metrics"]
    trail = play("FollowEnv/OmniFixedHead-v0", "trail", l_corner())["episode_metrics"]
    assert trail["success"] == 1.0 and trail["collisions"] == 0
    assert person["min_clearance_m"] < 0.15 and trail["min_clearance_m"] > 0.3


def test_trail_id_plays_like_the_default_id_with_the_trail_override():
    a = play(TRAIL_ID, "trail", l_corner())["episode_metrics"]
    b = play("FollowEnv/PersonFollow-v0", "trail", l_corner())["episode_metrics"]
    assert a == b


def test_curves_action_still_drives_the_field_in_trail_mode():
    """p12 = p1 + p2 unchanged: with zero curves (no field) the trail follower still goes
    round the corner, and the field's p2 is zero."""
    env = gym.make("FollowEnv/PersonFollow-v0", controller={"follow": {"target": "trail"}},
                   curves=GainCurves.zeros(default_curves()))
    try:
        env.reset(seed=0, options={"scenario": l_corner()})
        action = env.unwrapped.episodes.template_action.copy()
        for _ in range(1000):
            _, _, terminated, truncated, info = env.step(action)
            np.testing.assert_array_equal(info["p12"], info["p1"])
            if terminated or truncated:
                break
    finally:
        env.close()
    assert info["episode_metrics"]["collisions"] == 0
