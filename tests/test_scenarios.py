"""Scenarios: dataclasses, YAML files, the person's walk,
feasibility, the eight seeded families and the train / validation / test splits.

The person's walk is the stream of person positions ``p`` that module 1001 turns into the
follow set-point (patent [0060]-[0063]); its timing is checked by hand below.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import math
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from follow_env.config import ConfigError
from follow_env.scenarios import (
    FAMILIES,
    SPLITS,
    BoxObstacle,
    CircleObstacle,
    GenerationError,
    Pedestrian,
    PersonSpec,
    PersonTrajectory,
    Scenario,
    WallObstacle,
    check_feasible,
    generate,
    load_scenario,
    sample,
    save_scenario,
    scenario_from_dict,
    scenario_from_yaml,
    scenario_to_yaml,
    seeds_for,
    split_of,
    split_seed,
)
from follow_env.scenarios import families as families_module
from follow_env.scenarios.feasibility import (
    _Clearances,
    _closest,
    clearance_lower_bound,
    gap_lower_bound,
    obstacle_clearance,
    obstacle_gap,
    route_points,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "configs" / "scenarios" / "hall_with_pillars.yaml"
FAMILY_NAMES = ("open", "pillars", "corridor", "doorway", "u_trap", "clutter", "crossing",
                "slalom", "crowd")
ROBOT_CLEAR = 0.25 + 0.1  # robot radius + margin [m]


def _person(*points, **kw) -> PersonSpec:
    return PersonSpec(waypoints=tuple(points), **kw)


def _scenario(person: PersonSpec, obstacles=(), pedestrians=(), duration=30.0) -> Scenario:
    return Scenario(name="t", duration=duration, person=person, obstacles=tuple(obstacles),
                    pedestrians=tuple(pedestrians))


# ------------------------------------------------------------------------------ YAML files
ISSUE_EXAMPLE = """\
version: 1
name: hall_with_pillars
duration: 40.0
robot: {pose: [0.0, 0.0, 0.0]}            # x, y, yaw
person: {waypoints: [[1.5, 0.0], [6.0, 0.0], [9.0, 2.0]], speed: 1.0, height: 1.6}
obstacles:
  - {type: circle, center: [3.0, 0.3], radius: 0.35}
  - {type: box, center: [5.0, -1.0], size: [1.0, 0.6], angle: 0.0}
  - {type: wall, start: [0.0, 2.0], end: [10.0, 2.0], thickness: 0.1}
  - {type: pedestrian, waypoints: [[7.0, -3.0], [7.0, 3.0]], speed: 0.8, radius: 0.25}
"""


def test_shipped_example_is_the_issue_example_made_feasible():
    """configs/scenarios/hall_with_pillars.yaml: the issue's layout, moved clear of the path."""
    sc = load_scenario(EXAMPLE)
    assert sc.name == "hall_with_pillars" and sc.person.waypoints[-1] == (9.0, 1.4)
    assert sc.obstacles[0] == CircleObstacle(center=(3.0, 0.75), radius=0.35)
    assert check_feasible(sc)
    assert not check_feasible(scenario_from_yaml(ISSUE_EXAMPLE))


def test_issue_example_loads(tmp_path):
    """The example of the scenario format, verbatim, loads as written with ``check=False``;
    it is infeasible, so a plain load refuses it."""
    path = tmp_path / "issue.yaml"
    path.write_text(ISSUE_EXAMPLE)
    with pytest.raises(ConfigError, match=r"issue\.yaml: infeasible: "):
        load_scenario(path)
    sc = load_scenario(path, check=False)
    assert sc.version == 1 and sc.name == "hall_with_pillars" and sc.duration == 40.0
    assert sc.robot_pose == (0.0, 0.0, 0.0)
    assert sc.person.waypoints == ((1.5, 0.0), (6.0, 0.0), (9.0, 2.0))
    assert sc.person.speed == 1.0 and sc.person.height == 1.6
    assert sc.person.torso_height == pytest.approx(0.88)  # 0.55 * 1.6
    assert sc.obstacles == (
        CircleObstacle(center=(3.0, 0.3), radius=0.35),
        BoxObstacle(center=(5.0, -1.0), size=(1.0, 0.6), angle=0.0),
        WallObstacle(start=(0.0, 2.0), end=(10.0, 2.0), thickness=0.1),
    )
    assert sc.pedestrians == (Pedestrian(waypoints=((7.0, -3.0), (7.0, 3.0)), speed=0.8,
                                         radius=0.25),)
    assert sc.family == "custom" and sc.seed is None


def _full_custom() -> Scenario:
    """Every optional field away from its default."""
    person = PersonSpec(waypoints=((1.0, 0.5), (4.0, 0.5), (6.0, 2.0)), speed=0.9, height=1.75,
                        radius=0.2, pauses=((1, 2.5),), segment_speeds=(1.1, 0.7),
                        turn_radius=0.5, turn_slowdown=0.2, lateral_accel=0.8, accel=0.6)
    return Scenario(name="custom", duration=33.5, robot_pose=(0.1, -0.2, 0.3), person=person,
                    obstacles=(CircleObstacle((3.0, 2.0), 0.3),
                               BoxObstacle((5.0, -1.0), (0.4, 0.7), 0.25),
                               WallObstacle((0.0, 3.0), (8.0, 3.0), 0.2)),
                    pedestrians=(Pedestrian(((7.0, -2.0), (7.0, 2.0), (9.0, 0.0)), 0.7,
                                            radius=0.3, loop=True, delay=1.5),),
                    family="custom", seed=None)


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_yaml_round_trip_generated(family, tmp_path):
    sc = generate(family, 11, 0.8)
    path = tmp_path / f"{family}.yaml"
    save_scenario(sc, path)
    assert load_scenario(path) == sc
    assert scenario_from_yaml(scenario_to_yaml(sc)) == sc


