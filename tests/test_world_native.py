"""The compiled period loop (``follow_env.world.physics_native``) against the Python reference.

``step_worlds`` runs the physics steps of a period either as the Python loop
``World._advance`` (the reference) or as one call of the compiled loop for all the batch's
worlds (``follow_env.world.physics``). Both do the same arithmetic in the same order, so every
number a world's state holds (poses, velocities, wheel states, contact counts, path lengths,
walker positions, the contact clock) and every fault message must agree bit for bit, period
by period, for every scenario family, alone and in a batch, through collisions, faults
(rolled back in both) and pickling. The compiled loop validates its arrays (TypeError for a
wrong dtype or type, ValueError for a wrong shape or a null pointer) before touching
anything, and releases them on every path.

Every native-vs-reference test is skipped when the extension is not built (CI builds it).
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from conftest import (
    FAMILY_NAMES,
    assert_rejected,
    check_native_switch,
    family_scenario,
    random_drive,
)

from follow_env.controller.robot import HeadConfig, RobotConfig
from follow_env.world import World, WorldBatch, WorldConfig, physics

requires_native = pytest.mark.skipif(
    not physics.NATIVE,
    reason="follow_env.world.physics_native is not built (pip install -e . needs a C compiler) or "
           "FOLLOW_ENV_NATIVE=0: only the Python loop is available")

DT = 0.05  # control period [s]
PERIODS = 200
ROBOT = RobotConfig(head=HeadConfig(dof=2))
CONFIG = WorldConfig()
NAMES = FAMILY_NAMES


# World j of a batch: the scenario families in turn (``conftest.family_scenario``) with its
# own random wheel and head set-points (``conftest.random_drive``).
scenario = family_scenario
inputs = random_drive


def state(world: World) -> tuple:
    """Everything a period changes (floats compared exactly, the fault as text)."""
    body, control = world.robot_body.body, world.robot_body.control
    numbers = np.concatenate([
        [world.t, world.collisions, world.person_collisions, world._touching,
         *world._shared.path[world._row].tolist(), world._t_physics],
        tuple(body.position), [body.angle], tuple(body.velocity), [body.angular_velocity],
        tuple(control.position), [control.angle], tuple(control.velocity),
        [control.angular_velocity], world.wheel_speeds, world.wheel_integral,
        world.head_angles,
        [v for agent in world._agents
         for v in (agent.x, agent.y, agent.path_length, *agent.body.position,
                   *agent.body.velocity)],
        sorted(world._separated_at.values()),
        world._shared.pedestrians.world(world._row).reshape(-1),  # the sensors' circles
    ])
    return numbers, world.fault


def assert_same(a: World, b: World, context: str) -> None:
    (x, fault_x), (y, fault_y) = state(a), state(b)
    assert fault_x == fault_y, context
    np.testing.assert_array_equal(x, y, err_msg=context)


class Broken:
    """A trajectory that leaves the floor (a non-finite point)."""

    def state(self, t):
        return np.array([math.nan, 0.0]), np.zeros(2)


def run(indices: list[int], native: bool, periods: int = PERIODS,
        inject: bool = False, rebuild: bool = False) -> list[list[tuple]]:
    """States of the worlds ``indices`` stepped as one batch, after every period.

    With ``inject``: world 1 gets a non-finite trajectory at period 50, world 3 a non-finite
    robot velocity at period 80, world 5 a non-finite wheel speed at period 110 (finite
    inputs, non-finite twists), world 6 a non-finite input at period 150.
    With ``rebuild``: at period 60 world 2 is rebuilt with the next family's scenario (other
    walkers) and world 4 with its own again (the same walkers); at period 70 world 0's clock
    is moved on by 1 s by hand (its key table is stale).
    """
    with physics.use_native(native):
        batch = WorldBatch(ROBOT, CONFIG, len(indices))
        for i, j in enumerate(indices):
            batch.reset(i, scenario(j))
        own = [inputs(j, periods) for j in indices]
        wheels = np.stack([w for w, _ in own], axis=1)
        heads = np.stack([h for _, h in own], axis=1)
        rows = []
        for k in range(periods):
            w = wheels[k].copy()
            if inject:
                if k == 50:
                    batch.worlds[1].person.trajectory = Broken()
                if k == 80:
                    batch.worlds[3].robot_body.body.velocity = (math.nan, 0.0)
                if k == 110:
                    batch.drive.wheel_speeds[5, 0] = math.inf
                if k == 150:
                    w[6] = (math.inf, 0.0)
            if rebuild and k == 60:
                batch.reset(2, scenario(indices[2] + 1))
                batch.reset(4, scenario(indices[4]))
            if rebuild and k == 70:
                batch.worlds[0].t = batch.worlds[0].t + 1.0
            batch.step(w, heads[k], DT)
            rows.append([state(world) for world in batch.worlds])
        return rows


def compare(indices: list[int], periods: int = PERIODS, inject: bool = False,
            rebuild: bool = False) -> list:
    reference = run(indices, False, periods, inject, rebuild)
    compiled = run(indices, True, periods, inject, rebuild)
    for k, (ref_row, fast_row) in enumerate(zip(reference, compiled)):
        for i, ((x, fault_x), (y, fault_y)) in enumerate(zip(ref_row, fast_row)):
            context = f"period {k}, world {i} ({NAMES[indices[i] % len(NAMES)]})"
            assert fault_x == fault_y, context
            np.testing.assert_array_equal(x, y, err_msg=context)
    return reference


@requires_native
@pytest.mark.parametrize("family", range(len(NAMES)), ids=NAMES)
def test_one_world_of_every_family_matches_the_reference(family):
    compare([family])


@requires_native
def test_worlds_rebuilt_and_a_clock_set_by_hand_mid_batch_match_the_reference():
    """A world rebuilt in a running batch (with another number of walkers, or the same) and a
    clock moved by hand: the compiled loop's packs and the key tables follow."""
    rows = compare([2, 3, 2, 1, 2, 0], periods=120, rebuild=True)
    n_walkers = [len(scenario(j).pedestrians) for j in (2, 3)]
    assert n_walkers[0] != n_walkers[1]  # world 2 changed its number of walkers
    assert rows[-1][0][0][0] == pytest.approx(120 * DT + 1.0)  # world 0's clock went on


