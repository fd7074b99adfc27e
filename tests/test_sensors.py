"""Tests of follow_env.sensors: lidar, IR and ultrasonic rings, camera, encoders/IMU, oracle.

The devices read N robots at once (docs/batching.md); most cases here are a batch of one
(``snapshot`` builds a ``SnapshotBatch`` of one world), tests/test_sensors_batch.py checks that a
robot reads the same in any batch.

Patent [0065] (obstacle sensors: 2-D lidar, IR ring, ultrasonic ring measuring the shortest
outline distance), [0057]-[0058] (camera coordinates and the camera-to-robot transform),
[0071] (``r`` points from the obstacle to the robot, ``theta`` its angle to X) and [0097]
(encoders and the inertial sensor feed odometry). Expected numbers are worked out by hand.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from follow_env.config import ConfigError, from_mapping
from follow_env.controller.obstacle import detect, ring_points
from follow_env.controller.readings import LidarScan, RangeRing, Readings, unstack
from follow_env.controller.robot import HeadConfig, OutlineConfig, RobotConfig
from follow_env.geometry import StaticGeometry
from follow_env.sensors import (
    SENSORS,
    Camera,
    CameraConfig,
    IRConfig,
    IRRing,
    Lidar,
    LidarConfig,
    LineLaserConfig,
    LineLaserRing,
    OdometrySensorConfig,
    OdometrySensors,
    SensorSuite,
    SensorSuiteConfig,
    SnapshotBatch,
    UltrasonicConfig,
    UltrasonicRing,
    WorldSnapshot,
    make_sensor,
    oracle,
    person_clearance,
)
from follow_env.sensors.common import ring_mounts

EXACT_LIDAR = LidarConfig(noise_std=0.0, dropout=0.0)
EXACT_CAMERA = CameraConfig(noise_std_per_m=0.0, miss_prob=0.0)
FAR = np.array([50.0, 50.0])  # where the person stands when a test does not need her


def world(static: StaticGeometry | None = None, pose=(0.0, 0.0, 0.0), person=FAR,
          person_height: float = 1.1, person_radius: float = 0.22, dynamic=None,
          robot: RobotConfig | None = None, head_angles=(0.0, 0.0), t: float = 0.0,
          wheel_speeds=(1.0, 2.0)) -> WorldSnapshot:
    return WorldSnapshot(
        t=t, pose=np.array(pose, dtype=float), twist_world=np.zeros(3),
        wheel_speeds=np.array(wheel_speeds, dtype=float),
        head_angles=np.array(head_angles, dtype=float),
        person_position=np.array(person, dtype=float), person_height=person_height,
        person_radius=person_radius, static=static or StaticGeometry.empty(),
        dynamic_circles=np.zeros((0, 3)) if dynamic is None else np.asarray(dynamic, float),
        robot=robot or RobotConfig())


def snapshot(*args, n: int = 1, **kwargs) -> SnapshotBatch:
    """A batch of ``n`` copies of :func:`world` (one by default)."""
    return SnapshotBatch.stack([world(*args, **kwargs)] * n)


def room() -> StaticGeometry:
    """A closed 6 x 6 m room around the origin (walls 0.2 thick, inner faces at +-2.9)."""
    return StaticGeometry.from_obstacles(walls=[(-3, -3, 3, -3, 0.2), (3, -3, 3, 3, 0.2),
                                                (3, 3, -3, 3, 0.2), (-3, 3, -3, -3, 0.2)])


def rng(seed: int = 0) -> list[np.random.Generator]:
    """The generators of a batch of one robot."""
    return [np.random.default_rng(seed)]


def rngs(seed: int, n: int) -> list[np.random.Generator]:
    """Independent generators of ``n`` robots."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


# ------------------------------------------------------------------------------- lidar


def test_lidar_angles():
    # full turn, 36 rays: every 10 deg, one straight ahead, no duplicate at the seam
    angles = LidarConfig().angles
    assert angles.shape == (36,)
    np.testing.assert_allclose(np.diff(angles), math.radians(10.0))
    assert 0.0 in angles and angles[-1] == pytest.approx(math.pi)
    np.testing.assert_allclose(LidarConfig(n_rays=3, fov=math.pi).angles,
                               [-math.pi / 2, 0.0, math.pi / 2])
    np.testing.assert_array_equal(LidarConfig(n_rays=1, fov=1.0).angles, [0.0])


