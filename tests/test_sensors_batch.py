"""A robot reads the same whatever batch it is in (docs/batching.md, "Sensors").

Robot ``i`` draws all its noise from its own generator, one ``standard_normal`` and one
``random`` call of fixed sizes per tick, and everything else is computed row by row from its
own world. So robot ``i`` of a batch of N reads exactly (``==``, ``nan`` at the same places)
what it reads alone from a generator in the same state, tick after tick, and its generator's
state after a tick does not depend on what the world looks like.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from follow_env import geometry
from follow_env.controller.readings import Readings
from follow_env.controller.robot import OutlineConfig, RobotConfig
from follow_env.geometry import StaticGeometry
from follow_env.sensors import (
    CameraConfig,
    SensorSuite,
    SensorSuiteConfig,
    SnapshotBatch,
    WorldSnapshot,
    oracle,
    person_clearance,
)
from follow_env.sensors.common import draw_noise

ALL_SENSORS = SensorSuiteConfig(obstacle_sensors=("lidar", "ir", "ultrasonic", "line_laser"),
                                camera=CameraConfig(miss_prob=0.2))
TICKS = 4
DT = 0.05


def scenes(rng: np.random.Generator, count: int) -> list[StaticGeometry]:
    """A few different static worlds: an empty one, a room, and random pillars and boxes."""
    out = [StaticGeometry.empty(),
           StaticGeometry.from_obstacles(walls=[(-3, -3, 3, -3, 0.2), (3, -3, 3, 3, 0.2),
                                                (3, 3, -3, 3, 0.2), (-3, 3, -3, -3, 0.2)])]
    while len(out) < count:
        circles = [(*rng.uniform(-3, 3, 2), rng.uniform(0.1, 0.5))
                   for _ in range(rng.integers(0, 6))]
        boxes = [(*rng.uniform(-3, 3, 2), *rng.uniform(0.2, 1.0, 2), rng.uniform(-3, 3))
                 for _ in range(rng.integers(0, 4))]
        out.append(StaticGeometry.from_obstacles(circles, boxes))
    return out


def worlds(n: int, robot: RobotConfig, seed: int = 0) -> list[list[WorldSnapshot]]:
    """``TICKS`` snapshots of ``n`` worlds: ``out[tick][i]``, the robots and people moving."""
    rng = np.random.default_rng(seed)
    statics = scenes(rng, 5)
    static = [statics[k] for k in rng.integers(0, len(statics), n)]
    pose = np.column_stack((rng.uniform(-1.5, 1.5, (n, 2)), rng.uniform(-math.pi, math.pi, n)))
    twist = rng.uniform(-0.5, 0.5, (n, 3))
    bearing = rng.uniform(-0.8, 0.8, n) + pose[:, 2]
    reach = rng.uniform(0.5, 4.0, n)
    person = pose[:, :2] + reach[:, None] * np.column_stack((np.cos(bearing), np.sin(bearing)))
    pedestrians = [rng.uniform([-3, -3, 0.2], [3, 3, 0.3], (rng.integers(0, 4), 3))
                   for _ in range(n)]
    heads = rng.uniform([-0.5, -0.2], [0.5, 0.2], (n, 2))
    out = []
    for tick in range(TICKS):
        p = pose + tick * DT * twist
        out.append([WorldSnapshot(
            t=tick * DT, pose=p[i], twist_world=twist[i],
            wheel_speeds=rng.uniform(-5, 5, 2), head_angles=heads[i],
            person_position=person[i] + tick * DT * 0.3, person_height=1.1,
            person_radius=0.22, static=static[i],
            dynamic_circles=pedestrians[i] + tick * DT * 0.2 * np.array([1.0, 0.0, 0.0]),
            robot=robot) for i in range(n)])
    return out


def generators(n: int) -> list[np.random.Generator]:
    """Robot ``i``'s generator: seeded ``1000 + i`` (the same alone and in any batch)."""
    return [np.random.default_rng(1000 + i) for i in range(n)]


