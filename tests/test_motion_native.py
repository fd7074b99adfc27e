"""The compiled module 1005 (``follow_env.controller.motion_native``) against its numpy
reference, ``PatentController._motion_numpy``.

One call of the kernel does, for N robots, the position loops with their resets
(``_position_loops``, ``_loop_twist``, ``PID.reset`` / ``PID.step``), ``limit_twist``,
``Kinematics.inverse`` with ``saturate_wheels`` and the head loop (``_head_targets``,
``HeadController.step``). Both do the same arithmetic in the same order, so the twists, wheel
speeds, head set-points and every loop state (integral, derivative, previous error, whether
there is one, the twist sent) must agree bit for bit (signed zeros and nans included, not a
nan's own bits: see ``assert_same``), tick after tick, for every configuration the
controller supports. The kernel checks its arguments before it writes anything (TypeError
for an argument it does not take, ValueError for a dt that is not > 0) and releases them on
every path; a controller whose loops, head or kinematics have their own code keeps it.

Every kernel-vs-numpy test is skipped when the extension is not built (CI builds it).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from conftest import assert_rejected, assert_same, check_native_switch, controller_readings
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.controller import PatentController, controller
from follow_env.controller.config import ControllerConfig, MotionConfig
from follow_env.controller.controller import Perception, use_native_motion
from follow_env.controller.motion import PID, Differential, Kinematics, PIDConfig
from follow_env.controller.obstacle import ObstacleReading
from follow_env.controller.presets import preset
from follow_env.controller.readings import stack
from follow_env.controller.robot import BaseConfig, HeadConfig, RobotConfig
from follow_env.native import libm_differs

requires_native = pytest.mark.skipif(
    not controller.MOTION_NATIVE,
    reason="follow_env.controller.motion_native is not built (pip install -e . needs a C "
           "compiler) or FOLLOW_ENV_NATIVE=0: only the numpy module 1005 is available")

STATES = ("integral", "derivative", "_prev_error", "_has_prev")


def perception(person: np.ndarray, person_z: np.ndarray, head: np.ndarray,
               dt: np.ndarray) -> Perception:
    """A batched perception with what module 1005 reads: the person (N, 2) [m] and height
    (N,) [m], the head angles (N, 2) [rad] (yaw and pitch as the strided columns
    ``perceive`` gives) and dt (N,) [s]."""
    n = person.shape[0]
    obstacle = ObstacleReading(d=np.full(n, np.inf), theta=np.full(n, np.nan),
                               r=np.full((n, 2), np.nan), point=np.full((n, 2), np.nan))
    return Perception(t=np.zeros(n), dt=dt, pose=np.zeros((n, 3)), twist=np.zeros((n, 3)),
                      person_fix=person, person=person,
                      person_visible=np.isfinite(person).all(axis=1), person_z=person_z,
                      obstacle=obstacle, head_yaw=head[:, 0], head_pitch=head[:, 1],
                      points=np.zeros((n, 0, 2)), points_d=np.zeros((n, 0)),
                      observation=None)


def state(ctrl: PatentController) -> list[np.ndarray]:
    """Everything module 1005 keeps from one tick to the next."""
    return [ctrl._twist, *(getattr(pid, name) for pid in (ctrl.pid_x, ctrl.pid_y, ctrl.pid_rz)
                           for name in STATES)]


class Counting:
    """The loaded kernel, counting its calls (to prove the compiled path ran)."""

    def __init__(self) -> None:
        self.kernel = controller._MOTION_EXTENSION
        self.calls = 0

    def tick(self, *args):
        self.calls += 1
        return self.kernel.tick(*args)


# -------------------------------------------------------------------- random configurations
def _limits(draw: st.DrawFn, span: float) -> tuple[float, float]:
    kind = draw(st.sampled_from(["random", "zero lower", "zero upper", "open"]))
    if kind == "zero lower":
        return 0.0, draw(st.floats(0.1, span))
    if kind == "zero upper":
        return -draw(st.floats(0.1, span)), 0.0
    if kind == "open":
        return -math.inf, math.inf
    return -draw(st.floats(0.05, span)), draw(st.floats(0.05, span))


@st.composite
def pid_configs(draw: st.DrawFn) -> PIDConfig:
    """Every PID option: P only to PID, an output limit or none, an integral limit of 0,
    finite or none, an unfiltered or filtered derivative."""
    return PIDConfig(kp=draw(st.sampled_from([0.0, 1.0]) | st.floats(0.0, 4.0)),
                     ki=draw(st.just(0.0) | st.floats(0.0, 4.0)),
                     kd=draw(st.just(0.0) | st.floats(0.0, 0.6)),
                     out_limit=draw(st.just(math.inf) | st.floats(0.05, 3.0)),
                     i_limit=draw(st.sampled_from([0.0, math.inf]) | st.floats(0.0, 2.0)),
                     d_filter_tau=draw(st.just(0.0) | st.floats(1e-3, 0.3)))


@st.composite
def configs(draw: st.DrawFn) -> ControllerConfig:
    """A controller of any base, head and motion options module 1005 has."""
    base = BaseConfig(kind=draw(st.sampled_from(["differential", "mecanum", "omni3"])),
                      wheel_radius=draw(st.floats(0.03, 0.15)),
                      track_width=draw(st.floats(0.2, 0.6)),
                      half_length=draw(st.floats(0.1, 0.3)),
                      half_width=draw(st.floats(0.1, 0.3)),
                      omni_radius=draw(st.floats(0.1, 0.3)),
                      max_wheel_speed=draw(st.floats(0.5, 40.0)))
    head = HeadConfig(dof=draw(st.sampled_from([0, 1, 2])),
                      pivot=(draw(st.floats(-0.2, 0.2)), draw(st.floats(-0.2, 0.2)),
                             draw(st.floats(0.3, 1.5))),
                      yaw_limits=_limits(draw, 3.0), pitch_limits=_limits(draw, 1.0),
                      max_rate=draw(st.floats(0.1, 6.0)),
                      fixed_pitch=draw(st.sampled_from([0.0, -0.0]) | st.floats(-0.5, 0.5)),
                      pitch_rule=draw(st.sampled_from(["elevation", "patent"])))
    positive = st.floats(0.05, 5.0)
    motion = MotionConfig(pid_x=draw(pid_configs()), pid_y=draw(pid_configs()),
                          pid_rz=draw(pid_configs()),
                          v_max=tuple(draw(positive) for _ in range(3)),
                          a_max=tuple(draw(positive) for _ in range(3)),
                          heading_gate=draw(st.booleans()), face_person=draw(st.booleans()),
                          head_kp=draw(st.floats(0.1, 30.0)))
    return ControllerConfig(robot=RobotConfig(base=base, head=head), motion=motion)


def _sprinkle(rng: np.random.Generator, x: np.ndarray, values: list[float],
              p: float = 0.1) -> np.ndarray:
    """``x`` with some entries replaced by special ``values``."""
    hit = rng.random(x.shape) < p
    x[hit] = rng.choice(values, size=int(hit.sum()))
    return x


def tick_inputs(rng: np.random.Generator, n: int, same_dt: bool
                ) -> tuple[np.ndarray, np.ndarray, Perception]:
    """``(p12, following, perception)`` of one tick: ordinary values with nan rows, inf,
    signed zeros and exact limits sprinkled in."""
    p12 = _sprinkle(rng, rng.normal(0.0, 2.0, (n, 2)),
                    [np.nan, 0.0, -0.0, np.inf, -np.inf, math.pi, -math.pi, 5.0])
    person = rng.uniform(-4.0, 4.0, (n, 2))
    rows = rng.random(n)
    person[rows < 0.15] = np.nan  # a person row unknown
    person[(rows >= 0.15) & (rows < 0.2), 0] = np.inf
    person[(rows >= 0.2) & (rows < 0.25)] = 0.0
    person_z = _sprinkle(rng, rng.uniform(0.0, 2.0, n), [np.nan, 0.0, 1.1])
    head = _sprinkle(rng, rng.uniform(-3.0, 3.0, (n, 2)),
                     [np.nan, 0.0, -0.0, 0.6, -0.6, 2.5, -2.5])
    dt = np.full(n, rng.uniform(0.001, 0.2)) if same_dt else rng.uniform(0.001, 0.2, n)
    following = rng.random(n) < rng.uniform(0.0, 1.0)
    return p12, following, perception(person, person_z, head, dt)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # nan inputs
@requires_native
@settings(max_examples=150, deadline=None)
@given(config=configs(), n=st.integers(1, 9), ticks=st.integers(1, 6),
       seed=st.integers(0, 2**32 - 1), same_dt=st.booleans())
def test_the_kernel_is_the_numpy_path_bit_for_bit(config, n, ticks, seed, same_dt):
    rng = np.random.default_rng(seed)
    fast, reference = (PatentController(config, n_robots=n) for _ in range(2))
    for k in range(ticks):
        between = rng.integers(0, 4)  # between ticks: nothing, reset, stop or start some
        mask = rng.random(n) < 0.4
        for ctrl in (fast, reference):
            (lambda m: None, ctrl.reset, ctrl.stop, ctrl.start)[between](mask)
        p12, following, seen = tick_inputs(rng, n, same_dt)
        with use_native_motion(True):
            got = fast._motion(p12, following, seen)
        with use_native_motion(False):
            want = reference._motion(p12, following, seen)
        for name, a, b in zip(("twist", "wheels", "head"), got, want):
            assert_same(a, b, f"tick {k}: {name}")
        for j, (a, b) in enumerate(zip(state(fast), state(reference))):
            assert_same(a, b, f"tick {k}: state {j}")


@requires_native
@pytest.mark.parametrize("name", ["default", "omni_fixed_head", "diff_yaw_pitch_head"])
@pytest.mark.parametrize("n_robots", [None, 3])
def test_controller_steps_take_the_kernel_and_give_the_numpy_commands(name, n_robots,
                                                                      monkeypatch):
    """``step(readings)`` of a whole controller, single-robot and batched: the kernel is
    called every tick (the perceived head angles are strided columns) and every command
    field equals the numpy controller's."""
    cfg = ControllerConfig() if name == "default" else preset(name)
    counting = Counting()
    fast, reference = (PatentController(cfg, n_robots=n_robots) for _ in range(2))
    rng = np.random.default_rng(3)
    for k in range(25):
        people = [None if rng.random() < 0.2 else rng.uniform([0.5, -2.0], [4.0, 2.0])
                  for _ in range(n_robots or 1)]
        heads = rng.uniform(-0.5, 0.5, (n_robots or 1, 2))
        readings = [controller_readings(cfg, person, t=0.05 * k, z=1.5, head=head,
                                        lidar_points=[(1.0, 0.4)])
                    for person, head in zip(people, heads)]
        obs = readings[0] if n_robots is None else stack(readings)
        if k == 12:
            for ctrl in (fast, reference):
                ctrl.stop()
        if k == 16:
            for ctrl in (fast, reference):
                ctrl.start()
        monkeypatch.setattr(controller._MOTION, "active", counting)
        got = fast.step(obs)
        monkeypatch.setattr(controller._MOTION, "active", None)
        want = reference.step(obs)
        for field in ("wheel_speeds", "body_velocity", "head_targets", "p12"):
            assert_same(getattr(got, field), getattr(want, field), f"tick {k}: {field}")
        for j, (a, b) in enumerate(zip(state(fast), state(reference))):
            assert_same(a, b, f"tick {k}: state {j}")
    assert counting.calls == 25


