"""PatentController on N robots in lockstep (``docs/batching.md``) and the patent details of
its composition: the [0081] threshold, start / stop [0060], the head pitch rule [0115], the
omni base facing the person (not in [0102]), person gate, heading gate, Rz saturation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from follow_env.controller import ConfigError, GainCurves, PatentController, default_curves
from follow_env.controller.apf import khatib_offset
from follow_env.controller.config import AVOIDANCE_LAW_NAMES, ControllerConfig
from follow_env.controller.controller import AVOIDANCE_LAWS
from follow_env.controller.follow_path import robot_to_camera
from follow_env.controller.presets import PRESETS, preset
from follow_env.controller.readings import (
    CameraDetection,
    LidarScan,
    RangeRing,
    Readings,
    stack,
    unstack,
)

BEAMS = np.linspace(-math.pi, math.pi, 24, endpoint=False)
BEAMS.setflags(write=False)
IR_POSITIONS = 0.25 * np.column_stack([np.cos(BEAMS[::4]), np.sin(BEAMS[::4])])
IR_DIRECTIONS = BEAMS[::4].copy()


def _observation(cfg: ControllerConfig, rng: np.random.Generator, t: float, robot: int,
                 head: np.ndarray) -> Readings:
    """Robot ``robot``'s readings at ``t``: a person ahead (sometimes missed), a pillar whose
    lidar returns and IR echoes depend on the robot and the tick, noisy encoders and IMU."""
    cam = None
    if rng.random() > 0.2:
        person = np.array([2.0 + 0.3 * robot + 0.5 * math.sin(t),
                           0.4 * math.cos(0.7 * t + robot), 1.0 + 0.05 * robot])
        cam = CameraDetection(robot_to_camera(person, cfg.robot.head, head[0], head[1]), t)
    ranges = rng.uniform(0.35, 1.6, BEAMS.size)
    ranges[rng.random(BEAMS.size) < 0.4] = np.nan
    ir = rng.uniform(0.05, 1.2, IR_DIRECTIONS.size)
    ir[rng.random(IR_DIRECTIONS.size) < 0.5] = np.nan
    n_w = cfg.robot.base.n_wheels
    return Readings(
        t=t, camera=cam, wheel_speeds=rng.normal(3.0, 2.0, n_w),
        imu_yaw=float(rng.uniform(-0.2, 0.2)) if rng.random() > 0.1 else math.nan,
        head_angles=head.copy(), lidar=LidarScan(BEAMS, ranges, np.zeros(2)),
        ir=RangeRing(IR_POSITIONS, IR_DIRECTIONS, ir, kind="ir"))


def _commands_equal(batch, i: int, single) -> None:
    for name in ("wheel_speeds", "body_velocity", "head_targets", "p1", "p2", "p12", "pose"):
        np.testing.assert_array_equal(getattr(batch, name)[i], getattr(single, name),
                                      err_msg=name)
    for name in ("d", "theta", "avoiding", "person_visible", "following"):
        a, b = getattr(batch, name)[i], getattr(single, name)
        assert a == b or (a != a and b != b), name


def _config(name: str, variant: str) -> ControllerConfig:
    overrides = {"": {},
                 "multi": {"avoidance": {"multi_obstacle": True, "mode": "1d"}},
                 "khatib": {"avoidance": {"law": "khatib"}}}[variant]
    return preset(name, overrides)


@pytest.mark.parametrize("variant", ["", "multi", "khatib"])
@pytest.mark.parametrize("n", [1, 7])
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_batch_rows_equal_single_robots(name, n, variant):
    """Row i of a batch fed different readings is exactly a single-robot controller fed row
    i's readings: 50 ticks, camera misses, IMU gaps, per-robot curves, a masked reset."""
    if variant and n == 1:
        pytest.skip("variants run on the larger batch")
    cfg = _config(name, variant)
    template = default_curves()
    rng_curves = np.random.default_rng(11)
    curves = [template.from_vector(rng_curves.uniform(-1, 1, template.n_params()))
              for _ in range(n)]
    batch = PatentController(cfg, template, n_robots=n)
    singles = [PatentController(cfg, c) for c in curves]
    batch.set_curve_params(np.array([c.params() for c in curves]))
    rngs = [np.random.default_rng(100 + i) for i in range(n)]
    heads = np.zeros((n, 2))
    for k in range(50):
        t = 0.05 * k
        if k == 30:
            mask = np.arange(n) % 2 == 1
            batch.reset(mask)
            for i in np.flatnonzero(mask):
                singles[i].reset()
        observations = [_observation(cfg, rngs[i], t, i, heads[i]) for i in range(n)]
        command = batch.step(stack(observations))
        assert command.p12.shape == (n, 2) and command.wheel_speeds.shape[0] == n
        for i, ctrl in enumerate(singles):
            _commands_equal(command, i, ctrl.step(observations[i]))
        heads = command.head_targets.copy()
    perception = batch.last_perception
    assert perception.points.shape[0] == n and perception.points_d.shape == \
        perception.points.shape[:2]