def rows(obs: Readings, n: int) -> list[dict[str, np.ndarray]]:
    """Each robot's readings as flat arrays (camera ``None`` = a ``nan`` row)."""
    camera = np.full((n, 3), np.nan) if obs.camera is None else obs.camera.point
    stamp = np.full(n, np.nan) if obs.camera is None else obs.camera.stamp
    return [{"t": obs.t[i:i + 1], "camera": camera[i], "stamp": stamp[i:i + 1],
             "wheels": obs.wheel_speeds[i], "imu": obs.imu_yaw[i:i + 1],
             "head": obs.head_angles[i], "lidar": obs.lidar.ranges[i],
             "ir": obs.ir.ranges[i], "ultrasonic": obs.ultrasonic.ranges[i],
             "line_laser": obs.line_laser.ranges[i]}
            for i in range(n)]


def assert_same(batch: dict[str, np.ndarray], alone: dict[str, np.ndarray], where: str) -> None:
    for name, value in batch.items():
        np.testing.assert_array_equal(value, alone[name], err_msg=f"{where}: {name}")


@pytest.mark.parametrize("native", [True, False] if geometry.NATIVE else [False])
@pytest.mark.parametrize("n", [1, 7, 64])
def test_robot_reads_the_same_in_any_batch(n, native):
    robot = RobotConfig()
    ticks = worlds(n, robot)
    with geometry.use_native(native):
        suite, rngs = SensorSuite(ALL_SENSORS, n=n), generators(n)
        batched = [rows(suite.read(SnapshotBatch.stack(tick), rngs), n) for tick in ticks]
        for i, rng in enumerate(generators(n)):
            alone = SensorSuite(ALL_SENSORS)
            for k, tick in enumerate(ticks):
                single = rows(alone.read(SnapshotBatch.stack([tick[i]]), [rng]), 1)[0]
                assert_same(batched[k][i], single, f"robot {i}, tick {k}")
            # the generators end in the same state
            assert rng.bit_generator.state == rngs[i].bit_generator.state
    # the readings are not trivial: some returns, some detections, some misses
    lidar = np.concatenate([[r["lidar"] for r in tick] for tick in batched])
    assert np.isfinite(lidar).any() and np.isnan(lidar).any()
    if n == 64:
        seen = np.array([[np.isfinite(r["camera"]).all() for r in tick] for tick in batched])
        assert seen.any() and not seen.all()


def test_rectangle_robot_reads_the_same_in_a_batch():
    robot = RobotConfig(outline=OutlineConfig(shape="rectangle", length=0.6, width=0.4))
    ticks = worlds(7, robot, seed=3)
    suite, rngs = SensorSuite(ALL_SENSORS, n=7), generators(7)
    batched = [rows(suite.read(SnapshotBatch.stack(tick), rngs), 7) for tick in ticks]
    for i, rng in enumerate(generators(7)):
        alone = SensorSuite(ALL_SENSORS)
        for k, tick in enumerate(ticks):
            assert_same(batched[k][i], rows(alone.read(SnapshotBatch.stack([tick[i]]), [rng]),
                                            1)[0], f"robot {i}, tick {k}")


def test_reset_mask_restarts_only_those_robots():
    # resetting robot 2 of 7 mid-run equals a lone robot 2 that was reset at the same tick,
    # and leaves the others as if nothing happened
    ticks = worlds(7, RobotConfig(), seed=5)
    suite, rngs = SensorSuite(ALL_SENSORS, n=7), generators(7)
    mask = np.zeros(7, dtype=bool)
    mask[2] = True
    batched = []
    for k, tick in enumerate(ticks):
        if k == 2:
            suite.reset(mask)
        batched.append(rows(suite.read(SnapshotBatch.stack(tick), rngs), 7))
    for i, rng in enumerate(generators(7)):
        alone = SensorSuite(ALL_SENSORS)
        for k, tick in enumerate(ticks):
            if k == 2 and i == 2:
                alone.reset()
            assert_same(batched[k][i], rows(alone.read(SnapshotBatch.stack([tick[i]]), [rng]),
                                            1)[0], f"robot {i}, tick {k}")


def test_draws_per_tick_do_not_depend_on_the_world():
    # the same generator state after a tick in an empty world, a cluttered one, with the
    # person in view or behind, at any wheel count: only the config fixes the draws
    suite = SensorSuite(ALL_SENSORS)
    ticks = worlds(12, RobotConfig(), seed=9)[0]
    states = set()
    for snapshot in ticks:
        rng = np.random.default_rng(77)
        suite.read(SnapshotBatch.stack([snapshot]), [rng])
        states.add(str(rng.bit_generator.state))
    assert len(states) == 1
    # and that state is exactly one standard_normal(k) and one random(m) call
    k, m = suite.n_draws(SnapshotBatch.stack([ticks[0]]))
    # lidar 36, IR 12, ultrasonic 8, line laser 4 x 15; camera 3 + 1, wheels 2, IMU 3
    assert (k, m) == (36 + 12 + 8 + 60 + 3 + 2 + 3, 36 + 12 + 8 + 60 + 1)
    rng = np.random.default_rng(77)
    rng.standard_normal(k)
    rng.random(m)
    assert {str(rng.bit_generator.state)} == states