# -------------------------------------------------------------------- hand-computed ticks
def _one_tick(cfg: ControllerConfig, p12, following, person, person_z, head, dt,
              enabled=None) -> tuple[PatentController, tuple[np.ndarray, ...]]:
    n = len(p12)
    ctrl = PatentController(cfg, n_robots=n)
    if enabled is not None:
        ctrl.stop(~np.asarray(enabled))
    seen = perception(np.array(person, dtype=float), np.array(person_z, dtype=float),
                      np.array(head, dtype=float), np.array(dt, dtype=float))
    with use_native_motion(True):
        out = ctrl._motion(np.array(p12, dtype=float), np.array(following), seen)
    return ctrl, out


def _config(kind: str = "differential", head: HeadConfig | None = None,
            max_wheel_speed: float = 100.0, **motion) -> ControllerConfig:
    base = BaseConfig(kind=kind, wheel_radius=0.1, track_width=0.4, half_length=0.2,
                      half_width=0.1, max_wheel_speed=max_wheel_speed)
    settings = dict(pid_x=PIDConfig(kp=1.0), pid_y=PIDConfig(kp=1.0), pid_rz=PIDConfig(kp=2.0),
                    v_max=(1.0, 1.0, 3.0), a_max=(10.0, 10.0, 50.0))
    settings.update(motion)
    return ControllerConfig(robot=RobotConfig(base=base, head=head or HeadConfig(dof=0)),
                            motion=MotionConfig(**settings))


