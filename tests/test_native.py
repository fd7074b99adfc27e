"""``follow_env.native``: how an extension's check decides whether it is used.

A failed check is an ImportError under ``FOLLOW_ENV_NATIVE=1`` (the build is broken), except
an :class:`~follow_env.native.Unsupported` answer: this machine's numpy is another reference
(its float64 ``arctan2`` or ``cos`` not the C library's), so the reference is used with a
warning; :func:`~follow_env.native.libm_differs` is the probe those checks run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from follow_env.native import Unsupported, libm_differs, load_extension


@pytest.mark.parametrize("setting", [None, "1"])
def test_an_unsupported_machine_uses_the_reference_with_a_warning(monkeypatch, setting):
    if setting is None:
        monkeypatch.delenv("FOLLOW_ENV_NATIVE", raising=False)
    else:
        monkeypatch.setenv("FOLLOW_ENV_NATIVE", setting)
    with pytest.warns(RuntimeWarning, match="not the C library's; using the reference"):
        assert load_extension("json", lambda m: Unsupported("not the C library's"),
                              "using the reference") is None


def test_a_failed_check_is_an_import_error_only_when_required(monkeypatch):
    monkeypatch.setenv("FOLLOW_ENV_NATIVE", "1")
    with pytest.raises(ImportError, match="stale"):
        load_extension("json", lambda m: "stale build", "using the reference")
    monkeypatch.delenv("FOLLOW_ENV_NATIVE")
    with pytest.warns(RuntimeWarning, match="stale build"):
        assert load_extension("json", lambda m: "stale build", "using the reference") is None
    import json

    assert load_extension("json", lambda m: None, "using the reference") is json
    monkeypatch.setenv("FOLLOW_ENV_NATIVE", "0")
    assert load_extension("json", lambda m: None, "using the reference") is None


def test_libm_differs_finds_a_function_numpy_computes_otherwise(monkeypatch):
    real = {name: getattr(np, name) for name in ("cos", "sin", "arctan2")}
    for name, function in real.items():  # numpy one ulp away from the C library: found
        monkeypatch.setattr(np, name, lambda *args, f=function: np.nextafter(f(*args), math.inf))
        assert libm_differs((name,)) == name
        monkeypatch.setattr(np, name, function)


def test_the_controller_kernels_are_unsupported_where_numpy_trig_is_not_the_c_librarys(
        monkeypatch):
    from follow_env.controller import controller, obstacle

    modules = {"obstacle": obstacle._EXTENSION, "motion": controller._MOTION_EXTENSION}
    if None in modules.values():
        pytest.skip("the controller's compiled kernels are not loaded here")
    monkeypatch.setattr(obstacle, "libm_differs", lambda functions: "arctan2")
    monkeypatch.setattr(controller, "libm_differs", lambda functions: "cos")
    for answer in (obstacle._problem(modules["obstacle"]),
                   controller._motion_problem(modules["motion"])):
        assert isinstance(answer, Unsupported) and "not the C library's" in answer