def test_lidar_exact_ranges_by_hand():
    static = StaticGeometry.from_obstacles(circles=[(3.0, 0.0, 1.0)])
    scan = Lidar(EXACT_LIDAR).read(snapshot(static), rng())
    assert isinstance(scan, LidarScan) and scan.ranges.shape == (1, 36)
    ranges = scan.ranges[0]
    ahead = int(np.flatnonzero(scan.angles == 0.0)[0])
    assert ranges[ahead] == pytest.approx(2.0)  # 3 - 1
    # the pillar spans +-asin(1/3) = +-19.47 deg: the 10 deg beams hit, the 20 deg ones miss
    assert np.isfinite(ranges[ahead - 1]) and np.isfinite(ranges[ahead + 1])
    assert np.isnan(ranges[ahead - 2]) and np.isnan(ranges[ahead + 2])
    # 10 deg beam: t = 3 cos10 - sqrt(1 - 9 sin^2 10) = 2.954423 - 0.854358 = 2.100065
    s10, c10 = math.sin(math.radians(10)), math.cos(math.radians(10))
    assert ranges[ahead + 1] == pytest.approx(3 * c10 - math.sqrt(1 - 9 * s10 ** 2))


def test_lidar_beams_follow_pose_and_mount():
    # robot at (1, 1) facing +y, mount 0.1 ahead -> sensor at (1, 1.1); pillar (1, 4) r = 1:
    # 4 - 1.1 - 1 = 1.9 along the robot's X
    static = StaticGeometry.from_obstacles(circles=[(1.0, 4.0, 1.0)])
    lidar = Lidar(dataclasses.replace(EXACT_LIDAR, mount=(0.1, 0.0)))
    scan = lidar.read(snapshot(static, pose=(1.0, 1.0, math.pi / 2)), rng())
    assert scan.ranges[0, scan.angles == 0.0][0] == pytest.approx(1.9)
    np.testing.assert_array_equal(scan.origin, [0.1, 0.0])


def test_lidar_sees_the_person():
    # person at (2, 0), radius 0.22: 2 - 0.22 = 1.78; a pedestrian behind at (-1, 0) r 0.25
    scan = Lidar(EXACT_LIDAR).read(
        snapshot(person=(2.0, 0.0), dynamic=[[-1.0, 0.0, 0.25]]), rng())
    assert scan.ranges[0, scan.angles == 0.0][0] == pytest.approx(1.78)
    assert scan.ranges[0, scan.angles == math.pi][0] == pytest.approx(0.75)


def test_lidar_range_limits():
    # a pillar 0.03 m from the sensor is under range_min 0.05; one 9 m away is beyond 8 m
    static = StaticGeometry.from_obstacles(circles=[(0.53, 0.0, 0.5), (-10.0, 0.0, 1.0)])
    scan = Lidar(EXACT_LIDAR).read(snapshot(static), rng())
    assert np.isnan(scan.ranges[0, scan.angles == 0.0][0])
    assert np.isnan(scan.ranges[0, scan.angles == math.pi][0])


def test_lidar_dropout_rate_with_fixed_seed():
    # every beam hits a wall of the room; dropout 0.2 over 20 ticks x 2 robots x 360 beams:
    # binomial std sqrt(0.2 * 0.8 / 14400) = 0.0033, so +-0.02 is over 6 sigma
    lidar = Lidar(LidarConfig(n_rays=360, noise_std=0.0, dropout=0.2))
    generators, snap = rngs(7, 2), snapshot(room(), n=2)
    dropped = np.mean([np.isnan(lidar.read(snap, generators).ranges) for _ in range(20)])
    assert abs(dropped - 0.2) < 0.02


def test_lidar_noise_statistics():
    # noise_std 0.05: errors have mean ~0 (std of the mean 0.05 / sqrt(7200) = 0.0006)
    exact = Lidar(dataclasses.replace(EXACT_LIDAR, n_rays=360)).read(snapshot(room()), rng())
    lidar = Lidar(LidarConfig(n_rays=360, noise_std=0.05, dropout=0.0))
    generator = rng(3)
    errors = np.concatenate([lidar.read(snapshot(room()), generator).ranges[0]
                             - exact.ranges[0] for _ in range(20)])
    assert abs(errors.mean()) < 0.003
    assert errors.std() == pytest.approx(0.05, rel=0.05)


@pytest.mark.parametrize(("mapping", "field"), [
    ({"range_min": 0.0}, "range_min"),
    ({"range_min": 1.0, "range_max": 1.0}, "range_max"),
    ({"dropout": 1.0}, "dropout"),
    ({"dropout": -0.1}, "dropout"),
    ({"noise_std": -0.01}, "noise_std"),
    ({"n_rays": 0}, "n_rays"),
    ({"fov": 7.0}, "fov"),
])
def test_lidar_config_validation(mapping, field):
    with pytest.raises(ConfigError, match=f"lidar.{field}"):
        from_mapping(LidarConfig, mapping, "lidar")


# -------------------------------------------------------------------------- range rings


