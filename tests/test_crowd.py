"""The ORCA crowd (``follow_env.world.crowd``): pedestrians that see the robot and each other.

Scenes are built by hand: a corridor 2.4 m wide along x, the robot standing still in the middle
of it, pedestrians walking its length. Contacts are the world's own counters (pymunk contact
begins of the robot), distances between pedestrians are measured on their positions.
"""

from __future__ import annotations

import json
import math
import pickle
import subprocess
import sys

import numpy as np
import pytest

from follow_env.config import ConfigError, from_mapping
from follow_env.controller.robot import RobotConfig
from follow_env.scenarios import Pedestrian, PersonSpec, Scenario, WallObstacle
from follow_env.world import World, WorldBatch, WorldConfig, physics
from follow_env.world.crowd import (
    Crowd,
    CrowdBatch,
    CrowdConfig,
    obstacle_polygons,
    preferred_velocities,
    walk_crowd_batch,
    walk_crowds,
)

DT = 0.05  # control period [s]
HALF_WIDTH = 1.2  # corridor half width [m] (wall faces at y = +-1.2)
WALLS = (WallObstacle(start=(-8.0, HALF_WIDTH + 0.05), end=(8.0, HALF_WIDTH + 0.05),
                      thickness=0.1),
         WallObstacle(start=(-8.0, -HALF_WIDTH - 0.05), end=(8.0, -HALF_WIDTH - 0.05),
                      thickness=0.1))
# the person far away, walking slowly away from the corridor's end
PERSON = PersonSpec(waypoints=((10.0, 0.0), (14.0, 0.0)), speed=0.3)


def corridor(pedestrians: tuple[Pedestrian, ...], duration: float = 12.0) -> Scenario:
    """The robot at the corridor's centre facing +x, the given pedestrians."""
    return Scenario(name="corridor", duration=duration, robot_pose=(0.0, 0.0, 0.0),
                    person=PERSON, obstacles=WALLS, pedestrians=pedestrians)