@requires_native
def test_a_batch_of_eight_matches_the_reference_with_collisions():
    rows = compare([*range(1, 8), 10])  # pedestrians steer clear: world 10 hits a pillar too
    final = [x for x, _ in rows[-1]]
    assert sum(int(x[1] + x[2] > 0) for x in final) >= 2  # contacts happened


@requires_native
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_faults_match_the_reference_and_roll_back():
    rows = compare(list(range(7)), inject=True)
    faults = [fault for _, fault in rows[-1]]
    assert "trajectory of the person not finite" in faults[1]
    assert "robot body state not finite" in faults[3]
    assert "wheel speeds not finite" in faults[5]
    assert "wheel_setpoints not finite" in faults[6]
    assert [i for i, f in enumerate(faults) if f is not None] == [1, 3, 5, 6]
    for i, k in ((1, 50), (6, 150)):  # rolled back: the state before the period
        np.testing.assert_array_equal(rows[k][i][0], rows[k - 1][i][0])
        assert rows[k - 1][i][1] is None


@requires_native
def test_inactive_and_reset_worlds_match_the_reference():
    def go(native: bool) -> list:
        with physics.use_native(native):
            batch = WorldBatch(ROBOT, CONFIG, 4)
            for i in range(4):
                batch.reset(i, scenario(i + 2))
            rng = np.random.default_rng(5)
            out = []
            for k in range(120):
                if k == 40:
                    batch.reset(2, scenario(30))  # new spaces: the packed pointers change
                if k == 70:
                    batch.worlds[0].reset()  # rebuilt in place
                active = rng.uniform(size=4) < 0.7
                batch.step(rng.uniform(-5.0, 25.0, size=(4, 2)),
                           rng.uniform(-1.0, 1.0, size=(4, 2)), DT, active=active)
                out.append([state(w) for w in batch.worlds])
            return out

    for k, (a, b) in enumerate(zip(go(False), go(True))):
        for i, ((x, fx), (y, fy)) in enumerate(zip(a, b)):
            assert fx == fy
            np.testing.assert_array_equal(x, y, err_msg=f"period {k}, world {i}")


