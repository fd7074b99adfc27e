"""Tests of ``WorldBatch``: N worlds stepped in lockstep (``docs/batching.md``).

The contract: world ``i`` of a batch moves bit-identically to the same scenario stepped alone
by ``World.step`` with the same inputs, whatever the batch size and whatever the other worlds
do (collide, fault, get reset, sit inactive); a batch pickles mid-episode and continues
identically.
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from conftest import FAMILY_NAMES, family_scenario, random_drive

from follow_env.config import ConfigError
from follow_env.controller.robot import HeadConfig, RobotConfig
from follow_env.scenarios import FAMILIES
from follow_env.sensors.snapshot import SnapshotBatch
from follow_env.world import World, WorldBatch, WorldConfig, physics

DT = 0.05  # control period [s]
PERIODS = 200  # 10 s of 20 Hz control
ROBOT = RobotConfig(head=HeadConfig(dof=2))
CONFIG = WorldConfig()
NAMES = FAMILY_NAMES


# World j of a batch: the scenario families in turn (``conftest.family_scenario``) with its
# own random wheel and head set-points (``conftest.random_drive``).
scenario = family_scenario
inputs = random_drive


def state(world: World) -> np.ndarray:
    """Everything a world's step changes, as one flat float row."""
    body = world.robot_body
    return np.concatenate([
        [world.t, world.collisions, world.person_collisions, world.robot_path_length,
         world.person_path_length, float(world.in_contact)],
        body.position(), body.velocity(), world.wheel_speeds, world.wheel_integral,
        world.head_angles, (world.person.x, world.person.y),
        tuple(world.person.body.position), world.pedestrian_circles().reshape(-1),
        [p for agent in world.pedestrians for p in agent.body.position],
    ])


def run_alone(j: int, periods: int = PERIODS) -> np.ndarray:
    world = World(scenario(j), ROBOT, CONFIG)
    wheels, heads = inputs(j, periods)
    rows = []
    for k in range(periods):
        world.step(wheels[k], heads[k], DT)
        rows.append(state(world))
    return np.array(rows)


@pytest.fixture(scope="module")
def alone() -> list[np.ndarray]:
    """The 64 worlds each stepped alone: their state after every period."""
    return [run_alone(j) for j in range(64)]


def run_batch(indices: list[int], periods: int = PERIODS) -> list[np.ndarray]:
    batch = WorldBatch(ROBOT, CONFIG, len(indices))
    for i, j in enumerate(indices):
        batch.reset(i, scenario(j))
    own = [inputs(j, periods) for j in indices]
    wheels = np.stack([w for w, _ in own], axis=1)  # (P, N, 2)
    heads = np.stack([h for _, h in own], axis=1)
    rows = [[] for _ in indices]
    for k in range(periods):
        batch.step(wheels[k], heads[k], DT)
        for i, world in enumerate(batch.worlds):
            rows[i].append(state(world))
    return [np.array(r) for r in rows]


@pytest.mark.parametrize("indices", [[0], [9], list(range(7)), list(range(64))],
                         ids=["N=1", "N=1b", "N=7", "N=64"])
def test_each_world_of_a_batch_is_bit_identical_to_it_alone(alone, indices):
    for i, got in zip(indices, run_batch(indices)):
        np.testing.assert_array_equal(got, alone[i], err_msg=f"world {i} ({NAMES[i % 8]})")


def test_the_comparison_covers_every_family_and_collisions(alone):
    assert {NAMES[j % len(NAMES)] for j in range(64)} == set(FAMILIES)
    collided = [j for j in range(64) if alone[j][-1, 1] + alone[j][-1, 2] > 0]
    assert len(collided) >= 5  # robots that hit obstacles, pedestrians or their person
    assert all(np.isfinite(a).all() for a in alone)