def test_yaml_round_trip_every_field(tmp_path):
    sc = _full_custom()
    save_scenario(sc, tmp_path / "sub" / "custom.yaml")
    back = load_scenario(tmp_path / "sub" / "custom.yaml", check=False)  # a format test
    assert back == sc
    assert back.pedestrians[0].loop and back.pedestrians[0].delay == 1.5


def test_scenarios_and_trajectories_pickle():
    sc = generate("crossing", 2, 0.9)
    assert pickle.loads(pickle.dumps(sc)) == sc and copy.deepcopy(sc) == sc
    tr = sc.pedestrian_trajectories()[0]
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(tr)).position(4.2), tr.position(4.2))


def test_a_walker_spec_builds_its_trajectory_once():
    """Generator, feasibility check and worlds share one trajectory per walker spec; equal
    specs stay equal, and a pickle carries the fields only (the copy builds its own)."""
    sc = generate("crowd", 5, 0.7)
    person = sc.person_trajectory()
    assert sc.person_trajectory() is person is sc.person.trajectory()
    walkers = sc.pedestrian_trajectories()
    assert [w is v for w, v in zip(walkers, sc.pedestrian_trajectories())] == [True] * len(walkers)
    fresh = PersonTrajectory(sc.person)  # what the cached one must equal
    times = np.linspace(0.0, sc.duration, 57)
    np.testing.assert_array_equal(person.positions(times), fresh.positions(times))
    back = pickle.loads(pickle.dumps(sc))
    assert back == sc and hash(back) == hash(sc)
    assert "_trajectory" not in back.person.__dict__
    np.testing.assert_array_equal(back.person_trajectory().positions(times),
                                  fresh.positions(times))
    assert "_trajectory" not in dataclasses.replace(sc.person, speed=1.1).__dict__


def test_scenario_normalises_points():
    """Lists, tuples and numpy arrays give equal (hashable) scenarios."""
    a = _scenario(_person([0, 0], [5, 0]), [CircleObstacle(np.array([1.0, 2.0]), 1)])
    b = _scenario(_person((0.0, 0.0), (5.0, 0.0)), (CircleObstacle((1.0, 2.0), 1.0),))
    assert a == b and hash(a) == hash(b)
    assert type(a.obstacles[0].center[0]) is float


def _example_dict() -> dict:
    return {
        "version": 1, "name": "x", "duration": 30.0, "robot": {"pose": [0.0, 0.0, 0.0]},
        "person": {"waypoints": [[1.5, 0.0], [6.0, 0.0]], "speed": 1.0, "height": 1.6},
        "obstacles": [
            {"type": "circle", "center": [3.0, 1.3], "radius": 0.35},
            {"type": "box", "center": [5.0, -1.0], "size": [1.0, 0.6], "angle": 0.0},
            {"type": "circle", "center": [4.0, 2.0], "radius": 0.2},
        ],
    }


def _edit(path: tuple, value):
    data = _example_dict()
    target = data
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return data


BAD = [
    (("obstacles", 2, "radius"), -1, r"^obstacles\[2\]\.radius: must be > 0, got -1$"),
    (("obstacles", 0, "colour"), "red",
     r"^obstacles\[0\]: unknown key 'colour'; allowed keys are \['center', 'radius', 'type'\]$"),
    (("obstacles", 1, "type"), "cone",
     r"^obstacles\[1\]\.type: unknown value 'cone'; choose from "
     r"\['box', 'circle', 'pedestrian', 'wall'\]$"),
    (("obstacles", 1, "type"), KeyError, r"^obstacles\[1\]\.type: required; choose from"),
    (("obstacles", 0, "radius"), KeyError, r"^obstacles\[0\]\.radius: required$"),
    (("obstacles", 1, "size"), [1.0, 0.6, 2.0], r"^obstacles\[1\]\.size: expected 2 values"),
    (("obstacles", 1, "size"), [1.0, 0.0], r"^obstacles\[1\]\.size: must be > 0"),
    (("obstacles", 2), {"type": "wall", "start": [0, 2], "end": [9, 2], "thickness": 0.05},
     r"^obstacles\[2\]\.thickness: must be >= 0\.1"),
    (("obstacles", 2), {"type": "wall", "start": [0, 2], "end": [0, 2]},
     r"^obstacles\[2\]\.end: must differ from start"),
    (("obstacles", 2), {"type": "pedestrian", "waypoints": [[7, -3], [7, 3]], "speed": 0.0},
     r"^obstacles\[2\]\.speed: must be > 0 \[m/s\], got 0$"),
    (("obstacles", 2, "center"), [1.0, float("nan")],
     r"^obstacles\[2\]\.center\[1\]: must be finite"),
    (("person", "waypoints"), KeyError, r"^person\.waypoints: required$"),
    (("person", "waypoints"), [[1.0, 0.0]], r"^person\.waypoints: needs at least 2 points"),
    (("person", "waypoints"), [[1.0, 0.0], [1.0, 0.0]],
     r"^person\.waypoints\[1\]: must differ from the previous waypoint"),
    (("person", "pauses"), [[5, 1.0]],
     r"^person\.pauses\[0\]\[0\]: waypoint index must be an integer in \[0, 1\]"),
    (("person", "segment_speeds"), [1.0, 1.0],
     r"^person\.segment_speeds: needs one factor per segment \(1\) or none, got 2$"),
    (("person", "walk"), True, r"^person: unknown key 'walk'; allowed keys are \['accel', "),
    (("robot", "pose"), [0.0, 0.0], r"^robot\.pose: expected 3 values, got 2$"),
    (("version",), 2, r"^version: unsupported scenario version 2"),
    (("duration",), "long", r"^duration: expected a number, got 'long'$"),
    (("duration",), -5.0, r"^duration: must be > 0 \[s\], got -5$"),
    (("speed",), 1.0, r"^speed: unknown key; allowed keys are \['difficulty', 'duration'"),
    (("obstacles",), {"type": "circle"}, r"^obstacles: expected a list, got dict$"),
]