def walker(seed: int) -> Pedestrian:
    """A pedestrian walking the corridor's length through the robot's place: start and end
    lateral offsets within +-0.3 m and speed 0.8-1.4 m/s drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    y0, y1 = rng.uniform(-0.3, 0.3, size=2)
    return Pedestrian(waypoints=((-6.0, float(y0)), (6.0, float(y1))),
                      speed=float(rng.uniform(0.8, 1.4)), radius=0.25)


def config(**pedestrians) -> WorldConfig:
    return from_mapping(WorldConfig, {"pedestrians": pedestrians})


def stand_still(batch: WorldBatch, seconds: float) -> None:
    """Step every world of ``batch`` with the wheels held at rest."""
    n, n_wheels = len(batch), batch.wheel_speeds.shape[1]
    for _ in range(round(seconds / DT)):
        batch.step(np.zeros((n, n_wheels)), np.zeros((n, 2)), DT)


def robot_contacts(see_robot: bool, seeds: range) -> np.ndarray:
    """Contact begins of a standing robot with one pedestrian per seed walking at it."""
    batch = WorldBatch(RobotConfig(), config(see_robot=see_robot), len(seeds))
    for i, seed in enumerate(seeds):
        batch.reset(i, corridor((walker(seed),)))
    stand_still(batch, 12.0)
    return batch.collisions


def test_pedestrians_walk_round_a_standing_robot_that_they_see():
    contacts = robot_contacts(True, range(100))
    assert contacts.tolist() == [0] * 100


def test_pedestrians_that_do_not_see_the_robot_walk_into_it():
    contacts = robot_contacts(False, range(100))
    assert (contacts > 0).mean() > 0.9  # they aim within 0.3 m of its centre


def test_scripted_pedestrians_walk_through_a_standing_robot():
    batch = WorldBatch(RobotConfig(), config(model="scripted"), 10)
    for i in range(10):
        batch.reset(i, corridor((walker(i),)))
    stand_still(batch, 12.0)
    assert (batch.collisions > 0).all()


def test_a_head_on_pair_passes_without_contact():
    """Two pedestrians walking at each other on the same line (the robot out of the way)."""
    pair = (Pedestrian(waypoints=((-6.0, 0.0), (6.0, 0.0)), speed=1.2, radius=0.25),
            Pedestrian(waypoints=((6.0, 0.0), (-6.0, 0.0)), speed=1.2, radius=0.25))
    scene = Scenario(name="head_on", duration=12.0, robot_pose=(-7.0, -0.8, 0.0),
                     person=PERSON, obstacles=WALLS, pedestrians=pair)
    w = World(scene, RobotConfig(), WorldConfig())
    closest, passed = math.inf, False
    for _ in range(round(8.0 / DT)):
        w.step(np.zeros(2), np.zeros(2), DT)
        (ax, ay, ra), (bx, by, rb) = w.pedestrian_circles()
        closest = min(closest, math.hypot(ax - bx, ay - by) - ra - rb)
        passed = passed or ax > bx + 1.0
    assert passed, "the pair never passed each other"
    assert closest > 0.0
    assert w.collisions == 0


def test_pedestrians_keep_out_of_walls():
    """Walkers aimed at the corridor's walls (goals 0.1 m off the wall faces) never overlap
    the wall polygons: ORCA keeps them clear of static obstacles."""
    peds = tuple(Pedestrian(waypoints=((-6.0, 0.0), (6.0, sign * (HALF_WIDTH - 0.1))),
                            speed=1.2, radius=0.25) for sign in (-1.0, 1.0))
    w = World(corridor(peds), RobotConfig(), WorldConfig())
    for _ in range(round(10.0 / DT)):
        w.step(np.zeros(2), np.zeros(2), DT)
        circles = w.pedestrian_circles()
        assert (np.abs(circles[:, 1]) + circles[:, 2] <= HALF_WIDTH + 1e-3).all()


def test_pedestrians_keep_their_goals():
    """A lone pedestrian (nothing in its way) walks there and back between its waypoints."""
    ped = Pedestrian(waypoints=((-5.0, 0.8), (5.0, 0.8)), speed=1.0, radius=0.25, delay=1.0)
    w = World(corridor((ped,), duration=40.0), RobotConfig(), WorldConfig())
    xs = []
    for _ in range(round(26.0 / DT)):
        w.step(np.zeros(2), np.zeros(2), DT)
        xs.append(w.pedestrian_circles()[0, 0])
    xs = np.array(xs)
    assert xs[: round(0.9 / DT)].tolist() == [pytest.approx(-5.0)] * round(0.9 / DT)  # delay
    assert xs.max() > 4.6 and xs[np.argmax(xs):].min() < -4.6  # reached both ends
    speed = np.abs(np.diff(xs)).max() / DT
    assert speed <= 1.0 + 1e-3


def test_the_person_is_an_obstacle_to_pedestrians():
    """A pedestrian walking at the standing person steps round it (kinematic bodies do not
    touch in the physics, so the distance is measured)."""
    person = PersonSpec(waypoints=((2.0, 0.0), (2.2, 0.0)), speed=0.02)
    ped = Pedestrian(waypoints=((-6.0, 0.0), (6.0, 0.0)), speed=1.2, radius=0.25)
    scene = Scenario(name="person", duration=12.0, robot_pose=(-7.0, -0.8, 0.0),
                     person=person, obstacles=WALLS, pedestrians=(ped,))
    w = World(scene, RobotConfig(), WorldConfig())
    closest = math.inf
    for _ in range(round(10.0 / DT)):
        w.step(np.zeros(2), np.zeros(2), DT)
        px, py = w.snapshot().person_position
        (x, y, r), = w.pedestrian_circles()
        closest = min(closest, math.hypot(x - px, y - py) - r - w.person.radius)
    assert closest > 0.0


def test_the_person_walks_its_trajectory_unless_it_gives_way():
    ped = Pedestrian(waypoints=((6.0, 0.0), (-6.0, 0.0)), speed=1.0, radius=0.25)
    person = PersonSpec(waypoints=((-3.0, 0.0), (6.0, 0.0)), speed=1.0)
    scene = Scenario(name="give_way", duration=12.0, robot_pose=(-7.0, -0.8, 0.0),
                     person=person, obstacles=WALLS, pedestrians=(ped,))
    ys = {}
    for gives_way in (False, True):
        w = World(scene, RobotConfig(), config(person_gives_way=gives_way))
        track = []
        for _ in range(round(8.0 / DT)):
            w.step(np.zeros(2), np.zeros(2), DT)
            track.append(w.snapshot().person_position[1])
        ys[gives_way] = np.abs(track).max()
    assert ys[False] == 0.0  # on its straight walk
    assert ys[True] > 0.05  # stepped aside


def test_pickling_mid_episode_continues_bit_identically():
    scene = corridor(tuple(walker(s) for s in range(3)))
    w = World(scene, RobotConfig(), WorldConfig())
    wheels = np.array([3.0, 2.0])
    for _ in range(60):
        w.step(wheels, np.zeros(2), DT)
    copy = pickle.loads(pickle.dumps(w))
    for _ in range(60):
        w.step(wheels, np.zeros(2), DT)
        copy.step(wheels, np.zeros(2), DT)
    assert w.pedestrian_circles().tobytes() == copy.pedestrian_circles().tobytes()
    assert w.pose.tobytes() == copy.pose.tobytes()


_RUN = """
import json, numpy as np
from follow_env.controller.robot import RobotConfig
from follow_env.world import World, WorldConfig
import tests.test_crowd as t
w = World(t.corridor(tuple(t.walker(s) for s in range(4))), RobotConfig(), WorldConfig())
for _ in range(120):
    w.step(np.array([4.0, 3.0]), np.zeros(2), t.DT)