def test_single_mode_is_a_batch_of_one():
    """n_robots=None: unbatched readings in, unbatched perception / command out, the same
    numbers as a batch of one."""
    cfg = preset("diff_yaw_pitch_head")
    single, one = PatentController(cfg), PatentController(cfg, n_robots=1)
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    for k in range(20):
        obs = _observation(cfg, rng_a, 0.05 * k, 0, np.zeros(2))
        assert _observation(cfg, rng_b, 0.05 * k, 0, np.zeros(2)).t == obs.t
        a = single.step(obs)
        b = one.step(stack([obs]))
        _commands_equal(b, 0, a)
        assert type(a.d) is float and type(a.avoiding) is bool and a.p12.shape == (2,)
    with pytest.raises(ValueError, match="unbatched"):
        single.step(stack([obs]))
    with pytest.raises(ValueError, match="batched over 1"):
        one.step(obs)


def test_stack_unstack_round_trip():
    cfg = preset("diff_yaw_head")
    rng = np.random.default_rng(3)
    observations = [_observation(cfg, rng, 0.1, i, np.array([0.1 * i, 0.0])) for i in range(4)]
    observations[2] = dataclasses.replace(observations[2], camera=None)
    batch = stack(observations)
    assert batch.lidar.ranges.shape == (4, BEAMS.size) and batch.lidar.angles is BEAMS
    assert np.isnan(batch.camera.point[2]).all()
    for a, b in zip(observations, unstack(batch)):
        assert (a.camera is None) == (b.camera is None)
        if a.camera is not None:
            np.testing.assert_array_equal(a.camera.point, b.camera.point)
        np.testing.assert_array_equal(a.lidar.ranges, b.lidar.ranges)
        np.testing.assert_array_equal(a.ir.ranges, b.ir.ranges)
        np.testing.assert_array_equal(a.wheel_speeds, b.wheel_speeds)
        assert a.t == b.t
    other = dataclasses.replace(observations[1], lidar=LidarScan(BEAMS + 0.1, BEAMS * 0 + 1.0))
    with pytest.raises(ValueError, match=r"lidar\.angles differs"):
        stack([observations[0], other])


def test_reset_mask_forgets_only_the_masked_robots():
    """reset(mask, pose): the masked robots start over at ``pose`` (odometry, person, loops),
    the others carry on (their last perception is kept); a full reset forgets it."""
    cfg = preset("omni_fixed_head")
    ctrl = PatentController(cfg, n_robots=3)
    rng = np.random.default_rng(0)
    for k in range(10):
        ctrl.step(stack([_observation(cfg, rng, 0.05 * k, i, np.zeros(2)) for i in range(3)]))
    before = ctrl.odometry.pose.copy()
    integral = ctrl.pid_x.integral.copy()
    ctrl.reset(np.array([True, False, False]), pose=np.array([1.0, 2.0, 0.5]))
    np.testing.assert_array_equal(ctrl.odometry.pose[0], [1.0, 2.0, 0.5])
    np.testing.assert_array_equal(ctrl.odometry.pose[1:], before[1:])
    assert ctrl.pid_x.integral[0] == 0.0
    np.testing.assert_array_equal(ctrl.pid_x.integral[1:], integral[1:])
    np.testing.assert_array_equal(ctrl.follow.visible, [False, True, True])
    assert ctrl.last_perception is not None
    ctrl.reset()
    assert ctrl.last_perception is None


