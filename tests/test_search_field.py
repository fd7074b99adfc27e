"""Searching the field's own parameters (``d0``, ``vanish_width``) with the curves."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import optuna
import pytest

from follow_env.config import ConfigError
from follow_env.controller.curves import PiecewiseLinear, default_curves
from tuning.search_space import SearchSpace, field_bounds
from tuning.tune import main

ACTIVE = ("k_x", "k_rz")


def test_field_parameters_follow_the_curve_parameters():
    template = default_curves()  # d0 = 0.8, vanish_width = 0.2, d_min = 0.05
    space = SearchSpace(template, ACTIVE, field_bounds(template, {"d0": [0.6, 1.2]}))
    assert space.names == ["k_x.value", "k_rz.a", "k_rz.b", "d0"]
    assert space.bounds[-1] == (0.6, 1.2)
    warm = space.template_params()
    assert warm["d0"] == 0.8  # the hand-set curves are the warm start
    curves = space.curves(warm | {"d0": 1.1, "k_rz.b": 3.0})
    assert curves.d0 == 1.1 and curves.k_rz.b == 3.0
    assert curves.vanish_width == template.vanish_width
    assert space.describe()["names"][-1] == "d0"  # checked when a study is resumed
    # the action (the env's Box) is the curves' alone: d0 travels in the env's template
    assert space.action(curves).shape == (3,)


def test_field_bounds_are_checked_against_the_template():
    template = default_curves()
    with pytest.raises(ConfigError, match=r"^curves.field_params: unknown parameter 'd_0'; "
                                          r"choose from \['d0', 'vanish_width'\]"):
        field_bounds(template, {"d_0": [0.5, 1.0]})
    with pytest.raises(ConfigError, match=r"^curves.field_params.d0: expected \[low, high\]"):
        field_bounds(template, {"d0": [1.0, 0.5]})
    with pytest.raises(ConfigError, match=r"vanish_width up to 0.5 m needs d0 >= 0.55 m"):
        field_bounds(template, {"d0": [0.4, 1.0], "vanish_width": [0.1, 0.5]})
    knotted = replace(template, k_y=PiecewiseLinear(knots=(0.05, 0.4, 0.7),
                                                    values=(1.0, 0.5, 0.0)))
    with pytest.raises(ConfigError, match=r"^curves.field_params.d0: low 0.6 m is below the "
                                          r"last knot of k_y \(0.7 m\)"):
        field_bounds(knotted, {"d0": [0.6, 1.0]})
    assert field_bounds(template, {}) == ()


def test_a_study_searches_d0(tmp_path: Path):
    """Two trials of a tiny study with ``d0`` in the space: the warm start keeps the
    template's d0, the sampled trial's d0 is inside the bounds, and both ran."""
    out = tmp_path / "out"
    code = main(["--out", str(out), "--families", "open", "--episodes", "1", "--trials", "2",
                 "--validation-episodes", "0", "--test-episodes", "0",
                 "--no-progress", "--workers", "1",
                 "--set", "plots=false", "--set", "selection.episodes=0",
                 "--set", "curves.field_params={d0: [0.6, 1.0]}"])
    assert code == 0
    study = optuna.load_study(study_name="follow-tune", storage=f"sqlite:///{out}/study.db")
    d0s = [t.params["d0"] for t in study.trials]
    assert d0s[0] == 0.8 and all(0.6 <= d <= 1.0 for d in d0s)
    summary = json.loads((out / "summary.json").read_text())
    assert "d0" in summary["search_space"]["names"]
