"""Module 1003, "intelligent avoidance": the potential field that gives the offset ``p2``.

Patent [0067]-[0086], SPEC §1.3. Inputs are the shortest outline-to-outline distance ``d`` [m]
and the angle ``theta`` [rad] of the segment ``r`` (pointing **from the obstacle to the
robot**) to the robot X axis, so ``rx = d cos(theta)``, ``ry = d sin(theta)`` [0071].

2-D avoidance [0074]-[0079], active for ``d <= d0`` and ``|d cos(theta)| < d0``::

    f_x  = k_x(d) * (sgn(-cos theta) * d * cos theta + d0) = k_x(d) * (d0 - |d cos theta|)
    f_y  = k_y(d) * d * sin theta
    f_rz = k_rz(d) * sin theta / d

1-D avoidance [0083]-[0086] (X untouched, ``theta`` not needed)::

    f_y  = k_y(d) / d        f_rz = k_rz(d) / d

Forms of ``f_x`` (SPEC sign note):
    * ``"patent"``: the literal formula; ``k_x(d) * (d0 - |rx|)`` is ``k_x`` times a
      non-negative magnitude, so the direction of the X correction is the sign of ``k_x``
      (negative ``k_x`` pulls the X set-point back).
    * ``"directional"``: ``k_x(d) * sgn(cos theta) * (d0 - |rx|)``: positive ``k_x`` pushes
      along ``r``, i.e. away from the obstacle, whether it is ahead or behind.

1-D side choice (the patent gives no sign): the offset takes the sign of ``ry`` (it pushes
away from the side the nearest point was seen on). When the obstacle is dead ahead or behind
(``|sin theta| < dead_ahead``) the configured ``preferred_side`` (+1 left, -1 right) is used.

Extension (not in the patent, which uses the nearest obstacle only): :func:`potential_field_sum`
adds the offsets of several obstacle clusters.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from follow_env.controller.curves import GainCurves

DOFS = ("xy", "xrz", "y", "rz")
FORMS = ("patent", "directional")
DOF_CURVES = {"xy": ("k_x", "k_y"), "xrz": ("k_x", "k_rz"), "y": ("k_y",), "rz": ("k_rz",)}
"""The curves each DOF set uses: these are the env's active curves."""


