"""Gain curves ``k_x(d), k_y(d), k_rz(d)``: the strength of the potential field per DOF.

Patent [0082]: "k_x(d), k_y(d), k_rz(d) are functions of d that set the strength of the field
in each direction; their values must be found by debugging on the real robot". This module
gives them a parameterisation so that a tuner can search them instead.

Each curve is defined on ``[d_min, d0]`` [m] (``d`` is clamped to ``d_min`` below); the
potential field is on for ``d <= d0`` and off for ``d > d0`` (patent [0081]). Families (YAML
``family:`` key):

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

Continuity (docs/design.md §4): ``f_x``, ``f_y`` and ``f_rz`` jump at ``d = d0`` unless
``k(d0) = 0``.
With ``vanish_at_d0`` (default on) every curve is multiplied by a smoothstep taper that is 1
up to ``d0 - vanish_width`` and falls to exactly 0 at ``d0``, so the offset is continuous.

:class:`GainCurves` holds the three curves, evaluates them vectorised, maps a normalised vector
in ``[-1, 1]^n`` to the parameters of the *active* curves and back (each parameter scaled
linearly into its ``bounds``), and reads and writes the YAML curve file that the tuner writes
and the controller, the env and the evaluator read.

:class:`CurveBatch` is its batched companion (``docs/batching.md``): one template's structure
(families, knots, bounds, ``d0``, ``d_min``, taper) and a parameter matrix ``params (N, P)``,
one row per robot. Each family writes its formula once (``Curve.formula`` on a parameter
array); a single curve, :meth:`GainCurves.k` and :meth:`CurveBatch.k` all evaluate it.
:class:`MixedCurveBatch` holds robots of several structures in one batch, a
:class:`CurveBatch` per structure.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from follow_env.config import ConfigError, choice, parse_yaml, read_yaml, require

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


def _with(obj: Any, **changes: Any) -> Any:
    """A shallow copy of frozen dataclass ``obj`` with ``changes`` (no re-validation: only for
    changes that keep the validated structure, such as new parameter values)."""
    new = object.__new__(type(obj))
    new.__dict__.update(obj.__dict__)
    new.__dict__.update(changes)
    return new


class Curve(ABC):
    """One gain curve ``k(d)``. Subclasses are frozen dataclasses registered in
    :data:`CURVE_FAMILIES`."""

    family: ClassVar[str]
    param_keys: ClassVar[tuple[str, ...]]
    default_bounds: ClassVar[dict[str, Bounds]]

    @abstractmethod
    def formula(self, params: np.ndarray, d: np.ndarray | float, d0: float) -> np.ndarray:
        """The family's ``k(d)`` from a parameter array (the one place it is written).

        Args:
            params: ``(..., n_params)`` parameters in real units, vector order (one row per
                robot in a :class:`CurveBatch`, shape ``(n_params,)`` for one curve).
            d: distances [m] already clamped to ``[d_min, d0]``, broadcastable against
                ``params.shape[:-1]`` (``(N,)`` for a batch; any shape for one curve).
            d0: avoidance threshold [m].

        Returns:
            ``k(d)``, shape ``broadcast(params.shape[:-1], shape(d))``.
        """

    def __call__(self, d: np.ndarray | float, d0: float) -> np.ndarray | np.floating:
        """``k(d)`` of this curve for distances ``d`` [m] already clamped to ``[d_min, d0]``:
        :meth:`formula` of :meth:`params` (a numpy float for a scalar ``d``)."""
        return self.formula(np.asarray(self.params(), dtype=float), d, d0)[()]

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

    @staticmethod
    def formula(params: np.ndarray, d: np.ndarray | float, d0: float) -> np.ndarray:
        """``k(d) = value``: ``params (..., 1)`` -> ``broadcast(params.shape[:-1], shape(d))``."""
        value = params[..., 0]
        return np.full(np.broadcast_shapes(value.shape, np.shape(d)), value)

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

    def formula(self, params: np.ndarray, d: np.ndarray | float, d0: float) -> np.ndarray:
        """Linear between ``(knots[j], params[..., j])``, flat outside: ``params (..., K)``
        (one value per knot, each row its own curve) -> ``broadcast(params.shape[:-1],
        shape(d))``."""
        return interpolate_rows(d, np.asarray(self.knots, dtype=float), params)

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
        params = np.asarray(values, dtype=float).reshape(-1)
        if params.shape[0] != len(self.knots):
            raise ValueError(f"expected {len(self.knots)} parameters, got {params.shape[0]}")
        return _with(self, values=tuple(self.values_from_params(params).tolist()))

    @staticmethod
    def values_from_params(params: np.ndarray) -> np.ndarray:
        """Knot values from ``(v0, ratio[1], ...)``, shape ``(..., K)`` -> ``(..., K)``:
        ``v[0] = v0``, ``v[i] = v[i-1] * clip(ratio[i], 0, 1)`` (a running product)."""
        ratios = np.clip(params[..., 1:], 0.0, 1.0)
        return np.cumprod(np.concatenate((params[..., :1], ratios), axis=-1), axis=-1)

    def formula(self, params: np.ndarray, d: np.ndarray | float, d0: float) -> np.ndarray:
        """The piecewise-linear formula of the knot values :meth:`values_from_params` gives
        for ``params (..., K)`` = ``(v0, ratios)``."""
        return PiecewiseLinear.formula(self, self.values_from_params(params), d, d0)

    def __call__(self, d: np.ndarray | float, d0: float) -> np.ndarray | np.floating:
        """``k(d)`` of the stored knot values (the same piecewise-linear formula; a curve read
        from a file keeps its values exactly, not as re-multiplied ratios)."""
        return PiecewiseLinear.formula(self, np.asarray(self.values, dtype=float), d, d0)[()]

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

    @staticmethod
    def formula(params: np.ndarray, d: np.ndarray | float, d0: float) -> np.ndarray:
        """``a * ((d0 - d) / d0) ** b``: ``params (..., 2)`` = ``(a, b)`` ->
        ``broadcast(params.shape[:-1], shape(d))``."""
        a, b = params[..., 0], params[..., 1]
        base = np.maximum(d0 - np.asarray(d, dtype=float), 0.0) / d0
        # np.power on contiguous arrays of at least one element, never on scalars: numpy's
        # vectorised loop and its scalar pow may differ by an ulp, and one robot must get
        # the bits of its batch row
        if base.ndim and base.shape == b.shape:  # a batch: one distance per row
            return a * np.power(base, np.ascontiguousarray(b))
        shape = np.broadcast_shapes(base.shape, b.shape)
        power = np.power(np.ascontiguousarray(np.broadcast_to(base, shape).reshape(-1)),
                         np.ascontiguousarray(np.broadcast_to(b, shape).reshape(-1)))
        return a * power.reshape(shape)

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


CURVE_FAMILIES: dict[str, type[Curve]] = {
    cls.family: cls for cls in (Constant, PiecewiseLinear, Power, Monotone)
}
"""Curve family (the ``family:`` key of a curve in a curve file) -> its class. Not to be
confused with the scenario families, ``follow_env.scenarios.FAMILIES``."""


def curve_from_dict(data: Mapping[str, Any], path: str = "curve") -> Curve:
    """Build a curve from its YAML mapping, choosing the class by its ``family`` key."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: expected a mapping with a 'family' key, got {data!r}")
    require("family" in data, f"{path}.family", f"missing; choose from {sorted(CURVE_FAMILIES)}")
    family = choice(data["family"], f"{path}.family", CURVE_FAMILIES)
    return CURVE_FAMILIES[family].from_dict(data, path)


