"""Gain curves ``k_x(d), k_y(d), k_rz(d)``: the strength of the potential field per DOF.

Patent [0082]: "k_x(d), k_y(d), k_rz(d) are functions of d that set the strength of the field
in each direction; their values must be found by debugging on the real robot". This module
gives them a parameterisation so that a tuner can search them instead.

Each curve is defined on ``[d_min, d0]`` [m] (``d`` is clamped to ``d_min`` below); the
potential field is off beyond ``d0``. Families (YAML ``family:`` key):

============== ======================================= ==============================
family          k(d)                                     parameters (vector order)
============== ======================================= ==============================
constant        ``value``                                value
piecewise_linear linear between fixed ``knots``, flat     values (one per knot)
                outside
power           ``a * ((d0 - d) / d0) ** b``             a, b
monotone        piecewise linear, ``|k|`` non-increasing v0 (value at the first knot),
                in ``d``, one sign throughout            then ratios ``v[i+1]/v[i]`` in [0, 1]
============== ======================================= ==============================

Continuity (SPEC §1.3): ``f_x``, ``f_y`` and ``f_rz`` jump at ``d = d0`` unless ``k(d0) = 0``.
With ``vanish_at_d0`` (default on) every curve is multiplied by a smoothstep taper that is 1
up to ``d0 - vanish_width`` and falls to exactly 0 at ``d0``, so the offset is continuous.

:class:`GainCurves` holds the three curves, evaluates them vectorised, maps a normalised vector
in ``[-1, 1]^n`` to the parameters of the *active* curves and back (each parameter scaled
linearly into its ``bounds``), and reads and writes the YAML curve file that the tuner writes
and the controller, the env and the evaluator read.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from bisect import bisect_right
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from follow_env.controller.schema import ConfigError, choice, require

SCHEMA_VERSION = 1
CURVE_NAMES = ("k_x", "k_y", "k_rz")
_CURVE_SET = frozenset(CURVE_NAMES)
_REL_TOL = 1e-9
_ABS_TOL = 1e-9

Bounds = tuple[float, float]


def _as_bounds(value: Any, field_name: str) -> Bounds:
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise ConfigError(f"{field_name}: expected [low, high], got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    require(math.isfinite(lo) and math.isfinite(hi) and lo < hi, field_name,
            f"bounds must be finite with low < high, got [{lo}, {hi}]")
    return lo, hi


def _as_float(value: Any, field_name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{field_name}: expected a number, got {value!r}")
    require(math.isfinite(float(value)), field_name, f"must be finite, got {value!r}")
    return float(value)


def _as_floats(value: Any, field_name: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) == 0:
        raise ConfigError(f"{field_name}: expected a non-empty list of numbers, got {value!r}")
    return tuple(_as_float(v, f"{field_name}[{i}]") for i, v in enumerate(value))


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=_REL_TOL, abs_tol=_ABS_TOL)


def _to_unit(value: float, bounds: Bounds) -> float:
    lo, hi = bounds
    return 2.0 * (value - lo) / (hi - lo) - 1.0


def _from_unit(x: float, bounds: Bounds) -> float:
    lo, hi = bounds
    return lo + (min(max(float(x), -1.0), 1.0) + 1.0) * 0.5 * (hi - lo)


def _is_scalar(d: Any) -> bool:
    """``np.ndim(d) == 0``, with a fast path for Python and numpy floats."""
    return isinstance(d, float) or np.ndim(d) == 0


def _interp1(x: float, xp: tuple[float, ...], fp: tuple[float, ...]) -> float:
    """``float(np.interp(x, xp, fp))`` for one float ``x`` and ``len(xp) >= 1``.

    The same arithmetic as numpy's C loop (flat outside ``xp``, ``fp[j]`` on a knot, else
    ``slope * (x - xp[j]) + fp[j]`` with numpy's nan fallbacks), so the result is bit-identical,
    without the cost of building arrays for one value.
    """
    if x != x:  # nan
        return x
    n = len(xp)
    if x > xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    j = bisect_right(xp, x) - 1  # xp[j] <= x < xp[j + 1]
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if out != out:
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if out != out and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


def _with(obj: Any, **changes: Any) -> Any:
    """A shallow copy of frozen dataclass ``obj`` with ``changes`` (no re-validation: only for
    changes that keep the validated structure, such as new parameter values)."""
    new = object.__new__(type(obj))
    new.__dict__.update(obj.__dict__)
    new.__dict__.update(changes)
    return new


class Curve(ABC):
    """One gain curve ``k(d)``. Subclasses are frozen dataclasses registered in ``FAMILIES``."""

    family: ClassVar[str]
    param_keys: ClassVar[tuple[str, ...]]
    default_bounds: ClassVar[dict[str, Bounds]]

    @abstractmethod
    def __call__(self, d: np.ndarray | float, d0: float) -> np.ndarray | float:
        """Evaluate ``k(d)`` for distances ``d`` [m] already clamped to ``[d_min, d0]``."""

    @abstractmethod
    def params(self) -> list[float]:
        """The tunable parameters in vector order."""

    @abstractmethod
    def param_bounds(self) -> list[Bounds]:
        """``(low, high)`` of each tunable parameter, in vector order."""

    @abstractmethod
    def with_params(self, values: Sequence[float]) -> Curve:
        """A copy with the tunable parameters replaced (values already inside the bounds)."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """The YAML mapping of this curve (``family`` first, then its keys, then bounds)."""

    @classmethod
    @abstractmethod
    def from_dict(cls, data: Mapping[str, Any], path: str) -> Curve:
        """Parse and validate the YAML mapping ``data``; errors name ``path.field``."""

    def _scalar(self, d: float, d0: float) -> float:
        """``k(d)`` for one float ``d`` (the families override this with a numpy-free path)."""
        return float(self(d, d0))

    def n_params(self) -> int:
        return len(self.params())

    def isclose(self, other: Curve) -> bool:
        """Same family and structure, parameters equal to 1e-9 (used by ``==``)."""
        if type(self) is not type(other):
            return False
        a, b = self.to_dict(), other.to_dict()
        return _close_nested(a, b)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Curve) and self.isclose(other)

    __hash__ = None  # type: ignore[assignment]

    def to_unit(self) -> list[float]:
        """Parameters scaled to ``[-1, 1]`` by their bounds."""
        return [_to_unit(v, b) for v, b in zip(self.params(), self.param_bounds())]

    def from_unit(self, x: Sequence[float]) -> Curve:
        """A copy whose parameters are ``x`` in ``[-1, 1]`` scaled into the bounds."""
        return self.with_params([_from_unit(v, b) for v, b in zip(x, self.param_bounds())])


def _close_nested(a: Any, b: Any) -> bool:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(_close_nested(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_close_nested(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return _close(float(a), float(b))
    return a == b


def _read_bounds(data: Mapping[str, Any], keys: Iterable[str], defaults: dict[str, Bounds],
                 path: str) -> dict[str, Bounds]:
    raw = data.get("bounds", {}) or {}
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{path}.bounds: expected a mapping of parameter -> [low, high]")
    keys = tuple(keys)
    unknown = sorted(set(raw) - set(keys))
    if unknown:
        raise ConfigError(f"{path}.bounds: unknown parameter {unknown[0]!r}; allowed {list(keys)}")
    return {k: _as_bounds(raw[k], f"{path}.bounds.{k}") if k in raw else defaults[k] for k in keys}


def _check_keys(data: Mapping[str, Any], allowed: Iterable[str], path: str) -> None:
    allowed = set(allowed) | {"family", "bounds"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(f"{path}: unknown key {unknown[0]!r}; allowed keys are {sorted(allowed)}")


def _check_in_bounds(value: float, bounds: Bounds, field_name: str) -> None:
    lo, hi = bounds
    require(lo - 1e-12 <= value <= hi + 1e-12, field_name,
            f"value {value} is outside its bounds [{lo}, {hi}]")


@dataclass(frozen=True, eq=False)
class Constant(Curve):
    """``k(d) = value`` on ``[d_min, d0]``."""

    value: float
    bounds: dict[str, Bounds] = field(default_factory=lambda: dict(Constant.default_bounds))

    family: ClassVar[str] = "constant"
    param_keys: ClassVar[tuple[str, ...]] = ("value",)
    default_bounds: ClassVar[dict[str, Bounds]] = {"value": (-5.0, 5.0)}

    def __call__(self, d, d0):
        if _is_scalar(d):
            return self.value
        return np.full(np.shape(d), self.value, dtype=float)

    def _scalar(self, d: float, d0: float) -> float:
        return self.value

    def params(self) -> list[float]:
        return [self.value]

    def param_bounds(self) -> list[Bounds]:
        return [self.bounds["value"]]

    def with_params(self, values):
        (value,) = values
        return _with(self, value=float(value))

    def to_dict(self) -> dict[str, Any]:
        return {"family": self.family, "value": self.value,
                "bounds": {k: list(v) for k, v in self.bounds.items()}}

    @classmethod
    def from_dict(cls, data, path):
        _check_keys(data, ["value"], path)
        require("value" in data, f"{path}.value", "missing (constant needs value)")
        bounds = _read_bounds(data, cls.param_keys, cls.default_bounds, path)
        value = _as_float(data["value"], f"{path}.value")
        _check_in_bounds(value, bounds["value"], f"{path}.value")
        return cls(value=value, bounds=bounds)


def _check_knots(knots: tuple[float, ...], path: str) -> None:
    for i, k in enumerate(knots):
        require(k >= 0.0, f"{path}.knots[{i}]", f"must be >= 0, got {k}")
    for i in range(1, len(knots)):
        require(knots[i] > knots[i - 1], f"{path}.knots",
                f"knots must be strictly increasing, got {list(knots)}")


@dataclass(frozen=True, eq=False)
class PiecewiseLinear(Curve):
    """Linear interpolation between ``values`` at fixed ``knots`` [m], held flat outside."""

    knots: tuple[float, ...]
    values: tuple[float, ...]
    bounds: dict[str, Bounds] = field(
        default_factory=lambda: dict(PiecewiseLinear.default_bounds))

    family: ClassVar[str] = "piecewise_linear"
    param_keys: ClassVar[tuple[str, ...]] = ("values",)
    default_bounds: ClassVar[dict[str, Bounds]] = {"values": (-5.0, 5.0)}

    def __call__(self, d, d0):
        if _is_scalar(d):
            return self._scalar(float(d), d0)
        if len(self.knots) == 1:
            return np.full(np.shape(d), self.values[0])
        return np.interp(d, self.knots, self.values)

    def _scalar(self, d: float, d0: float) -> float:
        if len(self.knots) == 1:
            return self.values[0]
        return float(_interp1(d, self.knots, self.values))

    def params(self) -> list[float]:
        return list(self.values)

    def param_bounds(self) -> list[Bounds]:
        return [self.bounds["values"]] * len(self.values)

    def with_params(self, values):
        values = tuple(float(v) for v in values)
        if len(values) != len(self.knots):
            raise ValueError(f"expected {len(self.knots)} values, got {len(values)}")
        return _with(self, values=values)

    def to_dict(self) -> dict[str, Any]:
        return {"family": self.family, "knots": list(self.knots), "values": list(self.values),
                "bounds": {k: list(v) for k, v in self.bounds.items()}}

    @classmethod
    def _parse(cls, data, path) -> tuple[tuple[float, ...], tuple[float, ...], dict]:
        _check_keys(data, ["knots", "values"], path)
        for key in ("knots", "values"):
            require(key in data, f"{path}.{key}", f"missing ({cls.family} needs knots and values)")
        knots = _as_floats(data["knots"], f"{path}.knots")
        values = _as_floats(data["values"], f"{path}.values")
        require(len(knots) == len(values), f"{path}.values",
                f"needs one value per knot ({len(knots)} knots, {len(values)} values)")
        _check_knots(knots, path)
        bounds = _read_bounds(data, cls.param_keys, cls.default_bounds, path)
        for i, v in enumerate(values):
            _check_in_bounds(v, bounds["values"], f"{path}.values[{i}]")
        return knots, values, bounds

    @classmethod
    def from_dict(cls, data, path):
        knots, values, bounds = cls._parse(data, path)
        return cls(knots=knots, values=values, bounds=bounds)


@dataclass(frozen=True, eq=False)
class Monotone(PiecewiseLinear):
    """Piecewise linear with ``|k|`` non-increasing in ``d`` and one sign throughout.

    Vector form: the first knot's value ``v0`` (in the ``values`` bounds), then the ratios
    ``v[i+1] / v[i]`` in ``[0, 1]``; any vector therefore gives a monotone curve.
    """

    family: ClassVar[str] = "monotone"

    def params(self) -> list[float]:
        out = [self.values[0]]
        for a, b in zip(self.values[:-1], self.values[1:]):
            out.append(1.0 if a == 0.0 else b / a)
        return out

    def param_bounds(self) -> list[Bounds]:
        return [self.bounds["values"]] + [(0.0, 1.0)] * (len(self.values) - 1)

    def with_params(self, values):
        values = [float(v) for v in values]
        if len(values) != len(self.knots):
            raise ValueError(f"expected {len(self.knots)} parameters, got {len(values)}")
        out = [values[0]]
        for ratio in values[1:]:
            out.append(out[-1] * min(max(ratio, 0.0), 1.0))
        return _with(self, values=tuple(out))

    @classmethod
    def from_dict(cls, data, path):
        knots, values, bounds = cls._parse(data, path)
        for i in range(1, len(values)):
            a, b = values[i - 1], values[i]
            require(abs(b) <= abs(a) + 1e-12 and a * b >= 0.0, f"{path}.values",
                    f"monotone needs |values| non-increasing with one sign, got {list(values)}")
        return cls(knots=knots, values=values, bounds=bounds)


@dataclass(frozen=True, eq=False)
class Power(Curve):
    """``k(d) = a * ((d0 - d) / d0) ** b``: strongest at contact, 0 at ``d0`` for ``b > 0``."""

    a: float
    b: float
    bounds: dict[str, Bounds] = field(default_factory=lambda: dict(Power.default_bounds))

    family: ClassVar[str] = "power"
    param_keys: ClassVar[tuple[str, ...]] = ("a", "b")
    default_bounds: ClassVar[dict[str, Bounds]] = {"a": (-5.0, 5.0), "b": (0.25, 4.0)}

    def __call__(self, d, d0):
        if _is_scalar(d):
            return self.a * (max(d0 - d, 0.0) / d0) ** self.b
        return self.a * (np.maximum(d0 - np.asarray(d, dtype=float), 0.0) / d0) ** self.b

    def _scalar(self, d: float, d0: float) -> float:
        return self.a * (max(d0 - d, 0.0) / d0) ** self.b

    def params(self) -> list[float]:
        return [self.a, self.b]

    def param_bounds(self) -> list[Bounds]:
        return [self.bounds["a"], self.bounds["b"]]

    def with_params(self, values):
        a, b = values
        return _with(self, a=float(a), b=float(b))

    def to_dict(self) -> dict[str, Any]:
        return {"family": self.family, "a": self.a, "b": self.b,
                "bounds": {k: list(v) for k, v in self.bounds.items()}}

    @classmethod
    def from_dict(cls, data, path):
        _check_keys(data, ["a", "b"], path)
        for key in ("a", "b"):
            require(key in data, f"{path}.{key}", "missing (power needs a and b)")
        bounds = _read_bounds(data, cls.param_keys, cls.default_bounds, path)
        a = _as_float(data["a"], f"{path}.a")
        b = _as_float(data["b"], f"{path}.b")
        require(b > 0.0, f"{path}.b", f"exponent must be > 0, got {b}")
        require(bounds["b"][0] > 0.0, f"{path}.bounds.b", "exponent bounds must be > 0")
        _check_in_bounds(a, bounds["a"], f"{path}.a")
        _check_in_bounds(b, bounds["b"], f"{path}.b")
        return cls(a=a, b=b, bounds=bounds)


FAMILIES: dict[str, type[Curve]] = {
    cls.family: cls for cls in (Constant, PiecewiseLinear, Power, Monotone)
}


def curve_from_dict(data: Mapping[str, Any], path: str = "curve") -> Curve:
    """Build a curve from its YAML mapping, choosing the class by its ``family`` key."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: expected a mapping with a 'family' key, got {data!r}")
    require("family" in data, f"{path}.family", f"missing; choose from {sorted(FAMILIES)}")
    family = choice(data["family"], f"{path}.family", FAMILIES)
    return FAMILIES[family].from_dict(data, path)


