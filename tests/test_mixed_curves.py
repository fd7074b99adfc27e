"""Robots of several curve structures in one batch: ``MixedCurveBatch``, the per-robot field
form, ``PatentController.set_robot_curves`` / ``set_robot_form`` and the env's reset options
``curves`` and ``form`` (an episode's own curves, held: bit-identical to an env built with them).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from conftest import any_curve
from hypothesis import given, settings
from hypothesis import strategies as st

import follow_env  # noqa: F401  (registers the env ids)
from follow_env.controller import (
    Constant,
    GainCurves,
    Monotone,
    PiecewiseLinear,
    Power,
    default_curves,
)
from follow_env.controller.controller import PatentController
from follow_env.controller.curves import CurveBatch, MixedCurveBatch
from follow_env.controller.potential import check_form, f_x, potential_field
from follow_env.evaluation import EpisodeSpec, env_seed

ENV_ID = "FollowEnv/PersonFollow-v0"
NAMES = ("k_x", "k_y", "k_rz")


# ---------------------------------------------------------------------- curves used below
def constant_curves(value: float = 1.0, d0: float = 0.8) -> GainCurves:
    """Constant curves without the taper: k(d) = value on [d_min, d0]."""
    return GainCurves(Constant(value), Constant(value), Constant(value), d0=d0, d_min=0.05,
                      vanish_at_d0=False, vanish_width=0.2)


def power_curves() -> GainCurves:
    """k_x = 0.5 ((1 - d) / 1) ** 2, d0 = 1.0, d_min = 0.1, no taper."""
    return GainCurves(Power(0.5, 2.0), Constant(1.5), Constant(-0.25), d0=1.0, d_min=0.1,
                      vanish_at_d0=False, vanish_width=0.3)


def piecewise_curves() -> GainCurves:
    """Four-knot piecewise-linear k_rz, d0 = 1.0, a 0.3 m taper (the default has 0.8 / 0.2)."""
    return dataclasses.replace(
        default_curves(), d0=1.0, vanish_width=0.3,
        k_rz=PiecewiseLinear((0.1, 0.4, 0.7, 1.0), (2.0, 1.0, 0.5, 0.1),
                             bounds={"values": (-3.0, 3.0)}))


def monotone_curves() -> GainCurves:
    """Monotone k_y (built from its vector, so its values are the ratios' products), power
    k_x, d0 = 0.6, a 0.15 m taper."""
    k_y = Monotone((0.1, 0.3, 0.5), (0.0,) * 3).with_params([3.0, 0.5, 0.25])  # 3, 1.5, 0.375
    return GainCurves(Power(-1.0, 1.5), k_y, Constant(0.4), d0=0.6, d_min=0.04,
                      vanish_at_d0=True, vanish_width=0.15)


def shared_batch(n: int, seed: int = 0) -> CurveBatch:
    """``n`` robots on the default structure, each its own random parameter row."""
    t = default_curves()
    x = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, t.n_params()))
    return CurveBatch(t, t.params_from_vectors(x))


def same_bits(a, b) -> bool:
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)


# ------------------------------------------------------------------ MixedCurveBatch.combine
def test_combine_without_own_curves_is_the_shared_batch_itself():
    shared = shared_batch(4)
    assert MixedCurveBatch.combine(shared, [None] * 4) is shared
    mixed = MixedCurveBatch.combine(shared, [None, power_curves(), None, None])
    assert isinstance(mixed, MixedCurveBatch)


def test_combine_groups_equal_own_curves_into_one_part():
    """Robots 0 and 3 hold equal curves (distinct objects), robot 2 others, robot 1 its row:
    three parts, {1}, {0, 3}, {2}."""
    shared = shared_batch(4)
    c = piecewise_curves()
    twin = GainCurves.from_dict(c.to_dict())
    assert twin is not c
    mixed = MixedCurveBatch.combine(shared, [c, None, power_curves(), twin])
    assert len(mixed.parts) == len(mixed.rows) == 3
    assert sorted(tuple(r.tolist()) for r in mixed.rows) == [(0, 3), (1,), (2,)]
    assert mixed.n == 4
    for part, rows in zip(mixed.parts, mixed.rows):
        assert part.n == len(rows)
        if rows.tolist() == [0, 3]:
            assert part.template.to_dict() == c.to_dict()


@pytest.mark.parametrize("d", [0.0, 0.03, 0.1, 0.35, 0.55, 0.7, 0.79, 0.8, 0.95, 1.0, 1.3])
def test_each_robot_evaluates_its_own_curves_exactly(d):
    """Five robots: the shared rows 0 and 3, Constant / Power / PiecewiseLinear / Monotone own
    curves of different d0 (0.8, 1.0, 1.0, 0.6) and taper; k of robot i == its curves' k
    bit for bit, for every curve, at distances inside, at and beyond each d0."""
    shared = shared_batch(5, seed=3)
    own = [None, power_curves(), piecewise_curves(), None, monotone_curves()]
    own[0] = constant_curves(-2.0)
    own_or_row = [c if c is not None else shared.row(i) for i, c in enumerate(own)]
    mixed = MixedCurveBatch.combine(shared, [own[0], own[1], own[2], None, own[4]])
    ds = np.full(5, d)
    for name in NAMES:
        k = mixed.k(name, ds)
        assert k.shape == (5,)
        for i, curves in enumerate(own_or_row):
            assert k[i] == curves.k(name, d), (name, i, k[i], curves.k(name, d))
        # robot 3 keeps its shared row: the same bits as the shared batch's own row 3
        assert same_bits(k[3], shared.k(name, ds)[3])


def test_each_robot_with_explicit_per_robot_d0():
    """``k(name, d, d0)`` with an (N,) d0: robot i as its curves' ``k(name, d_i, d0_i)``."""
    shared = shared_batch(3, seed=1)
    own = [power_curves(), None, monotone_curves()]
    mixed = MixedCurveBatch.combine(shared, own)
    d = np.array([0.5, 0.3, 0.45])
    d0 = np.array([0.9, 0.7, 0.55])
    for name in NAMES:
        k = mixed.k(name, d, d0)
        for i, curves in enumerate([own[0], shared.row(1), own[2]]):
            assert k[i] == curves.k(name, float(d[i]), float(d0[i])), (name, i)


def test_hand_computed_power_robot_beside_constant_neighbours():
    """Robot 1 owns k_x = 0.5 ((d0 - d) / d0) ** 2 with d0 = 1.0, d_min = 0.1, no taper; robots 0
    and 2 run constant curves k = 0.7 with d0 = 0.8 and no taper."""
    shared = CurveBatch.of(constant_curves(0.7), 3)
    mixed = MixedCurveBatch.combine(shared, [None, power_curves(), None])
    # d = 0.5: 0.5 * ((1.0 - 0.5) / 1.0) ** 2 = 0.5 * 0.25 = 0.125; the neighbours 0.7
    assert mixed.k("k_x", np.full(3, 0.5)).tolist() == [0.7, 0.125, 0.7]
    # d = 0.9: beyond the neighbours' d0 = 0.8 (0), inside robot 1's d0 = 1.0:
    # 0.5 * 0.1 ** 2 = 0.005
    k = mixed.k("k_x", np.full(3, 0.9))
    assert k[0] == k[2] == 0.0
    assert k[1] == pytest.approx(0.005, rel=1e-12)
    # d = 0.0: robot 1 clamps at its d_min = 0.1: 0.5 * 0.9 ** 2 = 0.405
    assert mixed.k("k_x", np.zeros(3))[1] == pytest.approx(0.405, rel=1e-12)
    # per-robot d0 and d_min
    assert mixed.d0.tolist() == [0.8, 1.0, 0.8]
    assert mixed.d_min.tolist() == [0.05, 0.1, 0.05]


def test_hand_computed_taper_of_an_own_curve():
    """Robot 0 owns k_x = 0.5 ((1 - d) / 1) ** 2 with a 0.4 m taper below d0 = 1.0:
    d = 0.8 -> s = (1.0 - 0.8) / 0.4 = 0.5, taper 0.25 * (3 - 1) = 0.5,
    k = 0.5 * 0.2 ** 2 * 0.5 = 0.01; robot 1 (constant 0.7, d0 = 0.8) is on at d = d0."""
    tapered = dataclasses.replace(power_curves(), vanish_at_d0=True, vanish_width=0.4)
    mixed = MixedCurveBatch.combine(CurveBatch.of(constant_curves(0.7), 2), [tapered, None])
    k = mixed.k("k_x", np.array([0.8, 0.8]))
    assert k[0] == pytest.approx(0.01, rel=1e-12)
    assert k[1] == 0.7


def test_d0_d_min_and_row_per_robot():
    shared = shared_batch(4, seed=2)
    own = [None, piecewise_curves(), monotone_curves(), None]
    mixed = MixedCurveBatch.combine(shared, own)
    assert mixed.d0.shape == mixed.d_min.shape == (4,)
    assert mixed.d0.tolist() == [0.8, 1.0, 0.6, 0.8]
    assert mixed.d_min.tolist() == [0.05, 0.05, 0.04, 0.05]
    assert mixed.row(1).to_dict() == own[1].to_dict()
    assert mixed.row(2).to_dict() == own[2].to_dict()
    for i in (0, 3):
        assert mixed.row(i).to_dict() == shared.row(i).to_dict()
    assert mixed.row(0).to_dict() != mixed.row(3).to_dict()  # their own parameter rows
    with pytest.raises(IndexError, match="robot 4"):
        mixed.row(4)


def test_potential_field_of_a_mixed_batch_is_each_robots_alone():
    """potential_field over (N,) robots of several structures and forms == each robot alone
    with its own curves and form (the controller's batched call)."""
    shared = shared_batch(4, seed=5)
    own = [piecewise_curves(), None, power_curves(), monotone_curves()]
    mixed = MixedCurveBatch.combine(shared, own)
    forms = np.array(["patent", "directional", "directional", "patent"], dtype=object)
    d = np.array([0.3, 0.5, 0.9, 0.2])
    theta = np.array([2.5, -0.4, math.pi, 1.2])
    for dofs in ("xy", "xrz", "y", "rz"):
        field = potential_field(d, theta, mixed, dofs=dofs, form=forms)
        for i, curves in enumerate([own[0], shared.row(1), own[2], own[3]]):
            alone = potential_field(float(d[i]), float(theta[i]), curves, dofs=dofs,
                                    form=str(forms[i]))
            assert same_bits(field[i], alone), (dofs, i, field[i], alone)
    # robot 2 (d = 0.9) is inside its own d0 = 1.0 only: a non-zero offset
    assert potential_field(d, theta, mixed, dofs="xy", form=forms)[2].any()


def test_validation_errors():
    two = CurveBatch.of(default_curves(), 2)
    one = CurveBatch.of(power_curves(), 1)
    with pytest.raises(ValueError, match=r"rows\[0\]: 1 robot\(s\) for a part of 2 rows"):
        MixedCurveBatch((two,), (np.array([0]),))
    with pytest.raises(ValueError, match=r"rows\[1\]: 2 robot\(s\) for a part of 1 rows"):
        MixedCurveBatch((two, one), (np.array([0, 1]), np.array([2, 3])))
    with pytest.raises(ValueError, match="one index array per part"):
        MixedCurveBatch((two, one), (np.array([0, 1]),))
    for rows in ((np.array([0, 1]), np.array([1])),    # robot 1 twice, no robot 2
                 (np.array([0, 1]), np.array([3])),    # robot 2 missing
                 (np.array([-1, 1]), np.array([0]))):  # a negative index
        with pytest.raises(ValueError, match="exactly once"):
            MixedCurveBatch((two, one), rows)
    assert MixedCurveBatch((two, one), (np.array([2, 0]), np.array([1]))).d0.tolist() == \
        [0.8, 1.0, 0.8]
    with pytest.raises(ValueError, match="own: expected 2 entries"):
        MixedCurveBatch.combine(two, [None, None, power_curves()])


def test_rows_are_a_copy_of_the_callers_arrays():
    """Like CurveBatch.params ('a copy: the batch is a value'), the rows of a constructed
    batch should not follow later changes of the arrays they were built from."""
    a, b = CurveBatch.of(default_curves(), 1), CurveBatch.of(power_curves(), 1)
    r0, r1 = np.array([0]), np.array([1])
    mixed = MixedCurveBatch((a, b), (r0, r1))
    with contextlib.suppress(ValueError):  # frozen in place also keeps the batch valid
        r1[0] = 0
    assert mixed.rows[1].tolist() == [1]
    assert mixed.d0.tolist() == [0.8, 1.0]


@pytest.mark.xfail(strict=True, reason="bug (CurveBatch.of, pre-existing): a Monotone curve "
                   "read from a file is evaluated from its re-multiplied ratios in a batch, "
                   "not from its stored values as GainCurves.k does (1 ulp apart)")
def test_monotone_from_a_file_evaluates_as_its_gain_curves():
    """values (3.27, 2.98, 1.81, 1.32) at knots (0.1, 0.3, 0.5, 0.7): at d = 0.5 GainCurves.k
    gives 1.81, the batch 3.27 * (2.98 / 3.27) * (1.81 / 2.98) = 1.8100000000000003."""
    own = GainCurves.from_dict({"version": 1, "d0": 0.8, "vanish_at_d0": False, "curves": {
        "k_x": {"family": "constant", "value": 0.0},
        "k_y": {"family": "monotone", "knots": [0.1, 0.3, 0.5, 0.7],
                "values": [3.27, 2.98, 1.81, 1.32]},
        "k_rz": {"family": "constant", "value": 0.0}}})
    assert own.k("k_y", 0.5) == 1.81
    mixed = MixedCurveBatch.combine(CurveBatch.of(default_curves(), 2), [None, own])
    assert mixed.k("k_y", np.full(2, 0.5))[1] == 1.81


# --------------------------------------------------------------------- property: exact rows
@st.composite
def some_curves(draw: st.DrawFn) -> GainCurves:
    """Curves of a random structure: each curve any family, d0 in [0.5, 1.2], its own d_min,
    taper on or off, taper width up to d0 - d_min."""
    d0 = draw(st.floats(0.5, 1.2))
    d_min = draw(st.floats(0.01, 0.1))
    knots = tuple(round(f * d0, 4) for f in (0.15, 0.5, 0.9))

    def one():
        return any_curve(draw, knots)

    width = draw(st.floats(0.05, 1.0)) * (d0 - d_min)
    return GainCurves(one(), one(), one(), d0=d0, d_min=d_min,
                      vanish_at_d0=draw(st.booleans()), vanish_width=width)


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_property_combine_k_is_each_robots_gain_curves_k(data):
    """N robots (1..6) assigned to 2-3 different GainCurves or to their shared row: every
    robot's k of every curve == its own curves' GainCurves.k, bit for bit, for d in [0, 1.5]."""
    n = data.draw(st.integers(1, 6), label="n")
    choices = data.draw(st.lists(some_curves(), min_size=2, max_size=3), label="curves")
    pick = data.draw(st.lists(st.integers(-1, len(choices) - 1), min_size=n, max_size=n),
                     label="assignment")
    seed = data.draw(st.integers(0, 2**16), label="shared seed")
    shared = shared_batch(n, seed)
    own = [None if j < 0 else choices[j] for j in pick]
    d = np.array(data.draw(st.lists(st.floats(0.0, 1.5), min_size=n, max_size=n), label="d"))
    mixed = MixedCurveBatch.combine(shared, own)
    if all(c is None for c in own):
        assert mixed is shared
    for name in NAMES:
        k = mixed.k(name, d)
        row_k = shared.k(name, d)
        for i, curves in enumerate(own):
            expected = row_k[i] if curves is None else curves.k(name, float(d[i]))
            assert same_bits(k[i], expected), (name, i, k[i], expected)
    expected_d0 = [shared.d0 if c is None else c.d0 for c in own]
    assert np.broadcast_to(mixed.d0, (n,)).tolist() == expected_d0


# ---------------------------------------------------------------------------- forms
def test_f_x_with_a_form_per_robot_is_each_rows_scalar_form():
    """theta = pi, d = 0.3, k = 1, d0 = 0.8: patent 1 * (+1 * -0.3 + 0.8) = 0.5, directional
    sgn(cos pi) = -1 -> -0.5; row 2 (theta = 0.5, k = -2) compared with its scalar form."""
    d = np.array([0.3, 0.3, 0.4, 0.6])
    theta = np.array([math.pi, math.pi, 0.5, -2.0])
    k = np.array([1.0, 1.0, -2.0, 0.7])
    forms = np.array(["patent", "directional", "directional", "patent"], dtype=object)
    out = f_x(d, theta, k, 0.8, forms)
    assert out[0] == pytest.approx(0.5) and out[1] == pytest.approx(-0.5)
    for i in range(4):
        assert out[i] == f_x(d[i], theta[i], k[i], 0.8, str(forms[i])), i
    # one form for all still works, and a (N,) str array of numpy dtype too
    assert same_bits(f_x(d, theta, k, 0.8, "directional"),
                     [f_x(d[i], theta[i], k[i], 0.8, "directional") for i in range(4)])
    assert same_bits(f_x(d, theta, k, 0.8, forms.astype(str)), out)


def test_check_form_names_a_bad_value_in_an_array():
    good = np.array(["patent", "directional"], dtype=object)
    assert check_form(good) is good
    assert check_form("directional") == "directional"
    with pytest.raises(ValueError, match=r"form: unknown value 'bogus'; choose from "
                                         r"\['patent', 'directional'\]"):
        check_form(np.array(["patent", "bogus", "directional"], dtype=object))
    with pytest.raises(ValueError, match="'bogus'"):
        potential_field(np.array([0.3, 0.3]), np.array([0.0, 0.0]), default_curves(),
                        form=np.array(["directional", "bogus"]))


# ----------------------------------------------------------------------- the controller
def test_controller_set_robot_curves_and_back():
    ctrl = PatentController(n_robots=3)
    assert isinstance(ctrl.curve_batch, CurveBatch)
    robot1 = np.array([False, True, False])
    own = piecewise_curves()
    ctrl.set_robot_curves(robot1, own)
    batch = ctrl.curve_batch
    assert isinstance(batch, MixedCurveBatch)
    assert batch.row(1).to_dict() == own.to_dict()
    assert batch.row(0).to_dict() == batch.row(2).to_dict() == default_curves().to_dict()
    assert batch.d0.tolist() == [0.8, 1.0, 0.8]
    with pytest.raises(TypeError, match="GainCurves or None"):
        ctrl.set_robot_curves(robot1, own.to_dict())
    ctrl.set_robot_curves(robot1, None)
    assert type(ctrl.curve_batch) is CurveBatch
    assert ctrl.curve_batch.row(1).to_dict() == default_curves().to_dict()


def test_controller_set_robot_form():
    ctrl = PatentController(n_robots=3)
    assert ctrl.forms.shape == (3,) and ctrl.forms.tolist() == ["patent"] * 3
    ctrl.set_robot_form(np.array([True, False, True]), "directional")
    assert ctrl.forms.tolist() == ["directional", "patent", "directional"]
    with pytest.raises(ValueError, match=r"'sideways'.*'directional'"):
        ctrl.set_robot_form(np.array([False, True, False]), "sideways")
    assert ctrl.forms.tolist() == ["directional", "patent", "directional"]  # unchanged
    ctrl.set_robot_form(np.array([True, False, False]), None)  # back to avoidance.form
    assert ctrl.forms.tolist() == ["patent", "patent", "directional"]


def test_set_curve_params_while_a_robot_holds_its_own_curves():
    """The shared rows move; robot 1 keeps its own curves, and its row is kept for when it
    returns."""
    ctrl = PatentController(n_robots=3)
    t = default_curves()
    ctrl.set_robot_curves(np.array([False, True, False]), power_curves())
    params = t.params_from_vectors(np.random.default_rng(7).uniform(-1, 1, (3, t.n_params())))
    ctrl.set_curve_params(params)
    batch = ctrl.curve_batch
    assert isinstance(batch, MixedCurveBatch)
    assert batch.row(1).to_dict() == power_curves().to_dict()
    for i in (0, 2):
        assert batch.row(i).to_dict() == t.with_param_row(params[i]).to_dict()
    with pytest.raises(ValueError, match="set_curve_params: expected shape"):
        ctrl.set_curve_params(np.zeros((3, power_curves().n_params())))
    ctrl.set_robot_curves(np.array([False, True, False]), None)
    assert ctrl.curve_batch.row(1).to_dict() == t.with_param_row(params[1]).to_dict()


def test_single_robot_controller_curves_follow_its_own():
    ctrl = PatentController()
    own = monotone_curves()
    ctrl.set_robot_curves(np.array([True]), own)
    assert ctrl.curves.to_dict() == own.to_dict()
    other = dataclasses.replace(default_curves(), k_x=Constant(0.5))
    ctrl.set_curves(other)  # the parameter row changes; the robot keeps its own curves
    assert ctrl.curves.to_dict() == own.to_dict()
    ctrl.set_robot_curves(np.array([True]), None)
    assert ctrl.curves.to_dict() == other.to_dict()


# -------------------------------------------------------------------------------- the env
def play(env, seed: int, options: dict, action: np.ndarray | None = None,
         rng: np.random.Generator | None = None, max_steps: int = 2000):
    """One episode; returns (observations, rewards, terminated, truncated, infos)."""
    obs, _ = env.reset(seed=seed, options=options)
    observations, rewards, infos = [obs], [], []
    for _ in range(max_steps):
        a = action if rng is None else rng.uniform(-1, 1, env.action_space.shape).astype(
            np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            return np.array(observations), np.array(rewards), terminated, truncated, infos
    raise AssertionError(f"the episode did not end in {max_steps} steps")


def assert_same(a, b, where: str = "") -> None:
    """Equal nested info values: dicts key by key, arrays bit for bit (NaN == NaN)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{where}: keys differ"
        for key in a:
            assert_same(a[key], b[key], f"{where}.{key}")
        return
    x, y = np.asarray(a), np.asarray(b)
    if x.dtype == object or y.dtype == object or x.dtype.kind in "US":
        assert x.tolist() == y.tolist(), where
    else:
        assert np.array_equal(x, y, equal_nan=True), f"{where}: {x} != {y}"


def template_play(kwargs: dict, seed: int, options: dict):
    env = gym.make(ENV_ID, **kwargs)
    try:
        return env, play(env, seed, options, action=env.unwrapped.episodes.template_action)
    finally:
        env.close()


SPECS = [EpisodeSpec("pillars", 3, 0.7), EpisodeSpec("crowd", 5, 0.5),
         EpisodeSpec("slalom", 2, 0.9)]
CASES = [(piecewise_curves(), "directional"), (default_curves(), "directional"),
         (monotone_curves(), "patent")]


def test_vector_env_held_curves_equal_envs_built_with_them():
    """Sub-env i with options curves=C_i, form=F_i, under random actions, plays exactly what a
    single env built with curves=C_i and avoidance.form=F_i plays under its template action:
    the same rewards every step, the same end step and flags, the same episode metrics."""
    n = len(SPECS)
    envs = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        autoreset_mode="Disabled")
    try:
        envs.reset(seed=[env_seed(s, 0) for s in SPECS],
                   options={"episodes": [dict(s.options(), curves=c, form=f)
                                         for s, (c, f) in zip(SPECS, CASES)]})
        rng = np.random.default_rng(0)
        rewards: list[list[float]] = [[] for _ in SPECS]
        ends: list[tuple[bool, bool] | None] = [None] * n
        metrics: list[dict | None] = [None] * n
        for _ in range(2000):
            if all(e is not None for e in ends):
                break
            actions = rng.uniform(-1.0, 1.0, envs.action_space.shape).astype(np.float32)
            _, reward, terminated, truncated, info = envs.step(actions)
            for i in range(n):
                if ends[i] is None:
                    rewards[i].append(reward[i])
                    if terminated[i] or truncated[i]:
                        ends[i] = (bool(terminated[i]), bool(truncated[i]))
                        metrics[i] = {k: v[i] for k, v in info["episode_metrics"].items()
                                      if not k.startswith("_")}
        assert all(e is not None for e in ends), "a sub-env did not end"
    finally:
        envs.close()
    for i, (spec, (curves, form)) in enumerate(zip(SPECS, CASES)):
        kwargs = {"curves": curves.to_dict(), "controller": {"avoidance": {"form": form}}}
        _, (_, r, terminated, truncated, infos) = template_play(kwargs, env_seed(spec, 0),
                                                                spec.options())
        assert len(r) == len(rewards[i]), (spec, len(r), len(rewards[i]))
        assert np.array_equal(r, np.array(rewards[i])), spec
        assert (terminated, truncated) == ends[i], spec
        assert_same(infos[-1]["episode_metrics"], metrics[i], f"{spec}.episode_metrics")
        # the held curves matter: the env's own template plays this episode differently
        _, (_, r_own, *_) = template_play({}, env_seed(spec, 0), spec.options())
        assert not np.array_equal(r_own, r), spec


def test_single_env_reset_curves_option_equals_env_built_with_them():
    """reset(options={'curves': mapping, 'form': ...}) plays what an env built with them plays
    (observations but their action entries, rewards, every info entry); the observation's
    action entries keep the env's own template vector. A later reset without the options
    runs the env's own template curves and form again, as a fresh env does."""
    spec = SPECS[0]
    seed = env_seed(spec, 0)
    curves = piecewise_curves()
    env = gym.make(ENV_ID)
    try:
        core = env.unwrapped.episodes
        held = play(env, seed, dict(spec.options(), curves=curves.to_dict(),
                                    form="directional"), rng=np.random.default_rng(1))
        assert env.unwrapped.curves.to_dict() == curves.to_dict()
        assert env.unwrapped.render_frame().d0 == 1.0
        built_env, built = template_play(
            {"curves": curves.to_dict(), "controller": {"avoidance": {"form": "directional"}}},
            seed, spec.options())
        na_held, na_built = core.n_action, built_env.unwrapped.episodes.n_action
        assert na_held != na_built  # the held curves have another structure (8 vs 6 params)
        assert np.array_equal(held[0][:, :-na_held], built[0][:, :-na_built])
        assert (held[0][:, -na_held:] == core.template_action).all()
        assert np.array_equal(held[1], built[1])
        assert held[2:4] == built[2:4]
        for t, (a, b) in enumerate(zip(held[4], built[4])):
            assert_same(a, b, f"step {t}")

        again = play(env, seed + 1, spec.options(), action=core.template_action)
        assert type(core.controller.curve_batch) is CurveBatch
        assert core.controller.forms.tolist() == ["patent"]
        _, fresh = template_play({}, seed + 1, spec.options())
        assert np.array_equal(again[0], fresh[0])
        assert np.array_equal(again[1], fresh[1])
        assert again[2:4] == fresh[2:4]
        assert_same(again[4][-1], fresh[4][-1], "last info")
    finally:
        env.close()


@pytest.mark.parametrize(("options", "message"), [
    ({"curves": 3}, r"options\['curves'\]: must be GainCurves or a curve-file mapping, got int"),
    ({"curves": {"bogus": 1}}, r"options\['curves'\]: bogus: unknown key"),
    ({"curves": dict(default_curves().to_dict(), d0=-1.0)}, r"options\['curves'\]: d0"),
    ({"form": "sideways"},
     r"options\['form'\]: unknown value 'sideways'; choose from \['patent', 'directional'\]"),
])
def test_bad_curves_and_form_options_name_the_option(options, message):
    env = gym.make(ENV_ID)
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode="Disabled")
    try:
        with pytest.raises(ValueError, match=message):
            env.reset(seed=0, options=options)
        with pytest.raises(ValueError, match=message):
            envs.reset(seed=0, options={"episodes": [{}, options]})
        with pytest.raises(ValueError, match=message):
            envs.reset(seed=0, options=options)
    finally:
        env.close()
        envs.close()


def test_k_runs_one_formula_call_per_structure_of_each_curve():
    """Robots of parts with different d0 and taper but one structure of a curve share one
    CurveGroup of it, with each robot's own d0, d_min and taper width in its row; the
    robots' values are those of their own curves (hand-computed for the power k_x)."""
    a = power_curves()  # k_x power, no taper, d0 1.0, d_min 0.1
    b = dataclasses.replace(power_curves(), k_x=Power(1.0, 1.0), d0=0.5, d_min=0.05)
    c = constant_curves(2.0)  # constant everywhere, d0 0.8
    shared = shared_batch(4, seed=2)
    mixed = MixedCurveBatch.combine(shared, [b, c, a, None])
    assert len(mixed.parts) == 4
    (k_x_power,) = [g for g in mixed.groups["k_x"] if isinstance(g.curve, Power)]
    assert k_x_power.rows.tolist() == [0, 2]
    assert k_x_power.d0.tolist() == [0.5, 1.0] and k_x_power.d_min.tolist() == [0.05, 0.1]
    assert k_x_power.taper_width is None
    assert not k_x_power.params.flags.writeable
    # the shared default row (k_x constant, tapered) and c (constant, no taper) differ in taper
    assert sorted(len(g.rows) for g in mixed.groups["k_x"]) == [1, 1, 2]
    d = np.array([0.3, 0.3, 0.3, 0.3])
    k = mixed.k("k_x", d, mixed.d0)
    assert k[0] == pytest.approx(1.0 * (0.2 / 0.5) ** 1.0)  # b: a (d0 - d) / d0 ** b
    assert k[2] == pytest.approx(0.5 * (0.7 / 1.0) ** 2.0)  # a
    assert k[1] == 2.0
    assert same_bits(k[3], shared.k("k_x", d)[3])


def test_power_curve_of_one_robot_has_the_bits_of_gain_curves_k():
    """A power curve evaluates through the same power loop for a batch of one, a batch row and
    a scalar GainCurves.k (numpy's vectorised and scalar pow may differ by an ulp: before,
    this batch of one gave 0.9671604302950783 and GainCurves.k 0.9671604302950784)."""
    c = GainCurves(Constant(0.0), Power(1.0, 2.0), Constant(0.0), d0=1.1533068997265004,
                   d_min=0.019095128748660865, vanish_at_d0=False, vanish_width=1.0)
    expected = c.k("k_y", 0.0)
    assert same_bits(CurveBatch.of(c, 1).k("k_y", np.array([0.0]))[0], expected)
    assert same_bits(CurveBatch.of(c, 5).k("k_y", np.zeros(5)), np.full(5, expected))
    mixed = MixedCurveBatch.combine(shared_batch(2), [c, None])
    assert same_bits(mixed.k("k_y", np.zeros(2))[0], expected)
