"""Gain curves k(d) (patent [0080]-[0082]): families, taper, vectors, YAML."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import any_curve
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.controller import (
    ConfigError,
    Constant,
    GainCurves,
    Monotone,
    PiecewiseLinear,
    Power,
    default_curves,
)

REPO = Path(__file__).resolve().parents[1]

EXAMPLE_FILE = """\
version: 1
curves:
  k_x:  {family: constant, value: -2.0}
  k_y:  {family: piecewise_linear, knots: [0.1, 0.3, 0.6], values: [3.0, 1.0, 0.0]}
  k_rz: {family: power, a: 1.0, b: 2.0}
"""


def no_taper(**kw) -> GainCurves:
    base = dict(k_x=Constant(1.0), k_y=Constant(1.0), k_rz=Constant(1.0), d0=0.8, d_min=0.05,
                vanish_at_d0=False, vanish_width=0.2)
    base.update(kw)
    return GainCurves(**base)


def test_constant_family():
    """[0080] k(d) as a constant."""
    c = no_taper(k_x=Constant(-2.0))
    assert c.k("k_x", 0.3) == -2.0
    np.testing.assert_allclose(c.k("k_x", np.array([0.1, 0.5])), [-2.0, -2.0])


def test_piecewise_linear_interpolates_and_holds_flat():
    """Knots (0.1, 0.3, 0.6), values (3, 1, 0): linear between, flat outside."""
    c = no_taper(k_y=PiecewiseLinear((0.1, 0.3, 0.6), (3.0, 1.0, 0.0)))
    # d = 0.2 halfway between 0.1 and 0.3 -> (3 + 1) / 2 = 2.0
    assert c.k("k_y", 0.2) == pytest.approx(2.0)
    # d = 0.45 halfway between 0.3 and 0.6 -> (1 + 0) / 2 = 0.5
    assert c.k("k_y", 0.45) == pytest.approx(0.5)
    # below the first knot (and clamped at d_min = 0.05) -> 3.0; above the last -> 0.0
    assert c.k("k_y", 0.0) == pytest.approx(3.0)
    assert c.k("k_y", 0.7) == pytest.approx(0.0)


def test_power_family():
    """k(d) = a ((d0 - d) / d0) ** b."""
    c = no_taper(k_rz=Power(a=1.0, b=2.0))
    # d = 0.4, d0 = 0.8: ((0.8 - 0.4) / 0.8)^2 = 0.25
    assert c.k("k_rz", 0.4) == pytest.approx(0.25)
    # d clamped at d_min = 0.05: ((0.75) / 0.8)^2 = 0.87890625
    assert c.k("k_rz", 0.0) == pytest.approx(0.87890625)


def test_zero_beyond_d0():
    c = no_taper()
    assert c.k("k_x", 0.81) == 0.0
    np.testing.assert_array_equal(c.k("k_x", np.array([0.9, 2.0])), [0.0, 0.0])


def test_vanish_taper_values():
    """Smoothstep taper of width 0.2 below d0 = 0.8."""
    c = no_taper(vanish_at_d0=True)
    # d = 0.5 <= d0 - width = 0.6 -> taper 1
    assert c.k("k_x", 0.5) == pytest.approx(1.0)
    # d = 0.7: s = (0.8 - 0.7) / 0.2 = 0.5 -> 0.25 * (3 - 1) = 0.5
    assert c.k("k_x", 0.7) == pytest.approx(0.5)
    # d = 0.8: s = 0 -> 0
    assert c.k("k_x", 0.8) == pytest.approx(0.0)


def test_monotone_vector_is_ratios():
    m = Monotone((0.1, 0.3, 0.6), (4.0, 2.0, 0.5))
    # params: v0 = 4, ratios 2/4 = 0.5, 0.5/2 = 0.25
    assert m.params() == pytest.approx([4.0, 0.5, 0.25])
    assert m.with_params([4.0, 0.5, 0.25]).values == pytest.approx((4.0, 2.0, 0.5))


def test_monotone_rejects_increasing_values():
    data = {"version": 1, "curves": {
        "k_x": {"family": "constant", "value": 0.0},
        "k_y": {"family": "monotone", "knots": [0.1, 0.3], "values": [1.0, 2.0]},
        "k_rz": {"family": "constant", "value": 0.0}}}
    with pytest.raises(ConfigError, match=r"curves\.k_y\.values.*non-increasing"):
        GainCurves.from_dict(data)


def test_vector_mapping_by_hand():
    """Bounds [-5, 5]: value -2.5 -> 2 * (-2.5 + 5) / 10 - 1 = -0.5."""
    c = no_taper(k_x=Constant(-2.5))
    assert c.to_vector(["k_x"]) == pytest.approx([-0.5])
    # and back: x = 0.5 -> -5 + 1.5 * 0.5 * 10 = 2.5
    assert c.from_vector([0.5], ["k_x"]).k_x.value == pytest.approx(2.5)


def test_from_vector_keeps_inactive_curves_and_clips():
    c = default_curves()
    new = c.from_vector([1.5, 0.0, 0.0, 0.0], ["k_x", "k_y"])
    assert new.k_rz == c.k_rz
    assert new.k_x.value == pytest.approx(2.0)  # 1.5 clipped to 1 -> upper bound of [-2, 2]
    with pytest.raises(ValueError, match="expected a vector of 4"):
        c.from_vector([0.0, 0.0], ["k_x", "k_y"])
    with pytest.raises(ValueError, match="finite"):
        c.from_vector([math.nan, 0.0, 0.0, 0.0], ["k_x", "k_y"])


def test_param_names_follow_vector_order():
    c = default_curves()
    assert c.param_names(["k_x", "k_rz"]) == ["k_x.value", "k_rz.a", "k_rz.b"]
    assert c.n_params() == len(c.param_names()) == len(c.to_vector())


def test_example_curve_file_loads(tmp_path):
    """The curve-file format (a constant, a piecewise-linear and a power curve)."""
    c = GainCurves.from_yaml(EXAMPLE_FILE)
    assert c.k_x.value == -2.0
    assert c.k_y.knots == (0.1, 0.3, 0.6)
    assert (c.k_rz.a, c.k_rz.b) == (1.0, 2.0)
    path = tmp_path / "c.yaml"
    c.to_yaml(path)
    assert GainCurves.from_yaml(path) == c


def test_default_file_matches_default_curves():
    assert GainCurves.from_yaml(REPO / "configs/curves/default.yaml") == default_curves()


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(version=2), r"version.*unsupported"),
        (lambda d: d.update(colour="red"), r"colour: unknown key"),
        (lambda d: d.update(d0=-1.0), r"d0: must be > 0"),
        (lambda d: d["curves"]["k_y"].update(knots=[0.3, 0.1, 0.6]), r"k_y\.knots.*increasing"),
        (lambda d: d["curves"]["k_y"].update(values=[1.0]), r"k_y\.values.*one value per knot"),
        (lambda d: d["curves"]["k_x"].update(family="spline"), r"k_x\.family.*'constant'"),
        (lambda d: d["curves"]["k_x"].update(value="big"), r"k_x\.value: expected a number"),
        (lambda d: d["curves"]["k_x"].update(value=9.0), r"k_x\.value.*outside its bounds"),
        (lambda d: d["curves"]["k_rz"].update(b=-1.0), r"k_rz\.b.*> 0"),
        (lambda d: d["curves"]["k_rz"].update(c=1.0), r"k_rz: unknown key 'c'"),
        (lambda d: d["curves"].pop("k_rz"), r"curves\.k_rz: missing"),
        (lambda d: d["curves"]["k_x"].update(bounds={"value": [3, 1]}), r"bounds\.value"),
    ],
)
def test_bad_files_name_the_field(mutate, message):
    import yaml

    data = yaml.safe_load(EXAMPLE_FILE)
    mutate(data)
    with pytest.raises(ConfigError, match=message):
        GainCurves.from_dict(data)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="curve file: file not found"):
        GainCurves.from_yaml(tmp_path / "nope.yaml")


def test_knots_beyond_d0_rejected():
    with pytest.raises(ConfigError, match=r"k_y\.knots.*d0"):
        no_taper(k_y=PiecewiseLinear((0.1, 0.9), (1.0, 0.0)))


def test_zeros_is_follow_only():
    z = GainCurves.zeros()
    assert not z.evaluate(np.linspace(0, 1, 11)).any()


@st.composite
def gain_curves(draw):
    def one():
        return any_curve(draw, (0.1, 0.3, 0.6))

    return GainCurves(one(), one(), one(), d0=0.8, d_min=0.05)


@settings(max_examples=150, deadline=None)
@given(gain_curves())
def test_property_vector_round_trip(c):
    """from_vector(to_vector(c)) == c for every family."""
    assert c.from_vector(c.to_vector()) == c


@settings(max_examples=100, deadline=None)
@given(gain_curves())
def test_property_yaml_round_trip(c):
    assert GainCurves.from_yaml(c.to_yaml()) == c


@settings(max_examples=100, deadline=None)
@given(gain_curves(), st.lists(st.floats(-1, 1), min_size=1, max_size=40))
def test_property_vectorised_matches_scalar(c, ds):
    d = np.asarray(ds) + 0.5
    for name in ("k_x", "k_y", "k_rz"):
        vec = c.k(name, d)
        np.testing.assert_allclose(vec, [c.k(name, float(x)) for x in d], rtol=1e-12, atol=1e-12)


def test_from_params_real_units():
    """from_params takes real parameter values: k_x = -1.5, k_rz = (a=2, b=0.5)."""
    c = default_curves()
    new = c.from_params([-1.5, 2.0, 0.5], ["k_x", "k_rz"])
    assert new.k_x.value == pytest.approx(-1.5)
    assert (new.k_rz.a, new.k_rz.b) == pytest.approx((2.0, 0.5))
    np.testing.assert_allclose(new.params(["k_x", "k_rz"]), [-1.5, 2.0, 0.5])
    assert c.param_bounds(["k_x"]) == [(-2.0, 2.0)]


def test_a_curve_file_without_version_names_the_missing_key():
    with pytest.raises(ConfigError, match=r"version: missing key"):
        GainCurves.from_dict({"d0": 0.8})


def test_binary_and_duplicate_key_curve_files_are_one_line(tmp_path):
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match=r"curve file: .*binary\.yaml"):
        GainCurves.from_yaml(binary)
    with pytest.raises(ConfigError, match=r"duplicate key 'd0'"):
        GainCurves.from_yaml("version: 1\nd0: 0.8\nd0: 0.7\ncurves: {}\n")
