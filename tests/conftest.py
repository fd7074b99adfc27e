"""Helpers shared by several test modules.

Test modules import them by name (``from conftest import controller_readings``): pytest puts
``tests/`` on ``sys.path`` for its rootdir conftest, so the module is the one pytest loaded.

* :func:`controller_readings`: the readings of one controller tick with the person at a given
  robot-frame position (an ideal camera, the exact inverse of the controller's own camera
  transform) and lidar returns at given robot-frame points.
* :func:`family_scenario` and :func:`random_drive`: world ``j`` of the world-batch tests (the
  scenario families in turn) and its own random wheel and head set-points.
* ``TINY_SCENARIO``: a 4 s scenario file (80 control steps) for training runs on tiny budgets.
* :func:`play_template`: one episode of a given scene with the env's template curves held.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest
from hypothesis import strategies as st

from follow_env.controller.config import ControllerConfig
from follow_env.controller.curves import Constant, Curve, Monotone, PiecewiseLinear, Power
from follow_env.controller.follow_path import robot_to_camera
from follow_env.controller.readings import CameraDetection, LidarScan, Readings
from follow_env.scenarios import FAMILIES, Scenario, generate

TINY_SCENARIO = """\
version: 1
name: tiny_walk
duration: 4.0
robot: {pose: [0.0, 0.0, 0.0]}
person: {waypoints: [[1.8, 0.0], [6.0, 0.0]], speed: 0.8, height: 1.6}
obstacles:
  - {type: circle, center: [3.0, 0.9], radius: 0.3}
