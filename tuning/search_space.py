"""The tuner's search space: which curves, which family, how many knots, which bounds.

A :class:`SearchSpace` wraps a *template* :class:`~follow_env.controller.GainCurves` (families,
knots and bounds of every curve) and the *active* curves a trial changes. Its parameters are the
template's real-unit parameters (``k_x.value`` [-], ``k_rz.a`` [-], ``k_rz.b`` [-],
``k_y.values[i]`` [-] at knot ``i`` [m] ...), each searched uniformly inside its bounds.

:func:`sample_curve_params` is the one function that turns an Optuna trial into curves (like
rl-zoo's ``sample_ppo_params``): it suggests every parameter and records the env's normalised
action vector with ``trial.set_user_attr("action", ...)``.

The curve parameterisation of the tuning config (``curves.parameterisation``) can replace a
template curve by another family before the search, e.g.::

    curves:
      parameterisation:
        k_rz: {family: piecewise_linear, knots: 4, bounds: [-3.0, 3.0]}

``knots`` is a count (evenly spaced on ``[d_min, d0 - vanish_width]``, the part of the domain
the taper leaves untouched, or ``[d_min, d0]`` without taper) or a list of distances [m]. The new
curve starts from the template curve's values at its knots (clipped into the bounds), so the
hand-set curves stay the search's warm start.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import optuna

from follow_env.config import ConfigError, choice, require
from follow_env.controller.curves import (
    CURVE_FAMILIES,
    CURVE_NAMES,
    Constant,
    Curve,
    GainCurves,
    Monotone,
    PiecewiseLinear,
    Power,
    curve_from_dict,
)

ACTION_ATTR = "action"
"""User attribute: the normalised action vector (the env's ``Box(-1, 1)``) of a trial."""

FIELD_PARAMS = ("d0", "vanish_width")
"""Parameters of the whole field (not of one curve) a search may include
(``curves.field_params``): the avoidance threshold ``d0`` [m] (patent [0081]) and the width
of the taper to 0 at ``d0`` [m] (docs/design.md §4.5). They are not in the env's action: each
trial's env is built with its curves (``d0`` included) as its template."""


@dataclass(frozen=True)
class SearchSpace:
    """The active curves' parameters of ``template`` as an Optuna search space.

    Attributes:
        template: the curves whose families, knots and bounds define the space.
        active: the curves a trial changes (the env's action), e.g. ``("k_x", "k_rz")``.
        field: searched field parameters ``((name, low, high), ...)`` of
            :data:`FIELD_PARAMS` (checked by :func:`field_bounds`), after the curve
            parameters.
    """

    template: GainCurves
    active: tuple[str, ...]
    field: tuple[tuple[str, float, float], ...] = ()

    @property
    def names(self) -> list[str]:
        """Optuna parameter names: the curves' in action-vector order, then the field's."""
        return self.template.param_names(self.active) + [name for name, _, _ in self.field]

    @property
    def bounds(self) -> list[tuple[float, float]]:
        """``(low, high)`` of each parameter in real units, in :attr:`names` order."""
        return (self.template.param_bounds(self.active)
                + [(lo, hi) for _, lo, hi in self.field])

    def distributions(self) -> dict[str, optuna.distributions.FloatDistribution]:
        """One uniform distribution per parameter."""
        return {n: optuna.distributions.FloatDistribution(lo, hi)
                for n, (lo, hi) in zip(self.names, self.bounds)}

    def template_params(self) -> dict[str, float]:
        """The template's own parameter values (the warm-start trial), inside the bounds."""
        values = [*self.template.params(self.active),
                  *(getattr(self.template, name) for name, _, _ in self.field)]
        return {n: float(np.clip(v, lo, hi))
                for n, v, (lo, hi) in zip(self.names, values, self.bounds)}

    def curves(self, params: Mapping[str, float]) -> GainCurves:
        """The curves of a trial's parameters (a mapping name -> real value)."""
        missing = [n for n in self.names if n not in params]
        if missing:
            raise ValueError(f"trial parameters lack {missing}; the search space has {self.names}")
        template = self.template
        if self.field:
            template = replace(template, **{name: float(params[name])
                                            for name, _, _ in self.field})
        n_curve = len(self.names) - len(self.field)
        return template.from_params([params[n] for n in self.names[:n_curve]], self.active)

    def action(self, curves: GainCurves) -> np.ndarray:
        """The env action (normalised vector, shape (n,)) of ``curves``."""
        return curves.to_vector(self.active).astype(np.float32)

    def describe(self) -> dict[str, Any]:
        """Plain-data description stored with the study (checked when a study is resumed)."""
        return {"active": list(self.active), "names": self.names,
                "bounds": [list(b) for b in self.bounds]}


def field_bounds(template: GainCurves, field: Mapping[str, Any],
                 path: str = "curves.field_params"
                 ) -> tuple[tuple[str, float, float], ...]:
    """The searched field parameters ``{name: [low, high]}`` checked against ``template``.

    Every value in the box must give valid curves: ``vanish_width`` in ``(0, d0 - d_min]``
    for the smallest ``d0`` searched, and every knot of a piecewise curve at most the smallest
    ``d0``.

    Raises:
        ConfigError: an unknown name (the message lists :data:`FIELD_PARAMS`), bounds that
            are not two finite numbers ``low < high``, or a box with invalid curves in it.
    """
    if not isinstance(field, Mapping):
        raise ConfigError(f"{path}: expected a mapping name -> [low, high] of "
                          f"{list(FIELD_PARAMS)}, got {field!r}")
    out = []
    for name, raw in field.items():
        where = f"{path}.{name}"
        if name not in FIELD_PARAMS:
            raise ConfigError(f"{path}: unknown parameter {name!r}; choose from "
                              f"{list(FIELD_PARAMS)}")
        ok = (isinstance(raw, (list, tuple)) and len(raw) == 2
              and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                      and math.isfinite(v) for v in raw))
        require(ok and float(raw[0]) < float(raw[1]), where,
                f"expected [low, high] with low < high [m], got {raw!r}")
        out.append((name, float(raw[0]), float(raw[1])))
    box = dict((name, (lo, hi)) for name, lo, hi in out)
    d0_low = box.get("d0", (template.d0, template.d0))[0]
    width_high = box.get("vanish_width", (template.vanish_width, template.vanish_width))[1]
    require(d0_low > template.d_min, f"{path}.d0",
            f"low must be > d_min = {template.d_min} [m], got {d0_low}")
    if template.vanish_at_d0:
        require(width_high <= d0_low - template.d_min, path,
                f"vanish_width up to {width_high} m needs d0 >= {width_high + template.d_min} "
                f"m, but d0 goes down to {d0_low} m")
    if "vanish_width" in box:
        require(box["vanish_width"][0] > 0.0, f"{path}.vanish_width",
                f"low must be > 0 [m], got {box['vanish_width'][0]}")
    for name in CURVE_NAMES:
        knots = getattr(template.curve(name), "knots", ())
        if knots and max(knots) > d0_low:
            raise ConfigError(f"{path}.d0: low {d0_low} m is below the last knot of {name} "
                              f"({max(knots)} m); raise it or give {name} knots within it")
    return tuple(out)