print(json.dumps([w.pedestrian_circles().tobytes().hex(), w.pose.tobytes().hex()]))
"""


def test_same_seed_same_crowd_across_processes():
    runs = [subprocess.run([sys.executable, "-c", _RUN], capture_output=True, text=True,
                           check=True).stdout for _ in range(2)]
    assert json.loads(runs[0]) == json.loads(runs[1])


def test_bad_crowd_settings_name_the_field():
    with pytest.raises(ConfigError, match=r"pedestrians\.model.*orca.*scripted"):
        config(model="social_force")
    with pytest.raises(ConfigError, match=r"pedestrians\.time_horizon"):
        config(time_horizon=0.0)


def test_obstacles_become_counter_clockwise_polygons():
    scene = corridor(())
    for polygon in obstacle_polygons(scene):
        xy = np.array(polygon)
        area = 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
        assert area > 0.0  # counter-clockwise
    assert CrowdConfig().model == "orca"


def test_preferred_velocities_by_hand():
    """v = (g - x) min(speed, |g - x| / dt) / |g - x|, 0 while waiting or at the goal."""
    positions = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [2.0, 2.0], [0.0, 0.0]])
    goals = np.array([[3.0, 4.0], [1.0, 1.05], [3.0, 4.0], [2.0, 2.0], [-6.0, 8.0]])
    speeds = np.array([1.0, 1.0, 1.0, 1.0, 2.0])
    waiting = np.array([False, False, True, False, False])
    v = preferred_velocities(positions, goals, speeds, 0.1, waiting)
    # |g - x| = 5 at 1 m/s; 0.05 m away: 0.05 / 0.1 = 0.5 m/s; waiting; at the goal; 2 m/s
    assert v.tolist() == [[0.6, 0.8], pytest.approx([0.0, 0.5]), [0.0, 0.0], [0.0, 0.0],
                          [-1.2, 1.6]]


def test_crowds_walked_together_walk_as_each_alone():
    """walk_crowds of three crowds gives each the walk it has when walked on its own."""
    scenes = [corridor(tuple(walker(s + 3 * k) for s in range(k + 1))) for k in range(3)]
    robots = np.array([[0.0, 0.0, 0.0, 0.0], [0.5, 0.1, 0.2, 0.0], [-0.5, 0.0, 0.0, 0.3]])
    person = np.array([[10.0, 0.0], [10.01, 0.0]])

    def crowds() -> list[Crowd]:
        return [Crowd(scene, CrowdConfig(), 0.3, 3.0) for scene in scenes]

    together, alone = crowds(), crowds()
    for step in range(80):
        t0 = step * 2 * DT
        batch = walk_crowds(together, [t0] * 3, [DT, DT], robots, [person] * 3)
        for crowd, robot, walked in zip(alone, robots, batch):
            single = crowd.advance(t0, [DT, DT], robot, person)
            assert single.shape == walked.shape
            assert single.tobytes() == walked.tobytes()
    assert not np.array_equal(together[0].positions(), crowds()[0].positions())  # it walked
    packed = CrowdBatch.of(together)
    assert packed.bounds == [0, 1, 3, 6]
    np.testing.assert_array_equal(packed.radii, np.concatenate([c.radii for c in together]))


def test_a_batch_that_holds_the_crowds_state_walks_each_as_alone():
    """A CrowdBatch kept from period to period holds its crowds' positions and goals (the
    crowds' own arrays are views of its rows) and knows their simulators' time step: it walks
    every crowd as the crowd walks alone, also while another batch takes two of its crowds
    for a few periods at other key intervals, and the crowds read their own state."""
    def shuttle(seed: int) -> Pedestrian:  # short legs: waypoints are reached and passed
        rng = np.random.default_rng(seed)
        y0, y1 = rng.uniform(-0.6, 0.6, size=2)
        return Pedestrian(waypoints=((-1.5, float(y0)), (1.5, float(y1))),
                          speed=float(rng.uniform(0.8, 1.4)), delay=0.05 * (seed % 3))

    scenes = [corridor(tuple(shuttle(s + 3 * k) for s in range(k + 1))) for k in range(3)]
    robots = np.array([[0.0, 0.9, 0.0, 0.0], [0.5, -0.9, 0.2, 0.0], [-0.5, 0.9, 0.0, 0.3]])

    def crowds() -> list[Crowd]:
        return [Crowd(scene, CrowdConfig(), 0.3, 3.0) for scene in scenes]

    together, alone = crowds(), crowds()
    batch = CrowdBatch.of(together)
    clock = np.zeros(3)  # each crowd's world time [s]
    for step in range(90):
        if step % 15 == 7:  # the last two crowds walked by another batch, at other keys
            intervals = [0.03, 0.04]
            person = np.array([[10.0, 0.0], [10.01, 0.0]])
            walk_crowds(together[1:], clock[1:], intervals, robots[1:], [person] * 2)
            for crowd, robot, t0 in zip(alone[1:], robots[1:], clock[1:]):
                crowd.advance(t0, intervals, robot, person)
            clock[1:] += sum(intervals)
        intervals = [DT] if step % 4 else [0.02, 0.03]
        person = np.array([[10.0 - 0.01 * j, 0.1] for j in range(len(intervals))])
        tables = [np.full((len(intervals), 1 + len(crowd.walks), 2), np.nan)
                  for crowd in together]
        for table in tables:
            table[:, 0] = person
        walk_crowd_batch(batch, clock, intervals, robots, tables)
        for c, (crowd, table) in enumerate(zip(alone, tables)):
            single = crowd.advance(clock[c], intervals, robots[c], person)
            assert single.tobytes() == table.tobytes(), (step, c)
            assert together[c].positions().tobytes() == crowd.positions().tobytes()
            assert together[c]._goal_xy.tobytes() == crowd._goal_xy.tobytes()
        clock += sum(intervals)
    assert batch.adopted and batch.time_step == DT
    assert all(np.shares_memory(crowd._positions, batch.positions) for crowd in together)
    assert [g.target for g in together[2]._goals] != [1, 1, 1]  # they reached waypoints
    walk_crowds(together[:1], clock[:1], [DT], robots[:1], [person[:1]])
    assert not batch.adopted  # another batch took a crowd: this one takes them on again
    assert not np.shares_memory(together[0]._positions, batch.positions)


# ------------------------------------------------------------ the compiled walk (RVO2 direct)

requires_crowd_native = pytest.mark.skipif(not physics.CROWD_NATIVE,
                                           reason="the compiled crowd walk is not loaded")


def walk_both_ways(settings: dict, steps: int, intervals: list[float]) -> list[np.ndarray]:
    """Walks of the same three crowds through ``steps`` periods by the compiled path and by
    pyrvo (the reference), each period's key points; asserts they are the same bits."""
    scenes = [corridor(tuple(walker(s + 3 * k) for s in range(k + 1))) for k in range(3)]
    scenes.append(corridor(()))  # a crowd of no pedestrians: the person and the robot only
    robots = np.array([[0.0, 0.0, 0.0, 0.0], [0.5, 0.1, 0.2, 0.0], [-0.5, 0.0, 0.0, 0.3],
                       [1.0, 0.5, -0.2, 0.1]])
    walks = {}
    for native in (False, True):
        crowds = [Crowd(scene, CrowdConfig(**settings), 0.3, 3.0) for scene in scenes]
        walks[native] = []
        with physics.use_native(native):
            for step in range(steps):
                t0 = step * sum(intervals)
                person = np.array([[10.0 - 0.02 * step - 0.01 * j, 0.1 * math.sin(step)]
                                   for j in range(len(intervals))])
                moved = robots + 0.01 * step
                walks[native].append(walk_crowds(crowds, [t0] * 4, intervals, moved,
                                                 [person] * 4))
    for step, (ref, fast) in enumerate(zip(walks[False], walks[True])):
        for c, (a, b) in enumerate(zip(ref, fast)):
            assert a.tobytes() == b.tobytes(), f"period {step}, crowd {c}"
    return [np.concatenate(w, axis=1) for w in walks[True]]