@requires_native
def test_a_pickled_world_continues_identically_with_the_compiled_loop():
    world = World(scenario(6), ROBOT, CONFIG)
    wheels, heads = inputs(6, 60)
    for k in range(30):
        world.step(wheels[k], heads[k], DT)
    assert world._handles is not None
    restored = pickle.loads(pickle.dumps(world))
    assert restored._handles is None  # pointers are taken again from the new space
    reference = pickle.loads(pickle.dumps(world))
    for k in range(30, 60):
        world.step(wheels[k], heads[k], DT)
        restored.step(wheels[k], heads[k], DT)
        with physics.use_native(False):
            reference.step(wheels[k], heads[k], DT)
        assert_same(world, restored, f"period {k}")
        assert_same(world, reference, f"period {k}")


@requires_native
def test_a_space_with_pending_pymunk_work_steps_in_python():
    world = World(scenario(0), ROBOT, CONFIG)
    from follow_env.world.world import _pending
    assert _pending(world.space)  # bodies just added: pymunk's step checks their masses
    world.step(np.full(2, 5.0), np.zeros(2), DT)
    assert not _pending(world.space)
    assert world._handles is None  # that period did not use the compiled loop
    world.step(np.full(2, 5.0), np.zeros(2), DT)
    assert world._handles is not None


def test_chipmunk_functions_and_pymunk_properties_agree():
    """The compiled loop reads and writes bodies with the functions the properties call."""
    from pymunk import cp as lib

    world = World(scenario(2), ROBOT, CONFIG)
    for _ in range(5):
        world.step(np.array([12.0, 9.0]), np.zeros(2), DT)
    for body in (world.robot_body.body, world.robot_body.control, world.person.body):
        p, v = lib.cpBodyGetPosition(body._body), lib.cpBodyGetVelocity(body._body)
        assert (p.x, p.y) == tuple(body.position) and (v.x, v.y) == tuple(body.velocity)
        assert lib.cpBodyGetAngle(body._body) == body.angle
        assert lib.cpBodyGetAngularVelocity(body._body) == body.angular_velocity
        value = (0.1 + 1e-17 * 3, -2.0 / 3.0)
        lib.cpBodySetVelocity(body._body, value)
        assert tuple(body.velocity) == value
        body.velocity = (math.pi, math.e)
        v = lib.cpBodyGetVelocity(body._body)
        assert (v.x, v.y) == (math.pi, math.e)


def test_lengths_use_the_formula_the_compiled_loop_uses():
    """``math.hypot`` (CPython's own algorithm) can differ from C's ``hypot`` in the last
    bit, so the reference's lengths are ``sqrt(x * x + y * y)``, as in the C loop."""
    world = World(scenario(2), ROBOT, CONFIG)
    agent = world.person
    x0, y0, length0 = agent.x, agent.y, agent.path_length
    x1, y1 = x0 + 0.1, y0 + 0.3
    agent.move_to(x1, y1, 0.05)
    dx, dy = x1 - x0, y1 - y0
    assert agent.path_length == length0 + math.sqrt(dx * dx + dy * dy)
    vx, vy = 3.0, 4.0 + 1e-15
    world.robot_body.body.velocity = (vx, vy)
    world.robot_body.clamp_speed(1.0, 10.0)
    scale = 1.0 / math.sqrt(vx * vx + vy * vy)
    assert tuple(world.robot_body.body.velocity) == (vx * scale, vy * scale)


