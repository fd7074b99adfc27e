"""Module 1003, "intelligent avoidance": the potential field that gives the offset ``p2``.

Patent [0067]-[0086], docs/design.md §4. Inputs are the shortest outline-to-outline distance
``d`` [m] and the angle ``theta`` [rad] of the segment ``r`` (pointing **from the obstacle to
the robot**) to the robot X axis, so ``rx = d cos(theta)``, ``ry = d sin(theta)`` [0071].

The field is on for ``d <= d0`` and off for ``d > d0`` [0081]; ``d`` below ``d_min`` is
clamped to it (so ``sin(theta) / d`` stays finite), and a ``nan`` / ``inf`` ``d`` (nothing seen)
or a non-finite ``theta`` gives no offset.

2-D avoidance [0074]-[0079], ``f_x`` additionally only while ``|d cos(theta)| < d0``::

    f_x  = k_x(d) * (sgn(-cos theta) * d * cos theta + d0) = k_x(d) * (d0 - |d cos theta|)
    f_y  = k_y(d) * d * sin theta
    f_rz = k_rz(d) * sin theta / d

1-D avoidance [0083]-[0086] (X untouched, ``theta`` not needed)::

    f_y  = k_y(d) / d        f_rz = k_rz(d) / d

Forms of ``f_x`` (docs/design.md §4.4, signs):
    * ``"patent"``: the literal formula; ``k_x(d) * (d0 - |rx|)`` is ``k_x`` times a
      non-negative magnitude, so the direction of the X correction is the sign of ``k_x``
      (negative ``k_x`` pulls the X set-point back).
    * ``"directional"``: ``k_x(d) * sgn(cos theta) * (d0 - |rx|)``: positive ``k_x`` pushes
      along ``r``, i.e. away from the obstacle, whether it is ahead or behind.

1-D side choice (the patent gives no sign): the offset takes the sign of ``ry`` (it pushes
away from the side the nearest point was seen on). When the obstacle is dead ahead or behind
(``|sin theta| < dead_ahead``) the configured ``preferred_side`` (+1 left, -1 right) is used.

Arrays (``docs/batching.md``): every function works elementwise on arrays with a leading batch
axis (``d``, ``theta`` of shape ``(N,)``, one robot per row) and on plain floats, with one
formula for both; :func:`potential_field` takes a :class:`~follow_env.controller.curves.GainCurves`
(the same curves for all robots) or a :class:`~follow_env.controller.curves.CurveBatch` (each
robot its own).

Extension (not in the patent, which uses the nearest obstacle only): :func:`potential_field_sum`
adds the offsets of several obstacle clusters.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from follow_env.controller.curves import CurveBatch, GainCurves, MixedCurveBatch

DOFS = ("xy", "xrz", "y", "rz")
FORMS = ("patent", "directional")
DOF_CURVES = {"xy": ("k_x", "k_y"), "xrz": ("k_x", "k_rz"), "y": ("k_y",), "rz": ("k_rz",)}
"""The curves each DOF set uses: these are the env's active curves."""

ArrayLike = np.ndarray | float


def _sgn(x: ArrayLike) -> np.ndarray:
    """``sgn(x)`` elementwise: +1, -1, or 0 (for 0 and for ``nan``)."""
    return np.where(x > 0.0, 1.0, np.where(x < 0.0, -1.0, 0.0))


def check_dofs(dofs: str) -> str:
    """Return ``dofs`` or raise ``ValueError`` naming the allowed values."""
    if dofs not in DOFS:
        raise ValueError(f"dofs: unknown value {dofs!r}; choose from {list(DOFS)}")
    return dofs


def check_form(form: str | np.ndarray) -> str | np.ndarray:
    """Return ``form`` (a name, or an array of names: one per robot) or raise ``ValueError``
    naming the allowed values."""
    values = [form] if isinstance(form, str) else set(np.asarray(form, dtype=object).ravel())
    for value in values:
        if value not in FORMS:
            raise ValueError(f"form: unknown value {value!r}; choose from {list(FORMS)}")
    return form


def f_x(d: ArrayLike, theta: ArrayLike, k_x: ArrayLike, d0: ArrayLike,
        form: str | np.ndarray = "patent") -> np.ndarray:
    """X offset [m] (patent [0077]): ``k_x(d) * (sgn(-cos theta) * d * cos theta + d0)``;
    0 where ``|d cos theta| >= d0``. ``"directional"`` multiplies by ``sgn(cos theta)``.

    Elementwise over broadcastable arrays (``(N,)``: one robot per row; ``form`` a name or
    one per robot); a numpy float for scalar inputs.
    """
    cos = np.cos(theta)
    rx = d * cos
    magnitude = _sgn(-cos) * rx + d0  # == d0 - |rx|
    direction = np.where(np.asarray(form, dtype=object) == "directional", _sgn(cos), 1.0)
    return np.where(np.abs(rx) >= d0, 0.0, k_x * direction * magnitude)[()]


def f_y(d: ArrayLike, theta: ArrayLike, k_y: ArrayLike) -> np.ndarray:
    """Y offset [m] (patent [0078]): ``k_y(d) * d * sin theta`` = ``k_y(d) * ry``."""
    return (k_y * d * np.sin(theta))[()]


