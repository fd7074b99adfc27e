"""Module 1003 (potential field) and 1004 (synthesis) against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.controller import (
    Constant,
    GainCurves,
    PiecewiseLinear,
    Power,
    potential_field,
    synthesize,
)
from follow_env.controller.potential import f_x, potential_field_sum, side_sign


def flat(kx: float = -1.0, ky: float = 2.0, krz: float = 0.5, *, vanish: bool = False,
         d0: float = 0.8) -> GainCurves:
    """Constant curves without the taper, so the patent formulas show through unchanged."""
    return GainCurves(Constant(kx), Constant(ky), Constant(krz), d0=d0, d_min=0.05,
                      vanish_at_d0=vanish, vanish_width=0.2)


def test_f_x_patent_form_obstacle_ahead():
    """[0077] f_x = k_x (sgn(-cos θ) d cos θ + d0); obstacle ahead -> r points back, θ = π."""
    # d = 0.3, θ = π: cos θ = -1, sgn(-cos θ) = +1, d cos θ = -0.3 -> (-0.3 + 0.8) = 0.5
    # f_x = -1.0 * 0.5 = -0.5 (negative k_x pulls the X set-point back)
    p2 = potential_field(0.3, math.pi, flat(), dofs="xy")
    assert p2[0] == pytest.approx(-0.5)
    # f_y = k_y d sin θ = 2 * 0.3 * sin(π) = 0
    assert p2[1] == pytest.approx(0.0, abs=1e-12)


def test_f_x_patent_form_is_even_in_cos_theta():
    """[0077] literal form: obstacle behind (θ = 0) gives the same f_x as ahead (θ = π)."""
    # θ = 0: sgn(-1) * 0.3 + 0.8 = 0.5 -> f_x = -0.5, same sign as ahead: the literal formula
    ahead = potential_field(0.3, math.pi, flat(), dofs="xy")[0]
    behind = potential_field(0.3, 0.0, flat(), dofs="xy")[0]
    assert ahead == pytest.approx(behind) == pytest.approx(-0.5)


def test_f_x_directional_form_pushes_along_r():
    """docs/design.md §4 'directional': k_x sgn(cos θ)(d0 - |d cos θ|); positive k_x pushes
    along r."""
    c = flat(kx=1.0)
    # ahead: θ = π, sgn(cos) = -1 -> f_x = 1 * -1 * (0.8 - 0.3) = -0.5 (back away)
    assert potential_field(0.3, math.pi, c, dofs="xy", form="directional")[0] == pytest.approx(-0.5)
    # behind: θ = 0, sgn(cos) = +1 -> f_x = +0.5 (move forward, away from it)
    assert potential_field(0.3, 0.0, c, dofs="xy", form="directional")[0] == pytest.approx(0.5)


def test_f_y_obstacle_on_the_right_pushes_left():
    """[0078] f_y = k_y d sin θ; obstacle on the right -> r points left, θ = +π/2."""
    # d = 0.4, θ = π/2: f_y = 2 * 0.4 * 1 = 0.8 [m] to the left (+Y)
    p2 = potential_field(0.4, math.pi / 2, flat(), dofs="xy")
    assert p2[1] == pytest.approx(0.8)
    # f_x: d cos θ = 0 -> (0 + 0.8) = 0.8 -> f_x = -1 * 0.8 = -0.8
    assert p2[0] == pytest.approx(-0.8)


def test_f_rz_differential():
    """[0079] f_rz = k_rz sin θ / d; [0075] differential base p2 = (f_x, f_rz)."""
    # d = 0.25, θ = -π/2 (obstacle on the left): f_rz = 0.5 * (-1) / 0.25 = -2.0 rad (turn right)
    p2 = potential_field(0.25, -math.pi / 2, flat(), dofs="xrz")
    assert p2[1] == pytest.approx(-2.0)
    assert p2[0] == pytest.approx(-0.8)  # d cos θ = 0 -> -1 * 0.8


def test_f_x_off_when_rx_beyond_d0():
    """[0077] condition |d cos θ| < d0: f_x is 0 where |rx| >= d0, on just inside it."""
    # d = 0.6, θ = π: |rx| = 0.6 >= d0 = 0.5 -> 0; at |rx| = d0 exactly -> 0 as well
    assert f_x(0.6, math.pi, 1.0, 0.5) == 0.0
    assert f_x(0.5, 0.0, 1.0, 0.5) == 0.0
    # the same point rotated so |rx| = 0.6 cos(1.0) = 0.324 < 0.5: k_x (d0 - |rx|)
    assert f_x(0.6, math.pi - 1.0, 1.0, 0.5) == pytest.approx(0.5 - 0.6 * math.cos(1.0))
    c = flat(d0=0.5)
    # through the field: d = 0.499, θ = π -> |rx| = 0.499 < 0.5 -> f_x = -1 * (0.5 - 0.499)
    assert potential_field(0.499, math.pi, c, dofs="xy")[0] == pytest.approx(-0.001)


def test_one_d_modes_use_side_of_ry():
    """[0083]-[0086] 1-D: p2 = k_y(d)/d or k_rz(d)/d, sign from ry (our documented choice)."""
    c = flat()
    # d = 0.4, obstacle on the right (θ = π/2): f_y = +2 / 0.4 = 5.0
    assert potential_field(0.4, math.pi / 2, c, dofs="y")[0] == pytest.approx(5.0)
    # obstacle on the left (θ = -π/2): f_rz = -0.5 / 0.4 = -1.25
    assert potential_field(0.4, -math.pi / 2, c, dofs="rz")[0] == pytest.approx(-1.25)
    # dead ahead (θ = π): preferred side decides: +1 -> +1.25, -1 -> -1.25
    assert potential_field(0.4, math.pi, c, dofs="rz")[0] == pytest.approx(1.25)
    assert potential_field(0.4, math.pi, c, dofs="rz", preferred_side=-1)[0] == pytest.approx(-1.25)
    assert side_sign(math.pi, 1.0) == 1.0


def test_shapes_per_dofs():
    """One entry per DOF in dofs order."""
    c = flat()
    assert potential_field(0.3, 1.0, c, dofs="xy").shape == (2,)
    assert potential_field(0.3, 1.0, c, dofs="xrz").shape == (2,)
    assert potential_field(0.3, 1.0, c, dofs="y").shape == (1,)
    assert potential_field(0.3, 1.0, c, dofs="rz").shape == (1,)


def test_zero_beyond_d0_and_without_obstacle():
    """[0081] d > d0 -> no avoidance; d = inf (nothing seen) -> no avoidance."""
    c = flat()
    for dofs in ("xy", "xrz", "y", "rz"):
        assert not potential_field(0.81, 2.0, c, dofs=dofs).any()
        assert not potential_field(math.inf, math.nan, c, dofs=dofs).any()


def test_d_clamped_at_d_min():
    """sin θ / d stays finite: d below d_min = 0.05 is evaluated at 0.05."""
    # d = 0 -> 0.05: f_rz = 0.5 * 1 / 0.05 = 10.0
    assert potential_field(0.0, math.pi / 2, flat(), dofs="xrz")[1] == pytest.approx(10.0)


def test_explicit_d0_argument_overrides_curves_d0():
    """potential_field(..., d0=...) sets the threshold [0081]."""
    c = flat(d0=0.8)
    assert not potential_field(0.6, math.pi / 2, c, d0=0.5, dofs="xy").any()
    # d0 = 1.0: f_x = -1 * (1.0 - 0) = -1.0
    assert potential_field(0.6, math.pi / 2, c, d0=1.0, dofs="xy")[0] == pytest.approx(-1.0)


def test_bad_dofs_and_form_name_the_choices():
    with pytest.raises(ValueError, match=r"dofs.*'xy'"):
        potential_field(0.3, 0.0, flat(), dofs="xz")
    with pytest.raises(ValueError, match=r"form.*'directional'"):
        potential_field(0.3, 0.0, flat(), form="khatib")


def test_sum_over_clusters_extension():
    """Extension: two symmetric obstacles left and right cancel in Y."""
    total = potential_field_sum([(0.4, math.pi / 2), (0.4, -math.pi / 2)], flat(), dofs="xy")
    assert total[1] == pytest.approx(0.0)
    assert total[0] == pytest.approx(2 * -0.8)


def test_synthesis_adds_dof_by_dof():
    """[0089] p12 = p1 + p2."""
    np.testing.assert_allclose(synthesize([1.0, 0.2], [-0.5, 0.3]), [0.5, 0.5])
    with pytest.raises(ValueError, match="same DOFs"):
        synthesize([1.0, 0.2], [0.1])


curves_st = st.builds(
    lambda kx, v0, v1, a, b: GainCurves(
        Constant(kx), PiecewiseLinear((0.1, 0.4), (v0, v1)), Power(a, b), d0=0.8, d_min=0.05,
        vanish_at_d0=True, vanish_width=0.2),
    st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5), st.floats(0.25, 4),
)
angle_st = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(curves_st, st.floats(0.8, 1e6), angle_st, st.sampled_from(["xy", "xrz", "y", "rz"]),
       st.sampled_from(["patent", "directional"]))
def test_property_zero_for_d_at_or_beyond_d0(curves, d, theta, dofs, form):
    """Beyond d0 the field is off [0081]; at d0 itself it is on, but the taper is 0 there."""
    assert not potential_field(d, theta, curves, dofs=dofs, form=form).any()


@settings(max_examples=200, deadline=None)
@given(curves_st, st.floats(-1e6, 1e6, allow_nan=False), angle_st,
       st.sampled_from(["xy", "xrz", "y", "rz"]), st.sampled_from(["patent", "directional"]))
def test_property_finite_for_finite_inputs(curves, d, theta, dofs, form):
    assert np.all(np.isfinite(potential_field(d, theta, curves, dofs=dofs, form=form)))


@settings(max_examples=200, deadline=None)
@given(curves_st, angle_st, st.sampled_from(["xy", "xrz", "y", "rz"]),
       st.sampled_from(["patent", "directional"]))
def test_property_continuous_at_d0_with_vanish(curves, theta, dofs, form):
    """With vanish_at_d0 the offset tends to 0 as d -> d0 from below (no jump at d0)."""
    inside = potential_field(0.8 - 1e-7, theta, curves, dofs=dofs, form=form)
    assert np.all(np.abs(inside) < 1e-6)


def test_without_vanish_the_offset_jumps_at_d0():
    """Why vanish_at_d0 exists: constant k_y gives f_y = 2 * 0.8 = 1.6 just inside d0, and at
    d0 itself (the field is on for d <= d0, [0081]); just beyond d0 it is 0."""
    inside = potential_field(0.8 - 1e-9, math.pi / 2, flat(vanish=False), dofs="xy")
    assert inside[1] == pytest.approx(1.6)
    assert potential_field(0.8, math.pi / 2, flat(vanish=False), dofs="xy")[1] == pytest.approx(1.6)
    assert potential_field(0.8 + 1e-9, math.pi / 2, flat(vanish=False), dofs="xy")[1] == 0.0