def test_reference_fallback_without_the_extension():
    script = ("import numpy as np; from follow_env.world import World, physics; "
              "from follow_env.scenarios import generate; "
              "from follow_env.controller.robot import RobotConfig; "
              "from follow_env.world import WorldConfig; "
              "w = World(generate('open', 0, 0.5), RobotConfig(), WorldConfig()); "
              "[w.step(np.full(2, 8.0), np.zeros(2), 0.05) for _ in range(3)]; "
              "print(physics.NATIVE, physics.enabled(), w.fault, round(w.t, 6))")
    check_native_switch("follow_env.world.physics_native", script,
                        lambda used: f"{used} {used} None 0.15")
    if not physics.NATIVE:
        with pytest.raises(RuntimeError, match="not loaded"), physics.use_native(True):
            pass


@requires_native
def test_use_native_restores():
    with physics.use_native(False):
        assert physics.kernel() is None and not physics.enabled()
        with physics.use_native(True):
            assert physics.kernel() is physics._EXTENSION
        assert physics.kernel() is None
    assert physics.kernel() is physics._EXTENSION


# ------------------------------------------------------------------------ bad arguments


def _arguments(world: World) -> list:
    """A valid argument list of ``advance`` for ``world`` alone (one period of 5 steps)."""
    from follow_env.world.world import _address, refresh_key_tables

    world.step(np.zeros(2), np.zeros(2), DT)  # pymunk's first step done
    n_steps, h, keys = world._schedule(DT)
    refresh_key_tables([world], np.array([0]), DT)
    n_agents = len(world._agents)
    robot = world.robot_body
    shared = world._shared
    return [
        [world._walkers],
        np.array([[_address(world.space._space), _address(robot.body._body),
                   _address(robot.control._body)]], dtype=np.uint64),
        np.array([_address(a.body._body) for a in world._agents], dtype=np.uint64),
        np.array([0, n_agents], dtype=np.int64),
        np.zeros((1, n_steps, 3)),
        np.array(keys, dtype=np.int64),
        shared.key_tables,
        shared.key_next,
        shared.t,
        DT,
        h,
        np.array([[CONFIG.max_robot_speed, CONFIG.max_robot_spin]]),
        np.empty((1, 10)),
        np.empty((n_agents, 7)),
        np.zeros((1, 3), dtype=np.int64),
        np.array([0], dtype=np.int64),
        shared.kinematics,
        shared.path,
        shared.t_physics,
        shared.counts,
        shared.pedestrians.circles,
        shared.pedestrians.offsets,
    ]


