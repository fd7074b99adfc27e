"""Tests of the simulated world (the drive of patent [0092]-[0098], [0103]-[0107]).

The robot is a pymunk body pulled by its wheels through traction-limited joints (pymunk's
``tank.py`` pattern), the person and pedestrians are kinematic bodies on their trajectories.
Every expected number is worked out by hand in the comment next to it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.config import ConfigError, from_mapping
from follow_env.controller.motion import make_kinematics
from follow_env.controller.robot import BaseConfig, HeadConfig, OutlineConfig, RobotConfig
from follow_env.geometry import StaticGeometry, outline_clearance
from follow_env.scenarios import (
    BoxObstacle,
    CircleObstacle,
    Pedestrian,
    PersonSpec,
    PersonTrajectory,
    Scenario,
    WallObstacle,
)
from follow_env.sensors.snapshot import WorldSnapshot
from follow_env.world import (
    CollisionType,
    World,
    WorldConfig,
    substep_count,
    torque_limit,
    traction_arm,
    traction_force,
)
from follow_env.world.drive import WheelDrive
from follow_env.world.obstacles import smallest_feature

DT = 0.05  # control period [s]
MAX_WHEEL = 25.0  # BaseConfig default max_wheel_speed [rad/s]
WALL = WallObstacle(start=(2.0, -3.0), end=(2.0, 3.0), thickness=0.1)  # face at x = 1.95
SCRIPTED = from_mapping(WorldConfig, {"pedestrians": {"model": "scripted"}})
"""Pedestrians on their scripted paths (the ORCA crowd has its own tests: test_crowd.py)."""


def scenario(obstacles=(), pedestrians=(), robot_pose=(0.0, 0.0, 0.0),
             person_waypoints=((0.0, 4.0), (20.0, 4.0)), person_speed=1.0,
             duration=30.0) -> Scenario:
    person = PersonSpec(waypoints=tuple(person_waypoints), speed=person_speed)
    return Scenario(name="test", duration=duration, robot_pose=tuple(robot_pose),
                    person=person, obstacles=tuple(obstacles), pedestrians=tuple(pedestrians))


def world(obstacles=(), robot: RobotConfig | None = None, config: WorldConfig | None = None,
          **kwargs) -> World:
    return World(scenario(obstacles, **kwargs), robot or RobotConfig(), config or WorldConfig())


def run(w: World, setpoints, seconds: float, duration: float = DT) -> list[np.ndarray]:
    """Hold ``setpoints`` for ``seconds``; return the pose after every control step."""
    poses = []
    for _ in range(round(seconds / duration)):
        w.step(np.asarray(setpoints, dtype=float), np.zeros(2), duration)
        poses.append(w.pose)
    return poses


# ------------------------------------------------------------------------------------------
# config and parameters
# ------------------------------------------------------------------------------------------


def test_physics_rate_below_100_is_rejected():
    with pytest.raises(ConfigError, match="physics_rate"):
        WorldConfig(physics_rate=99.0)
    with pytest.raises(ConfigError, match="physics_rate"):
        from_mapping(WorldConfig, {"physics_rate": 50})
    with pytest.raises(ConfigError, match="unknown key"):
        from_mapping(WorldConfig, {"physics_hz": 200})
    assert WorldConfig(physics_rate=100.0).physics_dt == pytest.approx(0.01)
    nested = from_mapping(WorldConfig, {"physics_rate": 400, "wheel_loop": {"kp": 1.5}})
    assert nested.physics_rate == 400.0 and nested.wheel_loop.kp == 1.5
    with pytest.raises(ConfigError, match="max_robot_speed"):
        WorldConfig(max_robot_speed=0.0)
    with pytest.raises(ConfigError, match="physics_rate"):
        world(config=WorldConfig(physics_rate=50.0))
    with pytest.raises(ConfigError, match="agent_key_dt"):
        WorldConfig(agent_key_dt=0.0)


def test_schedule_cuts_the_period_into_steps_and_walker_keys():
    w = world()
    # 100 Hz, one part per step: a 50 ms period is 5 steps of 10 ms, one walker key at its end
    assert w._schedule(0.05) == (5, pytest.approx(0.01), (5,))
    # a key every 20 ms: chords over steps 0-2, 2-4 and the last, shorter one 4-5
    fine = world(config=WorldConfig(agent_key_dt=0.02))
    assert fine._schedule(0.05)[2] == (2, 4, 5)
    # a 0.2 s period (5 Hz control) still puts the walkers on their path every 50 ms
    assert w._schedule(0.2)[2] == (5, 10, 15, 20)


def test_traction_and_torque_limits_by_hand():
    base = BaseConfig()  # friction 0.6, mass 25 kg, track 0.4 m
    # 0.6 * 25 * 9.81 = 147.15 N; arm = 0.4 / 2 = 0.2 m -> 29.43 N m
    assert traction_force(base) == pytest.approx(147.15)
    assert traction_arm(base) == pytest.approx(0.2)
    assert torque_limit(base) == pytest.approx(29.43)
    mecanum = BaseConfig(kind="mecanum")  # hypot(0.18, 0.20) = 0.269072
    assert traction_arm(mecanum) == pytest.approx(0.269072, abs=1e-6)
    assert traction_arm(BaseConfig(kind="omni3")) == pytest.approx(0.20)
    w = world()
    assert w.robot_body.pivot.max_force == pytest.approx(147.15)
    assert w.robot_body.gear.max_force == pytest.approx(29.43)
    assert w.robot_body.pivot.max_bias == 0.0 and w.robot_body.gear.max_bias == 0.0


def test_substep_count_by_hand():
    # robot 3 m/s * 5 ms = 15 mm <= 0.5 * min(0.25, 0.05) = 25 mm; robot + agent closing
    # (3 + 3) * 5 ms = 30 mm <= 0.5 * min(0.25, 0.22) = 110 mm -> 1 part
    assert substep_count(0.005, 3.0, 0.25, 3.0, [0.22], 0.05) == 1
    # a 1 cm wall (half-size 5 mm): 15 mm / (0.5 * 5 mm) = 6 parts
    assert substep_count(0.005, 3.0, 0.25, 3.0, [0.22], 0.005) == 6
    # a fast agent: (3 + 40) * 5 mm = 215 mm / (0.5 * 0.22 = 110 mm) = 1.95 -> 2 parts
    assert substep_count(0.005, 3.0, 0.25, 40.0, [0.22], math.inf) == 2
    # a world with a 5 mm pin at the defaults (100 Hz, robot clamp 2.5 m/s, agents 3 m/s):
    # 2.5 m/s * 10 ms = 25 mm / (0.5 * 5 mm) = 10 parts; agents (2.5 + 3) * 10 ms = 55 mm
    # <= 0.5 * min(0.25, 0.22) = 110 mm
    thin = world([CircleObstacle(center=(2.0, 1.0), radius=0.005)])
    assert thin.n_substeps == 10


def test_smallest_feature_by_hand():
    circles = [(1.0, 2.0, 0.3)]
    boxes = [(0.0, 0.0, 1.0, 0.4, 0.5)]
    walls = [(2.0, -3.0, 2.0, 3.0, 0.1)]
    # min(0.3, 0.4 / 2, 0.1 / 2) = 0.05
    assert smallest_feature(circles, boxes, walls) == pytest.approx(0.05)
    assert smallest_feature([], [], []) == math.inf


# ------------------------------------------------------------------------------------------
# contacts
# ------------------------------------------------------------------------------------------


def test_robot_driven_into_wall_stops_at_it_and_counts_one_collision():
    w = world([WALL])
    poses = run(w, [MAX_WHEEL, MAX_WHEEL], 4.0)
    x = np.array([p[0] for p in poses])
    # the robot (R = 0.25) touches the wall face x = 1.95 at x = 1.70. A contact is found
    # once the shapes overlap, so the robot sinks in by at most one physics step's travel
    # (0.06 m * 25 rad/s = 1.5 m/s * 10 ms = 15 mm), then rests at the collision slop (2 mm)
    assert x.max() <= 1.70 + 0.015
    assert x[-1] == pytest.approx(1.70 + 0.002, abs=0.001)
    assert w.collisions == 1 and w.person_collisions == 0
    assert w.in_contact
    # the wheels still turn at full speed: they slip, the wall holds the base
    assert np.allclose(w.wheel_speeds, MAX_WHEEL, rtol=1e-3)
    assert abs(poses[-1][1]) < 1e-6 and abs(poses[-1][2]) < 1e-6


def test_contact_pushes_back_and_each_new_contact_counts_once():
    w = world([WALL])
    run(w, [MAX_WHEEL, MAX_WHEEL], 3.0)
    assert w.collisions == 1
    run(w, [-MAX_WHEEL, -MAX_WHEEL], 1.0)  # back off
    assert not w.in_contact and w.collisions == 1
    assert w.pose[0] < 1.0
    run(w, [MAX_WHEEL, MAX_WHEEL], 3.0)  # hit it again
    assert w.collisions == 2 and w.in_contact


@pytest.mark.parametrize(("obstacle", "face", "parts"), [
    # a wall 0.1 m thick, face at x = 1.95; 2.5 m/s * 10 ms = 25 mm <= 0.5 * 0.05 -> 1 part
    (WALL, 1.95, 1),
    # a pin of radius 1 cm at x = 2: 25 mm / (0.5 * 10 mm) = 5 parts of 5 mm
    (CircleObstacle(center=(2.0, 0.0), radius=0.01), 1.99, 5),
])
def test_fastest_robot_never_passes_through_an_obstacle(obstacle, face, parts):
    # max_wheel_speed 50 rad/s * 0.06 m = 3 m/s, above the default speed clamp of 2.5 m/s;
    # sample every physics step (10 ms). Sink-in bound: one part's travel, 25 mm / parts.
    robot = RobotConfig(base=BaseConfig(max_wheel_speed=50.0))
    w = world([obstacle], robot=robot)
    assert w.n_substeps == parts
    poses = run(w, [50.0, 50.0], 3.0, duration=0.01)
    assert max(p[0] for p in poses) <= face - 0.25 + 0.025 / parts
    # rests sunk in by the collision slop (2 mm), as in the wall test above
    assert poses[-1][0] == pytest.approx(face - 0.25 + 0.002, abs=0.001)
    assert abs(poses[-1][1]) < 1e-6  # pushed straight, no sideways escape round the pin
    assert w.collisions == 1


def test_rectangle_robot_stops_with_its_front_face():
    robot = RobotConfig(outline=OutlineConfig(shape="rectangle", length=0.55, width=0.45))
    w = world([WALL], robot=robot)
    run(w, [MAX_WHEEL, MAX_WHEEL], 4.0)
    # front face at x + 0.55 / 2 = 1.95 -> x = 1.675
    assert w.pose[0] == pytest.approx(1.675, abs=0.005)
    assert w.collisions == 1


def test_walking_person_pushes_the_robot_and_counts_as_person_collision():
    # the person walks from x = 2 toward -5 at 1 m/s straight through the robot at the origin
    w = world(person_waypoints=((2.0, 0.0), (-5.0, 0.0)))
    run(w, [0.0, 0.0], 3.0)
    assert w.person_collisions == 1 and w.collisions == 0
    assert w.pose[0] < -0.5  # pushed back (the person does not yield)


def test_pedestrian_contact_counts_as_obstacle_collision():
    pedestrian = Pedestrian(waypoints=((2.0, 0.0), (-5.0, 0.0)), speed=1.0, radius=0.25)
    w = world(pedestrians=[pedestrian], config=SCRIPTED)  # walks into the robot
    run(w, [0.0, 0.0], 3.0)
    assert w.collisions == 1 and w.person_collisions == 0


# ------------------------------------------------------------------------------------------
# drive
# ------------------------------------------------------------------------------------------


def test_differential_pure_turn_does_not_drift_sideways():
    w = world()
    poses = run(w, [-10.0, 10.0], 3.0)
    # wz = r (w_R - w_L) / b = 0.06 * 20 / 0.4 = 3 rad/s once the motors settle (tau 0.05 s)
    assert np.hypot(poses[-1][0], poses[-1][1]) < 1e-6
    yaw_rate = (poses[-1][2] - poses[-21][2]) / (20 * DT)
    assert yaw_rate == pytest.approx(3.0, rel=0.02)


def test_differential_arc_has_no_sideways_slip():
    w = world()
    positions = []
    for k in range(120):
        w.step(np.array([10.0, 15.0]), np.zeros(2), DT)
        vx, vy, wz = w.robot_body.twist_world
        x, y, yaw = w.pose
        lateral = -math.sin(yaw) * vx + math.cos(yaw) * vy
        # the velocity follows the mid-step heading, half a step's turn behind the end heading:
        # |lateral| = v sin(wz h / 2) = 0.75 * sin(0.75 * 0.01 / 2) = 2.8125e-3 m/s, no more
        assert abs(lateral) <= 2.8125e-3
        if k >= 20:
            positions.append((x, y))
    # v = r (w_L + w_R) / 2 = 0.06 * 12.5 = 0.75 m/s, wz = 0.06 * 5 / 0.4 = 0.75 rad/s
    assert np.hypot(vx, vy) == pytest.approx(0.75, rel=1e-3)
    assert wz == pytest.approx(0.75, rel=1e-3)
    # no slip: once the motors settle the centre runs on one circle of radius v / wz = 1 m
    p = np.array(positions)
    design = np.column_stack([2.0 * p, np.ones(len(p))])
    (cx, cy, _), *_ = np.linalg.lstsq(design, (p**2).sum(axis=1), rcond=None)
    radii = np.hypot(p[:, 0] - cx, p[:, 1] - cy)
    assert radii.mean() == pytest.approx(1.0, abs=1e-3)
    assert radii.std() < 1e-4


@pytest.mark.parametrize("kind", ["mecanum", "omni3"])
def test_omnidirectional_robot_strafes(kind):
    robot = RobotConfig(base=BaseConfig(kind=kind))
    w = world(robot=robot)
    wheels = make_kinematics(robot.base).inverse(np.array([0.0, 0.5, 0.0]))
    if kind == "mecanum":
        # FL, FR, RL, RR = (-0.5, 0.5, 0.5, -0.5) / 0.06 = (-8.33, 8.33, 8.33, -8.33) rad/s
        assert np.allclose(wheels, np.array([-1.0, 1.0, 1.0, -1.0]) * 0.5 / 0.06)
    poses = run(w, wheels, 2.0)
    # after the wheel loops settle (~0.05 s lost) the base slides left at 0.5 m/s
    assert poses[-1][1] == pytest.approx(0.5 * 1.95, abs=0.03)
    assert abs(poses[-1][0]) < 1e-6 and abs(poses[-1][2]) < 1e-6


def test_speed_clamp_bounds_the_motion():
    w = world(config=WorldConfig(max_robot_speed=0.3))
    poses = run(w, [10.0, 10.0], 1.0, duration=0.005)  # the wheels ask for 0.6 m/s
    steps = np.diff([p[0] for p in poses])
    # one physics step moves at most 0.3 m/s * 5 ms = 1.5 mm
    assert steps.max() <= 0.0015 + 1e-12
    assert np.hypot(*w.robot_body.twist_world[:2]) <= 0.3 + 1e-12


def test_straight_drive_follows_the_wheels_and_measures_path_length():
    w = world()
    reference = WheelDrive(1, 2, w.robot.base, WorldConfig().wheel_loop)
    x_wheels = 0.0
    for _ in range(40):
        w.step(np.array([10.0, 10.0]), np.zeros(2), DT)
        for _ in range(10):  # 200 Hz physics: 10 steps of 5 ms per control period
            x_wheels += 0.06 * reference.step(np.array([[10.0, 10.0]]), 0.005).mean() * 0.005
    # final speed v = r w = 0.06 * 10 = 0.6 m/s
    assert w.robot_body.twist_world[0] == pytest.approx(0.6, rel=1e-3)
    # the base lags the wheel integral only while the wheels spin up faster than traction
    # allows (a <= 0.6 * 9.81 = 5.9 m/s^2): a few millimetres
    assert x_wheels - 0.01 < w.pose[0] <= x_wheels + 1e-9
    assert w.robot_path_length == pytest.approx(w.pose[0], rel=1e-9)
    assert w.t == pytest.approx(2.0)


# ------------------------------------------------------------------------------------------
# person, pedestrians, head
# ------------------------------------------------------------------------------------------


def test_person_follows_its_trajectory_within_1cm():
    spec_points = ((0.0, 3.0), (4.0, 3.0), (4.0, 7.0), (-2.0, 7.0))
    w = world(person_waypoints=spec_points, person_speed=1.2)
    reference = PersonTrajectory(w.scenario.person)
    for _ in range(200):
        w.step(np.zeros(2), np.zeros(2), DT)
        expected, _ = reference.state(w.t + w.person_time_offset)
        assert np.hypot(*(w.snapshot().person_position - expected)) < 0.01
        assert np.hypot(*(np.array(w.person.body.position) - expected)) < 0.01
    assert w.person_path_length > 0.0


def test_head_moves_toward_targets_at_the_rate_limit():
    head = HeadConfig(dof=2, max_rate=2.5, yaw_limits=(-2.0, 2.0))
    w = world(robot=RobotConfig(head=head))
    # reach per period = 2.5 rad/s * 0.05 s = 0.125 rad
    w.step(np.zeros(2), np.array([1.0, 0.3]), DT)
    assert np.allclose(w.head_angles, [0.125, 0.125])
    w.step(np.zeros(2), np.array([1.0, 0.3]), DT)
    w.step(np.zeros(2), np.array([1.0, 0.3]), DT)
    assert np.allclose(w.head_angles, [0.375, 0.3])  # pitch stops at its target
    for _ in range(40):
        w.step(np.zeros(2), np.array([5.0, 0.3]), DT)
    assert w.head_angles[0] == pytest.approx(2.0)  # clipped at the yaw limit
    fixed = world(robot=RobotConfig(head=HeadConfig(dof=1, fixed_pitch=0.1)))
    fixed.step(np.zeros(2), np.array([-1.0, 0.5]), DT)
    assert np.allclose(fixed.head_angles, [-0.125, 0.1])  # no pitch joint


def test_snapshot_carries_the_true_state():
    pedestrian = Pedestrian(waypoints=((5.0, -3.0), (5.0, 3.0)), speed=1.0, radius=0.3)
    w = world([WALL], pedestrians=[pedestrian])
    run(w, [10.0, 12.0], 0.5)
    snap = w.snapshot()
    assert isinstance(snap, WorldSnapshot)
    assert snap.t == pytest.approx(0.5)
    assert np.array_equal(snap.pose, w.pose)
    assert snap.wheel_speeds.shape == (2,) and snap.head_angles.shape == (2,)
    assert snap.dynamic_circles.shape == (1, 3)
    assert snap.dynamic_circles[0, 2] == pytest.approx(0.3)
    assert isinstance(snap.static, StaticGeometry) and len(snap.static.polygons) == 1
    assert snap.person_radius == pytest.approx(w.scenario.person.radius)
    assert snap.robot is w.robot


# ------------------------------------------------------------------------------------------
# faults and determinism
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [
    {"wheels": [math.nan, 1.0]},
    {"wheels": [1.0, math.inf]},
    {"head": [math.nan, 0.0]},
    {"duration": math.inf},
])
def test_non_finite_input_sets_fault_and_freezes_the_state(bad):
    w = world([WALL])
    run(w, [10.0, 10.0], 0.5)
    before = (w.pose, w.t, w.robot_path_length, w.person.x)
    w.step(np.array(bad.get("wheels", [1.0, 1.0])), np.array(bad.get("head", [0.0, 0.0])),
           bad.get("duration", DT))
    assert isinstance(w.fault, str) and "not finite" in w.fault
    for _ in range(3):
        w.step(np.array([10.0, 10.0]), np.zeros(2), DT)  # ignored after the fault
    assert np.array_equal(w.pose, before[0])
    assert (w.t, w.robot_path_length, w.person.x) == before[1:]
    assert np.isfinite(w.snapshot().pose).all()


def test_non_finite_state_during_a_step_sets_fault_and_rolls_back():
    w = world()
    run(w, [10.0, 10.0], 0.5)
    before = (w.pose, w.t)
    good = w.person.trajectory

    class Broken:
        def state(self, t):
            return np.array([math.nan, 0.0]), np.zeros(2)

    w.person.trajectory = Broken()
    w.step(np.array([10.0, 10.0]), np.zeros(2), DT)
    assert "person" in w.fault
    assert np.array_equal(w.pose, before[0]) and w.t == before[1]
    w.person.trajectory = good
    w.step(np.array([10.0, 10.0]), np.zeros(2), DT)
    assert w.t == before[1]


def test_wrong_setpoint_length_raises():
    w = world()
    with pytest.raises(ValueError, match="wheel_setpoints"):
        w.step(np.zeros(3), np.zeros(2), DT)
    with pytest.raises(ValueError, match="duration"):
        w.step(np.zeros(2), np.zeros(2), 0.0)


def test_two_worlds_with_the_same_inputs_are_bit_identical():
    obstacles = (WALL, CircleObstacle(center=(1.0, 1.0), radius=0.3))
    pedestrians = (Pedestrian(waypoints=((1.5, -2.0), (1.5, 2.0)), speed=0.8),)
    worlds = [world(obstacles, pedestrians=pedestrians) for _ in range(2)]
    rng = np.random.default_rng(3)
    for _ in range(80):
        setpoints = rng.uniform(-5.0, MAX_WHEEL, size=2)
        for w in worlds:
            w.step(setpoints, np.zeros(2), DT)
        a, b = worlds
        assert np.array_equal(a.pose, b.pose)
        assert np.array_equal(a.robot_body.twist_world, b.robot_body.twist_world)
    assert worlds[0].collisions == worlds[1].collisions
    worlds[0].reset()
    assert worlds[0].t == 0.0 and np.array_equal(worlds[0].pose, worlds[0].robot_start)


# ------------------------------------------------------------------------------------------
# spawn re-sampling
# ------------------------------------------------------------------------------------------


def test_overlapping_robot_spawn_moves_back_along_heading():
    pillar = CircleObstacle(center=(0.0, 0.0), radius=0.3)
    w = world([pillar], robot_pose=(0.1, 0.0, 0.0))
    # free once the centres are >= 0.3 + 0.25 = 0.55 apart: x <= -0.55, reached after
    # k = (0.1 + 0.55) / 0.05 = 13 steps back (14 if exact touching counts as overlap)
    assert -0.6 - 1e-9 <= w.robot_start[0] <= -0.55 + 1e-9
    assert w.robot_start[1] == 0.0 and w.robot_start[2] == 0.0
    assert np.array_equal(w.pose, w.robot_start)
    # heading 90 deg: back along -y
    turned = world([pillar], robot_pose=(0.0, 0.1, math.pi / 2))
    assert turned.robot_start[1] <= -0.55 + 1e-9 and abs(turned.robot_start[0]) < 1e-9
    run(w, [0.0, 0.0], 0.5)
    assert w.collisions == 0


def test_overlapping_person_spawn_moves_forward_along_path():
    pillar = CircleObstacle(center=(3.0, 0.0), radius=0.3)
    w = world([pillar], person_waypoints=((3.0, 0.0), (10.0, 0.0)))
    # free once the person (r = 0.22) is 0.3 + 0.22 = 0.52 past the pillar centre. The walk
    # starts from rest at accel 0.8 m/s^2 (PersonSpec default): s = 0.4 t^2 -> t = 1.140 s,
    # rounded up to the 0.1 s re-sample step -> 1.2 s, s = 0.4 * 1.44 = 0.576 m
    assert w.person_time_offset == pytest.approx(1.2)
    assert w.person.x == pytest.approx(3.576)


def test_impossible_robot_spawn_raises():
    wall = WallObstacle(start=(-10.0, 0.0), end=(10.0, 0.0), thickness=0.5)
    with pytest.raises(ConfigError, match=r"robot\.pose"):
        world([wall], robot_pose=(0.0, 0.0, math.pi / 2),
              config=WorldConfig(spawn_max_shift=0.1))


def test_walkers_reach_their_trajectory_point_exactly_at_each_key():
    pedestrian = Pedestrian(waypoints=((3.0, -2.0), (3.0, 2.0), (5.0, 2.0)), speed=0.9)
    w = world(pedestrians=[pedestrian], person_waypoints=((0.0, 3.0), (4.0, 3.0), (4.0, 7.0)),
              config=SCRIPTED)
    for _ in range(60):
        w.step(np.zeros(2), np.zeros(2), DT)
        for agent in w._agents:
            expected = agent.position_at(w.t)
            # pymunk integrated the chord velocity over the 5 steps of the period
            assert np.allclose(tuple(agent.body.position), expected, atol=1e-9)
            # the key point from the episode's table is the trajectory's point
            assert np.allclose((agent.x, agent.y), expected, rtol=0.0, atol=1e-12)


def test_key_tables_are_taken_at_the_clocks_own_sums():
    """A key table's period p starts at the clock after p more periods, summed one period at
    a time as the clock sums them, and its keys are the trajectories' points there."""
    pedestrian = Pedestrian(waypoints=((3.0, -2.0), (3.0, 2.0), (5.0, 2.0)), speed=0.9)
    w = world(pedestrians=[pedestrian], person_waypoints=((0.0, 3.0), (4.0, 3.0), (4.0, 7.0)),
              config=SCRIPTED)
    for _ in range(7):
        w.step(np.zeros(2), np.zeros(2), DT)
    w._fill_keys(DT)
    table = w._shared.key_tables[w._row]  # (periods, keys, agents, 2)
    _, h, keys = w._schedule(DT)
    clock = w.t
    for p in range(table.shape[0]):
        times = clock + np.array(keys, dtype=float) * h
        for a, agent in enumerate(w._agents):
            assert table[p, :, a].tobytes() == agent.positions_at(times).tobytes(), (p, a)
        clock += DT