@requires_crowd_native
@pytest.mark.parametrize("settings", [{}, {"see_robot": False}, {"person_gives_way": True},
                                      {"see_robot": False, "person_gives_way": True}],
                         ids=["default", "unseen_robot", "person_gives_way", "both"])
def test_the_compiled_walk_matches_pyrvo_bit_for_bit(settings):
    walks = walk_both_ways(settings, 90, [DT])
    assert not np.array_equal(walks[0], walks[-1])  # they walked


@requires_crowd_native
def test_the_compiled_walk_matches_pyrvo_with_several_keys_a_period():
    walk_both_ways({}, 40, [0.02, 0.02, 0.01])


@requires_crowd_native
def test_the_compiled_walk_reads_the_positions_pyrvo_reads():
    crowd = Crowd(corridor(tuple(walker(s) for s in range(3))), CrowdConfig(), 0.3, 3.0)
    kernel = physics.crowd_kernel()
    for agent in (crowd._person, *crowd._pedestrians):
        assert kernel.agent_position(crowd._sim, agent) == \
            crowd._sim.get_agent_position(agent).to_tuple()


@requires_crowd_native
def test_the_compiled_walk_writes_key_tables_as_it_writes_its_outputs():
    """walk_crowds with per-crowd tables (the person aimed at tables[c][key, 0], the walked
    points written to tables[c][key]) walks as with goals and outputs of its own."""
    scenes = [corridor(tuple(walker(s + 3 * k) for s in range(k + 1))) for k in range(3)]
    settings = [CrowdConfig(), CrowdConfig(person_gives_way=True), CrowdConfig(see_robot=False)]
    kernel = physics.crowd_kernel()
    robots = np.array([[0.0, 0.0, 0.3, 0.0], [0.5, 0.1, 0.2, 0.0], [-0.5, 0.0, 0.0, 0.3]])
    goals = np.array([[10.0, 0.0], [2.0, 0.5], [9.0, -0.5]])
    walks = []
    for with_tables in (False, True):
        crowds = [Crowd(scene, s, 0.3, 3.0) for scene, s in zip(scenes, settings)]
        batch = CrowdBatch.of(crowds)
        batch.adopt()
        batch.set_time_step(DT)
        points = []
        for step in range(30):
            preferred = np.full((6, 2), 0.7) * np.sin(step + np.arange(12)).reshape(6, 2)
            robot = robots if step % 2 == 0 else None
            out = np.empty((6, 2))
            if with_tables:
                tables = [np.full((3, 1 + len(c.walks), 2), np.nan) for c in crowds]
                for table, goal in zip(tables, goals):
                    table[1, 0] = goal + 0.01 * step
                kernel.walk_crowds(batch.sims, batch.agents, robot, None, DT, batch.ids,
                                   batch.bounds_array, preferred, None, out, tables, 1)
                assert all(np.isnan(np.delete(t, 1, axis=0)).all() for t in tables)
                points.append(np.concatenate([t[1] for t in tables]))
            else:
                person = np.empty((3, 2))
                kernel.walk_crowds(batch.sims, batch.agents, robot, goals + 0.01 * step, DT,
                                   batch.ids, batch.bounds_array, preferred, person, out)
                points.append(np.concatenate([np.vstack((person[c], out[lo:hi])) for c, (lo, hi)
                                              in enumerate(zip(batch.bounds, batch.bounds[1:]))]))
            points.append(out.copy())
        walks.append(np.concatenate(points))
    assert walks[0].tobytes() == walks[1].tobytes()
    crowd = Crowd(scenes[1], CrowdConfig(), 0.3, 3.0)
    args = [[crowd._sim], np.array([crowd._agent_row]), None, None, DT, crowd._pedestrian_ids,
            np.array([0, 2]), np.zeros((2, 2)), None, np.empty((2, 2))]
    for tables, key, error, match in [
            ([np.zeros((1, 2, 2))], 0, ValueError, "tables"),  # one pedestrian too few
            ([np.zeros((1, 3, 2))], 1, ValueError, "key"),
            ([np.zeros((1, 3, 2))], -1, ValueError, "key"),
            ((np.zeros((1, 3, 2)),), 0, TypeError, "tables"),
            ([np.zeros((1, 3, 2))[:, ::-1]], 0, TypeError, "tables")]:
        with pytest.raises(error, match=match):
            kernel.walk_crowds(*args, tables, key)
    with pytest.raises(TypeError, match="None with tables"):
        kernel.walk_crowds(*args[:3], np.zeros((1, 2)), *args[4:], [np.zeros((1, 3, 2))], 0)