@requires_native
def test_bad_arguments_raise_and_change_nothing():
    kernel = physics._EXTENSION
    world = World(scenario(2), ROBOT, CONFIG)  # crossing: the person and pedestrians
    good = _arguments(world)
    before = state(world)
    n_circles = good[20].shape[0]
    bad = {
        1: [np.zeros((1, 3), dtype=np.int64), np.zeros((1, 2), dtype=np.uint64),
            np.zeros((2, 3), dtype=np.uint64), np.zeros((1, 3), dtype=np.uint64),
            np.zeros(3, dtype=np.uint64), "pointers", None, np.zeros((3, 1), np.uint64).T],
        2: [good[2].astype(np.float64), good[2][:1], np.zeros_like(good[2])],
        3: [np.array([0, 5], dtype=np.int64), np.array([0], dtype=np.int64),
            good[3].astype(np.int32), np.array([1, len(world._agents)], dtype=np.int64)],
        4: [np.zeros((1, 5, 2)), np.zeros((2, 5, 3)), np.zeros((1, 5, 3), dtype=np.float32),
            np.zeros((1, 3, 5)).transpose(0, 2, 1), np.zeros(15)],
        5: [np.array([1, 2, 3], dtype=np.int64), np.array([], dtype=np.int64),
            np.array([5, 5], dtype=np.int64), np.array([0, 5], dtype=np.int64)],
        6: [[], [good[6][0][:, :, :1]], [good[6][0].astype(np.float32)], good[6][0], [None],
            [good[6][0][..., :1]], tuple(good[6]), good[6] * 2],
        7: [np.array([-1], dtype=np.int64), np.array([10 ** 6], dtype=np.int64),
            np.array([0, 0], dtype=np.int64), np.zeros(1), np.zeros(1, dtype=np.int32)],
        8: [np.zeros(2), np.zeros(1, dtype=np.int64), np.zeros((1, 1))],
        9: [0.0, -1.0, math.nan, math.inf, "duration"],
        10: [0.0, -1.0, math.nan, math.inf, "h"],
        11: [np.zeros((1, 3)), np.zeros(2)],
        12: [np.empty((1, 9)), np.empty((1, 10)).T, np.empty((1, 10))[:, ::1].copy().astype(
            np.float32)],
        13: [np.empty((len(world._agents) + 1, 7)), np.empty((len(world._agents), 6))],
        14: [np.zeros((1, 3), dtype=np.float64), np.zeros((1, 2), dtype=np.int64)],
        15: [np.array([1], dtype=np.int64), np.array([-1], dtype=np.int64),
             np.array([0, 0], dtype=np.int64), np.zeros(1)],
        16: [np.zeros((1, 7)), np.zeros((0, 8)), np.zeros((1, 8), dtype=np.float32),
             np.zeros((1, 16))[:, ::2]],
        17: [np.zeros((1, 3)), np.zeros((2, 4)), np.zeros((1, 4), dtype=np.float32),
             np.zeros((1, 8))[:, ::2]],
        18: [np.zeros(2), np.zeros((1, 1)), np.zeros(1, dtype=np.int64)],
        19: [np.zeros((1, 3)), np.zeros((1, 2), dtype=np.int64), np.zeros((2, 3), np.int64)],
        # one circle too few, too many; a float32 array; columns of another width
        20: [np.zeros((max(n_circles - 1, 0), 3)), np.zeros((n_circles + 1, 3)),
             good[20].astype(np.float32), np.zeros((n_circles, 2))],
        21: [np.array([0, n_circles + 1], dtype=np.int64), np.array([0], dtype=np.int64),
             good[21].astype(np.int32), np.array([0, 0, n_circles], dtype=np.int64),
             np.array([1, n_circles], dtype=np.int64)],
    }
    read_only = good[12].copy()
    read_only.setflags(write=False)
    bad[12].append(read_only)
    for position in (7, 8, 16, 17, 18, 20):
        read_only = good[position].copy()
        read_only.setflags(write=False)
        bad[position].append(read_only)
    bad[0] = [[np.zeros((len(world._agents) + 1, 4))], [np.zeros((len(world._agents), 3))],
              [world._walkers.astype(np.float32)], [world._walkers.T.copy().T], [],
              [world._walkers, world._walkers]]
    read_only = world._walkers.copy()
    read_only.setflags(write=False)
    bad[0].append([read_only])
    assert_rejected(kernel.advance, good, bad)
    with pytest.raises(TypeError):
        kernel.advance(*good[:-1])
    with pytest.raises(TypeError):
        kernel.advance(tuple(good[0]), *good[1:])
    args = list(good)
    args[0] = [object()]
    with pytest.raises(TypeError):
        kernel.advance(*args)
    numbers, fault = state(world)
    np.testing.assert_array_equal(numbers, before[0])
    assert fault == before[1] is None
    # the good arguments run the period (and the world is still consistent with the reference)
    t0, next_period = world.t, int(world._shared.key_next[0])
    kernel.advance(*good)
    assert good[14].tolist() == [[0, 0, 0]]
    assert world.t == t0 + DT and world._shared.key_next.tolist() == [next_period + 1]


@requires_native
def test_init_rejects_bad_addresses():
    kernel = physics._EXTENSION
    with pytest.raises(ValueError):
        kernel.init((1, 2, 3))
    with pytest.raises(ValueError, match="null"):
        kernel.init((0,) * len(kernel.FUNCTIONS))
    with pytest.raises(TypeError):
        kernel.init(5)