def test_draw_noise_is_one_call_of_each_per_robot():
    normals, uniforms = draw_noise(generators(3), 5, 2)
    for i, rng in enumerate(generators(3)):
        np.testing.assert_array_equal(normals[i], rng.standard_normal(5))
        np.testing.assert_array_equal(uniforms[i], rng.random(2))


def test_oracle_rows_are_the_single_world_oracle():
    for outline in (OutlineConfig(), OutlineConfig(shape="rectangle", length=0.6, width=0.4)):
        tick = worlds(16, RobotConfig(outline=outline), seed=11)[0]
        batch = SnapshotBatch.stack(tick)
        d, theta = oracle(batch)
        clearance = person_clearance(batch)
        for i, snapshot in enumerate(tick):
            single = oracle(snapshot)
            np.testing.assert_array_equal([d[i], theta[i]], single)
            assert clearance[i] == person_clearance(snapshot)
        assert np.isfinite(d).any()


def test_snapshot_batch_round_trip():
    tick = worlds(3, RobotConfig(), seed=1)[1]
    batch = SnapshotBatch.stack(tick)
    assert batch.n == 3 and batch.pose.shape == (3, 3) and not batch.pose.flags.writeable
    for i, snapshot in enumerate(tick):
        again = batch.world(i)
        for name in ("t", "pose", "twist_world", "wheel_speeds", "head_angles",
                     "person_position", "person_height", "person_radius", "dynamic_circles"):
            np.testing.assert_array_equal(getattr(again, name), getattr(snapshot, name))
        assert again.static is snapshot.static and again.robot == snapshot.robot
        np.testing.assert_array_equal(batch.range_circles.world(i), snapshot.range_circles)
        np.testing.assert_array_equal(batch.pedestrians.world(i), snapshot.dynamic_circles)
    with pytest.raises(ValueError, match="pose"):
        SnapshotBatch(t=np.zeros(1), pose=np.zeros((1, 2)), twist_world=np.zeros((1, 3)),
                      wheel_speeds=np.zeros((1, 2)), head_angles=np.zeros((1, 2)),
                      person_position=np.zeros((1, 2)), person_height=np.ones(1),
                      person_radius=np.ones(1), statics=(StaticGeometry.empty(),),
                      dynamic_circles=(np.zeros((0, 3)),), robot=RobotConfig())
    with pytest.raises(ValueError, match="same robot"):
        SnapshotBatch.stack([tick[0], dataclasses.replace(
            tick[1], robot=RobotConfig(outline=OutlineConfig(radius=0.3)))])


def test_robots_outside_the_read_mask_draw_nothing_and_keep_their_state():
    # robots 1 and 4 of 7 sit out tick 2: their generators are untouched, and afterwards they
    # read what a lone robot reads that skipped that tick (the IMU integrates across the gap)
    ticks = worlds(7, RobotConfig(), seed=13)
    suite, rngs = SensorSuite(ALL_SENSORS, n=7), generators(7)
    mask = np.ones(7, dtype=bool)
    mask[[1, 4]] = False
    batched = []
    for k, tick in enumerate(ticks):
        before = [str(r.bit_generator.state) for r in rngs]
        batched.append(rows(suite.read(SnapshotBatch.stack(tick), rngs,
                                       mask if k == 2 else None), 7))
        if k == 2:
            assert [str(r.bit_generator.state) == b for r, b in zip(rngs, before)] == \
                (~mask).tolist()
    for i, rng in enumerate(generators(7)):
        alone = SensorSuite(ALL_SENSORS)
        for k, tick in enumerate(ticks):
            if k == 2 and not mask[i]:
                continue
            assert_same(batched[k][i], rows(alone.read(SnapshotBatch.stack([tick[i]]), [rng]),
                                            1)[0], f"robot {i}, tick {k}")