def f_rz(d: ArrayLike, theta: ArrayLike, k_rz: ArrayLike) -> np.ndarray:
    """Rz offset [rad] (patent [0079]): ``k_rz(d) * sin theta / d``."""
    return (k_rz * np.sin(theta) / d)[()]


def side_sign(theta: ArrayLike, preferred_side: ArrayLike = 1.0,
              dead_ahead: float = 0.05) -> np.ndarray:
    """Sign of the 1-D offset: the sign of ``ry`` (``sin theta``), or the sign of
    ``preferred_side`` (+1 left, -1 right; 0 counts as left) where ``|sin theta| <
    dead_ahead``."""
    s = np.sin(theta)
    preferred = np.where(np.asarray(preferred_side) >= 0.0, 1.0, -1.0)
    return np.where(np.abs(s) < dead_ahead, preferred, _sgn(s))[()]


def potential_field(
    d: ArrayLike,
    theta: ArrayLike,
    curves: GainCurves | CurveBatch | MixedCurveBatch,
    d0: ArrayLike | None = None,
    dofs: str = "xy",
    form: str | np.ndarray = "patent",
    preferred_side: ArrayLike = 1.0,
    dead_ahead: float = 0.05,
) -> np.ndarray:
    """The avoidance offset ``p2`` for one obstacle (the nearest, as in the patent).

    Args:
        d: shortest outline-to-outline distance [m], ``(N,)`` (one robot per row) or a
            scalar; ``inf`` or ``nan`` means no obstacle. Values below ``curves.d_min`` are
            clamped to it.
        theta: angle of ``r`` (obstacle -> robot) to the robot X axis [rad], shaped as ``d``.
            Ignored by the 1-D modes except for choosing the side; non-finite: no offset.
        curves: the gain curves ``k_x, k_y, k_rz``: a ``GainCurves`` (all robots), a
            ``CurveBatch`` (row ``i`` for robot ``i``) or a ``MixedCurveBatch`` (robots of
            several structures).
        d0: avoidance threshold [m]; defaults to ``curves.d0``. The field is on for
            ``d <= d0`` and 0 for ``d > d0`` [0081].
        dofs: ``"xy"`` -> ``[f_x, f_y]`` (omni, 2-D), ``"xrz"`` -> ``[f_x, f_rz]``
            (differential, 2-D), ``"y"`` -> ``[f_y]``, ``"rz"`` -> ``[f_rz]`` (1-D).
        form: ``"patent"`` or ``"directional"`` (see the module docstring), or ``(N,)`` one
            per robot; affects ``f_x``.
        preferred_side: +1 (left) or -1 (right), the 1-D side when the obstacle is dead ahead
            (a scalar or one per robot).
        dead_ahead: ``|sin theta|`` below which the obstacle counts as dead ahead (1-D only).

    Returns:
        ``shape(d) + (n_dof,)``: ``(N, n_dof)`` for ``(N,)`` inputs, ``(n_dof,)`` for scalars;
        one entry per DOF in ``dofs`` order, m for X/Y, rad for Rz.
    """
    check_dofs(dofs)
    check_form(form)
    d = np.asarray(d, dtype=float)
    theta = np.asarray(theta, dtype=float)
    d0 = np.asarray(curves.d0 if d0 is None else d0, dtype=float)
    on = (d <= d0) & np.isfinite(theta)  # [0081]; False for a nan or +inf d
    # Where the field is off, evaluate at a harmless point (d0, 0) and discard the result.
    dc = np.where(on, np.maximum(d, curves.d_min), d0)
    th = np.where(on, theta, 0.0)
    if dofs in ("xy", "xrz"):
        fx = f_x(dc, th, curves.k("k_x", dc, d0), d0, form)
        if dofs == "xy":
            second = f_y(dc, th, curves.k("k_y", dc, d0))
        else:
            second = f_rz(dc, th, curves.k("k_rz", dc, d0))
        parts = (fx, second)
    else:  # 1-D [0083]-[0086]: k(d) / d on the side away from the obstacle
        (name,) = DOF_CURVES[dofs]
        parts = (side_sign(th, preferred_side, dead_ahead) * curves.k(name, dc, d0) / dc,)
    field = np.stack(np.broadcast_arrays(*parts), axis=-1)
    return np.where(on[..., None], field, 0.0)


def potential_field_sum(
    obstacles: Iterable[tuple[ArrayLike, ArrayLike]],
    curves: GainCurves | CurveBatch | MixedCurveBatch,
    d0: ArrayLike | None = None,
    dofs: str = "xy",
    form: str | np.ndarray = "patent",
    preferred_side: ArrayLike = 1.0,
    dead_ahead: float = 0.05,
) -> np.ndarray:
    """Extension: the sum of :func:`potential_field` over several ``(d, theta)`` clusters.

    Each cluster's ``d`` and ``theta`` may be scalars or ``(N,)`` (one cluster per robot per
    entry; pad robots with fewer clusters with ``d = inf``, which adds nothing). The sum runs
    in the order given; no clusters give zeros ``(n_dof,)``, which broadcast against a batch.
    """
    total = np.zeros(len(DOF_CURVES[check_dofs(dofs)]))
    for d, theta in obstacles:
        total = total + potential_field(d, theta, curves, d0, dofs, form, preferred_side,
                                        dead_ahead)
    return total
