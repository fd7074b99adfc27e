"""The tuner's search space: which curves, which family, how many knots, which bounds.

A :class:`SearchSpace` wraps a *template* :class:`~follow_env.controller.GainCurves` (families,
knots and bounds of every curve) and the *active* curves a trial changes. Its parameters are the
curves' real-unit parameters (``k_x.value`` [-], ``k_rz.a`` [-], ``k_rz.b`` [-],
``k_y.values[i]`` [-] at knot ``i`` [m] ...), each searched uniformly inside its bounds, and
optionally the field's ``d0`` / ``vanish_width`` [m], each active curve's family (categorical
``"<curve>.family"``, its parameters drawn only when chosen: define-by-run) and the field's form
(categorical ``"form"``, ``patent`` / ``directional``, docs/design.md §4).

:func:`sample_proposal` is the one function that turns an Optuna trial into a
:class:`Proposal` (curves and form; like rl-zoo's ``sample_ppo_params``): it suggests every
parameter and records the env's normalised action vector with
``trial.set_user_attr("action", ...)``. :func:`preset_space` builds the ``small``, ``medium``
and ``large`` spaces of ``--space``.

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
from collections.abc import Callable, Mapping, Sequence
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
class Proposal:
    """What one trial plays: its curves and the field's form.

    Attributes:
        curves: the trial's curves (families, parameters, ``d0``, taper): the env's template.
        form: ``"patent"`` or ``"directional"`` (``f_x`` of docs/design.md §4, the patent's
            sign note); the env gets it as ``controller.avoidance.form``.
    """

    curves: GainCurves
    form: str


@dataclass(frozen=True)
class SearchSpace:
    """The active curves' parameters of ``template`` as an Optuna search space.

    Define-by-run: a curve with several candidate families first draws its family (the
    categorical ``"<curve>.family"``), then only that family's parameters; the field form
    (``"form"``) is a categorical too. Parameter names are the curves' own
    (:meth:`GainCurves.param_names`: ``k_x.value``, ``k_rz.a``, ``k_rz.values[2]``,
    ``k_rz.v0``, ``k_rz.ratio[1]``), so each name has one distribution in every trial.

    Attributes:
        template: the curves whose families, knots and bounds define the space.
        active: the curves a trial changes (the env's action), e.g. ``("k_x", "k_rz")``.
        field: searched field parameters ``((name, low, high), ...)`` of
            :data:`FIELD_PARAMS` (checked by :func:`field_bounds`), after the curve
            parameters.
        families: ``((curve, (candidate, ...)), ...)``: the candidate curves of an active
            curve with a family choice (the template's own curve first); a curve not listed
            keeps the template's family.
        forms: the field forms to choose from (the template's first); empty = the template's.
        template_form: the form of the template (the env's ``controller.avoidance.form``).
    """

    template: GainCurves
    active: tuple[str, ...]
    field: tuple[tuple[str, float, float], ...] = ()
    families: tuple[tuple[str, tuple[Curve, ...]], ...] = ()
    forms: tuple[str, ...] = ()
    template_form: str = "patent"

    # ---------------------------------------------------------------- structure
    def candidates(self, name: str) -> tuple[Curve, ...]:
        """The candidate curves of curve ``name`` (one, the template's, without a choice)."""
        return dict(self.families).get(name, (self.template.curve(name),))

    def _curve_names(self, name: str, curve: Curve) -> list[str]:
        return replace(self.template, **{name: curve}).param_names([name])

    @property
    def categorical(self) -> dict[str, list[str]]:
        """Categorical parameters: ``"<curve>.family"`` and ``"form"`` -> their choices."""
        out = {f"{name}.family": [c.family for c in self.candidates(name)]
               for name in self.active if len(self.candidates(name)) > 1}
        if len(self.forms) > 1:
            out["form"] = list(self.forms)
        return out

    @property
    def names(self) -> list[str]:
        """Float parameter names: every candidate family's, curve by curve in action order,
        then the field's (a trial has those of its families only)."""
        out: list[str] = []
        for name in self.active:
            for curve in self.candidates(name):
                out += [n for n in self._curve_names(name, curve) if n not in out]
        return out + [name for name, _, _ in self.field]

    @property
    def bounds(self) -> list[tuple[float, float]]:
        """``(low, high)`` of each float parameter in real units, in :attr:`names` order."""
        found: dict[str, tuple[float, float]] = {}
        for name in self.active:
            for curve in self.candidates(name):
                for n, b in zip(self._curve_names(name, curve), curve.param_bounds()):
                    found.setdefault(n, (float(b[0]), float(b[1])))
        return [found[n] for n in self.names[:len(found)]] + [(lo, hi) for _, lo, hi in self.field]

    @property
    def dimension(self) -> tuple[int, int, int]:
        """``(fewest, most, distinct)``: parameters a trial draws at least and at most
        (categoricals included), and distinct parameter names of the space."""
        low = high = len(self.field) + (1 if len(self.forms) > 1 else 0)
        for name in self.active:
            sizes = [c.n_params() for c in self.candidates(name)]
            extra = 1 if len(sizes) > 1 else 0
            low += min(sizes) + extra
            high += max(sizes) + extra
        return low, high, len(self.names) + len(self.categorical)

    def distributions(self) -> dict[str, optuna.distributions.BaseDistribution]:
        """Every parameter's distribution: uniform floats, categorical choices."""
        out: dict[str, optuna.distributions.BaseDistribution] = {
            n: optuna.distributions.CategoricalDistribution(c)
            for n, c in self.categorical.items()}
        out.update({n: optuna.distributions.FloatDistribution(lo, hi)
                    for n, (lo, hi) in zip(self.names, self.bounds)})
        return out

    # ------------------------------------------------------------------ trials
    def build(self, pick_float: Callable[[str, float, float], float],
              pick_choice: Callable[[str, list[str]], str]) -> Proposal:
        """The proposal drawn by ``pick_float(name, low, high)`` and ``pick_choice(name,
        choices)`` (Optuna's suggest functions, or look-ups in a trial's parameters), in
        define-by-run order: per active curve its family, then that family's parameters;
        then the field's parameters, then the form."""
        changes: dict[str, Any] = {}
        categorical = self.categorical
        for name in self.active:
            candidates = self.candidates(name)
            curve = candidates[0]
            if f"{name}.family" in categorical:
                family = pick_choice(f"{name}.family", categorical[f"{name}.family"])
                curve = next(c for c in candidates if c.family == family)
            values = [pick_float(n, float(lo), float(hi)) for n, (lo, hi)
                      in zip(self._curve_names(name, curve), curve.param_bounds())]
            changes[name] = curve.with_params(values)
        for name, lo, hi in self.field:
            changes[name] = float(pick_float(name, lo, hi))
        form = pick_choice("form", list(self.forms)) if "form" in categorical else (
            self.template_form)
        return Proposal(replace(self.template, **changes), form)

    def proposal(self, params: Mapping[str, Any]) -> Proposal:
        """The proposal of a trial's parameters (a mapping name -> value)."""
        missing: list[str] = []

        def number(name: str, low: float, high: float) -> float:
            if name not in params:
                missing.append(name)
            return float(params.get(name, low))

        def category(name: str, choices: list[str]) -> str:
            if name not in params:
                missing.append(name)
            return params.get(name, choices[0])

        proposal = self.build(number, category)
        if missing:
            raise ValueError(f"trial parameters lack {missing}; the search space has "
                             f"{list(self.categorical) + self.names}")
        return proposal

    def curves(self, params: Mapping[str, Any]) -> GainCurves:
        """The curves of a trial's parameters (a mapping name -> value)."""
        return self.proposal(params).curves

    def template_params(self) -> dict[str, Any]:
        """The template's own parameter values (the warm-start trial), inside the bounds: its
        families, its parameters, its field values and its form."""
        out: dict[str, Any] = {}
        for name in self.active:
            curve = self.candidates(name)[0]
            if len(self.candidates(name)) > 1:
                out[f"{name}.family"] = curve.family
            for n, v, (lo, hi) in zip(self._curve_names(name, curve), curve.params(),
                                      curve.param_bounds()):
                out[n] = float(np.clip(v, lo, hi))
        for name, lo, hi in self.field:
            out[name] = float(np.clip(getattr(self.template, name), lo, hi))
        if len(self.forms) > 1:
            out["form"] = self.template_form
        return out

    def is_template(self, proposal: Proposal) -> bool:
        """``proposal`` is the template itself (curves equal to 1e-9, same form)."""
        return proposal.form == self.template_form and proposal.curves == self.template

    def action(self, curves: GainCurves) -> np.ndarray:
        """The env action (normalised vector, shape (n,)) of ``curves``."""
        return curves.to_vector(self.active).astype(np.float32)

    def describe(self) -> dict[str, Any]:
        """Plain-data description stored with the study (checked when a study is resumed)."""
        out: dict[str, Any] = {"active": list(self.active), "names": self.names,
                               "bounds": [list(b) for b in self.bounds]}
        if self.categorical:
            out["categorical"] = self.categorical
            out["knots"] = {name: [list(getattr(c, "knots", ())) for c in self.candidates(name)]
                            for name in self.active if len(self.candidates(name)) > 1}
        return out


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


def sample_proposal(trial: optuna.trial.Trial, space: SearchSpace) -> Proposal:
    """Suggest the parameters of ``space`` for ``trial`` (define-by-run: a curve's family,
    then that family's parameters; the field; the form); return the trial's proposal.

    Each float parameter is suggested in real units inside its bounds (``trial.params``
    therefore read as curve values); the normalised action the env receives is recorded as
    the user attribute ``"action"``.
    """
    proposal = space.build(trial.suggest_float, trial.suggest_categorical)
    trial.set_user_attr(ACTION_ATTR,
                        [round(float(x), 6) for x in space.action(proposal.curves)])
    return proposal


def sample_curve_params(trial: optuna.trial.Trial, space: SearchSpace) -> GainCurves:
    """:func:`sample_proposal`'s curves."""
    return sample_proposal(trial, space).curves


# ------------------------------------------------------------------- presets
SPACES = ("small", "medium", "large")
"""The search-space presets (``space:`` key, ``--space``), smallest first."""
PRESET_FIELD = {"d0": (0.6, 1.2), "vanish_width": (0.05, 0.4)}
"""Field box of the medium and large presets [m] (``d0`` from 0.6 m: the hand-set ``k_y``
has a knot there)."""
PRESET_FAMILIES = {"small": (), "medium": ("constant", "power"),
                   "large": ("constant", "power", "piecewise_linear", "monotone")}
"""Curve families each preset chooses from per active curve (() = the template's)."""


def amplitude_bounds(curve: Curve) -> tuple[float, float]:
    """The bounds of ``curve``'s strength parameter (``value``, ``a``, or the knot
    ``values``): what a curve of another family starts from."""
    key = {"constant": "value", "power": "a"}.get(curve.family, "values")
    lo, hi = curve.bounds[key]  # type: ignore[attr-defined]
    return float(lo), float(hi)


def family_candidates(template: GainCurves, name: str, families: Sequence[str],
                      knots: Sequence[float]) -> tuple[Curve, ...]:
    """Curve ``name`` of ``template`` and its counterparts in the other ``families``.

    The template's own curve comes first (its family, knots and bounds as they are). A curve
    of another family starts from the template's values (:func:`reparameterise`); its
    strength parameter gets the template curve's strength bounds, a shape parameter (the
    exponent ``b``) its family's default bounds, and a knot family the ``knots`` [m].
    """
    own = template.curve(name)
    out = [own]
    amplitude = list(amplitude_bounds(own))
    for family in families:
        if family == own.family:
            continue
        cls = CURVE_FAMILIES[family]
        bounds: dict[str, Any] = {"value": amplitude} if cls is Constant else (
            {"values": amplitude} if issubclass(cls, PiecewiseLinear)
            else {"a": amplitude, "b": list(Power.default_bounds["b"])})
        out.append(reparameterise(template, name, family,
                                  list(knots) if issubclass(cls, PiecewiseLinear) else None,
                                  bounds, f"space.{name}.{family}"))
    return tuple(out)


def preset_space(template: GainCurves, active: Sequence[str], preset: str,
                 field: Mapping[str, Any] | None = None, knots: int = 4,
                 template_form: str = "patent") -> SearchSpace:
    """The search space of a preset (module docstring, README table).

    * ``small``: the template's curves as they are (their families and bounds);
    * ``medium``: + ``d0`` and ``vanish_width`` (:data:`PRESET_FIELD`) + each active curve's
      family, ``constant`` or ``power``;
    * ``large``: + the knot families ``piecewise_linear`` and ``monotone`` (``knots`` evenly
      spaced knots on ``[d_min, smallest d0 searched]``) + the field form, ``patent`` or
      ``directional``.

    Args:
        template: the (re-parameterised) template curves.
        active: the curves a trial changes.
        preset: one of :data:`SPACES`.
        field: the ``curves.field_params`` box; a non-empty one replaces the preset's.
        knots: knot count of the knot families (``large``).
        template_form: the env's ``controller.avoidance.form``.

    Raises:
        ConfigError: unknown preset, a field box the template does not allow (naming
            ``curves.field_params``), fewer than 2 knots.
    """
    choice(preset, "space", SPACES)
    box = dict(field or {})
    if not box and preset != "small":
        box = {k: list(v) for k, v in PRESET_FIELD.items()}
    field_spec = field_bounds(template, box)
    families = PRESET_FAMILIES[preset]
    choices: tuple[tuple[str, tuple[Curve, ...]], ...] = ()
    if families:
        require(isinstance(knots, int) and not isinstance(knots, bool) and knots >= 2,
                "curves.knots", f"needs at least 2 knots, got {knots!r}")
        d0_low = min([template.d0] + [lo for name, lo, _ in field_spec if name == "d0"])
        end = d0_low - template.vanish_width if template.vanish_at_d0 and not field_spec \
            else d0_low
        positions = [round(float(k), 6) for k in
                     np.linspace(template.d_min, max(end, template.d_min + 1e-3), knots)]
        choices = tuple((name, family_candidates(template, name, families, positions))
                        for name in active)
    forms = ("patent", "directional") if preset == "large" else ()
    if forms:
        forms = (template_form, *[f for f in forms if f != template_form])
    return SearchSpace(template, tuple(active), field_spec, choices, forms, template_form)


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
    if set(base.param_keys) == set(keys):
        kept = {k: list(v) for k, v in base.bounds.items()}  # type: ignore[attr-defined]
    else:
        kept = {k: list(v) for k, v in family.default_bounds.items()}
    if raw is None:
        return kept
    if isinstance(raw, (list, tuple)):
        require(len(keys) == 1, path,
                f"{family.family} has parameters {list(keys)}: give bounds as a mapping")
        return {keys[0]: list(raw)}
    if isinstance(raw, Mapping):  # the parameters it leaves out keep their bounds
        return kept | {k: list(v) if isinstance(v, (list, tuple)) else v for k, v in raw.items()}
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