def test_snapshot_batch_carries_every_worlds_true_state():
    batch = WorldBatch(ROBOT, CONFIG, 3)
    for i, j in enumerate((0, 6, 2)):  # crossing (j = 6 with the sorted names) has walkers
        batch.reset(i, scenario(j))
    for _ in range(10):
        batch.step(np.full((3, 2), 8.0), np.full((3, 2), 0.4), DT)
    snap = batch.snapshot()
    assert isinstance(snap, SnapshotBatch)
    assert snap.pose.shape == (3, 3) and snap.twist_world.shape == (3, 3)
    assert snap.wheel_speeds.shape == (3, 2) and snap.head_angles.shape == (3, 2)
    assert snap.person_position.shape == (3, 2) and snap.person_radius.shape == (3,)
    assert len(snap.statics) == 3 and len(snap.dynamic_circles) == 3
    for i, world in enumerate(batch.worlds):
        one = world.snapshot()
        assert snap.t[i] == one.t
        np.testing.assert_array_equal(snap.pose[i], one.pose)
        np.testing.assert_array_equal(snap.twist_world[i], one.twist_world)
        np.testing.assert_array_equal(snap.wheel_speeds[i], one.wheel_speeds)
        np.testing.assert_array_equal(snap.head_angles[i], one.head_angles)
        np.testing.assert_array_equal(snap.person_position[i], one.person_position)
        np.testing.assert_array_equal(snap.dynamic_circles[i], one.dynamic_circles)
        assert snap.statics[i] is one.static and snap.person_height[i] == one.person_height
    assert snap.robot is ROBOT
    np.testing.assert_allclose(batch.t, [0.5, 0.5, 0.5], rtol=1e-12)
    assert batch.robot_start.shape == (3, 3) and batch.fault == [None, None, None]


def test_snapshots_share_the_packed_statics_until_a_world_is_rebuilt():
    batch = WorldBatch(ROBOT, CONFIG, 3)
    for i in range(3):
        batch.reset(i, scenario(i))
    first = batch.snapshot()
    batch.step(np.full((3, 2), 8.0), np.zeros((3, 2)), DT)
    assert batch.snapshot().geometry is first.geometry  # packed once per reset
    assert first.geometry.statics == tuple(w.static for w in batch.worlds)
    batch.reset(1, scenario(5))
    again = batch.snapshot()
    assert again.geometry is not first.geometry
    assert again.geometry.statics == tuple(w.static for w in batch.worlds)
    np.testing.assert_array_equal(again.geometry.packed,
                                  SnapshotBatch.stack([w.snapshot() for w in batch.worlds])
                                  .geometry.packed)
    # the pedestrians' packed circles follow a world rebuilt with another count of them
    counts = [len(w.pedestrians) for w in batch.worlds]
    assert [len(c) for c in again.dynamic_circles] == counts
    assert again.pedestrians is again.dynamic_circles
    assert not again.dynamic_circles.circles.flags.writeable


def test_snapshot_batch_rejects_packed_statics_of_other_worlds():
    batch = WorldBatch(ROBOT, CONFIG, 2)
    for i in range(2):
        batch.reset(i, scenario(i))
    snap = batch.snapshot()
    fields = {name: getattr(snap, name) for name in (
        "t", "pose", "twist_world", "wheel_speeds", "head_angles", "person_position",
        "person_height", "person_radius", "statics", "dynamic_circles", "robot")}
    other = snap.geometry.of(snap.statics[::-1])
    with pytest.raises(ValueError, match="packed_statics"):
        SnapshotBatch(**fields, packed_statics=other)
    assert SnapshotBatch(**fields, packed_statics=snap.geometry).geometry is snap.geometry


SNAPSHOT_ARRAYS = ("t", "pose", "twist_world", "wheel_speeds", "head_angles",
                   "person_position", "person_height", "person_radius")