@requires_crowd_native
def test_the_compiled_walk_rejects_bad_arguments():
    crowd = Crowd(corridor(tuple(walker(s) for s in range(2))), CrowdConfig(), 0.3, 3.0)
    kernel = physics.crowd_kernel()
    agents = np.array([crowd._agent_row], dtype=np.int64)
    ids, bounds = crowd._pedestrian_ids, np.array([0, 2], dtype=np.int64)
    good = [[crowd._sim], agents, np.zeros((1, 4)), np.zeros((1, 2)), DT, ids, bounds,
            np.zeros((2, 2)), np.empty((1, 2)), np.empty((2, 2))]
    cases = [
        (0, ["not a simulator"], TypeError, "pyrvo.RVOSimulator"),
        (0, (crowd._sim,), TypeError, "list"),
        (1, agents.astype(float), TypeError, "agents"),
        (2, np.zeros((1, 3)), ValueError, "robots"),
        (4, 0.0, ValueError, "dt"),
        (4, math.nan, ValueError, "dt"),
        (6, np.array([0, 1], dtype=np.int64), ValueError, "bounds"),
        (7, np.zeros((3, 2)), ValueError, "preferred"),
        (9, np.empty((2, 2))[::-1], TypeError, "out"),
        (1, np.array([[-1, -1, 0]], dtype=np.int64), ValueError, "agent numbers"),
    ]
    before = crowd._sim.get_agent_position(crowd._pedestrians[0]).to_tuple()
    for position, value, error, match in cases:
        arguments = list(good)
        arguments[position] = value
        with pytest.raises(error, match=match):
            kernel.walk_crowds(*arguments)
    assert crowd._sim.get_agent_position(crowd._pedestrians[0]).to_tuple() == before
    with pytest.raises(TypeError, match="10 arguments"):
        kernel.walk_crowds(*good[:9])
    kernel.walk_crowds(*good)  # the good arguments walk
    with pytest.raises(ValueError, match="null"):
        kernel.init_crowd(type(crowd._sim), (0,) * len(kernel.RVO_FUNCTIONS))