@requires_native
def test_hand_computed_differential_tick():
    """X loop ``vx = 1.0 * 0.8``, gated by ``cos(0.5)`` ([0107] heading); Rz loop
    ``wz = 2 * 0.5``; wheels ``(vx -+ wz * b / 2) / r``; a fixed head at 0."""
    ctrl, (twist, wheels, head) = _one_tick(
        _config(), p12=[(0.8, 0.5)], following=[True], person=[(2.0, 1.0)], person_z=[1.0],
        head=[(0.3, 0.1)], dt=[0.1])
    vx = 0.8 * math.cos(0.5)
    np.testing.assert_allclose(twist, [[vx, 0.0, 1.0]], rtol=1e-15)
    np.testing.assert_allclose(wheels, [[(vx - 0.2) / 0.1, (vx + 0.2) / 0.1]], rtol=1e-14)
    np.testing.assert_array_equal(head, [[0.0, 0.0]])
    assert ctrl.pid_x._has_prev[0] and ctrl.pid_x._prev_error[0] == 0.8
    # backing off is never gated; a pure integrator climbs by ki * e * dt
    cfg = _config(pid_x=PIDConfig(kp=1.0, ki=2.0), a_max=(0.5, 10.0, 50.0))
    ctrl, (twist, _, _) = _one_tick(cfg, p12=[(-0.3, 1.0)], following=[True],
                                    person=[(1.0, 0.0)], person_z=[1.0], head=[(0, 0)],
                                    dt=[0.1])
    # u = -0.3 + 2 * (-0.3) * 0.1 = -0.36, then |dv| <= a * dt = 0.05
    np.testing.assert_allclose(twist[0, 0], -0.05, rtol=1e-15)
    np.testing.assert_allclose(ctrl.pid_x.integral, [-0.06], rtol=1e-15)


