"""The compiled-call timer of ``benchmarks/env_speed.py --physics-floor``: what it counts, on
hand-made profile events and on a real batched step (times are never compared)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

pytest.importorskip("pymunk")

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmarks" / "env_speed.py"


@pytest.fixture(scope="module")
def env_speed():
    spec = importlib.util.spec_from_file_location("env_speed", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def function(module: str, name: str) -> SimpleNamespace:
    return SimpleNamespace(__module__=module, __name__=name)


class Clock:
    """A clock that advances 1 s per reading."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 1.0
        return self.now


def test_only_the_outermost_compiled_call_is_timed(env_speed) -> None:
    timer = env_speed.CompiledTimer(clock=Clock())
    advance = function("follow_env.world.physics_native", "advance")
    step = function("pymunk._chipmunk", "cpSpaceStep")
    reduce = function(None, "reduce")  # numpy's: not compiled code of the step's own
    events = [
        ("c_call", reduce), ("c_return", reduce),
        ("c_call", advance),  # start: clock 1
        ("call", None),  # a callback into Python ...
        ("c_call", step), ("c_return", step),  # ... calling pymunk: inside advance
        ("c_return", advance),  # end: clock 2
        ("c_call", step),  # start: clock 3
        ("c_exception", step),  # end: clock 4
    ]
    for event, arg in events:
        timer(None, event, arg)
    assert timer.totals == {"physics_native.advance": 1.0, "_chipmunk.cpSpaceStep": 1.0}
    assert timer.calls == 5  # four builtin calls and one Python call


def test_a_real_step_is_timed_in_its_kernels(env_speed) -> None:
    import follow_env.controller.controller as controller
    import follow_env.geometry as geometry
    import follow_env.world.physics as physics

    if not (geometry.NATIVE and physics.NATIVE and controller.MOTION_NATIVE):
        pytest.skip("the compiled kernels are not built (python setup.py build_ext --inplace)")
    per_call, step, calls = env_speed.compiled_floor("FollowEnv/PersonFollow-v0", 2, 5)
    assert sys.getprofile() is None
    for kernel in ("physics_native.advance", "geometry_native.ray_cast_batch",
                   "noise_native.draw",
                   "obstacle_native.detect", "motion_native.tick"):
        assert per_call[kernel] > 0.0, kernel
    assert all(name.partition(".")[0] != "numpy" for name in per_call)
    assert step > 0.0 and calls > 100