def test_fast_body_accessors_match_the_pymunk_properties():
    w = world([WALL])
    run(w, [12.0, 9.0], 1.0)
    body = w.robot_body
    x, y = body.body.position
    assert body.position() == (x, y, body.body.angle)
    assert body.velocity() == (*body.body.velocity, body.body.angular_velocity)
    assert np.array_equal(w.pose, body.position())


def test_shape_collision_types_and_kinematic_agents():
    w = world(pedestrians=[Pedestrian(waypoints=((5.0, 0.0), (6.0, 0.0)), speed=1.0)])
    types = {shape.collision_type for shape in w.space.shapes}
    assert types == {CollisionType.ROBOT, CollisionType.PERSON, CollisionType.PEDESTRIAN}
    assert w.person.body.body_type == w.person.body.KINEMATIC


@settings(max_examples=15, deadline=None)
@given(st.lists(st.tuples(st.floats(-MAX_WHEEL, MAX_WHEEL), st.floats(-MAX_WHEEL, MAX_WHEEL)),
                min_size=5, max_size=40))
def test_property_robot_never_sinks_into_obstacles(commands):
    obstacles = (WALL, CircleObstacle(center=(1.0, 0.6), radius=0.2),
                 BoxObstacle(center=(0.0, -1.0), size=(1.0, 0.3), angle=0.3))
    w = world(obstacles)
    for left, right in commands:
        w.step(np.array([left, right]), np.zeros(2), DT)
        d, _, _ = outline_clearance(w.robot.outline, w.pose, w.static, np.zeros((0, 3)))
        assert d >= -0.01  # never deeper than slop + solver tolerance
    assert w.fault is None