def test_a_snapshot_is_a_value_the_batch_never_changes():
    # a snapshot's arrays are its own: no view of the batch's live state, read-only, and
    # still the same numbers after the batch stepped and rebuilt a world (another scenario:
    # other statics, pedestrians and person)
    batch = WorldBatch(ROBOT, CONFIG, 3)
    for i in range(3):
        batch.reset(i, scenario(i))
    batch.step(np.full((3, 2), 8.0), np.full((3, 2), 0.4), DT)
    snap = batch.snapshot()
    shared = batch.worlds[0]._shared
    live = {"kinematics": shared.kinematics, "t": shared.t,
            "wheel_speeds": batch.drive.wheel_speeds, "head_angles": batch.head_angles,
            "person_height": shared.person_height, "person_radius": shared.person_radius,
            "pedestrians": shared.pedestrians.circles,
            "pedestrian offsets": shared.pedestrians.offsets}
    mine = {name: getattr(snap, name) for name in SNAPSHOT_ARRAYS}
    mine["dynamic_circles"] = snap.dynamic_circles.circles
    mine["dynamic offsets"] = snap.dynamic_circles.offsets
    for name, a in mine.items():
        for of, b in live.items():
            assert not np.shares_memory(a, b), f"snapshot {name} aliases the batch's {of}"
    for name in SNAPSHOT_ARRAYS:
        with pytest.raises(ValueError, match="read-only"):
            getattr(snap, name)[0] = 0.0
    with pytest.raises(ValueError, match="read-only"):
        snap.dynamic_circles.circles[...] = 0.0
    before = {name: a.copy() for name, a in mine.items()}
    statics = snap.statics
    for _ in range(3):
        batch.step(np.full((3, 2), 8.0), np.full((3, 2), 0.4), DT)
    batch.reset(1, scenario(13))
    batch.step(np.full((3, 2), -4.0), np.full((3, 2), -0.4), DT)
    for name, a in before.items():
        np.testing.assert_array_equal(mine[name], a, err_msg=name)
    assert snap.statics is statics and snap.geometry.statics is statics
    now = batch.snapshot()  # the batch did move on
    assert not np.array_equal(now.t, snap.t) and not np.array_equal(now.pose, snap.pose)
    assert now.statics[1] is batch.worlds[1].static is not statics[1]
    assert now.person_height is not snap.person_height


def assert_snapshot_is_the_worlds(batch: WorldBatch) -> None:
    """The batch's snapshot and array properties hold exactly each world's own values."""
    snap = batch.snapshot()
    for i, world in enumerate(batch.worlds):
        one = world.snapshot()
        context = f"world {i}"
        for name in ("t", "pose", "twist_world", "wheel_speeds", "head_angles",
                     "person_position", "person_height", "person_radius"):
            np.testing.assert_array_equal(getattr(snap, name)[i], getattr(one, name),
                                          err_msg=f"{context}: {name}")
        np.testing.assert_array_equal(snap.dynamic_circles[i], one.dynamic_circles,
                                      err_msg=context)
        assert snap.dynamic_circles[i].shape == one.dynamic_circles.shape, context
        assert snap.statics[i] is one.static, context
    worlds = batch.worlds
    np.testing.assert_array_equal(batch.t, [w.t for w in worlds])
    np.testing.assert_array_equal(batch.pose, [w.robot_body.position() for w in worlds])
    np.testing.assert_array_equal(batch.collisions, [w.collisions for w in worlds])
    np.testing.assert_array_equal(batch.person_collisions,
                                  [w.person_collisions for w in worlds])
    np.testing.assert_array_equal(batch.robot_path_length,
                                  [w.robot_path_length for w in worlds])
    np.testing.assert_array_equal(batch.person_path_length,
                                  [w.person_path_length for w in worlds])
    np.testing.assert_array_equal(batch.in_contact, [w.in_contact for w in worlds])
    np.testing.assert_array_equal(batch.robot_start, [w.robot_start for w in worlds])
    assert batch.fault == [w.fault for w in worlds]
    assert batch.collisions.dtype == batch.person_collisions.dtype == np.int64


@pytest.mark.parametrize("native", [False, True], ids=["python", "compiled"])
def test_batch_snapshot_is_exactly_every_worlds_own_snapshot(native):
    if native and not physics.NATIVE:
        pytest.skip("follow_env.world.physics_native is not built or FOLLOW_ENV_NATIVE=0")
    n = 16
    with physics.use_native(native):
        batch = WorldBatch(ROBOT, CONFIG, n)
        for i in range(n):
            batch.reset(i, scenario(i))
        assert_snapshot_is_the_worlds(batch)
        own = [inputs(j, 150) for j in range(n)]
        wheels = np.stack([w for w, _ in own], axis=1)
        heads = np.stack([h for _, h in own], axis=1)
        rng = np.random.default_rng(4)
        for k in range(150):
            w = wheels[k].copy()
            if k == 30:
                w[2] = (math.nan, 0.0)  # an input fault: world 2 stops
            if k == 50:
                batch.worlds[6].robot_body.body.velocity = (math.nan, 0.0)  # rolled back
            if k == 70:
                batch.reset(9, scenario(40))
            batch.step(w, heads[k], DT, active=rng.uniform(size=n) < 0.9)
            assert_snapshot_is_the_worlds(batch)
        assert batch.fault[2] is not None and batch.fault[6] is not None
        assert batch.collisions.sum() + batch.person_collisions.sum() > 0