def smoothstep_taper(d: np.ndarray | float, d0: float | np.ndarray,
                     width: float) -> np.ndarray:
    """1 for ``d <= d0 - width``, 0 for ``d >= d0``, C1-smooth (smoothstep) in between."""
    s = np.clip((d0 - np.asarray(d, dtype=float)) / width, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def interpolate_rows(x: np.ndarray | float, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Linear interpolation at fixed knots ``xp (K,)`` of values ``fp (..., K)``, row by row.

    Each row of ``fp`` is its own curve through ``(xp[j], fp[..., j])``, held flat outside
    ``[xp[0], xp[-1]]``; ``x`` broadcasts against ``fp.shape[:-1]``. Between knots the value is
    ``slope * (x - xp[j]) + fp[j]`` with ``slope = (fp[j+1] - fp[j]) / (xp[j+1] - xp[j])``,
    the arithmetic of ``np.interp`` (one row gives ``np.interp(x, xp, fp)`` bit for bit for
    finite values); a ``nan`` ``x`` gives ``nan``.
    """
    x = np.asarray(x, dtype=float)
    fp = np.asarray(fp, dtype=float)
    shape = np.broadcast_shapes(x.shape, fp.shape[:-1])
    x = np.broadcast_to(x, shape)
    fp = np.broadcast_to(fp, (*shape, fp.shape[-1]))
    n = xp.shape[0]
    if n == 1:
        return fp[..., 0].copy()
    xc = np.clip(x, xp[0], xp[-1])  # (an infinite x would make slope * (x - xp[j]) nan)
    j = np.clip(np.searchsorted(xp, xc, side="right") - 1, 0, n - 2)  # xc in [xp[j], xp[j+1]]
    f0 = np.take_along_axis(fp, j[..., None], axis=-1)[..., 0]
    f1 = np.take_along_axis(fp, j[..., None] + 1, axis=-1)[..., 0]
    slope = (f1 - f0) / (xp[j + 1] - xp[j])
    inner = slope * (xc - xp[j]) + f0
    return np.where(x <= xp[0], fp[..., 0], np.where(x >= xp[-1], fp[..., -1], inner))


def _effective_k(evaluate: Callable[[np.ndarray], np.ndarray], d: np.ndarray | float,
                 d0: float | np.ndarray, d_min: float, taper_width: float | None) -> np.ndarray:
    """The effective gain of the curve ``evaluate(dc)``: ``dc = max(d, d_min)``, times the
    smoothstep taper when ``taper_width`` is given, and 0 for ``d > d0`` (the field is on for
    ``d <= d0``, patent [0081]). Shared by :meth:`GainCurves.k` and :meth:`CurveBatch.k`."""
    d = np.asarray(d, dtype=float)
    dc = np.maximum(d, d_min)
    value = evaluate(dc)
    if taper_width is not None:
        value = value * smoothstep_taper(dc, d0, taper_width)
    return np.where(d > d0, 0.0, value)


@dataclass(frozen=True, eq=False)
class GainCurves:
    """The three strength curves of the patent's potential field, on ``[d_min, d0]``.

    Attributes:
        k_x, k_y, k_rz: the curves (patent [0077]-[0079]).
        d0: avoidance threshold [m] (patent [0081]): the field is on for ``d <= d0``,
            off for ``d > d0``.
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
        # the structure is fixed from here on (new parameter values keep it): each curve's
        # slice of the full parameter vector and the (P, 2) bounds, read on every call of
        # the vector methods below
        slices, start = {}, 0
        for name in CURVE_NAMES:
            stop = start + getattr(self, name).n_params()
            slices[name] = slice(start, stop)
            start = stop
        bounds = np.array(self.param_bounds(), dtype=float).reshape(-1, 2)
        bounds.setflags(write=False)
        object.__setattr__(self, "_slices", slices)
        object.__setattr__(self, "_bounds", bounds)

    # ----------------------------------------------------------------- evaluation
    def curve(self, name: str) -> Curve:
        """The curve called ``name`` (one of ``k_x``, ``k_y``, ``k_rz``)."""
        if name not in _CURVE_SET:
            choice(name, "curve", CURVE_NAMES)
        return getattr(self, name)

    def k(self, name: str, d: np.ndarray | float,
          d0: float | None = None) -> np.ndarray | np.floating:
        """Effective ``k(d)``: ``d`` clamped to ``d_min``, taper applied, 0 for ``d > d0``.

        Args:
            name: ``"k_x"``, ``"k_y"`` or ``"k_rz"``.
            d: distance(s) [m], scalar or any shape.
            d0: threshold [m]; defaults to ``self.d0``.

        Returns:
            Same shape as ``d`` (a numpy float for a scalar).
        """
        d0 = self.d0 if d0 is None else d0
        curve = self.curve(name)
        return _effective_k(lambda dc: curve(dc, d0), d, d0, self.d_min, self.taper_width)[()]

    @property
    def taper_width(self) -> float | None:
        """``vanish_width`` [m] when the taper is on (``vanish_at_d0``), else ``None``."""
        return self.vanish_width if self.vanish_at_d0 else None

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

    def param_slice(self, name: str) -> slice:
        """The columns of curve ``name`` in the full parameter vector (all three curves, the
        order of :meth:`param_names`), e.g. ``CurveBatch.params[:, slice]``."""
        self.curve(name)  # an unknown name raises, naming the choices
        return self._slices[name]

    def param_columns(self, active: Iterable[str] | None = None) -> np.ndarray:
        """The columns of the ``active`` curves (default all three) in the full parameter
        vector, in the order of ``active``: where the entries of their normalised vector go,
        (n,) int."""
        return np.concatenate([np.arange(self._slices[name].start, self._slices[name].stop)
                               for name in self._active(active)])

    def bounds_table(self) -> np.ndarray:
        """``(P, 2)`` read-only: ``(low, high)`` of every entry of the full parameter vector
        in real units (:meth:`param_bounds` of all three curves as one array)."""
        return self._bounds

    def n_params(self, active: Iterable[str] | None = None) -> int:
        """Length of the normalised vector for the ``active`` curves (default: all three)."""
        return sum(self._slices[name].stop - self._slices[name].start
                   for name in self._active(active))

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
        kept as they are. Entries of ``x`` outside ``[-1, 1]`` are clipped. One row of
        :meth:`params_from_vectors` (the same arithmetic).

        Raises:
            ValueError: ``x`` has the wrong length or is not finite.
        """
        names = self._active(active)
        n = self.n_params(names)
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape[0] != n:
            raise ValueError(f"expected a vector of {n} entries for {list(names)}, got {x.size}")
        if not np.isfinite(x).all():
            raise ValueError(f"curve vector must be finite, got {x.tolist()}")
        return self.with_param_row(self.params_from_vectors(x[None, :], names)[0], names)

    def params_from_vectors(self, x: np.ndarray,
                            active: Iterable[str] | None = None) -> np.ndarray:
        """The vectorised :meth:`from_vector`: normalised vectors -> full parameter rows.

        Args:
            x: ``(N, n_active)``, one normalised vector per robot (e.g. an agent's actions):
                the entries of the ``active`` curves in :meth:`param_names` order, clipped to
                ``[-1, 1]`` and mapped linearly into each parameter's bounds.
            active: the curves ``x`` sets (default all three); the others keep this
                template's parameters.

        Returns:
            ``(N, P)`` parameters in real units, ``P = self.n_params()`` (all three curves,
            :meth:`param_names` order): the ``params`` of a :class:`CurveBatch`.

        Raises:
            ValueError: ``x`` has the wrong shape, or a row is not finite (the message names
                the row, e.g. ``actions[3]: must be finite, got [...]``).
        """
        names = self._active(active)
        columns = self.param_columns(names)
        n_active = columns.size
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[1] != n_active:
            raise ValueError(f"actions: expected shape (N, {n_active}) for {list(names)}, "
                             f"got {x.shape}")
        finite = np.isfinite(x).all(axis=1)
        if not finite.all():
            i = int(np.argmin(finite))
            raise ValueError(f"actions[{i}]: must be finite, got {x[i].tolist()}")
        lo, hi = self._bounds[columns].T
        out = np.tile(self.params(), (x.shape[0], 1))
        out[:, columns] = lo + (np.clip(x, -1.0, 1.0) + 1.0) * 0.5 * (hi - lo)
        return out

    def with_param_row(self, row: np.ndarray,
                       active: Iterable[str] | None = None) -> GainCurves:
        """A copy whose ``active`` curves (default all three) take their parameters from
        ``row``: a full ``(P,)`` parameter row in real units, :meth:`param_names` order,
        values inside the bounds (as :meth:`params_from_vectors` and :class:`CurveBatch`
        rows are); the other curves are kept."""
        row = np.asarray(row, dtype=float)
        changes = {name: self.curve(name).with_params(row[self.param_slice(name)].tolist())
                   for name in self._active(active)}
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
        require("version" in data, "version",
                f"missing key (a curve file starts with version: {SCHEMA_VERSION})")
        version = data["version"]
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
        """Read a curve file (a path, or YAML text containing a newline) with the project's
        one YAML reader (:func:`follow_env.config.read_yaml`: a missing file, a directory, a
        binary file, a syntax error or a duplicate key is one ``ConfigError`` naming the file)."""
        if isinstance(source, Path) or "\n" not in str(source):
            data = read_yaml(source, "curve file")
        else:
            data = parse_yaml(str(source), "curve file")
        return cls.from_dict(data)

    @classmethod
    def zeros(cls, template: GainCurves | None = None) -> GainCurves:
        """All curves constant 0 (follow-only), keeping the template's domain."""
        t = template or default_curves()
        zero = Constant(0.0)
        return replace(t, k_x=zero, k_y=zero, k_rz=zero)


@dataclass(frozen=True, eq=False)
class CurveBatch:
    """Gain curves for ``N`` robots: one structure, each robot its own parameters.

    ``template`` fixes the families, knots, bounds, ``d0``, ``d_min`` and the taper; row ``i``
    of ``params`` holds robot ``i``'s parameters in real units, all three curves in the
    order of ``template.param_names()`` (``docs/batching.md``). Row ``i`` evaluates exactly as
    :meth:`row` ``(i)`` does alone.

    Attributes:
        template: the structure (its own parameter values are not used by :meth:`k`).
        params: ``(N, P)`` parameters, ``P = template.n_params()``, finite and inside the
            bounds; stored as a read-only copy.

    Raises:
        ValueError: ``params`` has the wrong shape, or a row is not finite or leaves the
            bounds (the message names the row, e.g. ``params[2]``).
    """

    template: GainCurves
    params: np.ndarray

    def __post_init__(self) -> None:
        t = self.template
        params = np.array(self.params, dtype=float)  # a copy: the batch is a value
        lo, hi = t.bounds_table().T
        n_params = lo.size
        if params.ndim != 2 or params.shape[1] != n_params:
            raise ValueError(f"params: expected shape (N, {n_params}) for {t.param_names()}, "
                             f"got {params.shape}")
        finite = np.isfinite(params).all(axis=1)
        if not finite.all():
            i = int(np.argmin(finite))
            raise ValueError(f"params[{i}]: must be finite, got {params[i].tolist()}")
        outside = (params < lo - 1e-12) | (params > hi + 1e-12)
        if outside.any():
            i, j = (int(v[0]) for v in np.nonzero(outside))
            raise ValueError(f"params[{i}]: {t.param_names()[j]} = {params[i, j]} is outside "
                             f"its bounds [{lo[j]}, {hi[j]}]")
        params.setflags(write=False)
        object.__setattr__(self, "params", params)

    @classmethod
    def of(cls, curves: GainCurves, n: int) -> CurveBatch:
        """``n`` robots, every one with the parameters of ``curves``."""
        if n < 1:
            raise ValueError(f"n: must be >= 1, got {n}")
        return cls(curves, np.tile(curves.params(), (n, 1)))

    @property
    def n(self) -> int:
        """Number of robots ``N``."""
        return self.params.shape[0]

    @property
    def d0(self) -> float:
        """Avoidance threshold [m] (patent [0081]), the template's."""
        return self.template.d0

    @property
    def d_min(self) -> float:
        """Distances below it are clamped to it [m], the template's."""
        return self.template.d_min

    @property
    def vanish_at_d0(self) -> bool:
        """Whether the smoothstep taper is applied, the template's."""
        return self.template.vanish_at_d0

    @property
    def vanish_width(self) -> float:
        """Width of the taper [m], the template's."""
        return self.template.vanish_width

    def k(self, name: str, d: np.ndarray | float, d0: float | None = None) -> np.ndarray:
        """Each robot's effective ``k(d)``, as :meth:`GainCurves.k` (``d`` clamped to
        ``d_min``, taper applied, 0 for ``d > d0``).

        Args:
            name: ``"k_x"``, ``"k_y"`` or ``"k_rz"``.
            d: ``(N,)`` distances [m], robot ``i``'s in row ``i`` (a scalar is shared).
            d0: threshold [m]; defaults to ``self.d0``.

        Returns:
            ``(N,)`` gains.
        """
        t = self.template
        d0 = t.d0 if d0 is None else d0
        curve = t.curve(name)
        params = self.params[:, t.param_slice(name)]
        return _effective_k(lambda dc: curve.formula(params, dc, d0), d, d0, t.d_min,
                            t.taper_width)

    def row(self, i: int) -> GainCurves:
        """Robot ``i``'s curves as a :class:`GainCurves` (the template's structure)."""
        return self.template.with_param_row(self.params[i])



def curve_structure(curve: Curve) -> tuple[Any, ...]:
    """What a curve's formula depends on besides its parameters: its family and, for the
    knot families, its knots (curves of one structure evaluate as rows of one array)."""
    return (type(curve), getattr(curve, "knots", None))


@dataclass(frozen=True, eq=False)
class CurveGroup:
    """The robots of a :class:`MixedCurveBatch` whose curve ``k_*`` has one structure
    (:func:`curve_structure`), whatever their other curves, ``d0`` and taper: one formula
    call evaluates them all, each row with its own numbers.

    Attributes:
        curve: a curve of that structure (its own parameter values are not used).
        rows: ``(n_g,)`` the robots, ascending.
        params: ``(n_g, P)`` each robot's parameters of that curve.
        d0, d_min: ``(n_g,)`` each robot's threshold and clamp distance [m].
        taper_width: ``(n_g,)`` each robot's taper width [m], or ``None`` (no taper for any).
    """

    curve: Curve
    rows: np.ndarray
    params: np.ndarray
    d0: np.ndarray
    d_min: np.ndarray
    taper_width: np.ndarray | None

    def __post_init__(self) -> None:
        for array in (self.rows, self.params, self.d0, self.d_min, self.taper_width):
            if array is not None:
                array.setflags(write=False)  # the batch is a value

    def k(self, d: np.ndarray, d0: np.ndarray) -> np.ndarray:
        """The group's effective gains at ``d`` ``(n_g,)`` [m] with thresholds ``d0``
        ``(n_g,)`` [m] (:func:`_effective_k`, per row as :meth:`CurveBatch.k`)."""
        curve, params = self.curve, self.params
        return _effective_k(lambda dc: curve.formula(params, dc, d0), d, d0, self.d_min,
                            self.taper_width)


def _curve_groups(parts: Sequence[CurveBatch], rows: Sequence[np.ndarray], name: str
                  ) -> tuple[CurveGroup, ...]:
    """The :class:`CurveGroup` s of curve ``name`` over ``parts`` (robots ``rows[p]``)."""
    members: dict[tuple[Any, ...], list[int]] = {}
    for p, part in enumerate(parts):
        t = part.template
        key = (*curve_structure(t.curve(name)), t.taper_width is None)
        members.setdefault(key, []).append(p)
    groups = []
    for indices in members.values():
        chosen = [parts[p] for p in indices]
        robots = np.concatenate([rows[p] for p in indices])
        order = np.argsort(robots, kind="stable")  # the group's rows in robot order
        sizes = [part.n for part in chosen]
        params = np.concatenate([part.params[:, part.template.param_slice(name)]
                                 for part in chosen])[order]
        widths = [part.template.taper_width for part in chosen]
        groups.append(CurveGroup(
            curve=chosen[0].template.curve(name), rows=robots[order], params=params,
            d0=np.repeat([part.d0 for part in chosen], sizes)[order],
            d_min=np.repeat([part.d_min for part in chosen], sizes)[order],
            taper_width=None if widths[0] is None else np.repeat(widths, sizes)[order]))
    return tuple(groups)


@dataclass(frozen=True)
class MixedCurveBatch:
    """Gain curves for ``N`` robots of several structures: each part a :class:`CurveBatch`
    over its own robots.

    A batch whose robots run curves of different families, knots, ``d0`` or taper (a tuner
    playing several proposals in one batch): part ``p`` holds the curves of the robots
    ``rows[p]``. Robot ``i`` evaluates exactly as its part's row does alone, so exactly as
    :meth:`row` ``(i)`` does (the same formula on the same numbers). :meth:`k` evaluates one
    curve of all robots with one formula call per structure of that curve
    (:class:`CurveGroup`), not one per part.

    Attributes:
        parts: one :class:`CurveBatch` per structure, ``parts[p].n == len(rows[p])``.
        rows: ``(n_p,)`` robot indices of each part; together each of ``0 .. N-1`` once.
        groups: per curve name, its :class:`CurveGroup` s (derived from the parts).

    Raises:
        ValueError: a part's size differs from its rows, or the rows do not cover
            ``0 .. N-1`` exactly once.
    """

    parts: tuple[CurveBatch, ...]
    rows: tuple[np.ndarray, ...]
    groups: dict[str, tuple[CurveGroup, ...]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        rows = tuple(np.array(r, dtype=np.intp).reshape(-1) for r in self.rows)  # copies
        if len(rows) != len(self.parts) or not rows:
            raise ValueError(f"rows: expected one index array per part ({len(self.parts)}), "
                             f"got {len(rows)}")
        for p, (part, idx) in enumerate(zip(self.parts, rows)):
            if part.n != len(idx):
                raise ValueError(f"rows[{p}]: {len(idx)} robot(s) for a part of {part.n} rows")
        every = np.sort(np.concatenate(rows))
        if not np.array_equal(every, np.arange(len(every))):
            raise ValueError("rows: must hold each robot index 0 .. N-1 exactly once")
        for idx in rows:
            idx.setflags(write=False)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "groups", {
            name: _curve_groups(self.parts, rows, name) for name in CURVE_NAMES})

    @classmethod
    def combine(cls, shared: CurveBatch, own: Sequence[GainCurves | None]
                ) -> CurveBatch | MixedCurveBatch:
        """The curves of ``N`` robots where robot ``i`` runs ``own[i]`` (any structure), or
        row ``i`` of ``shared`` where ``own[i]`` is ``None``; ``shared`` itself when no robot
        has its own curves. Robots with equal own curves share a part."""
        if len(own) != shared.n:
            raise ValueError(f"own: expected {shared.n} entries (one per robot), got {len(own)}")
        if own.count(None) == len(own):
            return shared
        mine = [i for i, c in enumerate(own) if c is None]
        parts, rows = [], []
        if mine:
            parts.append(CurveBatch(shared.template, shared.params[mine]))
            rows.append(np.array(mine))
        by_object: dict[int, tuple[GainCurves, list[int]]] = {}
        for i, curves in enumerate(own):
            if curves is not None:
                by_object.setdefault(id(curves), (curves, []))[1].append(i)
        groups: dict[str, tuple[GainCurves, list[int]]] = {}  # equal curves, other objects
        for curves, members in by_object.values():
            key = repr(curves.to_dict())
            groups.setdefault(key, (curves, []))[1].extend(members)
        for curves, members in groups.values():
            members.sort()
            parts.append(CurveBatch.of(curves, len(members)))
            rows.append(np.array(members))
        return cls(tuple(parts), tuple(rows))

    @property
    def n(self) -> int:
        """Number of robots ``N``."""
        return sum(len(r) for r in self.rows)

    def _per_robot(self, values: Sequence[float]) -> np.ndarray:
        out = np.empty(self.n)
        for value, idx in zip(values, self.rows):
            out[idx] = value
        return out

    @property
    def d0(self) -> np.ndarray:
        """``(N,)`` each robot's avoidance threshold [m] (patent [0081])."""
        return self._per_robot([part.d0 for part in self.parts])

    @property
    def d_min(self) -> np.ndarray:
        """``(N,)`` each robot's clamp distance [m]."""
        return self._per_robot([part.d_min for part in self.parts])

    def k(self, name: str, d: np.ndarray | float, d0: np.ndarray | float | None = None
          ) -> np.ndarray:
        """Each robot's effective ``k(d)`` (:meth:`CurveBatch.k` of its part).

        Args:
            name: ``"k_x"``, ``"k_y"`` or ``"k_rz"``.
            d: ``(N,)`` distances [m] (a scalar is shared).
            d0: ``(N,)`` thresholds [m] (a scalar is shared); defaults to each part's.

        Returns:
            ``(N,)`` gains.
        """
        if name not in _CURVE_SET:
            choice(name, "curve", CURVE_NAMES)
        n = self.n
        d = np.broadcast_to(np.asarray(d, dtype=float), (n,))
        d0s = None if d0 is None else np.broadcast_to(np.asarray(d0, dtype=float), (n,))
        out = np.empty(n)
        for group in self.groups[name]:
            rows = group.rows
            out[rows] = group.k(d[rows], group.d0 if d0s is None else d0s[rows])
        return out

    def row(self, i: int) -> GainCurves:
        """Robot ``i``'s curves as a :class:`GainCurves` (its part's structure)."""
        for part, idx in zip(self.parts, self.rows):
            (where,) = np.nonzero(idx == i)
            if len(where):
                return part.row(int(where[0]))
        raise IndexError(f"robot {i}: not in a batch of {self.n}")

def default_curves() -> GainCurves:
    """The hand-set curves an engineer would start from (same as ``configs/curves/default.yaml``).

    A small negative ``k_x``: in the literal ``patent`` form it pulls the X set-point back by
    up to ``0.1 * d0`` near an obstacle. ``k_y`` (omni) falls with distance; ``k_rz``
    (differential) is a steep power law, strong only close in. The bounds are the search
    space the tuner and the env's action use: ``k_x`` may take either sign (docs/design.md §4),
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