@requires_native
def test_hand_computed_omni_tick_faces_the_person_and_scales_the_wheels():
    """Mecanum: X and Y loops on p12, the Rz loop on the bearing ``atan2(2, 2) = pi / 4``;
    the wheels ``(vx -+ vy -+ l wz) / r`` scaled by one factor under the 5 rad/s limit."""
    ctrl, (twist, wheels, _) = _one_tick(
        _config("mecanum", max_wheel_speed=5.0), p12=[(1.0, -0.5)], following=[True],
        person=[(2.0, 2.0)], person_z=[1.0], head=[(0, 0)], dt=[0.1])
    wz = 2.0 * math.pi / 4
    np.testing.assert_allclose(twist, [[1.0, -0.5, wz]], rtol=1e-15)
    lever = 0.3
    raw = np.array([1.0 + 0.5 - lever * wz, 1.0 - 0.5 + lever * wz,
                    1.0 - 0.5 - lever * wz, 1.0 + 0.5 + lever * wz]) / 0.1
    np.testing.assert_allclose(wheels, [raw * 5.0 / np.abs(raw).max()], rtol=1e-14)
    assert np.abs(wheels).max() == pytest.approx(5.0, rel=1e-15)
    # without a person (a nan row) the Rz loop is reset and wz = 0
    ctrl, (twist, _, _) = _one_tick(
        _config("mecanum"), p12=[(1.0, -0.5)], following=[True], person=[(np.nan, np.nan)],
        person_z=[1.0], head=[(0, 0)], dt=[0.1])
    assert twist[0, 2] == 0.0 and not ctrl.pid_rz._has_prev[0]


@requires_native
@pytest.mark.parametrize("rule", ["elevation", "patent"])
def test_hand_computed_head_tick(rule):
    """[0110] yaw on ``atan2(Y - by, X - bx)``; [0115] pitch on the elevation from the pivot
    or, literally, ``arctan(X / Z)``; each joint moves ``kp * dt`` of its error, at most
    ``max_rate * dt``, inside its limits."""
    head = HeadConfig(dof=2, pivot=(0.1, 0.0, 1.0), pitch_limits=(-0.6, 0.6), max_rate=2.5,
                      pitch_rule=rule)
    _, (_, _, angles) = _one_tick(_config(head=head, head_kp=4.0), p12=[(0.0, 0.0)],
                                  following=[False], person=[(2.1, 0.0)], person_z=[2.0],
                                  head=[(0.3, 0.0)], dt=[0.05])
    pitch_target = math.atan2(1.0, 2.0) if rule == "elevation" else 0.6  # atan2(2.1, 2) > 0.6
    np.testing.assert_allclose(angles, [[0.3 - 0.2 * 0.3, 0.2 * pitch_target]], rtol=1e-15)


