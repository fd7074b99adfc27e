"""Train / validation / test splits of the generator seeds, disjoint by construction.

Scheme: the ``k``-th seed of a split is ``3 * k + offset`` with offset 0 for ``train``, 1 for
``validation`` and 2 for ``test``, so the residue of a seed modulo 3 names its split and no
seed is ever in two splits (:func:`split_of` inverts the map). The same seeds serve every
family: a family's name is part of its generator's seed derivation
(:func:`~follow_env.scenarios.generate`), so seed 7 of ``pillars`` and seed 7 of ``corridor``
are unrelated scenarios, and each family's splits are disjoint.

Evaluation uses fixed lists (:func:`seeds_for`: the first ``n`` seeds of a split);
training draws seeds at random from the whole split (:func:`sample`).
"""

from __future__ import annotations

import numbers

import numpy as np

from follow_env.config import choice, require
from follow_env.scenarios.families import FAMILIES, generate
from follow_env.scenarios.spec import Scenario

__all__ = ["MIX", "SPLITS", "sample", "seeds_for", "split_of", "split_seed"]

SPLITS = ("train", "validation", "test")
"""Split names; a split's seeds are ``3 * k + SPLITS.index(split)``."""

MIX = "mix"
"""Family argument of :func:`sample` that picks a family uniformly at random."""

SEEDS_PER_SPLIT = (2**31 - 1) // len(SPLITS)
"""Number of seeds in each split (seeds stay below 2**31, a portable integer seed)."""


def _split(split: str) -> int:
    return SPLITS.index(choice(split, "split", SPLITS))


def split_seed(split: str, index: int) -> int:
    """The ``index``-th seed of ``split`` (``3 * index + offset``)."""
    require(isinstance(index, numbers.Integral) and 0 <= index < SEEDS_PER_SPLIT, "index",
            f"must be an integer in [0, {SEEDS_PER_SPLIT}), got {index!r}")
    return len(SPLITS) * int(index) + _split(split)


def split_of(seed: int) -> str:
    """The split a seed belongs to."""
    require(isinstance(seed, numbers.Integral) and seed >= 0, "seed",
            f"must be an integer >= 0, got {seed!r}")
    return SPLITS[int(seed) % len(SPLITS)]


def _family(family: str, allow_mix: bool) -> str:
    names = [*FAMILIES, MIX] if allow_mix else list(FAMILIES)
    return choice(family, "family", names)


def seeds_for(split: str, family: str = MIX, n: int = 100, start: int = 0) -> list[int]:
    """Seeds ``start .. start + n - 1`` of a split.

    Args:
        split: ``"train"``, ``"validation"`` or ``"test"``.
        family: a family name or ``"mix"``; checked, the seeds are the same for every family
            (see the module docstring).
        n: how many, >= 0.
        start: index of the first seed in the split, >= 0.

    Raises:
        ConfigError: unknown split or family (naming the choices), bad n or start.
    """
    _family(family, allow_mix=True)
    require(isinstance(n, numbers.Integral) and n >= 0, "n", f"must be an integer >= 0, got {n!r}")
    require(isinstance(start, numbers.Integral) and start >= 0, "start",
            f"must be an integer >= 0, got {start!r}")
    return [split_seed(split, k) for k in range(int(start), int(start) + int(n))]


def sample(split: str, family: str, rng: np.random.Generator,
           difficulty: float | None = None) -> Scenario:
    """A random scenario of a split.

    Draws, in this order from ``rng``: the family (uniformly over FAMILIES if ``family`` is
    ``"mix"``), the seed's index in the split (uniform), and the difficulty (uniform in [0, 1]
    if ``difficulty`` is None).

    Raises:
        ConfigError: unknown split or family, difficulty outside [0, 1].
    """
    offset = _split(split)
    family = _family(family, allow_mix=True)
    if family == MIX:
        family = list(FAMILIES)[int(rng.integers(len(FAMILIES)))]
    seed = len(SPLITS) * int(rng.integers(SEEDS_PER_SPLIT)) + offset
    if difficulty is None:
        difficulty = float(rng.uniform(0.0, 1.0))
    return generate(family, seed, difficulty)