def sample_curve_params(trial: optuna.trial.Trial, space: SearchSpace) -> GainCurves:
    """Suggest every curve parameter of ``space`` for ``trial``; return the trial's curves.

    Each parameter is suggested in real units inside its bounds (``trial.params`` therefore
    read as curve values); the normalised action the env receives is recorded as the user
    attribute ``"action"``.
    """
    params = {name: trial.suggest_float(name, lo, hi)
              for name, (lo, hi) in zip(space.names, space.bounds)}
    curves = space.curves(params)
    trial.set_user_attr(ACTION_ATTR, [round(float(x), 6) for x in space.action(curves)])
    return curves


# ------------------------------------------------------------- parameterisation
def knot_positions(spec: int | Sequence[float], curves: GainCurves, path: str) -> tuple[float, ...]:
    """Knot distances [m] from a count or an explicit list (see the module docstring)."""
    if isinstance(spec, bool):
        raise ConfigError(f"{path}: expected a knot count or a list of distances, got {spec!r}")
    if isinstance(spec, int):
        require(spec >= 2, path, f"needs at least 2 knots, got {spec}")
        end = curves.d0 - curves.vanish_width if curves.vanish_at_d0 else curves.d0
        end = max(end, curves.d_min + 1e-3)
        return tuple(round(float(k), 6) for k in np.linspace(curves.d_min, end, spec))
    if not isinstance(spec, (list, tuple)) or len(spec) < 2:
        raise ConfigError(f"{path}: expected a knot count >= 2 or a list of >= 2 distances [m], "
                          f"got {spec!r}")
    knots = []
    for i, k in enumerate(spec):
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k):
            raise ConfigError(f"{path}[{i}]: expected a distance [m], got {k!r}")
        knots.append(float(k))
    return tuple(knots)