def test_faults_stop_one_world_and_leave_the_others_untouched(alone):
    indices = list(range(7))
    batch = WorldBatch(ROBOT, CONFIG, 7)
    for i in indices:
        batch.reset(i, scenario(i))
    own = [inputs(j) for j in indices]
    wheels = np.stack([w for w, _ in own], axis=1)
    heads = np.stack([h for _, h in own], axis=1)
    frozen = {}

    class Broken:
        def state(self, t):
            return np.array([math.nan, 0.0]), np.zeros(2)

    for k in range(120):
        w, h = wheels[k].copy(), heads[k].copy()
        if k == 40:
            w[3] = (math.nan, 1.0)  # a non-finite input
            frozen[3] = state(batch.worlds[3])
        if k == 70:
            batch.worlds[5].person.trajectory = Broken()  # a non-finite state mid-step
            frozen[5] = state(batch.worlds[5])
        batch.step(w, h, DT)
        for i, world in enumerate(batch.worlds):
            if i in frozen:
                np.testing.assert_array_equal(state(world), frozen[i])  # rolled back, stopped
            else:
                np.testing.assert_array_equal(state(world), alone[i][k])
    faults = batch.fault
    assert "wheel_setpoints not finite" in faults[3] and "person" in faults[5]
    assert [i for i, f in enumerate(faults) if f is not None] == [3, 5]
    assert np.flatnonzero(batch.faulted).tolist() == [3, 5]
    batch.reset(3, scenario(3))  # a new episode clears the fault
    assert np.flatnonzero(batch.faulted).tolist() == [5] and batch.fault[3] is None


def test_a_non_finite_duration_faults_every_stepped_world():
    batch = WorldBatch(ROBOT, CONFIG, 2)
    batch.reset(0, scenario(0))
    batch.reset(1, scenario(1))
    batch.step(np.ones((2, 2)), np.zeros((2, 2)), math.inf, active=np.array([True, False]))
    assert "duration" in batch.fault[0] and batch.fault[1] is None
    with pytest.raises(ValueError, match="duration"):
        batch.step(np.ones((2, 2)), np.zeros((2, 2)), 0.0)


def test_reset_of_one_world_mid_run_leaves_the_others_bit_identical(alone):
    indices = list(range(5))
    batch = WorldBatch(ROBOT, CONFIG, 5)
    for i in indices:
        batch.reset(i, scenario(i))
    own = [inputs(j) for j in indices]
    wheels = np.stack([w for w, _ in own], axis=1)
    heads = np.stack([h for _, h in own], axis=1)
    restart = World(scenario(20), ROBOT, CONFIG)  # what world 2 becomes at period 60
    for k in range(PERIODS):
        if k == 60:
            batch.reset(2, scenario(20))
            np.testing.assert_array_equal(state(batch.worlds[2]), state(restart))
        batch.step(wheels[k], heads[k], DT)
        if k >= 60:
            restart.step(wheels[k, 2], heads[k, 2], DT)
        for i, world in enumerate(batch.worlds):
            expected = state(restart) if (i == 2 and k >= 60) else alone[i][k]
            np.testing.assert_array_equal(state(world), expected)


def test_inactive_worlds_hold_and_the_active_ones_match_alone():
    batch = WorldBatch(ROBOT, CONFIG, 3)
    worlds = [World(scenario(j), ROBOT, CONFIG) for j in (1, 3, 4)]
    for i, j in enumerate((1, 3, 4)):
        batch.reset(i, scenario(j))
    rng = np.random.default_rng(2)
    for _ in range(60):
        active = rng.uniform(size=3) < 0.6
        wheels = rng.uniform(-5.0, 25.0, size=(3, 2))
        heads = rng.uniform(-1.0, 1.0, size=(3, 2))
        before = [state(w) for w in batch.worlds]
        batch.step(wheels, heads, DT, active=active)
        for i in range(3):
            if active[i]:
                worlds[i].step(wheels[i], heads[i], DT)
                np.testing.assert_array_equal(state(batch.worlds[i]), state(worlds[i]))
            else:
                np.testing.assert_array_equal(state(batch.worlds[i]), before[i])