def test_perceive_mask_advances_only_the_masked_robots():
    """perceive(obs, mask): the robots outside the mask keep their estimators and their last
    perception rows; the masked ones perceive as if alone."""
    cfg = preset("diff_yaw_head")
    ctrl = PatentController(cfg, n_robots=3)
    alone = PatentController(cfg, n_robots=3)
    rng = np.random.default_rng(1)
    for k in range(5):
        obs = stack([_observation(cfg, rng, 0.05 * k, i, np.zeros(2)) for i in range(3)])
        ctrl.step(obs)
        alone.step(obs)
    last = ctrl.last_perception
    pose = ctrl.odometry.pose.copy()
    obs = stack([_observation(cfg, rng, 0.3, i, np.zeros(2)) for i in range(3)])
    mask = np.array([False, True, False])
    got = ctrl.perceive(obs, mask)
    want = alone.perceive(obs)
    np.testing.assert_array_equal(got.pose[1], want.pose[1])
    np.testing.assert_array_equal(got.pose[[0, 2]], last.pose[[0, 2]])
    np.testing.assert_array_equal(ctrl.odometry.pose[[0, 2]], pose[[0, 2]])
    np.testing.assert_array_equal(got.obstacle.d[[0, 2]], last.obstacle.d[[0, 2]])
    assert got.obstacle.d[1] == want.obstacle.d[1] or np.isnan(want.obstacle.d[1])


# ------------------------------------------------------------------------ patent details
def _obs(cfg, person_xy, t: float = 0.0, lidar_points=(), z: float = 1.0) -> Readings:
    cam = None
    if person_xy is not None:
        p = np.array([person_xy[0], person_xy[1], z])
        cam = CameraDetection(robot_to_camera(p, cfg.robot.head, 0.0, 0.0), t)
    lidar = None
    if len(lidar_points):
        q = np.asarray(lidar_points, dtype=float).reshape(-1, 2)
        lidar = LidarScan(angles=np.arctan2(q[:, 1], q[:, 0]), ranges=np.hypot(q[:, 0], q[:, 1]))
    return Readings(t=t, camera=cam, wheel_speeds=np.zeros(cfg.robot.base.n_wheels),
                       imu_yaw=0.0, lidar=lidar)


def test_field_is_on_for_d_up_to_d0_inclusive():
    """[0081]: d > d0 no avoidance, d <= d0 avoidance on; Command.avoiding the same rule."""
    cfg = preset("diff_yaw_head", {"avoidance": {"person_gate": 0.0}})
    probe = PatentController(cfg).step(_obs(cfg, (3.0, 0.0), lidar_points=[(0.0, -1.05)]))
    d = probe.d  # 1.05 - 0.25 [m]
    at = dataclasses.replace(default_curves(), d0=d)
    cmd = PatentController(cfg, at).step(_obs(cfg, (3.0, 0.0), lidar_points=[(0.0, -1.05)]))
    assert cmd.d == at.d0 and cmd.avoiding
    below = dataclasses.replace(default_curves(), d0=float(np.nextafter(d, 0.0)))
    cmd = PatentController(cfg, below).step(_obs(cfg, (3.0, 0.0), lidar_points=[(0.0, -1.05)]))
    assert not cmd.avoiding and not cmd.p2.any()