def _sgn(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def check_dofs(dofs: str) -> str:
    """Return ``dofs`` or raise ``ValueError`` naming the allowed values."""
    if dofs not in DOFS:
        raise ValueError(f"dofs: unknown value {dofs!r}; choose from {list(DOFS)}")
    return dofs


def check_form(form: str) -> str:
    """Return ``form`` or raise ``ValueError`` naming the allowed values."""
    if form not in FORMS:
        raise ValueError(f"form: unknown value {form!r}; choose from {list(FORMS)}")
    return form


def f_x(d: float, theta: float, k_x: float, d0: float, form: str = "patent") -> float:
    """X offset [m] (patent [0077]); 0 unless ``|d cos theta| < d0``."""
    cos = math.cos(theta)
    rx = d * cos
    if abs(rx) >= d0:
        return 0.0
    magnitude = _sgn(-cos) * rx + d0  # == d0 - |rx|
    if form == "directional":
        return k_x * _sgn(cos) * magnitude
    return k_x * magnitude


def f_y(d: float, theta: float, k_y: float) -> float:
    """Y offset [m] (patent [0078]): ``k_y(d) * d * sin theta`` = ``k_y(d) * ry``."""
    return k_y * d * math.sin(theta)


def f_rz(d: float, theta: float, k_rz: float) -> float:
    """Rz offset [rad] (patent [0079]): ``k_rz(d) * sin theta / d``."""
    return k_rz * math.sin(theta) / d


def side_sign(theta: float, preferred_side: float = 1.0, dead_ahead: float = 0.05) -> float:
    """Sign of the 1-D offset: the sign of ``ry``, or ``preferred_side`` when dead ahead."""
    s = math.sin(theta)
    if abs(s) < dead_ahead:
        return 1.0 if preferred_side >= 0.0 else -1.0
    return _sgn(s)


def potential_field(
    d: float,
    theta: float,
    curves: GainCurves,
    d0: float | None = None,
    dofs: str = "xy",
    form: str = "patent",
    preferred_side: float = 1.0,
    dead_ahead: float = 0.05,
) -> np.ndarray:
    """The avoidance offset ``p2`` for one obstacle (the nearest, as in the patent).

    Args:
        d: shortest outline-to-outline distance [m]; ``inf`` or ``nan`` means no obstacle.
            Values below ``curves.d_min`` are clamped to it.
        theta: angle of ``r`` (obstacle -> robot) to the robot X axis [rad]. Ignored by the
            1-D modes except for choosing the side.
        curves: the gain curves ``k_x, k_y, k_rz``.
        d0: avoidance threshold [m]; defaults to ``curves.d0``. Zero offset for ``d >= d0``.
        dofs: ``"xy"`` -> ``[f_x, f_y]`` (omni, 2-D), ``"xrz"`` -> ``[f_x, f_rz]``
            (differential, 2-D), ``"y"`` -> ``[f_y]``, ``"rz"`` -> ``[f_rz]`` (1-D).
        form: ``"patent"`` or ``"directional"`` (see the module docstring); affects ``f_x``.
        preferred_side: +1 (left) or -1 (right), the 1-D side when the obstacle is dead ahead.
        dead_ahead: ``|sin theta|`` below which the obstacle counts as dead ahead (1-D only).

    Returns:
        float array, one entry per DOF in ``dofs`` order; units m for X/Y, rad for Rz.
    """
    check_dofs(dofs)
    check_form(form)
    return np.array(_offset(d, theta, curves, d0, dofs, form, preferred_side, dead_ahead))


def _offset(d: float, theta: float, curves: GainCurves, d0: float | None, dofs: str,
            form: str, preferred_side: float, dead_ahead: float = 0.05) -> tuple[float, ...]:
    """:func:`potential_field` as a tuple of floats, ``dofs`` and ``form`` already checked
    (the controller's per-tick path: no array for a 1- or 2-vector)."""
    d0 = curves.d0 if d0 is None else float(d0)
    if not (d < d0) or not math.isfinite(theta):  # also catches nan / inf d
        return _ZEROS[dofs]
    dc = max(float(d), curves.d_min)
    if dofs == "xy":
        return (f_x(dc, theta, curves.k("k_x", dc, d0), d0, form),
                f_y(dc, theta, curves.k("k_y", dc, d0)))
    if dofs == "xrz":
        return (f_x(dc, theta, curves.k("k_x", dc, d0), d0, form),
                f_rz(dc, theta, curves.k("k_rz", dc, d0)))
    side = side_sign(theta, preferred_side, dead_ahead)
    name = "k_y" if dofs == "y" else "k_rz"
    return (side * curves.k(name, dc, d0) / dc,)


_ZEROS = {dofs: (0.0,) * len(names) for dofs, names in DOF_CURVES.items()}


def potential_field_sum(
    obstacles: Iterable[tuple[float, float]],
    curves: GainCurves,
    d0: float | None = None,
    dofs: str = "xy",
    form: str = "patent",
    preferred_side: float = 1.0,
) -> np.ndarray:
    """Extension: the sum of :func:`potential_field` over several ``(d, theta)`` clusters."""
    total = np.zeros(len(DOF_CURVES[check_dofs(dofs)]))
    for d, theta in obstacles:
        total += potential_field(d, theta, curves, d0, dofs, form, preferred_side)
    return total


def _offset_sum(obstacles: Iterable[tuple[float, float]], curves: GainCurves, d0: float | None,
                dofs: str, form: str, preferred_side: float) -> tuple[float, ...]:
    """:func:`potential_field_sum` as a tuple of floats (same additions, same order)."""
    total = _ZEROS[dofs]
    for d, theta in obstacles:
        total = tuple(a + b for a, b in
                      zip(total, _offset(d, theta, curves, d0, dofs, form, preferred_side)))
    return total