def test_ring_mounts_circle_and_rectangle():
    positions, directions = ring_mounts(OutlineConfig(shape="circle", radius=0.25), 4)
    np.testing.assert_allclose(positions, [[0.25, 0], [0, 0.25], [-0.25, 0], [0, -0.25]],
                               atol=1e-12)
    np.testing.assert_allclose(directions, [0, math.pi / 2, math.pi, -math.pi / 2])
    # rectangle 0.6 x 0.4, 8 sensors: the 45 deg one leaves through the side Y = 0.2
    # (0.2 / sin 45 = 0.283 < 0.3 / cos 45 = 0.424): mount (0.2, 0.2)
    positions, _ = ring_mounts(OutlineConfig(shape="rectangle", length=0.6, width=0.4), 8)
    np.testing.assert_allclose(positions[0], [0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(positions[1], [0.2, 0.2], atol=1e-12)
    np.testing.assert_allclose(positions[2], [0.0, 0.2], atol=1e-12)


def test_ir_ring_by_hand():
    # wall face at x = 0.9 (wall x = 1, 0.2 thick); the front beam starts at (0.25, 0): 0.65
    # the 30 deg beam from 0.25 (cos30, sin30) = (0.2165, 0.125): (0.9 - 0.2165) / cos30 = 0.7892
    # the side beams see nothing within 1 m
    static = StaticGeometry.from_obstacles(walls=[(1.0, -5.0, 1.0, 5.0, 0.2)])
    ring = IRRing(IRConfig(noise_std=0.0, dropout=0.0)).read(snapshot(static), rng())
    assert isinstance(ring, RangeRing) and ring.kind == "ir" and ring.half_angle == 0.0
    assert ring.ranges.shape == (1, 12) and ring.positions.shape == (12, 2)
    ranges = ring.ranges[0]
    assert ranges[0] == pytest.approx(0.65)
    c30 = math.cos(math.radians(30))
    assert ranges[1] == pytest.approx((0.9 - 0.25 * c30) / c30)
    assert np.isnan(ranges[3]) and np.isnan(ranges[6])


def test_ultrasonic_cone_takes_the_nearest_echo():
    # sensor 0 at (0.25, 0) looks along X with a +-0.26 rad cone sampled at -15, -7.5, 0,
    # 7.5, 15 deg (n_subrays 5, half_angle 0.2618). A pillar r = 0.1 at 1 m from the mount,
    # 10 deg off axis, spans 10 +- asin(0.1) = 10 +- 5.74 deg: the 7.5 and 15 deg rays hit.
    # 7.5 deg ray (2.5 deg off the pillar): t = cos2.5 - sqrt(0.01 - sin^2 2.5) = 0.909063
    cfg = UltrasonicConfig(half_angle=math.radians(15), noise_std=0.0, dropout=0.0)
    a = math.radians(10)
    static = StaticGeometry.from_obstacles(circles=[(0.25 + math.cos(a), math.sin(a), 0.1)])
    ring = UltrasonicRing(cfg).read(snapshot(static), rng())
    d = math.radians(2.5)
    assert ring.kind == "ultrasonic" and ring.half_angle == cfg.half_angle
    assert ring.ranges.shape == (1, 8)
    assert ring.ranges[0, 0] == pytest.approx(math.cos(d) - math.sqrt(0.01 - math.sin(d) ** 2))
    # the IR beam along the axis alone misses it
    assert np.isnan(IRRing(IRConfig(noise_std=0.0, dropout=0.0)).read(
        snapshot(static), rng()).ranges[0, 0])


def test_ultrasonic_misses_between_cones():
    # 8 sensors 45 deg apart, cones +-15 deg; a pillar r = 0.05 at 22.5 deg, 1.5 m away
    # spans 22.5 +- 1.9 deg: inside neither cone
    a = math.radians(22.5)
    static = StaticGeometry.from_obstacles(circles=[(1.5 * math.cos(a), 1.5 * math.sin(a),
                                                     0.05)])
    cfg = UltrasonicConfig(half_angle=math.radians(15), noise_std=0.0, dropout=0.0)
    assert np.isnan(UltrasonicRing(cfg).read(snapshot(static), rng()).ranges).all()


@pytest.mark.parametrize(("mapping", "field"), [
    ({"half_angle": 1.6}, "half_angle"),
    ({"n_subrays": 0}, "n_subrays"),
    ({"n": 0}, "n"),
    ({"range_max": 0.01}, "range_max"),
])
def test_ultrasonic_config_validation(mapping, field):
    with pytest.raises(ConfigError, match=f"ultrasonic.{field}"):
        from_mapping(UltrasonicConfig, mapping, "ultrasonic")


# ------------------------------------------------------------------------------ camera


def test_camera_point_by_hand():
    # person at (3, 0), torso height 1.1; head pivot (0, 0, 1.1), camera offset (0.06, 0, 0.08)
    # robot frame (3, 0, 1.1) -> about the pivot (3, 0, 0) -> head frame minus offset
    # (2.94, 0, -0.08) -> optical (x = -Y, y = -Z, z = X) = (0, 0.08, 2.94)
    detection = Camera(EXACT_CAMERA).read(snapshot(person=(3.0, 0.0), t=2.5), rng())
    assert detection.point.shape == (1, 3) and detection.stamp.shape == (1,)
    np.testing.assert_allclose(detection.point[0], [0.0, 0.08, 2.94], atol=1e-12)
    assert detection.stamp[0] == 2.5


def test_camera_uses_pose_and_head_yaw():
    # robot at (1, 1) facing +x, person at (1, 4) on its left; head yawed +90 deg looks at her:
    # same optical point as straight ahead at 3 m
    detection = Camera(EXACT_CAMERA).read(
        snapshot(pose=(1.0, 1.0, 0.0), person=(1.0, 4.0), head_angles=(math.pi / 2, 0.0)),
        rng())
    np.testing.assert_allclose(detection.point[0], [0.0, 0.08, 2.94], atol=1e-12)
    # head straight: 90 deg off axis, outside the 1.2 rad field of view
    assert Camera(EXACT_CAMERA).read(snapshot(pose=(1.0, 1.0, 0.0), person=(1.0, 4.0)),
                                     rng()) is None


def test_camera_horizontal_fov_edge():
    # the lens is at (0.06, 0) in the robot frame; bearing a from the lens, 3 m away:
    # |atan2(x, z)| = a must be <= hfov / 2 = 0.6
    camera = Camera(EXACT_CAMERA)
    for a, seen in ((0.6 - 1e-3, True), (0.6 + 1e-3, False), (-0.6 + 1e-3, True),
                    (-0.6 - 1e-3, False)):
        person = (0.06 + 3 * math.cos(a), 3 * math.sin(a))
        assert (camera.read(snapshot(person=person), rng()) is not None) is seen


def test_camera_vertical_fov_edge():
    # lens height 1.1 + 0.08 = 1.18; a torso point 2 m ahead at height h is at vertical
    # angle atan((1.18 - h) / 2): it must be <= vfov / 2 = 0.45
    camera = Camera(EXACT_CAMERA)
    for angle, seen in ((0.45 - 1e-3, True), (0.45 + 1e-3, False), (-0.45 + 1e-3, True)):
        height = 1.18 - 2.0 * math.tan(angle)
        assert (camera.read(snapshot(person=(2.06, 0.0), person_height=height), rng())
                is not None) is seen


def test_camera_range_limits():
    camera = Camera(EXACT_CAMERA)
    assert camera.read(snapshot(person=(8.5, 0.0), person_height=1.18), rng()) is None
    assert camera.read(snapshot(person=(0.2, 0.0), person_height=1.18), rng()) is None
    assert camera.read(snapshot(person=(-3.0, 0.0)), rng()) is None  # behind


def test_camera_occlusion_by_pillar_and_pedestrian():
    camera = Camera(EXACT_CAMERA)
    pillar = StaticGeometry.from_obstacles(circles=[(1.5, 0.0, 0.2)])
    assert camera.read(snapshot(pillar, person=(3.0, 0.0)), rng()) is None
    # the pillar off the line of sight does not hide her
    aside = StaticGeometry.from_obstacles(circles=[(1.5, 0.6, 0.2)])
    assert camera.read(snapshot(aside, person=(3.0, 0.0)), rng()) is not None
    # a pedestrian between hides her; the person's own circle does not
    assert camera.read(snapshot(person=(3.0, 0.0), dynamic=[[1.5, 0.0, 0.25]]), rng()) is None


def test_camera_miss_rate_and_noise_growth():
    # 2000 robots in one batch, each with its own generator
    camera = Camera(CameraConfig(noise_std_per_m=0.02, miss_prob=0.3))
    generators = rngs(11, 2000)
    near = camera.read(snapshot(person=(2.06, 0.0), person_height=1.18, t=1.0, n=2000),
                       generators)
    missed = np.isnan(near.point[:, 0])
    assert abs(missed.mean() - 0.3) < 0.04  # binomial std sqrt(0.21 / 2000) = 0.010
    # a missed row is all nan, with a nan stamp; a detection is stamped with the frame time
    assert np.isnan(near.point[missed]).all() and np.isnan(near.stamp[missed]).all()
    assert (near.stamp[~missed] == 1.0).all()
    far = camera.read(snapshot(person=(6.06, 0.0), person_height=1.18, n=2000), generators)
    # std per axis = 0.02 * distance: 0.04 at 2 m, 0.12 at 6 m
    near_x = near.point[~missed, 0]
    far_x = far.point[~np.isnan(far.point[:, 0]), 0]
    assert near_x.std() == pytest.approx(0.04, rel=0.1)
    assert far_x.std() == pytest.approx(0.12, rel=0.1)


def test_camera_batch_rows_missed_and_seen():
    # robot 0 sees her, robot 1 looks away (person behind it): one nan row, not None
    snap = SnapshotBatch.stack([world(person=(3.0, 0.0)), world(person=(-3.0, 0.0))])
    detection = Camera(EXACT_CAMERA).read(snap, rngs(0, 2))
    np.testing.assert_allclose(detection.point[0], [0.0, 0.08, 2.94], atol=1e-12)
    assert np.isnan(detection.point[1]).all() and np.isnan(detection.stamp[1])



def test_camera_sight_reasons_in_priority_order():
    """Why each robot saw or did not see its person: the first that holds of seen, out of
    range, out of view, occluded, else missed (a detector miss)."""
    from follow_env.sensors.camera import Sight

    pillar = StaticGeometry.from_obstacles(circles=[(1.5, 0.0, 0.2)])
    snap = SnapshotBatch.stack([
        world(person=(3.0, 0.0)),                       # seen
        world(person=(8.5, 0.0), person_height=1.18),   # in view, beyond range_max
        world(person=(-3.0, 0.0)),                      # behind: out of view
        world(person=(-9.0, 0.0)),                      # behind and beyond: out of range
        world(pillar, person=(3.0, 0.0)),               # the pillar hides her
        world(pillar, person=(9.0, 0.0), person_height=1.18),  # hidden and beyond: range
    ])
    camera = Camera(EXACT_CAMERA)
    camera.read(snap, rngs(0, 6))
    assert camera.reason.dtype == np.int8
    assert camera.reason.tolist() == [Sight.SEEN, Sight.OUT_OF_RANGE, Sight.OUT_OF_VIEW,
                                      Sight.OUT_OF_RANGE, Sight.OCCLUDED, Sight.OUT_OF_RANGE]
    # the detector misses every frame: its uniform draw below miss_prob
    blind = Camera(CameraConfig(noise_std_per_m=0.0, miss_prob=0.5))
    assert blind.measure(snap, np.zeros((6, 3)), np.zeros((6, 1))) is None
    assert blind.reason.tolist() == [Sight.MISSED, Sight.OUT_OF_RANGE, Sight.OUT_OF_VIEW,
                                     Sight.OUT_OF_RANGE, Sight.OCCLUDED, Sight.OUT_OF_RANGE]


# ---------------------------------------------------------------------- encoders + IMU


def test_odometry_sensors_exact_and_reference_heading():
    sensors = OdometrySensors(OdometrySensorConfig(0.0, 0.0, 0.0, 0.0))
    wheels, yaw = sensors.read(snapshot(pose=(0, 0, 1.0), wheel_speeds=(3.0, 4.0)), rng())
    np.testing.assert_array_equal(wheels, [[3.0, 4.0]])
    assert yaw.shape == (1,) and yaw[0] == 0.0  # the first reading defines the odometry frame
    _, yaw = sensors.read(snapshot(pose=(0, 0, 1.5), t=1.0), rng())
    assert yaw[0] == pytest.approx(0.5)
    # continuous, not wrapped: 1 + 6 rad of turning reads 6
    _, yaw = sensors.read(snapshot(pose=(0, 0, 7.0), t=2.0), rng())
    assert yaw[0] == pytest.approx(6.0)
    sensors.reset()
    assert sensors.read(snapshot(pose=(0, 0, 7.0), t=3.0), rng())[1][0] == 0.0


def test_odometry_reset_mask_keeps_the_other_robots():
    sensors = OdometrySensors(OdometrySensorConfig(0.0, 0.0, 0.0, 0.0), n=2)
    generators = rngs(0, 2)
    sensors.read(snapshot(pose=(0, 0, 1.0), n=2), generators)
    sensors.reset(np.array([False, True]))
    _, yaw = sensors.read(snapshot(pose=(0, 0, 2.0), t=1.0, n=2), generators)
    np.testing.assert_allclose(yaw, [1.0, 0.0])  # robot 1 starts a new odometry frame


def test_imu_bias_drift_grows_linearly():
    # a constant bias b (no walk, no white noise): error b * t, so e(10 s) = 2 e(5 s)
    sensors = OdometrySensors(OdometrySensorConfig(imu_noise_std=0.0, imu_bias_std=0.01,
                                                   imu_bias_walk_std=0.0))
    generator = rng(5)
    assert sensors.read(snapshot(t=0.0), generator)[1][0] == 0.0
    e5 = sensors.read(snapshot(t=5.0), generator)[1][0]
    e10 = sensors.read(snapshot(t=10.0), generator)[1][0]
    assert e5 == pytest.approx(5.0 * sensors.bias[0]) and e5 != 0.0
    assert e10 == pytest.approx(2.0 * e5)


def test_encoder_relative_noise():
    sensors = OdometrySensors(OdometrySensorConfig(encoder_rel_std=0.01))
    generator = rng(2)
    readings = np.concatenate([sensors.read(snapshot(wheel_speeds=(10.0, -20.0)), generator)[0]
                               for _ in range(2000)])
    # std 1 % of the speed: 0.1 and 0.2 rad/s
    np.testing.assert_allclose(readings.std(axis=0), [0.1, 0.2], rtol=0.1)
    np.testing.assert_allclose(readings.mean(axis=0), [10.0, -20.0], atol=0.02)


# --------------------------------------------------------------------- line-laser ring
EXACT_LINE_LASER = LineLaserConfig(noise_std=0.0, dropout=0.0)


def test_line_laser_rays_fan_out_from_each_unit():
    cfg = LineLaserConfig(n_units=4, rays_per_unit=3, fan_angle=math.pi / 3)
    positions, directions = cfg.rays(OutlineConfig(shape="circle", radius=0.25))
    assert positions.shape == (12, 2) and directions.shape == (12,)
    # unit 1 sits at (0, 0.25) facing +Y; its three rays at 90 -+ 30 deg share the mount
    np.testing.assert_allclose(positions[3:6], [[0.0, 0.25]] * 3, atol=1e-12)
    np.testing.assert_allclose(directions[3:6], [math.pi / 3, math.pi / 2, 2 * math.pi / 3])
    np.testing.assert_array_equal(LineLaserConfig(rays_per_unit=1).fan_offsets, [0.0])


def test_line_laser_ranges_by_hand():
    # wall face at x = 0.9; the front unit at (0.25, 0) fans +-30 deg in 3 rays:
    # 0.65 on the axis, 0.65 / cos 30 on the edges; the side units see nothing within 2 m
    # except along the wall: the +Y unit's -30 deg edge ray (at 60 deg) from (0, 0.25) meets
    # x = 0.9 after 0.9 / cos 60 = 1.8 m
    cfg = dataclasses.replace(EXACT_LINE_LASER, rays_per_unit=3, fan_angle=math.pi / 3)
    static = StaticGeometry.from_obstacles(walls=[(1.0, -5.0, 1.0, 5.0, 0.2)])
    ring = LineLaserRing(cfg).read(snapshot(static), rng())
    assert isinstance(ring, RangeRing) and ring.kind == "line_laser" and ring.half_angle == 0.0
    assert ring.ranges.shape == (1, 12) and ring.range_max == 2.0
    c30 = math.cos(math.radians(30))
    np.testing.assert_allclose(ring.ranges[0, :3], [0.65 / c30, 0.65, 0.65 / c30])
    assert ring.ranges[0, 3] == pytest.approx(1.8)
    assert np.isnan(ring.ranges[0, 4:9]).all()  # the rest of +Y unit and the back unit
    # the controller reads it like an IR ring: point = mount + range * direction
    points = ring_points(ring)[0]
    np.testing.assert_allclose(points[1], [0.9, 0.0], atol=1e-12)
    np.testing.assert_allclose(points[[0, 2, 3], 0], 0.9, atol=1e-12)


def test_line_laser_tilt_limits_the_reach_to_the_floor():
    # 0.15 m high, tilted down 0.1 rad: the plane meets the floor 0.15 / tan 0.1 = 1.495 m out
    cfg = dataclasses.replace(EXACT_LINE_LASER, tilt=0.1, rays_per_unit=1)
    assert cfg.reach == pytest.approx(0.15 / math.tan(0.1))
    near = StaticGeometry.from_obstacles(walls=[(1.5, -5.0, 1.5, 5.0, 0.2)])  # face at 1.4
    far = StaticGeometry.from_obstacles(walls=[(1.9, -5.0, 1.9, 5.0, 0.2)])  # face at 1.8
    assert LineLaserRing(cfg).read(snapshot(near), rng()).ranges[0, 0] == pytest.approx(1.15)
    assert np.isnan(LineLaserRing(cfg).read(snapshot(far), rng()).ranges[0, 0])
    flat = dataclasses.replace(cfg, tilt=0.0)
    assert LineLaserRing(flat).read(snapshot(far), rng()).ranges[0, 0] == pytest.approx(1.55)


@pytest.mark.parametrize("mapping, field", [
    ({"n_units": 0}, "n_units"), ({"rays_per_unit": 0}, "rays_per_unit"),
    ({"fan_angle": 4.0}, "fan_angle"), ({"mount_height": 0.0}, "mount_height"),
    ({"tilt": 1.6}, "tilt"), ({"tilt": 1.5, "mount_height": 0.01}, "tilt"),
    ({"range_max": 0.01}, "range_max"), ({"dropout": 1.0}, "dropout"),
])
def test_line_laser_config_validation(mapping, field):
    with pytest.raises(ConfigError, match=f"line_laser.{field}"):
        from_mapping(LineLaserConfig, mapping, "line_laser")


def test_line_laser_in_the_suite_feeds_obstacle_detection():
    # a pillar r = 0.1 at 0.7 m, 20 deg to the left: between the front IR beams (every 30
    # deg) but inside the front line-laser fan (+-30 deg)
    a = math.radians(20)
    static = StaticGeometry.from_obstacles(circles=[(0.7 * math.cos(a), 0.7 * math.sin(a),
                                                     0.1)])
    cfg = from_mapping(SensorSuiteConfig, {"obstacle_sensors": ["line_laser"],
                                           "line_laser": {"noise_std": 0.0, "dropout": 0.0}},
                       "sensors")
    readings = SensorSuite(cfg).read(snapshot(static), rng())
    assert readings.lidar is None and readings.line_laser is not None
    outline = OutlineConfig(shape="circle", radius=0.25)
    reading = detect(unstack(readings)[0], outline)
    # the nearest pillar point is 0.7 - 0.1 = 0.6 m from the centre: d = 0.6 - 0.25, up to
    # the fan's 60 / 14 deg ray spacing
    assert reading.d == pytest.approx(0.35, abs=0.01)
    assert abs(math.remainder(reading.theta - (a + math.pi), 2 * math.pi)) < math.radians(5)


# ------------------------------------------------------------------------------ suite


def test_registry_and_unknown_sensor():
    assert set(SENSORS) == {"lidar", "ir", "ultrasonic", "line_laser"}
    assert isinstance(make_sensor("lidar"), Lidar)
    with pytest.raises(ConfigError, match=r"unknown value 'radar'; choose from \['ir', "
                                          r"'lidar', 'line_laser', 'ultrasonic'\]"):
        make_sensor("radar")
    with pytest.raises(ConfigError, match=r"sensors.obstacle_sensors\[1\]: unknown value"):
        from_mapping(SensorSuiteConfig, {"obstacle_sensors": ["lidar", "sonar"]}, "sensors")
    with pytest.raises(ConfigError, match="at most once"):
        SensorSuiteConfig(obstacle_sensors=("lidar", "lidar"))
    with pytest.raises(ConfigError, match="needs a LidarConfig"):
        make_sensor("lidar", IRConfig())


def test_suite_reads_the_fitted_sensors():
    cfg = from_mapping(SensorSuiteConfig,
                       {"obstacle_sensors": ["lidar", "ultrasonic"], "lidar": {"n_rays": 8}},
                       "sensors")
    obs = SensorSuite(cfg).read(snapshot(room(), person=(2.0, 0.0), t=1.5), rng())
    assert isinstance(obs, Readings) and obs.t.shape == (1,) and obs.t[0] == 1.5
    assert obs.lidar.ranges.shape == (1, 8) and obs.ultrasonic.ranges.shape == (1, 8)
    assert obs.ir is None
    assert obs.wheel_speeds.shape == (1, 2) and obs.imu_yaw.shape == (1,)
    np.testing.assert_array_equal(obs.head_angles, [[0.0, 0.0]])
    # 8 lidar + 8 ultrasonic + 3 camera + 2 wheels + 3 IMU normals; 8 + 8 + 1 uniforms
    assert SensorSuite(cfg).n_draws(snapshot()) == (24, 17)
    default = SensorSuite(SensorSuiteConfig()).read(snapshot(room()), rng())
    assert default.lidar is not None and default.ir is None and default.ultrasonic is None
    assert default.line_laser is None  # off by default


def test_suite_checks_the_batch():
    suite = SensorSuite(SensorSuiteConfig(), n=2)
    with pytest.raises(ValueError, match="2 generators"):
        suite.read(snapshot(n=2), rng())
    with pytest.raises(ValueError, match="2 generators"):
        suite.read(snapshot(n=2), np.random.default_rng(0))
    with pytest.raises(ConfigError, match="sensor suite 2 robots"):
        suite.read(snapshot(), rng())
    with pytest.raises(TypeError, match="SnapshotBatch"):
        suite.read(world(), rng())


def _flatten(obs: Readings) -> list:
    values = [obs.t[0], obs.imu_yaw[0], *obs.wheel_speeds[0], *obs.head_angles[0]]
    values += [math.nan] * 3 if obs.camera is None else list(obs.camera.point[0])
    for ring in (obs.lidar, obs.ir, obs.ultrasonic):
        values += list(ring.ranges[0])
    return values


def test_suite_is_deterministic_under_a_seed():
    cfg = SensorSuiteConfig(obstacle_sensors=("lidar", "ir", "ultrasonic"))
    snaps = [snapshot(room(), pose=(0.1 * k, 0.0, 0.05 * k), person=(2.0, 0.3), t=0.05 * k)
             for k in range(5)]

    def run(seed: int) -> list:
        suite, generator = SensorSuite(cfg), rng(seed)
        return [_flatten(suite.read(s, generator)) for s in snaps]

    first, again, other = run(42), run(42), run(43)
    np.testing.assert_array_equal(np.array(first), np.array(again))
    assert not np.array_equal(np.array(first), np.array(other), equal_nan=True)


# ------------------------------------------------------------------------------ oracle


def test_oracle_by_hand_and_theta_sign():
    static = StaticGeometry.from_obstacles(circles=[(1.0, 0.0, 0.25)])
    # obstacle straight ahead: d = 1 - 0.25 - 0.25 = 0.5; r points back -> theta = pi
    d, theta = oracle(world(static))
    assert d == pytest.approx(0.5) and abs(theta) == pytest.approx(math.pi)
    # facing +y, the obstacle at +x is on the robot's right: r points left, theta = +pi/2
    d, theta = oracle(world(static, pose=(0.0, 0.0, math.pi / 2)))
    assert d == pytest.approx(0.5) and theta == pytest.approx(math.pi / 2)


def test_oracle_ignores_person_and_counts_pedestrians():
    static = StaticGeometry.from_obstacles(circles=[(1.0, 0.0, 0.25)])
    # the person at (0.6, 0) is nearer but not an obstacle for the oracle
    assert oracle(world(static, person=(0.6, 0.0)))[0] == pytest.approx(0.5)
    # a pedestrian at (0, -0.8) r 0.25: 0.8 - 0.25 - 0.25 = 0.3, r points up: theta = pi/2
    d, theta = oracle(world(static, dynamic=[[0.0, -0.8, 0.25]]))
    assert d == pytest.approx(0.3) and theta == pytest.approx(math.pi / 2)
    assert oracle(world()) == (math.inf, pytest.approx(math.nan, nan_ok=True))


def test_oracle_in_contact():
    # overlapping pillar at (0.4, 0): d = 0, theta from the contact point back to the centre
    static = StaticGeometry.from_obstacles(circles=[(0.4, 0.0, 0.2)])
    d, theta = oracle(world(static))
    assert d == 0.0 and abs(theta) == pytest.approx(math.pi)


def test_oracle_rectangle_robot():
    # rectangle 0.6 x 0.4; a wall face at y = -0.9 (wall y = -1, 0.2 thick): 0.9 - 0.2 = 0.7,
    # r points from the wall up to the robot: theta = +pi/2
    robot = RobotConfig(outline=OutlineConfig(shape="rectangle", length=0.6, width=0.4))
    static = StaticGeometry.from_obstacles(walls=[(-5.0, -1.0, 5.0, -1.0, 0.2)])
    d, theta = oracle(world(static, robot=robot))
    assert d == pytest.approx(0.7) and theta == pytest.approx(math.pi / 2)


def test_person_clearance_by_hand():
    # circle robot r 0.25, person r 0.22 at (1, 0): 1 - 0.25 - 0.22 = 0.53
    assert person_clearance(world(person=(1.0, 0.0))) == pytest.approx(0.53)
    # rectangle 0.6 x 0.4 facing +x, person at (1, 0.5): corner (0.3, 0.2),
    # hypot(0.7, 0.3) - 0.22 = 0.541577
    robot = RobotConfig(outline=OutlineConfig(shape="rectangle", length=0.6, width=0.4),
                        head=HeadConfig())
    assert person_clearance(world(person=(1.0, 0.5), robot=robot)) == \
        pytest.approx(math.hypot(0.7, 0.3) - 0.22)


def test_oracle_and_person_clearance_batched():
    # the single-world cases above as one batch: the same numbers, as arrays
    static = StaticGeometry.from_obstacles(circles=[(1.0, 0.0, 0.25)])
    worlds = [world(static), world(static, pose=(0.0, 0.0, math.pi / 2)), world(),
              world(StaticGeometry.from_obstacles(circles=[(0.4, 0.0, 0.2)])),
              world(static, dynamic=[[0.0, -0.8, 0.25]], person=(1.0, 0.0))]
    d, theta = oracle(SnapshotBatch.stack(worlds))
    assert d.shape == theta.shape == (5,)
    np.testing.assert_allclose(d, [0.5, 0.5, math.inf, 0.0, 0.3])
    np.testing.assert_allclose(np.abs(theta[[0, 3]]), math.pi)
    np.testing.assert_allclose(theta[[1, 4]], math.pi / 2)
    assert np.isnan(theta[2])
    for i, w in enumerate(worlds):
        assert (d[i], theta[i]) == pytest.approx(oracle(w), nan_ok=True)
    clearance = person_clearance(SnapshotBatch.stack(worlds))
    assert clearance.shape == (5,) and clearance[4] == pytest.approx(0.53)