@requires_native
def test_hand_computed_rest_and_nan_rows():
    """A robot not following steps its X loop from rest every tick (``u = kp e + ki e dt``)
    and is left at rest (its integral 0 again); a stopped one also has its Rz loop reset; a
    nan set-point gives a nan twist on its axis and nan wheels, and touches no other
    robot."""
    cfg = _config(pid_x=PIDConfig(kp=1.0, ki=1.0), pid_rz=PIDConfig(kp=2.0, ki=1.0))
    ctrl, (twist, wheels, _) = _one_tick(
        cfg, p12=[(0.4, 0.1), (0.4, 0.1), (np.nan, 0.1)], following=[False, False, True],
        person=[(1.0, 0.0)] * 3, person_z=[1.0] * 3, head=[(0, 0)] * 3, dt=[0.1] * 3,
        enabled=[True, False, True])
    np.testing.assert_allclose(twist[:2, 0], [(0.4 + 0.4 * 0.1) * math.cos(0.1)] * 2, rtol=1e-15)
    np.testing.assert_array_equal(ctrl.pid_x.integral, [0.0, 0.0, np.nan])
    np.testing.assert_array_equal(ctrl.pid_rz.integral[:2], [0.1 * 0.1, 0.0])
    assert np.isnan(twist[2, 0]) and np.isnan(wheels[2]).all()
    assert np.isfinite(twist[:2]).all() and np.isfinite(wheels[:2]).all()


# -------------------------------------------------------------------- dt and the split
@requires_native
@pytest.mark.parametrize("bad", [0.0, -0.05, np.nan])
def test_a_bad_dt_raises_before_anything_changes(bad):
    cfg = _config(pid_x=PIDConfig(kp=1.0, ki=1.0, kd=0.2))
    rng = np.random.default_rng(0)
    ctrl = PatentController(cfg, n_robots=4)
    for _ in range(2):
        p12, following, seen = tick_inputs(rng, 4, False)
        ctrl._motion(p12, following, seen)
    before = [a.copy() for a in state(ctrl)]
    p12, following, seen = tick_inputs(rng, 4, False)
    seen.dt[2] = bad
    with use_native_motion(True), pytest.raises(ValueError, match=r"dt: must be > 0 \[s\]"):
        ctrl._motion(p12, following, seen)
    for a, b in zip(state(ctrl), before):
        assert_same(a, b, "after the error")
    with use_native_motion(False), pytest.raises(ValueError, match=r"dt: must be > 0 \[s\]"):
        ctrl._motion(p12, following, seen)