def test_pickled_batch_continues_identically():
    batch = WorldBatch(ROBOT, CONFIG, 4)
    for i in range(4):
        batch.reset(i, scenario(i + 4))
    rng = np.random.default_rng(9)
    wheels = rng.uniform(-5.0, 25.0, size=(60, 4, 2))
    heads = rng.uniform(-1.0, 1.0, size=(60, 4, 2))
    for k in range(30):
        batch.step(wheels[k], heads[k], DT)
    restored = pickle.loads(pickle.dumps(batch))
    assert all(w.slot.drive is restored.drive for w in restored.worlds)
    assert all(w.slot.heads is restored.head_angles for w in restored.worlds)
    # the state arrays the compiled loop writes are still the ones everything reads
    shared = restored.worlds[0]._shared
    assert all(w._shared is shared for w in restored.worlds)
    for name, array, column in (("robot_path_length", shared.path, 0),
                                ("collisions", shared.counts, 0),
                                ("person_collisions", shared.counts, 1),
                                ("touching", shared.counts, 2)):
        view = getattr(shared, name)
        assert np.shares_memory(view, array[:, column]), name
        np.testing.assert_array_equal(view, getattr(batch.worlds[0]._shared, name))
    for world in restored.worlds:
        assert all(agent._walkers is world._walkers for agent in world._agents)
    for k in range(30, 60):
        batch.step(wheels[k], heads[k], DT)
        restored.step(wheels[k], heads[k], DT)
        for a, b in zip(batch.worlds, restored.worlds):
            np.testing.assert_array_equal(state(a), state(b))
    np.testing.assert_array_equal(restored.collisions, batch.collisions)
    np.testing.assert_array_equal(restored.robot_path_length, batch.robot_path_length)


def test_pickled_world_continues_identically():
    world = World(scenario(6), ROBOT, CONFIG)
    wheels, heads = inputs(6, 60)
    for k in range(30):
        world.step(wheels[k], heads[k], DT)
    restored = pickle.loads(pickle.dumps(world))
    for k in range(30, 60):
        world.step(wheels[k], heads[k], DT)
        restored.step(wheels[k], heads[k], DT)
        np.testing.assert_array_equal(state(world), state(restored))


def test_bad_calls_raise():
    batch = WorldBatch(ROBOT, CONFIG, 2)
    batch.reset(0, scenario(0))
    with pytest.raises(ConfigError, match="not been reset"):
        batch.step(np.zeros((2, 2)), np.zeros((2, 2)), DT)
    batch.reset(0, scenario(0))  # rebuilt: world 1 is still missing
    with pytest.raises(ConfigError, match=r"worlds \[1\] have not been reset"):
        batch.snapshot()
    batch.step(np.zeros((2, 2)), np.zeros((2, 2)), DT, active=np.array([True, False]))
    assert batch.worlds[0].t == DT
    second = WorldBatch(ROBOT, CONFIG, 2)  # only its second world built, and stepped
    second.reset(1, scenario(0))
    for _ in range(2):
        second.step(np.zeros((2, 2)), np.zeros((2, 2)), DT, active=np.array([False, True]))
    assert second.worlds[1].t == 2 * DT and second.worlds[0] is None
    batch.reset(1, scenario(1))
    with pytest.raises(ConfigError, match="wheel_setpoints"):
        batch.step(np.zeros((2, 3)), np.zeros((2, 2)), DT)
    with pytest.raises(ConfigError, match="head_targets"):
        batch.step(np.zeros((2, 2)), np.zeros(2), DT)
    with pytest.raises(RuntimeError, match="WorldBatch"):
        batch.worlds[0].step(np.zeros(2), np.zeros(2), DT)
    with pytest.raises(ConfigError, match="i"):
        batch.reset(2, scenario(0))