def _bounds_mapping(raw: Any, family: type[Curve], base: Curve, path: str) -> dict[str, list]:
    keys = family.param_keys
    if raw is None:
        if set(base.param_keys) == set(keys):
            return {k: list(v) for k, v in base.bounds.items()}  # type: ignore[attr-defined]
        return {k: list(v) for k, v in family.default_bounds.items()}
    if isinstance(raw, (list, tuple)):
        require(len(keys) == 1, path,
                f"{family.family} has parameters {list(keys)}: give bounds as a mapping")
        return {keys[0]: list(raw)}
    if isinstance(raw, Mapping):
        return {k: list(v) if isinstance(v, (list, tuple)) else v for k, v in raw.items()}
    raise ConfigError(f"{path}: expected [low, high] or a mapping parameter -> [low, high], "
                      f"got {raw!r}")


def _clip(value: float, bounds: Sequence[float]) -> float:
    return float(min(max(value, float(bounds[0])), float(bounds[1])))


def reparameterise(base: GainCurves, name: str, family_name: str,
                   knots: int | Sequence[float] | None, bounds: Any, path: str) -> Curve:
    """A curve of family ``family_name`` that starts from ``base``'s curve ``name``.

    Args:
        base: the template curves (its curve ``name`` gives the starting values).
        name: ``k_x``, ``k_y`` or ``k_rz``.
        family_name: one of ``follow_env.controller.curves.CURVE_FAMILIES``.
        knots: knot count or distances [m] (knot families only).
        bounds: ``[low, high]`` or a mapping per parameter; None keeps the template's.
        path: config path for error messages.
    """
    family = CURVE_FAMILIES[choice(family_name, f"{path}.family", CURVE_FAMILIES)]
    old = base.curve(name)
    bmap = _bounds_mapping(bounds, family, old, f"{path}.bounds")
    d_lo = base.d_min

    def k_at(d: np.ndarray | float) -> np.ndarray | float:
        return old(np.maximum(d, d_lo), base.d0)

    data: dict[str, Any] = {"family": family.family, "bounds": bmap}
    if issubclass(family, PiecewiseLinear):
        if knots is None:
            knots = list(old.knots) if isinstance(old, PiecewiseLinear) else 3
        pos = knot_positions(knots, base, f"{path}.knots")
        first = bmap.get("values") or list(family.default_bounds["values"])
        values = [_clip(float(v), first) for v in np.asarray(k_at(np.asarray(pos)), dtype=float)]
        if issubclass(family, Monotone):
            values = _monotone(values)
        data.update(knots=list(pos), values=values)
    else:
        require(knots is None, f"{path}.knots", f"{family.family} curves have no knots")
        if family is Power:
            a, b = (old.a, old.b) if isinstance(old, Power) else (float(k_at(d_lo)), 1.0)
            data.update(a=_clip(a, bmap["a"]), b=_clip(b, bmap["b"]))
        elif family is Constant:
            mean = float(np.mean(k_at(np.linspace(d_lo, base.d0, 16))))
            value = old.value if isinstance(old, Constant) else mean
            data.update(value=_clip(value, bmap["value"]))
    return curve_from_dict(data, path)


def _monotone(values: list[float]) -> list[float]:
    """Project knot values onto ``|v|`` non-increasing with the sign of the first."""
    sign = 1.0 if values[0] >= 0.0 else -1.0
    out = [values[0]]
    for v in values[1:]:
        out.append(sign * min(abs(out[-1]), max(sign * v, 0.0)))
    return out


def parameterised(base: GainCurves, parameterisation: Mapping[str, Any],
                  path: str = "curves.parameterisation") -> GainCurves:
    """``base`` with the curves named in ``parameterisation`` replaced (module docstring).

    Raises:
        ConfigError: unknown curve name, family or key; bad knots or bounds.
    """
    if not isinstance(parameterisation, Mapping):
        raise ConfigError(f"{path}: expected a mapping curve -> {{family, knots, bounds}}")
    changes = {}
    for name, spec in parameterisation.items():
        where = f"{path}.{name}"
        if name not in CURVE_NAMES:
            raise ConfigError(f"{path}: unknown curve {name!r}; choose from {list(CURVE_NAMES)}")
        if not isinstance(spec, Mapping):
            raise ConfigError(f"{where}: expected a mapping with family, knots, bounds")
        unknown = sorted(set(spec) - {"family", "knots", "bounds"})
        if unknown:
            raise ConfigError(f"{where}: unknown key {unknown[0]!r}; allowed keys are "
                              "['bounds', 'family', 'knots']")
        family = spec.get("family", base.curve(name).family)
        changes[name] = reparameterise(base, name, family, spec.get("knots"),
                                       spec.get("bounds"), where)
    return replace(base, **changes) if changes else base