@pytest.mark.parametrize(("path", "value", "message"), BAD)
def test_bad_files_name_entry_and_field(path, value, message):
    with pytest.raises(ConfigError, match=message):
        scenario_from_dict(_edit(path, value))


def test_bad_file_error_names_the_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(EXAMPLE.read_text().replace("radius: 0.35", "radius: -1"))
    with pytest.raises(ConfigError, match=r"bad\.yaml: obstacles\[0\]\.radius: must be > 0, "
                                          r"got -1$"):
        load_scenario(path)
    path.write_text("version: 1\nname: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scenario(path)
    with pytest.raises(FileNotFoundError):
        load_scenario(tmp_path / "missing.yaml")


def test_static_geometry_matches_the_obstacles():
    """Scenario.static_geometry() hands the obstacles to follow_env.geometry unchanged."""
    pytest.importorskip("follow_env.geometry")
    sc = load_scenario(EXAMPLE)
    static = sc.static_geometry()
    np.testing.assert_allclose(static.circles, [[3.0, 0.75, 0.35]])
    assert len(static.polygons) == 2
    # the wall (0, 2)-(10, 2), 0.1 thick: x in [0, 10], y in [1.95, 2.05]
    wall = static.polygons[1]
    np.testing.assert_allclose(sorted(map(tuple, wall)),
                               [(0, 1.95), (0, 2.05), (10, 1.95), (10, 2.05)], atol=1e-12)
    for ours, theirs in zip(sc.obstacles[1:], static.polygons):
        np.testing.assert_allclose(sorted(map(tuple, ours.corners())),
                                   sorted(map(tuple, theirs)), atol=1e-12)


# ----------------------------------------------------------------------- person trajectory
def test_trajectory_straight_by_hand():
    """1 m/s cruise, 1 m/s^2 accel, (0, 0) -> (10, 0): accelerate 1 s over 0.5 m, cruise 9 m in
    9 s, brake 1 s over 0.5 m: walk_time = 11 s."""
    tr = PersonTrajectory(_person((0, 0), (10, 0), speed=1.0, accel=1.0))
    assert tr.length == pytest.approx(10.0) and tr.walk_time == pytest.approx(11.0)
    pos, vel = tr.state(2.0)  # 0.5 m in the first second, then 1 m: x = 1.5
    np.testing.assert_allclose(pos, [1.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(vel, [1.0, 0.0], atol=1e-12)
    pos, vel = tr.state(0.5)  # 0.5 * 1 * 0.5^2 = 0.125 m, v = 0.5 m/s
    np.testing.assert_allclose(pos, [0.125, 0.0], atol=1e-12)
    np.testing.assert_allclose(vel, [0.5, 0.0], atol=1e-12)
    pos, vel = tr.state(10.5)  # 0.5 s into braking: 9.5 + 1 * 0.5 - 0.5 * 0.25 = 9.875
    np.testing.assert_allclose(pos, [9.875, 0.0], atol=1e-12)
    np.testing.assert_allclose(vel, [0.5, 0.0], atol=1e-12)
    for t in (11.0, 20.0):  # then it stands at the end
        pos, vel = tr.state(t)
        np.testing.assert_allclose(pos, [10.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(vel, [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(tr.state(-1.0)[0], [0.0, 0.0])
    assert tr.time_at(1.5) == pytest.approx(2.0)


def test_trajectory_pause_holds_position():
    """(0,0) -> (4,0) -> (4,3), pause 2 s at waypoint 1: arrive at 1 + 3 + 1 = 5 s, stand
    until 7 s, then accelerate north: at 7.5 s y = 0.5 * 1 * 0.5^2 = 0.125 m."""
    tr = PersonTrajectory(_person((0, 0), (4, 0), (4, 3), speed=1.0, accel=1.0,
                                  pauses=((1, 2.0),)))
    for t in (5.0, 5.7, 6.3, 7.0):
        pos, vel = tr.state(t)
        np.testing.assert_allclose(pos, [4.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(vel, [0.0, 0.0], atol=1e-12)
    pos, vel = tr.state(7.5)
    np.testing.assert_allclose(pos, [4.0, 0.125], atol=1e-12)
    np.testing.assert_allclose(vel, [0.0, 0.5], atol=1e-12)
    # a stop corner is not rounded: length 4 + 3; the 3 m leg takes 1 s up (0.5 m), 2 s
    # cruising (2 m), 1 s down (0.5 m): walk_time = 5 + 2 + 4 = 11 s
    assert tr.length == pytest.approx(7.0) and tr.walk_time == pytest.approx(11.0)


def test_trajectory_slows_in_a_corner():
    """(0,0) -> (10,0) -> (10,10), turn radius 1: the arc starts at x = 10 - 1*tan(45°) = 9,
    centre (9, 1); its cap is min(1 * (1 - 0.4 * 0.5), sqrt(0.25 * 1)) = 0.5 m/s."""
    tr = PersonTrajectory(_person((0, 0), (10, 0), (10, 10), speed=1.0, turn_radius=1.0,
                                  turn_slowdown=0.4, lateral_accel=0.25, accel=1.0))
    assert tr.length == pytest.approx(9.0 + math.pi / 2 + 9.0)  # 9 + quarter circle + 9
    s_mid = 9.0 + math.pi / 4
    point, tangent = tr.point_at(s_mid)  # 45° round the arc: (9 + cos(-45°), 1 + sin(-45°))
    np.testing.assert_allclose(point, [9.0 + math.sqrt(0.5), 1.0 - math.sqrt(0.5)])
    np.testing.assert_allclose(tangent, [math.sqrt(0.5), math.sqrt(0.5)])
    _, vel = tr.state(tr.time_at(s_mid))
    np.testing.assert_allclose(vel, 0.5 * tangent, atol=1e-9)


def test_trajectory_segment_speed_change():
    """Segment factors (1, 0.5) on a straight line: cruise 1 m/s, then 0.5 m/s."""
    tr = PersonTrajectory(_person((0, 0), (10, 0), (20, 0), speed=1.0, accel=1.0,
                                  segment_speeds=(1.0, 0.5)))
    _, vel = tr.state(tr.time_at(5.0))
    np.testing.assert_allclose(vel, [1.0, 0.0], atol=1e-9)
    _, vel = tr.state(tr.time_at(15.0))
    np.testing.assert_allclose(vel, [0.5, 0.0], atol=1e-9)
    # braking from 1 to 0.5 m/s at 1 m/s^2 ends exactly at the junction x = 10
    _, vel = tr.state(tr.time_at(10.0 - (1.0 - 0.25) / 2.0))  # 0.375 m before it
    np.testing.assert_allclose(vel, [1.0, 0.0], atol=1e-9)


def test_pedestrian_ping_pong_and_loop_by_hand():
    """Pedestrians accelerate at 1 m/s^2: a 4 m leg at 1 m/s takes 1 + 3 + 1 = 5 s."""
    ped = PersonTrajectory(Pedestrian(((0.0, 0.0), (4.0, 0.0)), speed=1.0, delay=1.0))
    assert ped.walk_time == pytest.approx(10.0)  # there and back
    np.testing.assert_allclose(ped.position(0.5), [0.0, 0.0])  # still waiting
    np.testing.assert_allclose(ped.position(1.0 + 2.0), [1.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(ped.position(1.0 + 5.0), [4.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ped.position(1.0 + 7.0), [2.5, 0.0], atol=1e-12)  # 4 - 1.5
    np.testing.assert_allclose(ped.velocity(1.0 + 7.0), [-1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ped.position(1.0 + 12.0), [1.5, 0.0], atol=1e-12)  # repeats
    loop = PersonTrajectory(Pedestrian(((0, 0), (3, 0), (3, 3), (0, 3)), speed=1.0, loop=True))
    np.testing.assert_allclose(loop.position(loop.walk_time), [0.0, 0.0], atol=1e-12)
    # half way round the square is the middle of the arc rounding (3, 3): turn radius 0.5,
    # centre (2.5, 2.5), at 45°: 2.5 + 0.5 * sqrt(1/2)
    np.testing.assert_allclose(loop.position(0.5 * loop.walk_time),
                               [2.5 + 0.5 * math.sqrt(0.5)] * 2, atol=1e-9)


def _state_by_hand(tr: PersonTrajectory, t: float) -> tuple[float, float, float, float]:
    """``(x, y, vx, vy)`` of ``tr`` at world time ``t`` [s] point by point in plain floats:
    the walk's phase by bisection, the trapezoid's closed form, then the line or arc."""
    import bisect

    from follow_env.scenarios.trajectory import _Arc

    walk = tr._walk
    tau = t
    if tr.cyclic:
        tau = t - tr.spec.delay
        tau = 0.0 if tau <= 0.0 else math.fmod(tau, tr.walk_time)
    tl = walk.timeline
    last = walk.pieces[-1]
    if tau >= tl.end:
        k, local, v = len(walk.pieces) - 1, last.length, 0.0
    else:
        i = max(bisect.bisect_right(tl.t0, tau) - 1, 0)
        dt = min(max(tau - tl.t0[i], 0.0), tl.dur[i])
        v = max(tl.v0[i] + tl.acc[i] * dt, 0.0)
        s = tl.s0[i] + tl.v0[i] * dt + 0.5 * tl.acc[i] * dt * dt
        k = tl.piece[i]
        local = min(max(s - walk.piece_s0[k], 0.0), walk.pieces[k].length)
    piece = walk.pieces[k]
    if isinstance(piece, _Arc):
        alpha = piece.alpha0 + piece.sign * local / piece.radius
        c, sn = math.cos(alpha), math.sin(alpha)
        x, y = piece.cx + piece.radius * c, piece.cy + piece.radius * sn
        tx, ty = -piece.sign * sn, piece.sign * c
    else:
        x, y, tx, ty = piece.x0 + piece.ux * local, piece.y0 + piece.uy * local, piece.ux, piece.uy
    return x, y, v * tx, v * ty


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_vectorised_positions_are_the_per_point_values(family):
    """For the person and up to four pedestrians of each family (two seeds), over the whole
    scenario and beyond: ``positions`` / ``states`` give exactly ``point`` / ``state`` of each
    time, and agree with the plain-float formulas to 1e-12 m (m/s)."""
    for seed in (0, 1):
        sc = generate(family, seed, 0.5)
        for tr in (sc.person_trajectory(), *sc.pedestrian_trajectories()[:4]):
            times = np.concatenate([np.linspace(-0.5, sc.duration + 2.0, 1501),
                                    [0.0, tr.walk_time, tr.walk_time + 1e-9, 1e-300]])
            positions = tr.positions(times)
            pos, vel = tr.states(times)
            assert positions.shape == (times.size, 2)
            np.testing.assert_array_equal(positions, pos)
            np.testing.assert_array_equal(positions, [tr.point(t) for t in times])
            for t, p, v in zip(times[::11], pos[::11], vel[::11]):
                one = tr.state(t)
                assert one[0].tolist() == p.tolist() and one[1].tolist() == v.tolist()
            hand = np.array([_state_by_hand(tr, float(t)) for t in times])
            np.testing.assert_allclose(pos, hand[:, :2], rtol=0.0, atol=1e-12)
            np.testing.assert_allclose(vel, hand[:, 2:], rtol=0.0, atol=1e-12)
            path = tr.path(0.1)  # the vectorised point_at
            s = np.linspace(0.0, tr.length, len(path))
            np.testing.assert_array_equal(path, [tr.point_at(v)[0] for v in s])
    assert tr.positions(np.zeros(0)).shape == (0, 2)


points = st.lists(st.tuples(st.floats(-8, 8), st.floats(-8, 8)), min_size=2, max_size=6)


@settings(max_examples=40, deadline=None)
@given(points, st.floats(0.3, 1.5), st.floats(0.0, 1.5), st.floats(0.0, 0.9),
       st.floats(0.3, 2.0), st.floats(0.3, 2.0), st.booleans())
def test_trajectory_position_and_velocity_are_continuous(pts, speed, turn_radius, slowdown,
                                                         lateral, accel, pause):
    """|v(t+h) - v(t)| <= h * sqrt(accel^2 + lateral^2) and (p(t+h) - p(t)) / h ~ v."""
    spaced = [pts[0]]
    for p in pts[1:]:
        if math.dist(p, spaced[-1]) > 0.2:
            spaced.append(p)
    if len(spaced) < 2:
        return
    spec = PersonSpec(waypoints=tuple(spaced), speed=speed, turn_radius=turn_radius,
                      turn_slowdown=slowdown, lateral_accel=lateral, accel=accel,
                      pauses=((len(spaced) // 2, 0.7),) if pause else ())
    tr = PersonTrajectory(spec)
    h = 1e-3
    ts = np.arange(0.0, tr.walk_time + 0.5, h)
    pos, vel = tr.states(ts)
    for t, p, v in zip(ts[::97], pos[::97], vel[::97]):  # the same values one by one
        one = tr.state(t)
        assert one[0].tolist() == p.tolist() and one[1].tolist() == v.tolist()
    a_max = math.hypot(accel, lateral)
    assert np.linalg.norm(np.diff(vel, axis=0), axis=1).max() <= a_max * h * (1 + 1e-6) + 1e-9
    mid_v = 0.5 * (vel[1:] + vel[:-1])
    assert np.abs(np.diff(pos, axis=0) / h - mid_v).max() <= a_max * h
    np.testing.assert_allclose(pos[0], spaced[0], atol=1e-12)
    np.testing.assert_allclose(pos[-1], spaced[-1], atol=1e-9)
    assert np.linalg.norm(vel[-1]) == 0.0


# ------------------------------------------------------------------------------ feasibility
def test_feasible_door_by_hand():
    """A door 0.72 m wide, the person through its middle: clearance 0.36 m >= 0.35 m each side
    and gap 0.72 m > 2 * 0.35 m: feasible. 0.6 m wide: clearance 0.3 m, infeasible."""
    def door(gap):
        return (WallObstacle((5.0, 0.5 * gap), (5.0, 4.0), 0.1),
                WallObstacle((5.0, -0.5 * gap), (5.0, -4.0), 0.1))
    person = _person((2.0, 0.0), (9.0, 0.0))
    ok = check_feasible(_scenario(person, door(0.72)))
    assert ok and ok.problems == ()
    assert ok.route_clearance == pytest.approx(0.36) and ok.narrowest_gap == pytest.approx(0.72)
    bad = check_feasible(_scenario(person, door(0.6)))
    assert not bad
    assert any("robot route passes 0.3 m from obstacles[0]" in p for p in bad.problems)
    assert any("gap between obstacles[0] and obstacles[1] is 0.6 m" in p for p in bad.problems)


def test_feasible_person_path_and_start():
    person = _person((2.0, 0.0), (9.0, 0.0))
    through = check_feasible(_scenario(person, [CircleObstacle((5.0, 0.1), 0.3)]))
    assert not through and through.person_clearance == 0.0
    assert "the person's path passes 0 m from obstacles[0]" in through.problems[0]
    on_robot = check_feasible(_scenario(person, [CircleObstacle((0.0, -0.5), 0.2)]))
    assert any("robot's start disc passes 0.3 m" in p for p in on_robot.problems)
    close = check_feasible(_scenario(_person((0.5, 0.0), (9.0, 0.0))))
    assert any("person starts 0.5 m from the robot" in p for p in close.problems)


def test_slits_beside_the_route():
    """Two pillars 0.9 m apart centre to centre, radius 0.2: a 0.5 m slit (< 0.7 m) 1 m beside
    the route is rejected; touching pillars (gap 0) form one obstacle and pass."""
    person = _person((2.0, 0.0), (9.0, 0.0))
    slit = check_feasible(_scenario(person, [CircleObstacle((5.0, 1.0), 0.2),
                                             CircleObstacle((5.0, 1.9), 0.2)]))
    assert slit.problems == ("gap between obstacles[0] and obstacles[1] is 0.5 m; the robot "
                             "needs > 0.7 m",)
    touching = check_feasible(_scenario(person, [CircleObstacle((5.0, 1.0), 0.2),
                                                 CircleObstacle((5.0, 1.4), 0.2)]))
    assert touching.ok
    far = check_feasible(_scenario(person, [CircleObstacle((5.0, 3.0), 0.2),
                                            CircleObstacle((5.0, 3.9), 0.2)]))
    assert far.ok  # 2.8 m from the route: outside the 1.5 m corridor


def test_pedestrian_hitting_the_person_is_infeasible():
    """The person covers the 3 m to x = 5 in 1 s (0.5 m) + 2.5 s = 3.5 s; a pedestrian that
    needs 1 s (0.5 m) + 1.5 s = 2.5 s for its 2 m to (5, 0) and waits 1 s gets there at the
    same time and hits the person."""
    person = _person((2.0, 0.0), (12.0, 0.0), speed=1.0, accel=1.0)
    ped = Pedestrian(((5.0, -2.0), (5.0, 4.0)), speed=1.0, delay=1.0)
    report = check_feasible(_scenario(person, pedestrians=[ped]))
    assert report.problems == ("pedestrians[0] comes within 0 m of the person at t = 3.50 s; "
                               "needs >= 0.57 m",)  # radii 0.22 + 0.25 + margin 0.1
    later = Pedestrian(((5.0, -2.0), (5.0, 4.0)), speed=1.0, delay=4.0)
    assert check_feasible(_scenario(person, pedestrians=[later]))


def test_obstacle_gaps_by_hand():
    a = BoxObstacle((0.0, 0.0), (2.0, 2.0))  # x, y in [-1, 1]
    assert obstacle_gap(a, BoxObstacle((3.0, 0.0), (2.0, 2.0))) == pytest.approx(1.0)
    assert obstacle_gap(a, BoxObstacle((1.5, 0.5), (2.0, 2.0))) == 0.0  # overlap
    # a 45° square of half-diagonal sqrt(2) centred at (3, 0): nearest corner at x = 3 - sqrt 2
    rotated = BoxObstacle((3.0, 0.0), (2.0, 2.0), math.pi / 4)
    assert obstacle_gap(a, rotated) == pytest.approx(2.0 - math.sqrt(2.0))
    assert obstacle_gap(a, CircleObstacle((2.0, 2.0), 0.5)) == pytest.approx(math.sqrt(2) - 0.5)
    wall = WallObstacle((-1.0, 3.0), (1.0, 3.0), 0.2)  # y in [2.9, 3.1]
    assert obstacle_gap(a, wall) == pytest.approx(1.9)
    d = obstacle_clearance(np.array([[0.0, 0.0], [0.0, 2.5], [3.0, 3.0]]), [a, wall])
    np.testing.assert_allclose(d, [[0.0, 2.9], [1.5, 0.4], [math.hypot(2, 2), 2.0]])


def test_lower_bounds_by_hand():
    """Gaps: the bounding circles' distance, and where that falls short of ``need`` the
    smaller bounding circle against the larger obstacle's rectangle; clearances: a box's and
    a wall's own rectangle; all less 1e-9 m for rounding."""
    a = BoxObstacle((0.0, 0.0), (2.0, 2.0))  # circle of radius sqrt(2) round the origin
    far = CircleObstacle((5.0, 0.0), 1.0)
    circles = 5.0 - math.sqrt(2.0) - 1.0 - 1e-9
    assert gap_lower_bound(a, far, need=2.0) == pytest.approx(circles, abs=1e-12)
    # below need: far's circle against a's square, 4 m from its centre
    assert gap_lower_bound(a, far, need=3.0) == pytest.approx(3.0 - 1e-9, abs=1e-12)
    assert gap_lower_bound(far, a) == gap_lower_bound(a, far) == pytest.approx(3.0 - 1e-9,
                                                                               abs=1e-12)
    assert gap_lower_bound(a, far) < obstacle_gap(a, far) == pytest.approx(3.0)
    long_wall = WallObstacle((-5.0, 0.0), (5.0, 0.0), 0.2)  # y in [-0.1, 0.1]
    post = CircleObstacle((0.0, 2.0), 0.5)
    assert gap_lower_bound(long_wall, post, need=-math.inf) < 0.0  # the wall's circle: 5 m
    assert gap_lower_bound(long_wall, post) == pytest.approx(1.4 - 1e-9, abs=1e-12)
    assert obstacle_gap(long_wall, post) == pytest.approx(1.4)
    wall = WallObstacle((-1.0, 3.0), (1.0, 3.0), 0.2)  # y in [2.9, 3.1], x in [-1, 1]
    points = np.array([[0.0, 5.0], [3.0, 3.0]])
    assert clearance_lower_bound(points, wall) == pytest.approx(1.9, abs=1e-8)
    assert clearance_lower_bound(np.array([[0.5, 0.5]]), a) == pytest.approx(0.0, abs=1e-8)
    assert clearance_lower_bound(points, far) == pytest.approx(math.hypot(2, 3) - 1, abs=1e-8)


_coordinate = st.floats(-20.0, 20.0)
_size = st.floats(0.05, 6.0)
_obstacle = st.one_of(
    st.builds(CircleObstacle, st.tuples(_coordinate, _coordinate), _size),
    st.builds(BoxObstacle, st.tuples(_coordinate, _coordinate), st.tuples(_size, _size),
              st.floats(-7.0, 7.0)),
    st.tuples(_coordinate, _coordinate, st.floats(-8.0, 8.0), st.floats(-8.0, 8.0),
              st.floats(0.1, 0.5)).filter(lambda w: math.hypot(w[2], w[3]) > 0.1).map(
        lambda w: WallObstacle((w[0], w[1]), (w[0] + w[2], w[1] + w[3]), w[4])),
)


@settings(max_examples=300, deadline=None)
@given(a=_obstacle, b=_obstacle, points=st.lists(st.tuples(_coordinate, _coordinate),
                                                 min_size=1, max_size=8))
def test_lower_bounds_never_exceed_the_exact_distances(a, b, points):
    points = np.array(points)
    assert gap_lower_bound(a, b) <= obstacle_gap(a, b)
    assert gap_lower_bound(a, b, need=-math.inf) <= gap_lower_bound(a, b)  # the cheap one
    assert clearance_lower_bound(points, a) <= obstacle_clearance(points, [a]).min()


@settings(max_examples=100, deadline=None)
@given(obstacles=st.lists(_obstacle, min_size=1, max_size=6),
       points=st.lists(st.tuples(_coordinate, _coordinate), min_size=1, max_size=30),
       corridor=st.floats(0.0, 5.0))
def test_the_lazy_clearance_table_answers_as_the_full_table(obstacles, points, corridor):
    """The closest entry (value, obstacle, point) and the obstacles near the points are
    those of the full ``obstacle_clearance`` table, bit for bit."""
    points = np.array(points)
    full = obstacle_clearance(points, obstacles)
    least, j, where = _Clearances(points, obstacles).closest()
    expected = _closest(full, points)
    assert (least, j, where.tolist()) == (expected[0], expected[1], expected[2].tolist())
    assert _Clearances(points, obstacles).near(corridor) == \
        (full.min(axis=0) <= corridor).tolist()


def test_generated_scenarios_are_pinned():
    """What the families generate, and what the feasibility check reports on them, for a few
    seeds per family: the splits, the README's results and the tuners' episodes rely on the
    same seed giving the same scenario. Re-pin only for a deliberate change of the
    generator, and say why."""
    digest = hashlib.sha256()
    for family in sorted(FAMILY_NAMES):
        for seed in (0, 7, 123):
            for difficulty in (0.2, 0.9):
                scenario = generate(family, seed, difficulty)
                digest.update(repr(scenario).encode())
                digest.update(repr(check_feasible(scenario)).encode())
    assert digest.hexdigest() == \
        "3713ab74cdfe1b9c223caff4907d5f617ccf4313a6768c868ebaa1ffafe5dc6d"


# --------------------------------------------------------------------------------- families
def test_registry_and_bad_arguments():
    assert tuple(FAMILIES) == FAMILY_NAMES
    with pytest.raises(ConfigError, match=r"^family: unknown value 'maze'; choose from "
                                          r"\['clutter', 'corridor', 'crossing', 'crowd', "
                                          r"'doorway'"):
        generate("maze", 0, 0.5)
    with pytest.raises(ConfigError, match=r"^difficulty: must be in \[0, 1\], got 1.5"):
        generate("open", 0, 1.5)
    with pytest.raises(ConfigError, match=r"^seed: must be an integer >= 0"):
        generate("open", -1, 0.5)


def _near_route(sc: Scenario) -> float:
    route = route_points(sc.robot_pose, sc.person_trajectory(), 0.1)
    return float(obstacle_clearance(route, sc.obstacles).min())


def _check_generated(family: str, seed: int, difficulty: float) -> None:
    sc = generate(family, seed, difficulty)
    report = check_feasible(sc)
    assert report.ok, report.problems
    assert (sc.family, sc.seed, sc.difficulty) == (family, seed, difficulty)
    assert sc.robot_pose == (0.0, 0.0, 0.0)
    x, y = sc.person.waypoints[0]
    assert 1.5 <= x <= 2.5 and y == 0.0
    tr = sc.person_trajectory()
    assert 8.0 <= tr.length <= 18.0
    assert 25.0 <= sc.duration <= 45.0 and tr.walk_time <= sc.duration - 3.0
    if family == "open":
        assert sc.obstacles == () and sc.pedestrians == ()
    elif family == "crossing":
        assert len(sc.pedestrians) >= 1
    elif family == "crowd":
        assert len(sc.pedestrians) >= 4 and _near_route(sc) < ROBOT_CLEAR + 2.0  # the walls
    else:
        assert _near_route(sc) < ROBOT_CLEAR + 1.0  # something within 1 m of the footprint


@pytest.mark.parametrize("family", FAMILY_NAMES)
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**9), difficulty=st.floats(0.0, 1.0))
def test_every_family_generates_feasible_scenarios(family, seed, difficulty):
    """The person's path collision-free, every gap wider than the footprint plus margin;
    the person 1.5-2.5 m ahead, 8-18 m walk, 25-45 s; obstacles near the robot's route."""
    _check_generated(family, seed, difficulty)


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_every_family_feasible_over_many_seeds(family):
    for seed in range(150):
        _check_generated(family, seed, (seed % 11) / 10.0)  # difficulty 0, 0.1, ..., 1


@pytest.mark.parametrize("difficulty", [0.0, 0.5, 1.0])
def test_doorway_gap_follows_difficulty(difficulty):
    gaps = [obstacle_gap(*generate("doorway", s, difficulty).obstacles) for s in range(10)]
    assert min(gaps) > 2.0 * ROBOT_CLEAR
    lo = 0.8 + 0.7 * (1.0 - difficulty)  # the family's formula, before its random 0-0.2 m
    assert all(lo <= g <= lo + 0.2 for g in gaps)


def test_doorway_person_turns_right_behind_the_door():
    """A follower about Ds = 1 m behind is still before the wall when the person turns."""
    for seed in range(10):
        sc = generate("doorway", seed, 0.8)
        x_wall = sc.obstacles[0].start[0]
        _, before, after, bend, _ = sc.person.waypoints
        assert before[0] < x_wall < after[0] < x_wall + 1.0  # turns within 1 m of the wall
        turn = math.atan2(bend[1] - after[1], bend[0] - after[0])
        assert math.radians(55.0 + 30.0 * 0.8) <= abs(turn) <= math.radians(70.0 + 30.0 * 0.8)


def test_u_trap_opens_toward_the_robot_and_the_person_walks_round():
    for seed in range(10):
        sc = generate("u_trap", seed, 0.7)
        arm_a, arm_b, back = sc.obstacles
        assert obstacle_gap(arm_a, back) == 0.0 and obstacle_gap(arm_b, back) == 0.0
        mouth_x = arm_a.start[0]
        assert arm_b.start[0] == mouth_x and back.start[0] > mouth_x > 0.0  # opens to -x
        y_lo, y_hi = sorted((arm_a.start[1], arm_b.start[1]))
        end = sc.person.waypoints[-1]
        assert end[0] > back.start[0] + 1.0  # the person ends up behind the cup
        # the straight line from the robot start to the person's end enters the mouth and
        # hits the back wall between the arms: the local minimum of an attractive field
        y_back = end[1] * back.start[0] / end[0]
        y_mouth = end[1] * mouth_x / end[0]
        assert y_lo < y_back < y_hi and y_lo < y_mouth < y_hi
        # the person stands on the cup's axis right behind the back wall for 1 + 3 d to
        # 2 + 3 d seconds (d = 0.7: 3.1-4.1 s)
        (index, pause), = sc.person.pauses
        stand = sc.person.waypoints[index]
        assert stand[1] == pytest.approx(0.5 * (y_lo + y_hi))
        assert back.start[0] < stand[0] < back.start[0] + 1.0
        assert 3.1 <= pause <= 4.1


def test_same_seed_same_scenario_different_seeds_differ():
    for family in FAMILY_NAMES:
        a, b = generate(family, 5, 0.6), generate(family, 5, 0.6)
        assert a == b and scenario_to_yaml(a) == scenario_to_yaml(b)
        c = generate(family, 6, 0.6)
        assert c != a and c.person.waypoints != a.person.waypoints
    assert generate("pillars", 5, 0.6).person != generate("slalom", 5, 0.6).person


def test_same_seed_same_scenario_in_a_fresh_process():
    """Seeds derive from crc32(family), not the per-process salted hash()."""
    code = ("from follow_env.scenarios import generate, scenario_to_yaml\n"
            "print(scenario_to_yaml(generate('clutter', 123, 0.4)), end='')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout == scenario_to_yaml(generate("clutter", 123, 0.4))


def test_generation_gives_up_with_a_clear_error(monkeypatch):
    def blocked(rng, difficulty):
        person = PersonSpec(waypoints=((2.0, 0.0), (12.0, 0.0)))
        return families_module.Layout(person, (CircleObstacle((6.0, 0.0), 0.5),))

    monkeypatch.setitem(families_module.FAMILIES, "pillars", blocked)
    monkeypatch.setattr(families_module, "MAX_ATTEMPTS", 3)
    with pytest.raises(GenerationError, match=r"^pillars\(seed=4, difficulty=0.5\): no feasible "
                                              r"scenario in 3 draws; last problem: the person's"):
        generate("pillars", 4, 0.5)


# ------------------------------------------------------------------------------------ splits
def test_split_seeds_by_hand_and_disjoint():
    """Seed k of a split is 3k + (0 train, 1 validation, 2 test)."""
    assert seeds_for("train", "pillars", 3) == [0, 3, 6]
    assert seeds_for("validation", "mix", 3) == [1, 4, 7]
    assert seeds_for("test", "u_trap", 3, start=10) == [32, 35, 38]
    sets = [set(seeds_for(split, "mix", 5000)) for split in SPLITS]
    assert all(len(s) == 5000 for s in sets)
    assert not (sets[0] & sets[1]) and not (sets[0] & sets[2]) and not (sets[1] & sets[2])
    with pytest.raises(ConfigError, match=r"^split: unknown value 'dev'; choose from"):
        seeds_for("dev", "mix", 3)
    with pytest.raises(ConfigError, match=r"^family: unknown value 'maze'"):
        seeds_for("train", "maze", 3)


@given(st.sampled_from(SPLITS), st.integers(0, 10**8))
def test_split_of_inverts_split_seed(split, index):
    assert split_of(split_seed(split, index)) == split


def test_sample_draws_from_its_split():
    rng = np.random.default_rng(0)
    scenarios = [sample("validation", "mix", rng) for _ in range(16)]
    assert all(split_of(sc.seed) == "validation" for sc in scenarios)
    assert len({sc.family for sc in scenarios}) >= 4  # "mix" spreads over the families
    assert all(0.0 <= sc.difficulty <= 1.0 for sc in scenarios)
    a = sample("test", "corridor", np.random.default_rng(7), difficulty=0.3)
    b = sample("test", "corridor", np.random.default_rng(7), difficulty=0.3)
    assert a == b and a.family == "corridor" and a.difficulty == 0.3
    assert split_of(a.seed) == "test"
    with pytest.raises(ConfigError, match="split: unknown value"):
        sample("dev", "mix", rng)
