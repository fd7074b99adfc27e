"""Golden replay of ``PatentController``: recorded observations in, the recorded commands out.

``tests/data/controller_golden.npz`` holds env roll-outs (every registered patent
configuration plus a few variants: all three obstacle sensors, a rectangle outline, 1-D
avoidance, the multi-obstacle extension, the directional form, an omni3 base) with fixed
seeds and random actions: the :class:`Readings` fed to the controller each tick, the action
the env turned into ``GainCurves.from_vector`` and whether it changed, and the resulting
:class:`Command` (plus the obstacle reading and odometry twist). The test replays the recorded
observations through a fresh single-robot controller (never the env, which changes on its own)
and requires every field to match: bit for bit on the recording platform, elsewhere to 1e-12.
Both ``step(obs)`` and ``act(perceive(obs))`` (also in the env's order: perceive, set_curves,
act) are replayed, and a batch of all the cases' ticks side by side
(``test_batch_replay_matches_the_golden_record``) must give the same numbers row by row.

Why the commands were re-recorded for the batched controller (``docs/batching.md``): the old
record came from a per-tick path on Python floats (``math``) with hand-unrolled min/max; the
batched controller computes the same formulas with numpy ufuncs on ``(N, ...)`` arrays
(``np.sin``/``np.cos``/``np.arctan2``/``np.hypot`` instead of ``math``'s, which may round the
last bit differently), sums the kinematic matrix products in a fixed order instead of
``J @ twist``, and evaluates the curves and the field through ``CurveBatch``. The observations,
actions and episode structure are unchanged; only the ``cmd_*``, ``odom_twist`` and ``ob_*``
arrays were replaced (``benchmarks/record_controller_golden.py --record``). Measured before
re-recording, the largest absolute difference to the old record over all 8 cases x 3 seeds x
up to 100 ticks was 4.2e-14 rad/s (the wheel speed set-points, which amplify body-velocity
rounding by 1 / wheel_radius); the body velocities differed by at most 2.4e-15, ``p1``,
``p2``, ``p12`` by 1.3e-15, ``pose`` by 8.9e-16, ``theta`` by 4.4e-16, ``d`` and the obstacle
point not at all; every flag (``avoiding``, ``following``, ``person_visible``) was identical.
The recorded configurations lost the ``motion.wheel_loop`` key (it never acted in the
controller and is now the world's).

Re-record (only when an output change is intended, and say so in the commit), or compare the
working tree against the record::

    python benchmarks/record_controller_golden.py --compare
    python benchmarks/record_controller_golden.py --record
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from follow_env.controller import GainCurves, PatentController
from follow_env.controller.config import ControllerConfig
from follow_env.controller.readings import (
    CameraDetection,
    Command,
    LidarScan,
    RangeRing,
    Readings,
)

GOLDEN = Path(__file__).resolve().parent / "data" / "controller_golden.npz"
COMMAND_ARRAYS = ("wheel_speeds", "body_velocity", "head_targets", "p1", "p2", "p12", "pose")
COMMAND_SCALARS = ("d", "theta", "avoiding", "person_visible", "following")
N_CASES = 8
"""Number of recorded cases (configurations)."""


# ------------------------------------------------------------------------- loading
class GoldenCase:
    """One recorded case: config, curve template, observations and expected outputs."""

    def __init__(self, data, i: int) -> None:
        self.arrays = {k.split("__", 1)[1]: data[k] for k in data.files
                       if k.startswith(f"c{i}__")}
        a = self.arrays
        config = json.loads(str(a["config"]))
        # records made before the wheel loops moved to the world named them; they never
        # acted in the controller
        config.get("motion", {}).pop("wheel_loop", None)
        self.config = ControllerConfig.from_dict(config)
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

    def _observation(self, k: int) -> Readings:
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
        return Readings(t=float(a["t"][k]), camera=camera,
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
        pytest.fail(f"golden file missing: {GOLDEN} "
                    "(python benchmarks/record_controller_golden.py --record)")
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
              ("perception.twist", ctrl.last_perception.twist, a["odom_twist"][k]),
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


def _platform() -> str:
    """What decides the last bit: numpy, the machine, Python, and the SIMD levels numpy's
    kernels dispatch to on this CPU (the same numpy rounds differently on AVX2 and AVX-512)."""
    import platform

    from numpy.lib.introspect import opt_func_info

    levels = sorted({sig["current"] for func in opt_func_info().values()
                     for sig in func.values() if isinstance(sig, dict) and "current" in sig})
    return (f"numpy {np.__version__} {platform.machine()} python {platform.python_version()} "
            f"simd {' '.join(levels)}")


def _tick_step(ctrl, obs):
    return ctrl.step(obs)


def _tick_split(ctrl, obs):
    return ctrl.act(ctrl.perceive(obs))


# --------------------------------------------------------------------------- tests
def test_golden_file_covers_the_interesting_paths(golden_cases):
    """The record exercises avoidance, following, camera gaps and curve switching."""
    assert len(golden_cases) == N_CASES
    for case in golden_cases:
        a = case.arrays
        assert a["cmd_following"].any() and a["changed"].any() and not a["changed"].all()
    assert sum(int((~c.arrays["cmd_following"]).sum()) for c in golden_cases) > 50
    assert sum(int((~c.arrays["cmd_person_visible"]).sum()) for c in golden_cases) > 20
    assert sum(int(c.arrays["cmd_avoiding"].sum()) for c in golden_cases) > 50
    assert any(not c.arrays["camera_mask"].all() for c in golden_cases)


@pytest.mark.parametrize("tick", [_tick_step, _tick_split], ids=["step", "perceive+act"])
@pytest.mark.parametrize("i", range(N_CASES))
def test_replay_matches_the_golden_record(golden_cases, i, tick):
    """Single-robot mode: step(obs) and act(perceive(obs)) reproduce the recorded commands
    (to 1e-12)."""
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


def test_batch_replay_matches_the_golden_record(golden_cases):
    """Batch mode: each case's episodes run side by side as one batch (robot i = episode i,
    its own curves through set_curve_params) and every row matches the record."""
    from follow_env.controller.readings import stack

    for case in golden_cases:
        a = case.arrays
        episodes = [np.flatnonzero(a["episode"] == e) for e in np.unique(a["episode"])]
        n = len(episodes)
        ctrl = PatentController(case.config, case.template, n_robots=n)
        params = np.tile(case.template.params(), (n, 1))
        for k in range(min(len(ticks) for ticks in episodes)):
            rows = [ticks[k] for ticks in episodes]
            for i, j in enumerate(rows):
                if a["changed"][j]:
                    params[i] = case.template.from_vector(a["action"][j], case.active).params()
            ctrl.set_curve_params(params)
            command = ctrl.step(stack([case.observations[j] for j in rows]))
            for i, j in enumerate(rows):
                for key in COMMAND_ARRAYS:
                    diff = _diff(getattr(command, key)[i], a[f"cmd_{key}"][j])
                    assert diff <= TOLERANCE, (case.config.name, k, i, key)
                for key in COMMAND_SCALARS:
                    diff = _diff(getattr(command, key)[i], a[f"cmd_{key}"][j])
                    assert diff <= TOLERANCE, (case.config.name, k, i, key)