@requires_native
def test_overridden_parts_keep_their_code(monkeypatch):
    """A subclass overriding a step the kernel stands for gets its override (the numpy
    path); so does a controller given a PID, head or kinematics with their own steps, and
    one given other gains gets the kernel with those gains."""

    class StillLoops(PatentController):
        def _position_loops(self, p12, following, person, dt):
            return np.full((self.n, 3), 0.125)

    class OwnTwist(PatentController):
        def _loop_twist(self, p12, person, dt, rest, stopped):
            return np.full((self.n, 3), -0.125)

    class FixedHead(PatentController):
        def _head_targets(self, perception):
            return np.full((self.n, 2), 0.25)

    class CountingPID(PID):
        steps = 0

        def step(self, error, dt):
            CountingPID.steps += 1
            return super().step(error, dt)

    class Doubled(Differential):
        def inverse(self, twist):
            return 2.0 * super().inverse(twist)

    cfg = _config(head=HeadConfig(dof=2), a_max=(50.0, 50.0, 50.0))
    rng = np.random.default_rng(1)
    p12, following, seen = tick_inputs(rng, 3, False)
    following[:] = True
    counting = Counting()
    monkeypatch.setattr(controller._MOTION, "active", counting)
    twist, _, _ = StillLoops(cfg, n_robots=3)._motion(p12, following, seen)
    np.testing.assert_array_equal(twist, np.full((3, 3), 0.125))
    twist, _, _ = OwnTwist(cfg, n_robots=3)._motion(p12, following, seen)
    np.testing.assert_array_equal(twist, np.full((3, 3), -0.125))
    _, _, head = FixedHead(cfg, n_robots=3)._motion(p12, following, seen)
    np.testing.assert_array_equal(head, np.full((3, 2), 0.25))
    assert counting.calls == 0

    ctrl = PatentController(cfg, n_robots=3)
    ctrl._motion(p12, following, seen)
    assert counting.calls == 1
    ctrl.pid_x = CountingPID(cfg.motion.pid_x, 3)
    ctrl._motion(p12, following, seen)
    assert CountingPID.steps == 1 and counting.calls == 1
    ctrl.pid_x = PID(cfg.motion.pid_x, 3)
    ctrl.kinematics = Doubled(0.1, 0.4)
    twist, wheels, _ = ctrl._motion(p12, following, seen)
    np.testing.assert_array_equal(wheels, 2.0 * Kinematics.inverse(ctrl.kinematics, twist))
    assert counting.calls == 1

    # other gains on a plain controller: the kernel, with the new gains
    fast, reference = (PatentController(cfg, n_robots=3) for _ in range(2))
    for ctrl in (fast, reference):
        ctrl.pid_x.config = PIDConfig(kp=0.3, ki=0.7, kd=0.05, d_filter_tau=0.02)
        ctrl.head.kp = 9.0
    got = fast._motion(p12, following, seen)
    assert counting.calls == 2
    monkeypatch.setattr(controller._MOTION, "active", None)
    with use_native_motion(False):
        want = reference._motion(p12, following, seen)
    for a, b in zip((*got, *state(fast)), (*want, *state(reference))):
        assert_same(a, b, "other gains")


# -------------------------------------------------------------------- bad arguments
def _arguments(n: int = 3) -> tuple[list, PatentController]:
    """A valid argument list of ``tick`` for a fresh controller of ``n`` robots."""
    ctrl = PatentController(_config(head=HeadConfig(dof=2)), n_robots=n)
    rng = np.random.default_rng(2)
    p12, following, seen = tick_inputs(rng, n, False)
    loops = [getattr(pid, name) for pid in (ctrl.pid_x, ctrl.pid_y, ctrl.pid_rz)
             for name in STATES]
    return [ctrl._motion_params(), ctrl.kinematics._matrix_t, ctrl._v_max, ctrl._a_max, p12,
            following, ctrl.following_enabled, seen.person, seen.person_z, seen.head_yaw,
            seen.head_pitch, seen.dt, ctrl._twist, *loops, np.full((n, 3), 7.0),
            np.full((n, 2), 7.0), np.full((n, 2), 7.0)], ctrl


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # nan inputs
@requires_native
def test_bad_arguments_raise_write_nothing_and_release_their_buffers():
    kernel = controller._MOTION_EXTENSION
    good, _ = _arguments()
    n = 3
    floats = [k for k in range(len(good)) if good[k].dtype == np.float64]
    bools = [k for k in range(len(good)) if good[k].dtype == np.bool_]
    writable = list(range(13, len(good)))
    bad: dict[int, list] = {k: [] for k in range(len(good))}
    for k, value in enumerate(good):
        rows = np.concatenate([value, value[:1]])  # one row too many
        bad[k] += [rows, value[None], None, "array", value.tolist()]
        if value.ndim == 2:
            bad[k] += [value[:, :1].copy(), value.reshape(-1)]
    for k in floats:
        bad[k] += [good[k].astype(np.float32), good[k].astype(np.int64),
                   good[k].astype(np.complex128)]
    for k in bools:
        bad[k] += [good[k].astype(np.float64), good[k].astype(np.uint8)]
    for k in writable:
        strided = np.zeros((2 * n, *good[k].shape[1:]), dtype=good[k].dtype)[::2]
        read_only = good[k].copy()
        read_only.setflags(write=False)
        bad[k] += [strided, read_only]
    bad[0].append(good[0][:-1])  # a parameter layout of another length
    bad[1].append(np.zeros((2, good[1].shape[1])))  # a matrix of two rows
    before = [a.copy() for a in good]

    def nothing_written(position: int, value: object) -> None:
        for a, b in zip(good, before):
            assert_same(a, b, f"argument {position} = {value!r}")

    assert_rejected(kernel.tick, good, bad, nothing_written)
    for bad_dt in (0.0, -1.0, np.nan):
        args = list(good)
        args[11] = good[11].copy()
        args[11][1] = bad_dt
        with pytest.raises(ValueError, match="dt"):
            kernel.tick(*args)
    for a, b in zip(good, before):
        assert_same(a, b, "after a bad dt")
    with pytest.raises(TypeError, match="28 arguments"):
        kernel.tick(*good[:-1])
    # the good arguments run the tick (inputs may be strided, e.g. reversed)
    args = list(good)
    args[4] = good[4][::-1].copy()[::-1]
    args[9] = good[9][::-1].copy()[::-1]
    kernel.tick(*args)
    assert not (good[-3] == 7.0).any() and np.isfinite(good[-1]).all()