def _taper1(d: float, d0: float, width: float) -> float:
    """:func:`smoothstep_taper` for one float."""
    s = min(max((d0 - d) / width, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


def smoothstep_taper(d: np.ndarray | float, d0: float, width: float) -> np.ndarray | float:
    """1 for ``d <= d0 - width``, 0 for ``d >= d0``, C1-smooth (smoothstep) in between."""
    if _is_scalar(d):
        return _taper1(d, d0, width)
    s = np.clip((d0 - np.asarray(d, dtype=float)) / width, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


@dataclass(frozen=True, eq=False)
class GainCurves:
    """The three strength curves of the patent's potential field, on ``[d_min, d0]``.

    Attributes:
        k_x, k_y, k_rz: the curves (patent [0077]-[0079]).
        d0: avoidance threshold [m] (patent [0081]); the field is off for ``d > d0``.
        d_min: distances below it are clamped to it, so ``sin(theta) / d`` stays finite [m].
        vanish_at_d0: multiply each curve by a smoothstep taper that reaches 0 at ``d0``.
        vanish_width: width of that taper [m], ``0 < vanish_width <= d0 - d_min``.
    """

    k_x: Curve
    k_y: Curve
    k_rz: Curve
    d0: float = 0.8
    d_min: float = 0.05
    vanish_at_d0: bool = True
    vanish_width: float = 0.2

    def __post_init__(self) -> None:
        require(math.isfinite(self.d0) and self.d0 > 0.0, "d0", f"must be > 0 [m], got {self.d0}")
        require(0.0 < self.d_min < self.d0, "d_min",
                f"must satisfy 0 < d_min < d0 = {self.d0} [m], got {self.d_min}")
        require(0.0 < self.vanish_width <= self.d0 - self.d_min + 1e-12, "vanish_width",
                f"must satisfy 0 < vanish_width <= d0 - d_min = {self.d0 - self.d_min:g} [m], "
                f"got {self.vanish_width}")
        for name in CURVE_NAMES:
            curve = getattr(self, name)
            if isinstance(curve, PiecewiseLinear) and curve.knots[-1] > self.d0 + 1e-12:
                raise ConfigError(f"curves.{name}.knots: knots must lie in [0, d0 = {self.d0}], "
                                  f"got {list(curve.knots)}")

    # ----------------------------------------------------------------- evaluation
    def curve(self, name: str) -> Curve:
        """The curve called ``name`` (one of ``k_x``, ``k_y``, ``k_rz``)."""
        if name not in _CURVE_SET:
            choice(name, "curve", CURVE_NAMES)
        return getattr(self, name)

    def k(self, name: str, d: np.ndarray | float, d0: float | None = None):
        """Effective ``k(d)``: ``d`` clamped to ``d_min``, taper applied, 0 beyond ``d0``.

        Args:
            name: ``"k_x"``, ``"k_y"`` or ``"k_rz"``.
            d: distance(s) [m], scalar or any shape.
            d0: threshold [m]; defaults to ``self.d0``.

        Returns:
            Same shape as ``d`` (a float for a scalar).
        """
        d0 = self.d0 if d0 is None else d0
        curve = getattr(self, name) if name in _CURVE_SET else self.curve(name)
        if isinstance(d, float) or np.ndim(d) == 0:
            d = float(d)
            if d > d0:
                return 0.0
            d_min = self.d_min
            dc = d_min if d_min > d else d  # max(d, d_min)
            value = curve._scalar(dc, d0)
            if self.vanish_at_d0:
                value *= _taper1(dc, d0, self.vanish_width)
            return float(value)
        d = np.asarray(d, dtype=float)
        dc = np.maximum(d, self.d_min)
        value = np.asarray(curve(dc, d0), dtype=float)
        if self.vanish_at_d0:
            value = value * smoothstep_taper(dc, d0, self.vanish_width)
        return np.where(d > d0, 0.0, value)

    def evaluate(self, d: np.ndarray | float, d0: float | None = None) -> np.ndarray:
        """All three curves at ``d``: array of shape ``(3,) + shape(d)`` (k_x, k_y, k_rz)."""
        return np.stack([np.asarray(self.k(n, d, d0), dtype=float) for n in CURVE_NAMES])

    # ------------------------------------------------------------------- vectors
    @staticmethod
    def _active(active: Iterable[str] | None) -> tuple[str, ...]:
        if active is None:
            return CURVE_NAMES
        names = tuple(active)
        try:
            if len(set(names)) == len(names) and _CURVE_SET.issuperset(names):
                return names
        except TypeError:  # an unhashable entry: the checks below name it
            pass
        for name in names:
            choice(name, "active curve", CURVE_NAMES)
        require(len(set(names)) == len(names), "active", f"repeated curve in {list(names)}")
        return names

    def _vector_plan(self, active: Iterable[str] | None) -> tuple:
        """``(names, n, ((name, m, ((low, span), ...)), ...))`` of :meth:`from_vector`.

        Memoised per ``active`` tuple in a dict that :meth:`from_vector` copies share with
        their template (they have its families, knots and bounds: only parameter values
        differ), so an agent that changes its action every step pays for it once.
        """
        plans = self.__dict__.get("_plans")
        if plans is None:
            plans = {}
            object.__setattr__(self, "_plans", plans)
        key = active if active is None or type(active) is tuple else tuple(active)
        plan = plans.get(key)
        if plan is None:
            names = self._active(key)
            parts = []
            for name in names:
                curve = getattr(self, name)
                bounds = tuple((lo, hi - lo) for lo, hi in curve.param_bounds())
                parts.append((name, len(bounds), bounds))
            plan = (names, sum(p[1] for p in parts), tuple(parts))
            plans[key] = plan
        return plan

    def n_params(self, active: Iterable[str] | None = None) -> int:
        """Length of the normalised vector for the ``active`` curves (default: all three)."""
        return sum(self.curve(n).n_params() for n in self._active(active))

    def param_names(self, active: Iterable[str] | None = None) -> list[str]:
        """Names of the vector entries, e.g. ``["k_x.value", "k_y.values[0]", ...]``."""
        out = []
        for name in self._active(active):
            curve = self.curve(name)
            if isinstance(curve, Monotone):
                out += [f"{name}.v0"] + [f"{name}.ratio[{i}]" for i in range(1, len(curve.knots))]
            elif isinstance(curve, PiecewiseLinear):
                out += [f"{name}.values[{i}]" for i in range(len(curve.knots))]
            else:
                out += [f"{name}.{key}" for key in curve.param_keys]
        return out

    def param_bounds(self, active: Iterable[str] | None = None) -> list[Bounds]:
        """``(low, high)`` of each vector entry in real units (a tuner's search space)."""
        return [b for n in self._active(active) for b in self.curve(n).param_bounds()]

    def params(self, active: Iterable[str] | None = None) -> np.ndarray:
        """The active curves' parameters in real units, in vector order, shape (n,)."""
        return np.array([v for n in self._active(active) for v in self.curve(n).params()])

    def from_params(self, values: Sequence[float] | np.ndarray,
                    active: Iterable[str] | None = None) -> GainCurves:
        """Like :meth:`from_vector`, but ``values`` are in real units (clipped to the bounds)."""
        names = self._active(active)
        bounds = self.param_bounds(names)
        values = np.asarray(values, dtype=float).reshape(-1)
        if values.shape != (len(bounds),):
            raise ValueError(f"expected {len(bounds)} parameters for {list(names)}, "
                             f"got {values.size}")
        return self.from_vector([_to_unit(v, b) for v, b in zip(values, bounds)], names)

    def to_vector(self, active: Iterable[str] | None = None) -> np.ndarray:
        """The active curves' parameters scaled into ``[-1, 1]`` by their bounds, shape (n,)."""
        return np.array([x for n in self._active(active) for x in self.curve(n).to_unit()])

    def from_vector(self, x: Sequence[float] | np.ndarray,
                    active: Iterable[str] | None = None) -> GainCurves:
        """A copy of these curves whose ``active`` curves take their parameters from ``x``.

        ``self`` is the template: it fixes families, knots and bounds; inactive curves are
        kept as they are. Entries of ``x`` outside ``[-1, 1]`` are clipped.

        Cheap enough to call every control step (an agent's action): the layout of the vector
        (lengths and bounds per curve) is worked out once per ``active`` and shared with the
        copies made from this template, which have the same structure (curves are values:
        their ``bounds`` are never changed in place).

        Raises:
            ValueError: ``x`` has the wrong length or is not finite.
        """
        names, n, parts = self._vector_plan(active)
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape[0] != n:
            raise ValueError(f"expected a vector of {n} entries for {list(names)}, got {x.size}")
        values = x.tolist()
        for v in values:
            if not math.isfinite(v):
                raise ValueError(f"curve vector must be finite, got {values}")
        # The arithmetic of Curve.from_unit / _from_unit, without re-deriving bounds each call.
        changes, i = {}, 0
        for name, m, bounds in parts:
            params = [lo + (min(max(v, -1.0), 1.0) + 1.0) * 0.5 * span
                      for v, (lo, span) in zip(values[i:i + m], bounds)]
            changes[name] = getattr(self, name).with_params(params)
            i += m
        return _with(self, **changes)

    # ---------------------------------------------------------------- equality
    def isclose(self, other: GainCurves) -> bool:
        """Equal structure and parameters to 1e-9."""
        return isinstance(other, GainCurves) and _close_nested(self.to_dict(), other.to_dict())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, GainCurves) and self.isclose(other)

    __hash__ = None  # type: ignore[assignment]

    # ------------------------------------------------------------------- files
    def to_dict(self) -> dict[str, Any]:
        """The curve-file mapping (``version``, domain, ``curves``)."""
        return {
            "version": SCHEMA_VERSION,
            "d0": self.d0,
            "d_min": self.d_min,
            "vanish_at_d0": self.vanish_at_d0,
            "vanish_width": self.vanish_width,
            "curves": {name: getattr(self, name).to_dict() for name in CURVE_NAMES},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], path: str = "") -> GainCurves:
        """Parse a curve-file mapping; errors name the field (``curves.k_y.knots`` ...)."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"{path or 'curve file'}: expected a mapping, got {data!r}")
        allowed = {"version", "d0", "d_min", "vanish_at_d0", "vanish_width", "curves"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ConfigError(f"{unknown[0]}: unknown key; allowed keys are {sorted(allowed)}")
        version = data.get("version")
        require(version == SCHEMA_VERSION, "version",
                f"unsupported curve-file version {version!r}; this library reads {SCHEMA_VERSION}")
        raw = data.get("curves")
        require(isinstance(raw, Mapping), "curves", f"expected a mapping with {list(CURVE_NAMES)}")
        unknown = sorted(set(raw) - set(CURVE_NAMES))
        if unknown:
            raise ConfigError(
                f"curves.{unknown[0]}: unknown curve; choose from {list(CURVE_NAMES)}")
        curves = {}
        for name in CURVE_NAMES:
            require(name in raw, f"curves.{name}", "missing")
            curves[name] = curve_from_dict(raw[name], f"curves.{name}")
        kwargs: dict[str, Any] = {}
        for key in ("d0", "d_min", "vanish_width"):
            if key in data:
                kwargs[key] = _as_float(data[key], key)
        if "vanish_at_d0" in data:
            if not isinstance(data["vanish_at_d0"], bool):
                raise ConfigError(
                    f"vanish_at_d0: expected true/false, got {data['vanish_at_d0']!r}")
            kwargs["vanish_at_d0"] = data["vanish_at_d0"]
        if "vanish_width" not in kwargs and "d0" in kwargs:
            d_min = kwargs.get("d_min", 0.05)
            kwargs["vanish_width"] = min(0.25 * kwargs["d0"], kwargs["d0"] - d_min)
        return cls(**curves, **kwargs)

    def to_yaml(self, path: str | Path | None = None) -> str:
        """Write the curve file to ``path`` (atomically) if given; return the YAML text."""
        import yaml

        text = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)
        if path is not None:
            path = Path(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_text(text)
            tmp.replace(path)
        return text

    @classmethod
    def from_yaml(cls, source: str | Path) -> GainCurves:
        """Read a curve file (a path, or YAML text containing a newline)."""
        import yaml

        if isinstance(source, Path) or "\n" not in str(source):
            path = Path(source)
            if not path.is_file():
                raise FileNotFoundError(f"curve file not found: {path}")
            text = path.read_text()
        else:
            text = str(source)
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise ConfigError(f"curve file is not valid YAML: {err}") from None
        return cls.from_dict(data)

    @classmethod
    def zeros(cls, template: GainCurves | None = None) -> GainCurves:
        """All curves constant 0 (follow-only), keeping the template's domain."""
        t = template or default_curves()
        zero = Constant(0.0)
        return replace(t, k_x=zero, k_y=zero, k_rz=zero)


def default_curves() -> GainCurves:
    """The hand-set curves an engineer would start from (same as ``configs/curves/default.yaml``).

    A small negative ``k_x``: in the literal ``patent`` form it pulls the X set-point back by
    up to ``0.1 * d0`` near an obstacle. ``k_y`` (omni) falls with distance; ``k_rz``
    (differential) is a steep power law, strong only close in. The bounds are the search
    space the tuner and the env's action use: ``k_x`` may take either sign (SPEC §1.3),
    ``k_y`` and ``k_rz`` push away from the obstacle.
    """
    return GainCurves(
        k_x=Constant(-0.1, bounds={"value": (-2.0, 2.0)}),
        k_y=PiecewiseLinear(knots=(0.1, 0.3, 0.6), values=(4.0, 2.0, 0.5),
                            bounds={"values": (0.0, 6.0)}),
        k_rz=Power(a=0.3, b=2.5, bounds={"a": (0.0, 2.0), "b": (0.5, 4.0)}),
        d0=0.8,
        d_min=0.05,
        vanish_at_d0=True,
        vanish_width=0.2,
    )
