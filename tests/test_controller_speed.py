"""Golden record of ``PatentController``: the speed work must not change a single output.

``tests/data/controller_golden.npz`` holds env roll-outs (every registered patent
configuration plus a few variants: all three obstacle sensors, a rectangle outline, 1-D
avoidance, the multi-obstacle extension, the directional form, an omni3 base) with fixed
seeds and random actions: the :class:`Observation` fed to the controller each tick, the action
the env turned into ``GainCurves.from_vector`` and whether it changed, and the resulting
:class:`Command` (plus the obstacle reading and odometry twist the env reads back). It was
made by the controller *before* the speed-up, so the test replays the recorded observations
through a fresh controller (never the env, which changes on its own) and requires every field
to match bit for bit.

Both ``step(obs)`` and ``act(perceive(obs))`` (also in the env's order: perceive, set_curves,
act) are replayed; on the recording platform bit for bit, elsewhere to 1e-12. The fast paths
(lidar points, detection with the person gate, ``from_vector``, scalar ``np.interp``, the
min/max rewrites) are also checked against the formulations they replace on random inputs.

Re-record (only when an output change is intended, and say so in the commit)::

    python tests/test_controller_speed.py --record

Time the controller against a git revision, in one process (``--compare HEAD``)::

    python tests/test_controller_speed.py --compare HEAD
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from follow_env.controller import ConfigError, GainCurves, PatentController
from follow_env.controller.config import ControllerConfig
from follow_env.controller.readings import (
    CameraDetection,
    Command,
    LidarScan,
    Observation,
    RangeRing,
)

GOLDEN = Path(__file__).resolve().parent / "data" / "controller_golden.npz"
ALL_SENSORS = {"obstacle_sensors": ["lidar", "ir", "ultrasonic"]}

CASES: list[tuple[str, dict]] = [
    ("FollowEnv/PersonFollow-v0", {}),
    ("FollowEnv/OmniFixedHead-v0", {}),
    ("FollowEnv/DiffFixedHead-v0", {}),
    ("FollowEnv/DiffYawPitchHead-v0", {}),
    ("FollowEnv/PersonFollow-v0", {
        "sensors": ALL_SENSORS,
        "controller": {"avoidance": {"multi_obstacle": True, "form": "directional"},
                       "robot": {"outline": {"shape": "rectangle"}}}}),
    ("FollowEnv/OmniFixedHead-v0", {
        "sensors": ALL_SENSORS | {"camera": {"miss_prob": 0.6}},
        "controller": {"avoidance": {"mode": "1d"}, "motion": {"face_person": False},
                       "follow": {"Ds": 2.0, "hold_timeout": 0.2}}}),
    ("FollowEnv/DiffYawHead-v0", {
        "sensors": {"obstacle_sensors": ["ultrasonic", "ir"], "camera": {"miss_prob": 0.4}},
        "controller": {"avoidance": {"mode": "1d", "preferred_side": -1.0},
                       "motion": {"heading_gate": False},
                       "follow": {"Ds": 2.5, "hold_timeout": 0.15}}}),
    ("FollowEnv/OmniFixedHead-v0", {
        "sensors": ALL_SENSORS,
        "controller": {"avoidance": {"multi_obstacle": True, "form": "directional"},
                       "robot": {"base": {"kind": "omni3"}, "outline": {"shape": "rectangle"}}}}),
]
SEEDS = (4, 7, 11)
STEPS_PER_EPISODE = 100
COMMAND_ARRAYS = ("wheel_speeds", "body_velocity", "head_targets", "p1", "p2", "p12", "pose")
COMMAND_SCALARS = ("d", "theta", "avoiding", "person_visible", "following")
RING_FIELDS = ("positions", "directions", "ranges", "half_angle", "range_max")


# ----------------------------------------------------------------------- recording
def _record_case(env_id: str, kwargs: dict, seeds=SEEDS, steps=STEPS_PER_EPISODE) -> dict:
    """Roll out ``env_id`` and return the flat arrays of one golden case."""
    import gymnasium as gym

    import follow_env  # noqa: F401  (registers the ids)
    from follow_env.controller.schema import to_mapping

    env = gym.make(env_id, **kwargs)
    inner = env.unwrapped
    ctrl = inner.controller
    template, active = inner.template, tuple(inner.active_curves)
    obs_log: list[Observation] = []
    cmd_log: list[Command] = []
    extra: dict[str, list] = {"episode": [], "action": [], "changed": [], "odom_twist": [],
                              "ob_r": [], "ob_point": []}
    step_orig = ctrl.step
    state = {"episode": -1, "curves": None, "action": None}

    def recording_step(obs):
        command = step_orig(obs)
        changed = ctrl.curves is not state["curves"]
        if changed:  # the env called set_curves(template.from_vector(a)) before this tick
            expect = template.from_vector(state["action"], active).to_dict()
            assert ctrl.curves.to_dict() == expect, "could not reproduce the env's curves"
        state["curves"] = ctrl.curves
        obs_log.append(obs)
        cmd_log.append(command)
        extra["episode"].append(state["episode"])
        extra["action"].append(np.array(state["action"], dtype=float))
        extra["changed"].append(changed)
        extra["odom_twist"].append(np.array(ctrl.odometry.twist, dtype=float))
        extra["ob_r"].append(np.array(ctrl.last_obstacle.r, dtype=float))
        extra["ob_point"].append(np.array(ctrl.last_obstacle.point, dtype=float))
        return command

    ctrl.step = recording_step
    rng = np.random.default_rng(12345)
    n_act = env.action_space.shape[0]
    for episode, seed in enumerate(seeds):
        env.reset(seed=seed)
        state["episode"] = episode
        state["curves"] = ctrl.curves  # the template, set by reset
        previous = None
        for _ in range(steps):
            if previous is not None and rng.random() < 0.25:
                action = previous  # a repeated action: no set_curves
            else:
                action = rng.uniform(-1.2, 1.2, n_act).astype(np.float32)
            previous = action
            state["action"] = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    env.close()

    out: dict[str, np.ndarray] = {
        "config": np.array(json.dumps(to_mapping(inner.controller_config))),
        "template": np.array(json.dumps(template.to_dict())),
        "active": np.array(list(active)),
        "episode": np.array(extra["episode"], dtype=np.int64),
        "action": np.array(extra["action"]),
        "changed": np.array(extra["changed"], dtype=bool),
        "odom_twist": np.array(extra["odom_twist"]),
        "ob_r": np.array(extra["ob_r"]),
        "ob_point": np.array(extra["ob_point"]),
        "t": np.array([o.t for o in obs_log], dtype=float),
        "camera_mask": np.array([o.camera is not None for o in obs_log]),
        "camera_point": np.array([o.camera.point if o.camera is not None else np.full(3, np.nan)
                                  for o in obs_log], dtype=float),
        "camera_stamp": np.array([o.camera.stamp if o.camera is not None else np.nan
                                  for o in obs_log], dtype=float),
        "wheel_speeds": np.array([o.wheel_speeds for o in obs_log], dtype=float),
        "imu_yaw": np.array([o.imu_yaw for o in obs_log], dtype=float),
        "head_angles": np.array([o.head_angles for o in obs_log], dtype=float),
    }
    for name in ("lidar", "ir", "ultrasonic"):
        readings = [getattr(o, name) for o in obs_log]
        present = [r is not None for r in readings]
        assert all(present) or not any(present), f"{name} sometimes missing"
        if not any(present):
            continue
        if name == "lidar":
            for key in ("angles", "ranges", "origin", "range_max"):
                out[f"lidar_{key}"] = np.array([getattr(r, key) for r in readings], dtype=float)
        else:
            for key in RING_FIELDS:
                out[f"{name}_{key}"] = np.array([getattr(r, key) for r in readings], dtype=float)
            out[f"{name}_kind"] = np.array(readings[0].kind)
            assert all(r.kind == readings[0].kind for r in readings)
    for key in COMMAND_ARRAYS:
        out[f"cmd_{key}"] = np.array([getattr(c, key) for c in cmd_log], dtype=float)
    for key in COMMAND_SCALARS:
        out[f"cmd_{key}"] = np.array([getattr(c, key) for c in cmd_log])
    return out


def record(path: Path = GOLDEN) -> None:
    """Roll out every case and write the golden file."""
    arrays = {}
    for i, (env_id, kwargs) in enumerate(CASES):
        case = _record_case(env_id, kwargs)
        n = len(case["t"])
        print(f"case {i} {env_id} {kwargs}: {n} ticks, "
              f"avoiding {int(case['cmd_avoiding'].sum())}, "
              f"following {int(case['cmd_following'].sum())}, "
              f"camera {int(case['camera_mask'].sum())}, changed {int(case['changed'].sum())}")
        arrays |= {f"c{i}__{k}": v for k, v in case.items()}
    arrays["cases"] = np.array(json.dumps([[e, k] for e, k in CASES]))
    arrays["platform"] = np.array(_platform())
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} kB)")


# ------------------------------------------------------------------------- loading
class GoldenCase:
    """One recorded case: config, curve template, observations and expected outputs."""

    def __init__(self, data, i: int) -> None:
        self.arrays = {k.split("__", 1)[1]: data[k] for k in data.files
                       if k.startswith(f"c{i}__")}
        a = self.arrays
        self.config = ControllerConfig.from_dict(json.loads(str(a["config"])))
        self.template = GainCurves.from_dict(json.loads(str(a["template"])))
        self.active = tuple(str(s) for s in a["active"])
        self.n = len(a["t"])
        # A driver hands out its fixed geometry (beam directions, mounts) as the same
        # read-only arrays with every reading: so do we, when the record has them constant.
        self._fixed = {}
        for key in ("lidar_angles", "lidar_origin", "ir_positions", "ir_directions",
                    "ultrasonic_positions", "ultrasonic_directions"):
            if key in a and (a[key] == a[key][0]).all():
                fixed = a[key][0].copy()
                fixed.setflags(write=False)
                self._fixed[key] = fixed
        self.observations = [self._observation(k) for k in range(self.n)]

    def _get(self, key: str, k: int) -> np.ndarray:
        fixed = self._fixed.get(key)
        return fixed if fixed is not None else self.arrays[key][k].copy()

    def _observation(self, k: int) -> Observation:
        a = self.arrays
        camera = None
        if a["camera_mask"][k]:
            camera = CameraDetection(point=a["camera_point"][k].copy(),
                                     stamp=float(a["camera_stamp"][k]))
        sensors = {}
        if "lidar_ranges" in a:
            sensors["lidar"] = LidarScan(angles=self._get("lidar_angles", k),
                                         ranges=a["lidar_ranges"][k].copy(),
                                         origin=self._get("lidar_origin", k),
                                         range_max=float(a["lidar_range_max"][k]))
        for name in ("ir", "ultrasonic"):
            if f"{name}_ranges" in a:
                sensors[name] = RangeRing(
                    positions=self._get(f"{name}_positions", k),
                    directions=self._get(f"{name}_directions", k),
                    ranges=a[f"{name}_ranges"][k].copy(),
                    half_angle=float(a[f"{name}_half_angle"][k]),
                    range_max=float(a[f"{name}_range_max"][k]),
                    kind=str(a[f"{name}_kind"]))
        return Observation(t=float(a["t"][k]), camera=camera,
                           wheel_speeds=a["wheel_speeds"][k].copy(),
                           imu_yaw=float(a["imu_yaw"][k]),
                           head_angles=a["head_angles"][k].copy(), **sensors)

    def replay(self, ctrl: PatentController | None = None, tick=None):
        """Feed every observation through ``ctrl`` (default: a fresh controller) as the env
        does: reset + template at each episode start, ``set_curves(from_vector(a))`` when the
        action changed. Yields ``(k, command, ctrl)``."""
        a = self.arrays
        ctrl = ctrl or PatentController(self.config, self.template)
        episode = None
        for k, obs in enumerate(self.observations):
            if a["episode"][k] != episode:
                episode = a["episode"][k]
                ctrl.set_curves(self.template)
                ctrl.reset()
            if a["changed"][k]:
                ctrl.set_curves(self.template.from_vector(a["action"][k], self.active))
            command = ctrl.step(obs) if tick is None else tick(ctrl, obs)
            yield k, command, ctrl


def load_cases(path: Path = GOLDEN) -> list[GoldenCase]:
    with np.load(path) as data:
        n = len(json.loads(str(data["cases"])))
        return [GoldenCase(data, i) for i in range(n)]


@pytest.fixture(scope="module")
def golden_cases() -> list[GoldenCase]:
    if not GOLDEN.is_file():
        pytest.fail(f"golden file missing: {GOLDEN} (python {__file__} --record)")
    return load_cases()


def _diff(actual, expected) -> float:
    """Largest abs difference; ``inf`` for a shape, nan or infinity mismatch."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    if actual.shape != expected.shape:
        return math.inf
    if not np.array_equal(np.isnan(actual), np.isnan(expected)):
        return math.inf
    ok = ~np.isnan(actual)
    a, e = actual[ok], expected[ok]
    if not np.array_equal(np.isinf(a), np.isinf(e)) or not np.array_equal(a[np.isinf(a)],
                                                                           e[np.isinf(e)]):
        return math.inf
    fin = np.isfinite(a)
    return float(np.max(np.abs(a[fin] - e[fin]), initial=0.0))


