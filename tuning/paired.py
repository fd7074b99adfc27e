"""Paired comparisons: two controllers on the same episodes, differences with 95 % intervals.

Every tool plays each controller on the same scenarios with the same env seeds
(:func:`follow_env.evaluation.run_episodes`), so episode ``i`` of controller ``a`` and episode
``i`` of controller ``b`` differ only by the controller. The difference is therefore taken per
episode, ``d_i = m_i(b) - m_i(a)``, which removes the spread between scenarios that two
independent means would carry:

* the mean paired difference ``mean(d)`` and its interval from ``scipy.stats.bootstrap``
  (BCa, episodes resampled as pairs, ``resamples`` draws from a fixed seed, so a report is
  reproducible); when every ``d_i`` is equal the interval is that value;
* for a 0/1 metric (:data:`BINARY_METRICS`: success, and collision as the tuner's
  multi-objective mode counts it), McNemar's exact test: under "no difference" the discordant
  episodes (one controller succeeded, the other failed) split 50/50, so the p-value is the
  two-sided ``scipy.stats.binomtest`` of ``b``'s wins among them.

A difference is *above zero* (or *below zero*) when its whole interval is and, for a 0/1
metric, McNemar's test rejects "no difference" at the same level too (a few discordant
episodes all one way can put a bootstrap interval of 0/1 data above zero while the exact test
does not reject).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["BINARY_METRICS", "PairedDifference", "mcnemar_p", "paired_difference"]

BINARY_METRICS = ("success", "collision_rate")
"""Metrics that are 0/1 per episode: their paired difference also gets McNemar's p-value."""


@dataclass(frozen=True)
class PairedDifference:
    """``b - a`` over paired episodes.

    Attributes:
        metric: the metric compared (a key of ``episode_metrics``).
        n: number of pairs (episodes where both values are finite).
        mean: mean paired difference (in the metric's unit).
        low, high: its confidence interval.
        confidence: the interval's level, e.g. 0.95.
        p_value: McNemar's exact p-value (:data:`BINARY_METRICS` only), else ``None``.
    """

    metric: str
    n: int
    mean: float
    low: float
    high: float
    confidence: float
    p_value: float | None = None

    @property
    def significant(self) -> bool:
        """McNemar's test rejects "no difference" at ``1 - confidence`` (no test: True)."""
        return self.p_value is None or self.p_value < 1.0 - self.confidence

    @property
    def above_zero(self) -> bool:
        """The whole interval is above 0 (``b`` better where larger is better) and the
        difference is :attr:`significant`."""
        return self.n > 0 and self.low > 0.0 and self.significant

    @property
    def below_zero(self) -> bool:
        """The whole interval is below 0 and the difference is :attr:`significant`."""
        return self.n > 0 and self.high < 0.0 and self.significant

    def text(self, digits: int = 2) -> str:
        """``+0.05 [+0.01, +0.09]`` (and ``p=0.03`` for a 0/1 metric)."""
        if self.n == 0:
            return "n/a"
        out = f"{self.mean:+.{digits}f} [{self.low:+.{digits}f}, {self.high:+.{digits}f}]"
        if self.p_value is not None:
            out += f" p={self.p_value:.2g}"
        return out


def mcnemar_p(a: Sequence[float], b: Sequence[float]) -> float:
    """McNemar's exact two-sided p-value of paired successes ``a`` and ``b`` (0/1 each)."""
    a_, b_ = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    wins, losses = int(np.sum(b_ & ~a_)), int(np.sum(a_ & ~b_))
    if wins + losses == 0:
        return 1.0
    return float(stats.binomtest(wins, wins + losses, 0.5).pvalue)


def paired_difference(a: Sequence[float], b: Sequence[float], metric: str = "success",
                      confidence: float = 0.95, resamples: int = 9999,
                      seed: int = 0) -> PairedDifference:
    """The paired difference ``b - a`` of one metric (module docstring).

    Args:
        a, b: the metric per episode, same length and episode order.
        metric: its name; one of :data:`BINARY_METRICS` adds McNemar's p-value.
        confidence: interval level in (0, 1).
        resamples: bootstrap resamples.
        seed: the bootstrap's random seed.

    Raises:
        ValueError: ``a`` and ``b`` of different lengths, or ``confidence`` outside (0, 1).
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"a, b: need two 1-D sequences of one length, got {x.shape} and "
                         f"{y.shape}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: must be in (0, 1), got {confidence}")
    keep = np.isfinite(x) & np.isfinite(y)
    d = y[keep] - x[keep]
    p = mcnemar_p(x[keep], y[keep]) if metric in BINARY_METRICS else None
    if d.size == 0:
        return PairedDifference(metric, 0, math.nan, math.nan, math.nan, confidence, p)
    mean = float(d.mean())
    if d.size == 1 or np.all(d == d[0]):
        return PairedDifference(metric, int(d.size), mean, mean, mean, confidence, p)
    for method in ("BCa", "percentile"):  # percentile where BCa degenerates (nan bounds)
        with warnings.catch_warnings():  # a degenerate BCa warns, then falls back here
            warnings.simplefilter("ignore", RuntimeWarning)
            warnings.simplefilter("ignore", getattr(stats, "DegenerateDataWarning",
                                                    RuntimeWarning))
            result = stats.bootstrap((d,), np.mean, confidence_level=confidence,
                                     n_resamples=resamples, method=method,
                                     random_state=np.random.default_rng(seed))
        low, high = (float(v) for v in result.confidence_interval)
        if math.isfinite(low) and math.isfinite(high):
            break
    return PairedDifference(metric, int(d.size), mean, low, high, confidence, p)