def test_omni_face_person_is_an_option():
    """Example 1 ([0099]-[0102]) moves the omni base in (X, Y) only; face_person (default on,
    not in [0102]) also turns it toward the person."""
    literal = preset("omni_fixed_head", {"motion": {"face_person": False}})
    assert PatentController(literal).step(_obs(literal, (2.0, 1.0))).body_velocity[2] == 0.0
    facing = preset("omni_fixed_head")
    assert PatentController(facing).step(_obs(facing, (2.0, 1.0))).body_velocity[2] > 0.0


def test_head_pitch_rules():
    """[0115]: default "elevation" looks down at a torso below the head (pivot 1.1 m, torso
    1.0 m); "patent" is the literal Ry = arctan(X / Z) = arctan(2 / 1) = 1.107 rad, which the
    pitch limit 0.6 clips: first step kp * dt * 0.6 = 4 * 0.05 * 0.6 = 0.12 rad."""
    cfg = preset("diff_yaw_pitch_head")
    assert PatentController(cfg).step(_obs(cfg, (2.0, 0.0))).head_targets[1] < 0.0
    literal = preset("diff_yaw_pitch_head", {"robot": {"head": {"pitch_rule": "patent"}}})
    pitch = PatentController(literal).step(_obs(literal, (2.0, 0.0))).head_targets[1]
    assert pitch == pytest.approx(0.12)
    with pytest.raises(ConfigError, match=r"pitch_rule.*'elevation'"):
        preset("diff_yaw_pitch_head", {"robot": {"head": {"pitch_rule": "down"}}})


def test_stop_and_start_following():
    """[0060] function 1: a stopped robot has p1 = 0, is not following and its loops are
    reset; start() resumes."""
    cfg = preset("omni_fixed_head")
    ctrl = PatentController(cfg, GainCurves.zeros())
    for k in range(5):
        assert ctrl.step(_obs(cfg, (1.5, 0.2), t=0.05 * k)).following
    assert ctrl.pid_x.integral != 0.0
    ctrl.stop()
    cmd = ctrl.step(_obs(cfg, (1.5, 0.2), t=0.25))
    assert not cmd.following and not cmd.p1.any() and cmd.person_visible
    assert ctrl.pid_x.integral == 0.0 and ctrl.pid_rz.integral == 0.0
    ctrl.start()
    assert ctrl.step(_obs(cfg, (1.5, 0.2), t=0.3)).following
    batch = PatentController(cfg, n_robots=2)
    batch.stop(np.array([False, True]))
    cmd = batch.step(stack([_obs(cfg, (3.0, 0.5)), _obs(cfg, (3.0, 0.5))]))
    np.testing.assert_array_equal(cmd.following, [True, False])


def test_loops_reset_when_not_following():
    """[0063]: inside Ds the translation loops restart from rest (no integral creeping)."""
    cfg = preset("omni_fixed_head")
    ctrl = PatentController(cfg, GainCurves.zeros())
    for k in range(5):
        ctrl.step(_obs(cfg, (1.5, 0.0), t=0.05 * k))
    assert ctrl.pid_x.integral > 0.0
    cmd = ctrl.step(_obs(cfg, (0.3, 0.0), t=0.25))  # EMA: 1.5 + 0.5 (0.3 - 1.5) = 0.9 < Ds
    assert not cmd.following
    assert ctrl.pid_x.integral == 0.0 and ctrl.pid_y.integral == 0.0


def test_person_gate_keeps_the_followed_person_out_of_the_field():
    """At the follow distance Ds the range sensors see the person (here a return 0.2 m in
    front of the person's centre at 1.2 m, d = 1.0 - 0.25 = 0.75 < d0): with the gate the
    field ignores it, without it the robot would avoid the person it follows."""
    gated = preset("omni_fixed_head")
    cmd = PatentController(gated).step(_obs(gated, (1.2, 0.0), lidar_points=[(1.0, 0.0)]))
    assert cmd.d == math.inf and not cmd.avoiding and not cmd.p2.any()
    open_gate = preset("omni_fixed_head", {"avoidance": {"person_gate": 0.0}})
    cmd = PatentController(open_gate).step(_obs(open_gate, (1.2, 0.0),
                                                lidar_points=[(1.0, 0.0)]))
    assert cmd.d == pytest.approx(0.75) and cmd.avoiding