def _bits(actual, expected) -> bool:
    """Bit for bit (so 0.0 and -0.0 differ)."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    return actual.shape == expected.shape and actual.tobytes() == expected.tobytes()


def _check_tick(case: GoldenCase, k: int, command: Command, ctrl: PatentController,
                strict: bool = False) -> float:
    """Every output of tick ``k`` against the record: bit for bit with ``strict``, else to
    ``TOLERANCE``. Returns the largest difference."""
    a = case.arrays
    where = f"tick {k} of case {case.config.name}"
    worst = 0.0
    pairs = [(key, getattr(command, key), a[f"cmd_{key}"][k]) for key in COMMAND_ARRAYS]
    pairs += [("d", command.d, a["cmd_d"][k]), ("theta", command.theta, a["cmd_theta"][k]),
              ("odometry.twist", ctrl.odometry.twist, a["odom_twist"][k]),
              ("last_obstacle.d", ctrl.last_obstacle.d, a["cmd_d"][k]),
              ("last_obstacle.theta", ctrl.last_obstacle.theta, a["cmd_theta"][k]),
              ("last_obstacle.r", ctrl.last_obstacle.r, a["ob_r"][k]),
              ("last_obstacle.point", ctrl.last_obstacle.point, a["ob_point"][k])]
    for key, value, expected in pairs:
        if key in COMMAND_ARRAYS:
            assert isinstance(value, np.ndarray), (where, key, type(value))
        if key in ("d", "theta"):
            assert type(value) is float, (where, key, type(value))
        if strict:
            assert _bits(value, expected), (where, key, value, expected)
        else:
            diff = _diff(value, expected)
            assert diff <= TOLERANCE, (where, key, value, expected)
            worst = max(worst, diff)
    for key in ("avoiding", "person_visible", "following"):
        value = getattr(command, key)
        assert type(value) is bool, (where, key, type(value))
        assert value == bool(a[f"cmd_{key}"][k]), (where, key, value)
    assert ctrl.last_command is command, where
    return worst


TOLERANCE = 1e-12
"""Allowed difference to the record on another platform (numpy's SIMD kernels and libm may
round the last bit differently); on the recording platform the replay is bit for bit."""


def _tick_step(ctrl, obs):
    return ctrl.step(obs)


def _tick_split(ctrl, obs):
    return ctrl.act(ctrl.perceive(obs))


# --------------------------------------------------------------------------- tests
def test_golden_file_covers_the_interesting_paths(golden_cases):
    """The record exercises avoidance, following, camera gaps and curve switching."""
    assert len(golden_cases) == len(CASES)
    for case in golden_cases:
        a = case.arrays
        assert a["cmd_following"].any() and a["changed"].any() and not a["changed"].all()
    assert sum(int((~c.arrays["cmd_following"]).sum()) for c in golden_cases) > 50
    assert sum(int((~c.arrays["cmd_person_visible"]).sum()) for c in golden_cases) > 20
    assert sum(int(c.arrays["cmd_avoiding"].sum()) for c in golden_cases) > 50
    assert any(not c.arrays["camera_mask"].all() for c in golden_cases)


@pytest.mark.parametrize("tick", [_tick_step, _tick_split], ids=["step", "perceive+act"])
@pytest.mark.parametrize("i", range(len(CASES)))
def test_replay_matches_the_golden_record(golden_cases, i, tick):
    """step(obs) and act(perceive(obs)) reproduce the recorded commands (to 1e-12)."""
    case = golden_cases[i]
    for k, command, ctrl in case.replay(tick=tick):
        _check_tick(case, k, command, ctrl)


def test_replay_is_bit_identical_on_the_recording_platform(golden_cases):
    """Where the record was made (same numpy, same machine type) nothing moves by one bit."""
    with np.load(GOLDEN) as data:
        recorded = str(data["platform"]) if "platform" in data.files else ""
    if recorded != _platform():
        pytest.skip(f"record made on {recorded!r}, this is {_platform()!r}")
    for case in golden_cases:
        for tick in (_tick_step, _tick_split):
            for k, command, ctrl in case.replay(tick=tick):
                _check_tick(case, k, command, ctrl, strict=True)


def test_env_order_perceive_then_set_curves_then_act(golden_cases):
    """The env's order: perceive right after the sensors, set_curves(new action), act() on
    the last perception: the same commands as step()."""
    for case in golden_cases[:2]:
        a = case.arrays
        ctrl = PatentController(case.config, case.template)
        episode = None
        for k, obs in enumerate(case.observations):
            if a["episode"][k] != episode:
                episode = a["episode"][k]
                ctrl.set_curves(case.template)
                ctrl.reset()
            ctrl.perceive(obs)
            if a["changed"][k]:
                ctrl.set_curves(case.template.from_vector(a["action"][k], case.active))
            _check_tick(case, k, ctrl.act(), ctrl)


def _platform() -> str:
    import platform

    return f"numpy {np.__version__} {platform.machine()} python {platform.python_version()}"


# ------------------------------------------------- fast paths against their references
def _reference_lidar_points(scan: LidarScan) -> np.ndarray:
    """``lidar_points`` as it was: valid beams, then ``_polar``."""
    from follow_env.controller.obstacle import _polar

    rho = np.asarray(scan.ranges, dtype=float)
    angles = np.asarray(scan.angles, dtype=float)
    valid = np.isfinite(rho) & (rho > 0.0)
    if not valid.all():
        rho, angles = rho[valid], angles[valid]
    return _polar(np.asarray(scan.origin, dtype=float), rho, angles)


def _same_reading(a, b) -> bool:
    return (_bits(a.d, b.d) and _bits(a.theta, b.theta) and _bits(a.r, b.r)
            and _bits(a.point, b.point))


def _random_scan(rng, fixed_angles=None) -> LidarScan:
    n = int(rng.integers(1, 40))
    angles = fixed_angles if fixed_angles is not None else rng.uniform(-math.pi, math.pi, n)
    n = len(angles)
    ranges = rng.uniform(0.05, 3.0, n)
    if rng.random() < 0.3:  # ties: repeated ranges along repeated beams
        ranges[: n // 2] = ranges[0]
    kinds = rng.random(n)
    ranges[kinds < 0.2] = np.nan
    ranges[(kinds > 0.2) & (kinds < 0.25)] = np.inf
    ranges[(kinds > 0.25) & (kinds < 0.28)] = -1.0
    ranges[(kinds > 0.28) & (kinds < 0.3)] = 0.0
    origin = np.zeros(2) if rng.random() < 0.5 else rng.uniform(-0.2, 0.2, 2)
    return LidarScan(angles=angles, ranges=ranges, origin=origin)


def test_lidar_points_equal_the_reference_bit_for_bit():
    from follow_env.controller.obstacle import _lidar_xy, lidar_points

    rng = np.random.default_rng(0)
    fixed = rng.uniform(-math.pi, math.pi, 36)
    fixed.setflags(write=False)  # a driver's beam directions: the trigonometry is memoised
    for trial in range(400):
        scan = _random_scan(rng, fixed if trial % 2 else None)
        if trial % 3 == 0:
            _lidar_xy(scan)  # the controller's path first, the points from its memo
        points = lidar_points(scan)
        assert _bits(points, _reference_lidar_points(scan)), trial
        assert not points.flags.writeable and lidar_points(scan) is points


@pytest.mark.parametrize("shape", ["circle", "rectangle"])
def test_detect_equals_gate_then_nearest_bit_for_bit(shape):
    """detect() (lidar-only fast path, iterative person gate) == the composition it replaces,
    ties, nan/inf ranges, empty scans and any gate included."""
    from follow_env.controller.obstacle import detect, exclude_person, nearest_obstacle, ring_points
    from follow_env.controller.robot import OutlineConfig

    outline = OutlineConfig(shape=shape, radius=0.25, length=0.6, width=0.4)
    rng = np.random.default_rng(1 if shape == "circle" else 2)
    fixed = rng.uniform(-math.pi, math.pi, 36)
    fixed.setflags(write=False)
    for trial in range(600):
        scan = _random_scan(rng, fixed if trial % 2 else None)
        ring = None
        if trial % 5 == 0:
            m = 8
            ring = RangeRing(positions=rng.uniform(-0.3, 0.3, (m, 2)),
                             directions=rng.uniform(-math.pi, math.pi, m),
                             ranges=np.where(rng.random(m) < 0.3, np.nan,
                                             rng.uniform(0.02, 1.5, m)),
                             half_angle=0.2 if trial % 2 else 0.0)
        obs = Observation(t=0.0, camera=None, wheel_speeds=np.zeros(2), imu_yaw=0.0,
                          lidar=scan, ultrasonic=ring)
        reference_points = _reference_lidar_points(scan)
        if ring is not None:
            reference_points = np.concatenate([reference_points, ring_points(ring, outline)])
        if len(reference_points) and rng.random() < 0.8:  # the person on a sensed point
            person = reference_points[rng.integers(len(reference_points))] + rng.normal(0, 0.1, 2)
        else:
            person = None if rng.random() < 0.5 else rng.uniform(-2, 2, 2)
        gate = float(rng.choice([0.0, 0.3, 0.5, 1.0, 2.5, math.nan]))
        expected = nearest_obstacle(exclude_person(reference_points, person, gate), outline)
        sensors = ("lidar", "ultrasonic") if trial % 2 else ["ultrasonic", "lidar", "ir"]
        if ring is not None and not trial % 2:  # pooled in the order named
            reference_points = np.concatenate([ring_points(ring, outline),
                                               _reference_lidar_points(scan)])
            expected = nearest_obstacle(exclude_person(reference_points, person, gate), outline)
        got = detect(obs, outline, sensors, person, gate)
        assert _same_reading(got, expected), (trial, got, expected)


def _reference_from_vector(curves, x, active):
    from follow_env.controller.curves import _with

    names = curves._active(active)
    x = np.asarray(x, dtype=float).reshape(-1)
    changes, i = {}, 0
    for name in names:
        curve = getattr(curves, name)
        m = curve.n_params()
        changes[name] = curve.from_unit(x[i:i + m].tolist())
        i += m
    return _with(curves, **changes)


def test_from_vector_equals_the_reference_bit_for_bit():
    from follow_env.controller.curves import Constant, Monotone, PiecewiseLinear, Power

    rng = np.random.default_rng(3)
    template = GainCurves(
        k_x=Constant(0.1, bounds={"value": (-2.0, 2.0)}),
        k_y=Monotone(knots=(0.1, 0.3, 0.6), values=(3.0, 1.5, 0.5),
                     bounds={"values": (0.0, 6.0)}),
        k_rz=Power(a=0.3, b=2.5, bounds={"a": (0.0, 2.0), "b": (0.5, 4.0)}))
    other = GainCurves(k_x=PiecewiseLinear(knots=(0.2, 0.5), values=(1.0, -1.0)),
                       k_y=Constant(0.0), k_rz=Constant(1.0))
    for base in (template, other):
        for active in (None, ("k_x", "k_rz"), ["k_y"], ("k_rz", "k_x")):
            n = base.n_params(active)
            curves = base
            for _ in range(50):  # chained, as the env does from its template
                x = rng.uniform(-1.3, 1.3, n).astype(rng.choice([np.float32, np.float64]))
                got = curves.from_vector(x, active)
                assert got.to_dict() == _reference_from_vector(curves, x, active).to_dict()
                for d in (0.0, 0.07, 0.2, 0.45, 0.79, 0.9):
                    for name in ("k_x", "k_y", "k_rz"):
                        assert _bits(got.k(name, d), got.k(name, np.array([d]))[0]) or \
                            name == "k_rz"  # numpy's array pow may round differently
                curves = got if rng.random() < 0.5 else base
    with pytest.raises(ValueError, match="expected a vector of 4"):
        template.from_vector([0.0, 0.0], ("k_x", "k_y"))
    with pytest.raises(ValueError, match="finite"):
        template.from_vector([0.0, math.nan, 0.0], ("k_x", "k_rz"))
    with pytest.raises(ConfigError, match="active curve"):
        template.from_vector([0.0], ("k_q",))


def test_scalar_interp_equals_numpy():
    from follow_env.controller.curves import _interp1

    rng = np.random.default_rng(4)
    for _ in range(3000):
        n = int(rng.integers(1, 6))
        xp = tuple(float(v) for v in np.unique(rng.uniform(0.0, 1.0, n)))
        fp = tuple(float(v) for v in rng.uniform(-5.0, 5.0, len(xp)))
        xs = [*rng.uniform(-0.2, 1.2, 4).tolist(), *xp, *np.nextafter(xp, 2.0).tolist(),
              *np.nextafter(xp, -2.0).tolist()]
        for x in xs:
            assert _bits(_interp1(float(x), xp, fp), np.interp(x, xp, fp)), (x, xp, fp)


def _reference_pid_step(pid, error, dt):
    """PID.step as it was (builtin min/max)."""
    if pid._kd > 0.0 and pid._prev_error is not None:
        raw = pid._kd * (error - pid._prev_error) / dt
        if pid._tau > 0.0:
            pid.derivative += dt / (pid._tau + dt) * (raw - pid.derivative)
        else:
            pid.derivative = raw
    pid._prev_error = error
    proportional = pid._kp * error
    out_limit = pid._out_limit
    integral = pid.integral
    headroom_hi = max(integral, out_limit - proportional - pid.derivative)
    headroom_lo = min(integral, -out_limit - proportional - pid.derivative)
    integral = min(max(integral + pid._ki * error * dt, headroom_lo), headroom_hi)
    pid.integral = min(max(integral, -pid._i_limit), pid._i_limit)
    u = proportional + pid.integral + pid.derivative
    return min(max(u, -pid._out_limit), pid._out_limit)


def test_min_max_rewrites_equal_the_builtins():
    """PID, twist limiter and head joint use conditionals for min/max: same results, nan and
    signed zeros included."""
    from follow_env.controller.motion import PID, HeadController, PIDConfig, limit_twist
    from follow_env.controller.robot import HeadConfig

    rng = np.random.default_rng(5)
    specials = [0.0, -0.0, math.nan, 1e-300, -2.0, 3.5]
    for trial in range(200):
        cfg = PIDConfig(kp=float(rng.uniform(0, 3)), ki=float(rng.choice([0.0, 0.5])),
                        kd=float(rng.choice([0.0, 0.2])), out_limit=float(rng.uniform(0.5, 2)),
                        i_limit=float(rng.uniform(0, 0.5)),
                        d_filter_tau=float(rng.choice([0.0, 0.05])))
        fast, slow = PID(cfg), PID(cfg)
        for _ in range(30):
            e = float(rng.choice(specials)) if rng.random() < 0.2 else float(rng.normal(0, 2))
            a, b = fast.step(e, 0.05), _reference_pid_step(slow, e, 0.05)
            assert _bits(a, b) and _bits(fast.integral, slow.integral), (trial, e, a, b)
    for _ in range(2000):
        cmd, prev = rng.normal(0, 2, 3), rng.normal(0, 2, 3)
        cmd[rng.random(3) < 0.1] = math.nan
        cmd[rng.random(3) < 0.1] = -0.0
        v_max, a_max = rng.uniform(0.5, 2, 3), rng.uniform(0.5, 5, 3)
        expected = []
        for c, p, top, acc in zip(cmd, prev, v_max, a_max):
            step = acc * 0.05
            v = p + min(max(c - p, -step), step)
            expected.append(min(max(v, -top), top))
        assert _bits(limit_twist(cmd, prev, v_max, a_max, 0.05), expected)
    head = HeadController(HeadConfig(dof=2), kp=4.0)
    for _ in range(2000):
        target, angle = (float(rng.choice(specials)) if rng.random() < 0.2
                         else float(rng.normal(0, 2)) for _ in range(2))
        dt = float(rng.choice([0.01, 0.05, 0.5]))
        lo, hi = -0.6, 0.6
        a = min(max(angle, lo), hi)
        if math.isfinite(target):
            error = min(max(target, lo), hi) - a
            step = head.head.max_rate * dt
            a = min(max(a + min(max(error * min(head.kp * dt, 1.0), -step), step), lo), hi)
        assert _bits(head._joint(target, angle, (lo, hi), dt), a), (target, angle, dt)


# ------------------------------------------------------------------------- timing
def _package_at(rev: str, folder: Path) -> str:
    """Copy ``follow_env/controller`` at git revision ``rev`` into ``folder`` as a package of
    its own (imports rewritten) and return its name, to time it in this very process."""
    import subprocess

    repo = Path(__file__).resolve().parents[1]
    name = "controller_at_" + "".join(c if c.isalnum() else "_" for c in rev)
    target = folder / name
    target.mkdir(parents=True, exist_ok=True)
    files = subprocess.run(["git", "ls-tree", "--name-only", rev, "follow_env/controller/"],
                           cwd=repo, capture_output=True, text=True, check=True).stdout.split()
    for path in files:
        if path.endswith(".py"):
            text = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=repo,
                                  capture_output=True, text=True, check=True).stdout
            text = text.replace("follow_env.controller", name)
            (target / Path(path).name).write_text(text)
    return name


def time_controllers(rev: str | None = None, rounds: int = 15) -> None:
    """Print us per ``step`` (each golden case) and per ``from_vector``, for the working tree
    and, if given, git revision ``rev`` timed in the same process (rounds interleaved, best
    of each)."""
    import importlib
    import tempfile

    cases = load_cases()
    builds = {"now": (PatentController, ControllerConfig, GainCurves)}
    if rev is not None:
        folder = Path(tempfile.mkdtemp())
        sys.path.insert(0, str(folder))
        name = _package_at(rev, folder)
        old = importlib.import_module(name)
        builds[rev] = (old.PatentController, importlib.import_module(f"{name}.config")
                       .ControllerConfig, old.GainCurves)

    def prepared(which, case):
        cls, config_cls, curves_cls = builds[which]
        config = config_cls.from_dict(json.loads(str(case.arrays["config"])))
        template = curves_cls.from_dict(json.loads(str(case.arrays["template"])))
        return cls, config, template

    def step_us(which, case):
        cls, config, template = prepared(which, case)
        curves = [template.from_vector(a, case.active) for a in case.arrays["action"]]
        ctrl = cls(config, template)
        start = time.perf_counter()
        for obs, c in zip(case.observations, curves):
            ctrl.set_curves(c)
            ctrl.step(obs)
        return 1e6 * (time.perf_counter() - start) / case.n

    def vector_us(which, case):
        _, _, template = prepared(which, case)
        start = time.perf_counter()
        for a in case.arrays["action"]:
            template.from_vector(a, case.active)
        return 1e6 * (time.perf_counter() - start) / case.n

    best: dict[tuple, float] = {}
    for _ in range(rounds):
        for i, case in enumerate(cases):
            for which in builds:
                for what, fn in (("step", step_us), ("from_vector", vector_us)):
                    if what == "from_vector" and i:
                        continue
                    key = (what, i, which)
                    best[key] = min(best.get(key, math.inf), fn(which, case))
    names = list(builds)
    print("us per call, best of", rounds, "rounds;", " | ".join(names))
    for i, case in enumerate(cases):
        for what in ("step", "from_vector"):
            if (what, i, "now") not in best:
                continue
            row = [best[(what, i, w)] for w in names]
            ratio = f"  x{row[1] / row[0]:.2f}" if len(row) == 2 else ""
            label = f"{what} case {i} {case.config.name} {CASES[i][1] or ''}"[:70]
            print(f"{label:70s} " + " ".join(f"{v:7.1f}" for v in row) + ratio)


if __name__ == "__main__":
    if "--record" in sys.argv:
        record()
    else:  # python tests/test_controller_speed.py [--compare REV]
        compare = sys.argv[sys.argv.index("--compare") + 1] if "--compare" in sys.argv else None
        time_controllers(compare)