"""
"""A 4 s walk past one pillar: episodes that end inside a training run of a few hundred steps."""

FAMILY_NAMES = sorted(FAMILIES)
"""The scenario families in the order :func:`family_scenario` cycles through them."""


def controller_readings(cfg: ControllerConfig, person_xy: Sequence[float] | None,
                        t: float = 0.0, lidar_points: Sequence[Sequence[float]] = (),
                        z: float = 1.0, head: Sequence[float] = (0.0, 0.0)) -> Readings:
    """One tick's readings for a controller built from ``cfg``.

    Args:
        cfg: the controller configuration (head geometry, number of wheels).
        person_xy: the person (X, Y) in the robot frame [m]; ``None`` = the camera missed.
        t: time stamp of the readings and of the detection [s].
        lidar_points: robot-frame points [m] the lidar (at the base centre) returns, one beam
            each.
        z: the detected person's height in the robot frame [m].
        head: the measured head (yaw, pitch) [rad]; the camera point is built through it.

    The wheels read 0 rad/s and the IMU 0 rad, so the odometry pose stays at the origin.
    """
    head_angles = np.asarray(head, dtype=float)
    camera = None
    if person_xy is not None:
        p = np.array([person_xy[0], person_xy[1], z], dtype=float)
        camera = CameraDetection(robot_to_camera(p, cfg.robot.head, head_angles[0],
                                                 head_angles[1]), t)
    lidar = None
    if len(lidar_points):
        q = np.asarray(lidar_points, dtype=float).reshape(-1, 2)
        lidar = LidarScan(angles=np.arctan2(q[:, 1], q[:, 0]), ranges=np.hypot(q[:, 0], q[:, 1]),
                          origin=np.zeros(2))
    return Readings(t=t, camera=camera, wheel_speeds=np.zeros(cfg.robot.base.n_wheels),
                       imu_yaw=0.0, head_angles=head_angles, lidar=lidar)


def family_scenario(j: int) -> Scenario:
    """World ``j``'s scenario: the families in turn, seed ``j // 8``, difficulty 0.5."""
    return generate(FAMILY_NAMES[j % len(FAMILY_NAMES)], j // len(FAMILY_NAMES), 0.5)


def random_drive(j: int, periods: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """World ``j``'s own random wheel set-points (periods, 2) [rad/s], mostly forward so the
    robots hit things, and head targets (periods, 2) [rad] (seeded ``1000 + j``; 200 periods
    are 10 s of 20 Hz control)."""
    rng = np.random.default_rng(1000 + j)
    wheels = rng.uniform(-8.0, 25.0, size=(periods, 2))
    heads = rng.uniform(-1.5, 1.5, size=(periods, 2))
    return wheels, heads


def play_template(env: Any, scene: Scenario, options: dict | None = None,
                  max_steps: int = 2000) -> dict:
    """Play ``scene`` to its end on ``env`` (env seed 0) holding the template curves (the
    hand-set field on); return the last ``info``. The env is closed afterwards."""
    try:
        env.reset(seed=0, options={"scenario": scene, **(options or {})})
        action = env.unwrapped.episodes.template_action.copy()
        for _ in range(max_steps):
            _, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                return info
    finally:
        env.close()
    raise AssertionError(f"the episode did not end in {max_steps} steps")


def wait_for_running(storage: str, name: str, proc: Any, timeout: float = 120.0) -> Any:
    """Wait until the study ``name`` at ``storage`` (a ``follow-tune`` storage URL) holds a
    finished trial and a running one with its worker recorded, while the tuning process
    ``proc`` (a ``subprocess.Popen``) lives; returns the running trial (the one to kill)."""
    import time

    import optuna
    from optuna.trial import TrialState

    from follow_env.config import ConfigError
    from tuning.storage import make_storage

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()
        try:
            study = optuna.load_study(study_name=name,
                                      storage=make_storage(storage, repair=False))
            trials = study.get_trials()
        except (KeyError, ConfigError, ValueError):
            trials = []
        running = [t for t in trials if t.state == TrialState.RUNNING and "worker" in t.user_attrs]
        if running and any(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials):
            return running[0]
        time.sleep(0.02)
    raise AssertionError("no running trial appeared")


def sigkill_mid_trial(argv: Sequence[str], storage: str, name: str, cwd: Any) -> Any:
    """Run ``python -m tuning.tune *argv`` in ``cwd``, SIGKILL it while a trial runs (see
    :func:`wait_for_running`); returns ``(that trial as it was seen running, the killed
    process id)``."""
    import os
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "tuning.tune", *argv], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        victim = wait_for_running(storage, name, proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return victim, proc.pid


@pytest.fixture
def template_plays(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """A list that grows by one each time ``tuning.racing.compute_template`` plays the
    template curves (which it still does)."""
    from tuning import racing

    calls: list[int] = []
    real = racing.compute_template
    monkeypatch.setattr(racing, "compute_template",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    return calls


def any_curve(draw: st.DrawFn, knots: tuple[float, float, float]) -> Curve:
    """A gain curve of any family, drawn by hypothesis: constant or power (values in [-5, 5],
    ``b`` in [0.25, 4]), or piecewise linear / monotone on the three ``knots`` [m]."""
    family = draw(st.sampled_from(["constant", "piecewise", "power", "monotone"]))
    if family == "constant":
        return Constant(draw(st.floats(-5, 5)))
    if family == "power":
        return Power(draw(st.floats(-5, 5)), draw(st.floats(0.25, 4)))
    values = draw(st.lists(st.floats(-5, 5), min_size=3, max_size=3))
    if family == "monotone":
        ratios = draw(st.lists(st.floats(0, 1), min_size=2, max_size=2))
        return Monotone(knots, (0.0,) * 3).with_params([values[0], *ratios])
    return PiecewiseLinear(knots, tuple(values))


def requeued_of_dead_workers(err: str) -> list[int]:
    """The trial numbers of ``follow-tune``'s "trial(s) [...] of dead workers failed" line
    (every trial a killed worker held: it races several at once)."""
    import re

    found = re.search(r"trial\(s\) \[([0-9, ]+)\] of dead workers failed", err)
    assert found, err
    return [int(n) for n in found.group(1).split(",")]


def assert_same(got, want, where: str = "") -> None:
    """Equal bit for bit, what the compiled kernels promise against their numpy references:
    the values with nans at the same places (``assert_array_equal``), dtype, shape and the
    signs of zeros. A nan's own bits are not compared: where two nans meet, numpy's loops give
    either one's, depending on the batch size and the place in it."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.dtype == want.dtype and got.shape == want.shape, (where, got.shape, want.shape,
                                                                 got.dtype, want.dtype)
    np.testing.assert_array_equal(got, want, err_msg=where)
    x, y = got.astype(float), want.astype(float)
    np.testing.assert_array_equal(np.signbit(x) & ~np.isnan(x), np.signbit(y) & ~np.isnan(y),
                                  err_msg=f"{where}: signs of zero")


def assert_rejected(call: Callable[..., Any], good: list, bad: dict[int, list],
                    after: Callable[[int, Any], None] | None = None) -> None:
    """``call(*args)`` with ``good`` arguments but ``bad[position]``'s values one at a time in
    their place raises TypeError or ValueError and releases every buffer it took (a held
    buffer keeps a reference to its array); ``after(position, value)`` checks more after
    each (that nothing was written, ...)."""
    for position, values in bad.items():
        for value in values:
            args = list(good)
            args[position] = value
            held = [a for a in args if isinstance(a, np.ndarray)]
            counts = [sys.getrefcount(a) for a in held]
            with pytest.raises((TypeError, ValueError)):
                call(*args)
            assert [sys.getrefcount(a) for a in held] == counts, (position, value)
            if after is not None:
                after(position, value)


def check_native_switch(module: str, script: str, printed: Callable[[bool], str],
                        supported: bool = True) -> None:
    """How ``FOLLOW_ENV_NATIVE`` picks the compiled ``module`` (``follow_env.native``), each
    case in a fresh interpreter running ``script``, which must print ``printed(used)``:
    ``0`` forces the reference, a module that fails to import falls back to it silently
    unless ``1`` requires the module (an ImportError naming it), and unset uses what is
    built where this machine is ``supported`` (its numpy is what the module reproduces:
    ``follow_env.native.libm_differs``)."""

    def run(code: str, setting: str | None, check: bool = True) -> subprocess.CompletedProcess:
        env = dict(os.environ)
        env.pop("FOLLOW_ENV_NATIVE", None)
        if setting is not None:
            env["FOLLOW_ENV_NATIVE"] = setting
        return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, check=check)

    absent = f"import sys; sys.modules[{module!r}] = None; " + script
    assert run(script, "0").stdout.strip() == printed(False)
    assert run(absent, None).stdout.strip() == printed(False)
    required = run(absent, "1", check=False)
    assert required.returncode != 0 and module in required.stderr
    built = importlib.util.find_spec(module) is not None
    assert run(script, None).stdout.strip() == printed(built and supported)