# -------------------------------------------------------------------- loading and the env
@requires_native
def test_the_import_check_turns_away_a_kernel_that_differs():
    real = controller._MOTION_EXTENSION

    class OneUlp:
        ABI = real.ABI

        @staticmethod
        def tick(*args):
            real.tick(*args)
            wheels = args[-2]
            wheels[-1, -1] = np.nextafter(wheels[-1, -1], np.inf)

    class Refuses:
        ABI = real.ABI

        @staticmethod
        def tick(*args):
            raise TypeError("not my arrays")

    assert controller._motion_problem(real) is None
    assert "other numbers" in controller._motion_problem(OneUlp())
    assert "other numbers" in controller._motion_problem(Refuses())
    assert "stale" in controller._motion_problem(SimpleNamespace(ABI=0, tick=real.tick))


def test_environment_switch():
    script = ("import numpy as np; from follow_env.controller import PatentController, "
              "controller as c; ctrl = PatentController(n_robots=8); "
              "rng = np.random.default_rng(4); seen = c._check_perception(8, rng); "
              "out = ctrl._motion(rng.uniform(-2, 2, (8, 2)), np.ones(8, bool), seen); "
              "print(c.MOTION_NATIVE, np.concatenate([a.ravel() for a in out]).tobytes().hex())")
    with use_native_motion(False):
        ctrl = PatentController(n_robots=8)
        rng = np.random.default_rng(4)
        seen = controller._check_perception(8, rng)
        out = ctrl._motion(rng.uniform(-2, 2, (8, 2)), np.ones(8, bool), seen)
    numbers = np.concatenate([a.ravel() for a in out]).tobytes().hex()
    check_native_switch("follow_env.controller.motion_native", script,
                        lambda used: f"{used} {numbers}",
                        supported=libm_differs(("cos", "arctan2")) is None)
    if not controller.MOTION_NATIVE:
        with pytest.raises(RuntimeError, match="not loaded"), use_native_motion(True):
            pass


def _rollout(env_id: str, native: bool, steps: int = 100) -> list[np.ndarray]:
    """Observations, rewards, terminations and truncations of a 4-env batch on fixed random
    actions, module 1005 compiled or numpy."""
    with use_native_motion(native):
        env = gym.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point")
        try:
            obs, _ = env.reset(seed=21)
            rows = [obs]
            rng = np.random.default_rng(9)
            space = env.single_action_space
            for _ in range(steps):
                actions = rng.uniform(space.low, space.high, (4, *space.shape))
                obs, reward, terminated, truncated, _ = env.step(actions.astype(space.dtype))
                rows += [obs, reward, terminated, truncated]
        finally:
            env.close()
    return rows


@requires_native
@pytest.mark.parametrize("env_id", ["FollowEnv/PersonFollow-v0", "FollowEnv/OmniFixedHead-v0"])
def test_a_batched_env_is_the_same_with_the_kernel_on_and_off(env_id, monkeypatch):
    counting = Counting()
    monkeypatch.setattr(controller._MOTION, "extension", counting)
    compiled = _rollout(env_id, True)
    assert counting.calls >= 100
    reference = _rollout(env_id, False)
    assert len(compiled) == len(reference)
    for k, (a, b) in enumerate(zip(compiled, reference)):
        assert_same(a, b, f"{env_id}: row {k}")