@requires_native
def test_the_crowd_walk_is_bound_only_when_it_reads_pyrvo_right():
    """The compiled crowd walk is used only when RVO2's functions are found and it reads a
    simulator as pyrvo does; otherwise the crowds walk in Python."""
    real = physics._EXTENSION

    class Misreads:
        RVO_FUNCTIONS = real.RVO_FUNCTIONS

        @staticmethod
        def init_crowd(simulator_type, addresses):
            assert len(addresses) == len(real.RVO_FUNCTIONS) and all(addresses)

        @staticmethod
        def agent_position(sim, agent):
            return (0.0, 0.0)

    class Lacks(Misreads):
        RVO_FUNCTIONS = (*real.RVO_FUNCTIONS, "_ZN3RVO12RVOSimulator9noSuchOneEv")

    assert "wrongly" in physics._bind_crowd(Misreads)
    assert "lacks a function" in physics._bind_crowd(Lacks)
    assert physics._bind_crowd(real) is None and physics.CROWD_NATIVE
    with physics.use_native(False):
        assert physics.crowd_kernel() is None
    assert physics.crowd_kernel() is real


@requires_native
def test_a_rebuilt_world_is_put_into_the_packs_that_hold_it():
    from follow_env.world.world import _Pack

    batch = WorldBatch(ROBOT, CONFIG, 3)
    for i, j in enumerate((2, 2, 2)):
        batch.reset(i, scenario(j))
    for _ in range(2):  # the first period of a new space runs in Python (pending work)
        batch.step(np.full((3, 2), 4.0), np.zeros((3, 2)), DT)
    packs = batch.worlds[0]._shared.packs
    assert list(packs) == [(0, 1, 2)]
    pack: _Pack = packs[(0, 1, 2)]
    before = pack.handles.copy()
    batch.reset(1, scenario(2))  # the same walkers: its rows of the pack are rewritten
    assert packs[(0, 1, 2)] is pack
    handles = batch.worlds[1]._native_handles()
    assert pack.handles[1].tolist() == list(handles.bodies) != before[1].tolist()
    lo, hi = pack.offsets[1:3].tolist()
    assert pack.agent_handles[lo:hi].tolist() == list(handles.agents)
    assert pack.walkers[1] is batch.worlds[1]._walkers
    np.testing.assert_array_equal(pack.handles[[0, 2]], before[[0, 2]])
    assert len(scenario(3).pedestrians) != len(scenario(2).pedestrians)
    batch.reset(2, scenario(3))  # other walkers: the pack is dropped, made again when used
    assert not packs


@requires_native
def test_pending_rows_is_the_reference_for_every_space():
    import pymunk

    from follow_env.world.world import _pending

    kernel = physics._EXTENSION
    spaces = []
    for kind in range(7):
        world = World(scenario(kind % 3), ROBOT, CONFIG)
        world.step(np.zeros(2), np.zeros(2), DT)  # pymunk's first step done: nothing pending
        space = world.space
        if kind == 1:
            space.add(pymunk.Body(1.0, 1.0))  # a body to check
        elif kind == 2:
            space._add_later.add(pymunk.Body(1.0, 1.0))
        elif kind == 3:
            space._remove_later[world.person.shape] = None
        elif kind == 4:
            space.add_post_step_callback(lambda s: None, "key")
        elif kind == 5:
            space._removed_shapes[world.person.shape] = None
        spaces.append(space)
    expected = [i for i, space in enumerate(spaces) if _pending(space)]
    assert expected == [1, 2, 3, 4, 5]
    assert kernel.pending_rows(spaces, list(range(7))) == expected
    assert kernel.pending_rows(spaces, [6, 4, 0, 4]) == [4, 4]
    assert kernel.pending_rows(spaces, []) == []
    with pytest.raises(IndexError):
        kernel.pending_rows(spaces, [7])
    with pytest.raises(TypeError):
        kernel.pending_rows(tuple(spaces), [0])
    with pytest.raises(TypeError):
        kernel.pending_rows(spaces, ["0"])
    with pytest.raises(AttributeError):
        kernel.pending_rows([object()], [0])