def test_heading_gate_turns_before_driving():
    """Differential: with the set-point behind the robot's side (Rz = atan2(3, -0.5) =
    1.73 rad > pi/2, cos < 0) the gate holds vx at 0 while the base turns; off, the literal
    independent loops drive forward at once."""
    gated = preset("diff_fixed_head")
    cmd = PatentController(gated, GainCurves.zeros()).step(_obs(gated, (-0.5, 3.0)))
    assert cmd.body_velocity[0] == 0.0 and cmd.body_velocity[2] > 0.0
    literal = preset("diff_fixed_head", {"motion": {"heading_gate": False}})
    assert PatentController(literal, GainCurves.zeros()).step(
        _obs(literal, (-0.5, 3.0))).body_velocity[0] > 0.0


def test_rz_setpoint_saturates_at_pi():
    """p12_rz = p1_rz + f_rz is a heading set-point: saturated (never wrapped) at +-pi, so a
    huge offset still turns the same way: wz = kp * pi with kp = 1 and no other limit."""
    cfg = preset("diff_fixed_head", {"motion": {
        "pid_rz": {"kp": 1.0, "ki": 0.0, "kd": 0.0, "out_limit": 100.0},
        "v_max": [1.5, 1.0, 100.0], "a_max": [1.5, 1.5, 1000.0]}})

    class Pushed(PatentController):
        push = 10.0

        def avoidance_offset(self, perception):
            return np.array([[0.0, self.push]])

    ctrl = Pushed(cfg, GainCurves.zeros())
    assert ctrl.step(_obs(cfg, (3.0, 0.0))).body_velocity[2] == pytest.approx(math.pi)
    ctrl = Pushed(cfg, GainCurves.zeros())
    ctrl.push = -10.0
    assert ctrl.step(_obs(cfg, (3.0, 0.0))).body_velocity[2] == pytest.approx(-math.pi)


# --------------------------------------------------------------------- avoidance laws
def test_avoidance_law_registry_and_config():
    assert tuple(AVOIDANCE_LAWS) == AVOIDANCE_LAW_NAMES
    with pytest.raises(ConfigError, match=r"avoidance\.law.*'khatib'.*'patent'|"
                                          r"avoidance\.law.*'patent'.*'khatib'"):
        preset("diff_yaw_head", {"avoidance": {"law": "vfh"}})
    with pytest.raises(ConfigError, match=r"avoidance\.khatib\.rho0"):
        preset("diff_yaw_head", {"avoidance": {"law": "khatib", "khatib": {"rho0": -1.0}}})


def test_wheel_loop_key_is_removed_with_a_clear_message():
    with pytest.raises(ConfigError, match=r"controller\.motion\.wheel_loop: removed.*"
                                          r"world\.wheel_loop"):
        preset("diff_yaw_head", {"motion": {"wheel_loop": {"kp": 1.0}}})


@pytest.mark.parametrize("name", ["omni_fixed_head", "diff_yaw_head"])
def test_khatib_law_is_apf_khatib_offset(name):
    """avoidance.law = khatib: p2 is apf.khatib_offset of the reading and the person."""
    cfg = preset(name, {"avoidance": {"law": "khatib",
                                      "khatib": {"eta": 0.05, "rho0": 0.8}}})
    cmd = PatentController(cfg).step(_obs(cfg, (3.0, 0.3), lidar_points=[(0.6, -0.2)]))
    assert cmd.avoiding
    expected = khatib_offset(cmd.d, cmd.theta, np.array([3.0, 0.3]), cfg.avoidance.khatib,
                             cfg.dofs, cfg.follow.Ds)
    np.testing.assert_allclose(cmd.p2, expected, atol=1e-9)
    np.testing.assert_allclose(cmd.p12, cmd.p1 + cmd.p2)
