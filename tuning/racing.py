"""Racing over episodes: successive halving on common episodes, paired to the template curves.

The patent's "take measurements, plot the avoidance path, keep the better one" [0082] with
the measurements spent where they decide something. Every trial plays *rung 0* (``r_0``
episodes of every scenario family), then, while it stays among the best ``1 / eta`` of the
trials that reached the same rung, rungs of ``r_0 eta, r_0 eta^2, ...`` episodes per family
up to ``episodes`` (asynchronous successive halving: Li et al., "A System for Massively
Parallel Hyperparameter Tuning", MLSys 2020).

Common random numbers: every trial plays the *same* episodes with the same env seeds
(``seed + spec.seed``, :func:`follow_env.evaluation.env_seed`), and rung ``k + 1``'s episodes
extend rung ``k``'s (:func:`rung_specs`: seeds ``0 .. r_k - 1`` of each family's training
seeds, interleaved by family; the new episodes of a rung are appended). The template curves
are played once on all of them and cached in the study (:data:`TEMPLATE_ATTR`), so every
worker process, every machine and a resumed study compare against the same numbers.

A trial's value at a rung is its **paired difference to the template** on that rung's
episodes, balanced over families::

    d_i       = s_i(trial) - s_i(template)                 s_i: the score of episode i alone
    D_f       = mean of d_i over the episodes of family f
    value     = mean_f D_f                                  (objective.aggregate = mean)
              = cvar_alpha(D_f)                             (objective.aggregate = cvar)

where ``cvar_alpha`` is the mean of the worst ``alpha`` fraction of the families
(:func:`cvar`). The template's own value is 0 at every rung; it is a competitor at every
rung of :class:`RacingPruner`, and a trial below ``racing.min_difference`` (0: worse than the
template) stops at the rung where it is.

**Multi-objective mode** (NSGA-II) races on the same rungs, episodes and template cache.
Each of the three minimised objectives (:data:`tuning.objective.MULTI_OBJECTIVES`) is the
same paired, family-balanced difference, of that metric instead of the score
(:func:`paired_objectives`)::

    v_j = mean_f mean_{i in f} ( m_ij(trial) - m_ij(template) )      j: collision, tracking, jerk

(``objective.aggregate = cvar``: the mean of the worst, i.e. largest, ``alpha`` fraction of
the family means), so a trial stopped at rung 0 and one that played every rung are compared
on one scale, the template at ``(0, 0, 0)``. Optuna has no ``trial.report`` or
``should_prune`` for several objectives, so :class:`MultiObjectiveRacing` applies the rule
itself and stops a trial (below: it ends complete at that rung): at the end of every rung
but the last, a trial goes on only if

1. the template does not dominate it (worse or equal on every objective, worse on one;
   ``racing.min_difference: null`` drops this test), and
2. it is among the best ``ceil(n / eta)`` of the ``n`` points at that rung (its own, every
   other trial's that reached the rung, complete, stopped or running, and the template's),
   ordered as NSGA-II orders a population (Deb et al., "A fast and elitist multiobjective
   genetic algorithm: NSGA-II", IEEE TEC 6(2), 2002): by non-dominated rank, then by
   crowding distance, larger first (:func:`promoted`). Ties go on.

This is asynchronous successive halving with the single value replaced by non-dominated
sorting, the NSGA-II variant of multi-objective ASHA (Schmucker et al., "Multi-objective
Asynchronous Successive Halving", arXiv:2106.12639, 2021). Each rung's values, per-family
means, the number of competitors and the decision are kept in the trial's :data:`RACE_ATTR`.

**A stopped trial is complete at its rung.** ``NSGAIISampler`` (optuna 5.1,
``BaseGASampler``) fills a generation with ``COMPLETE`` trials only (a new trial is of
generation ``g + 1`` once ``population_size`` complete trials are of generation ``g``) and
draws the parents of ``g + 1`` from the complete trials of ``g`` and the parents of ``g``.
A trial ended by ``TrialPruned`` has no values and would be neither: with racing most trials
stop, so the generations would barely close and NSGA-II would be random search. So a
stopped trial returns its values at the rung where it stopped (paired differences to the
template on the common episodes, every rung's scale), with that rung in
:data:`STOPPED_ATTR`: Optuna records it ``COMPLETE``, it fills its generation and can be a
parent. :class:`RaceElitism` chooses the parents: NSGA-II's elite selection, ordered first
by the rung reached (the race's verdict: a trial that went further was among the best
``1 / eta`` at every rung before), then by non-dominated rank and crowding among the trials
whose last rung is the same, i.e. on the same episodes (values of 9 episodes are never set
against values of 72). Only trials that played every rung (:func:`played_every_rung`) are
results: the Pareto front, its re-scoring and what ships.

Optuna's NSGA-II also crosses over only the parameters *every* complete trial has (its
``IntersectionSearchSpace``); a curve family's own parameters (``k_rz.a``, ``k_rz.b`` of a
``power`` curve) exist only in the trials that chose that family, so every child drew them
at random (in the medium space 4 of a trial's 6-8 parameters were inherited).
:class:`RaceNSGAIISampler` copies them from a parent that has them.
"""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable, Generator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna
from optuna.pruners import BasePruner
from optuna.trial import FrozenTrial, TrialState

from follow_env.config import ConfigError, require, to_mapping
from follow_env.evaluation import EpisodeSpec, env_seed, episode_specs
from tuning.objective import (
    MULTI_OBJECTIVES,
    ScoreConfig,
    episode_objectives,
    episode_scores,
    interleave,
    play_proposal,
    train_summary,
)
from tuning.search_space import Proposal, SearchSpace, sample_proposal

TEMPLATE_ATTR = "racing_template"
"""Study user attribute: the template curves' per-episode scores on every racing episode."""
RACE_ATTR = "race"
"""Trial user attribute: per rung the episodes played, the value (multi-objective: the three
``values`` and whether it ``goes_on``) and the per-family means."""
EPISODES_ATTR = "race_episodes"
"""Trial user attribute: ``[family, scenario seed, env seed]`` of every episode played, in
play order (rung ``k``'s are the first ``F r_k``)."""
STOPPED_ATTR = "race_stopped_at"
"""Trial user attribute of a multi-objective trial the race stopped: total episodes of the
rung where it stopped (its values are those of that rung); absent when it played every
rung."""
IS_TEMPLATE_ATTR = "is_template"
"""Trial user attribute: the trial's curves and form are the template's (its results are the
cached ones; the pruner counts the template once, not twice)."""


@dataclass(frozen=True)
class RacingConfig:
    """Successive halving over episodes (module docstring).

    Attributes:
        enabled: race the trials (both modes); False = every trial plays its ``episodes``
            in chunks, scored on its own (the median pruner's mode; multi-objective: the
            batch means, no stopping).
        min_episodes: episodes per family of rung 0.
        eta: each rung plays ``eta`` times the episodes of the one before (the last is
            ``episodes``) and keeps the best ``1 / eta`` of the trials that reached it.
        min_difference: a trial whose paired difference to the template is below this at
            a rung stops there (0 = not worse than the template); None = by rank only.
            Multi-objective mode takes 0 (a trial the template dominates stops) or None.
        concurrent: trials each worker races at once, their episodes in one batch (up to
            twice as many while the batch has idle room; :class:`tuning.workers.RaceBatch`;
            1 = one trial at a time, each rung its own batch). A trial's results do not
            depend on it; the trials in flight decide before the ones they would have seen
            finish, as with more workers.
    """

    enabled: bool = True
    min_episodes: int = 1
    eta: int = 2
    min_difference: float | None = 0.0
    concurrent: int = 4

    def __post_init__(self) -> None:
        require(isinstance(self.min_episodes, int) and self.min_episodes >= 1,
                "racing.min_episodes", f"must be an integer >= 1, got {self.min_episodes!r}")
        require(isinstance(self.eta, int) and self.eta >= 2, "racing.eta",
                f"must be an integer >= 2, got {self.eta!r}")
        require(isinstance(self.concurrent, int) and not isinstance(self.concurrent, bool)
                and self.concurrent >= 1, "racing.concurrent",
                f"must be an integer >= 1 (trials a worker races at once), got "
                f"{self.concurrent!r}")
        require(self.min_difference is None or math.isfinite(self.min_difference),
                "racing.min_difference", f"must be a number or null, got {self.min_difference}")

    def rungs(self, episodes: int) -> tuple[int, ...]:
        """Episodes per family at each rung: ``min_episodes * eta^k`` below ``episodes``,
        then ``episodes``."""
        out, n = [], self.min_episodes
        while n < episodes:
            out.append(n)
            n *= self.eta
        return (*out, episodes)

    @property
    def keep(self) -> float:
        """Fraction of the trials at a rung that go on: ``1 / eta``."""
        return 1.0 / self.eta


# --------------------------------------------------------------------- episodes
def rung_specs(split: str, families: Sequence[str], rungs: Sequence[int],
               difficulty: float | None) -> list[list[EpisodeSpec]]:
    """The episodes each rung adds: rung ``k`` adds seeds ``r_{k-1} .. r_k - 1`` of every
    family (interleaved by family), so rung ``k``'s episodes are the first ``F r_k`` of the
    concatenation, a prefix of rung ``k + 1``'s."""
    out, done = [], 0
    for n in rungs:
        out.append(interleave(episode_specs(split, families, n - done, start=done,
                                            difficulty=difficulty)))
        done = n
    return out


def episode_keys(specs: Sequence[EpisodeSpec], seed: int) -> list[list[Any]]:
    """``[family, scenario seed, env seed]`` of each episode (what a trial records)."""
    return [[s.family, int(s.seed), env_seed(s, seed)] for s in specs]


# ------------------------------------------------------------------- objective
def family_means(differences: Sequence[float], families: Sequence[str]) -> dict[str, float]:
    """Mean of ``differences`` per family, families in first-seen order."""
    by: dict[str, list[float]] = {}
    for d, f in zip(differences, families):
        by.setdefault(f, []).append(float(d))
    return {f: float(np.mean(v)) for f, v in by.items()}


def cvar(values: Sequence[float], alpha: float) -> float:
    """Mean of the worst (lowest) ``alpha`` fraction of ``values``, the boundary value
    weighted by its fraction: with ``n`` values, the lowest ``floor(alpha n)`` count fully
    and the next one by ``alpha n - floor(alpha n)`` (the conditional value at risk of the
    uniform distribution on ``values``; ``alpha = 1`` is the mean)."""
    x = np.sort(np.asarray(values, dtype=float))
    require(x.size > 0, "values", "need at least one value")
    require(0.0 < alpha <= 1.0, "cvar_alpha", f"must be in (0, 1], got {alpha}")
    mass = alpha * x.size
    full = min(math.floor(mass + 1e-12), x.size)
    weights = np.zeros(x.size)
    weights[:full] = 1.0
    if full < x.size:
        weights[full] = max(mass - full, 0.0)
    return float(np.dot(weights, x) / mass)


def aggregate(by_family: Mapping[str, float], weights: ScoreConfig) -> float:
    """The racing value of per-family mean differences (``objective.aggregate``)."""
    values = list(by_family.values())
    if weights.aggregate == "cvar":
        return cvar(values, weights.cvar_alpha)
    return float(np.mean(values))


def paired_value(trial_scores: Sequence[float], template_scores: Sequence[float],
                 families: Sequence[str], weights: ScoreConfig) -> tuple[float, dict]:
    """``(value, per-family means)`` of a trial's episode scores against the template's on
    the same episodes (module docstring)."""
    d = np.asarray(trial_scores, dtype=float) - np.asarray(template_scores, dtype=float)
    by_family = family_means(d, families)
    return aggregate(by_family, weights), by_family


def paired_objectives(trial_metrics: Mapping[str, Sequence[float]],
                      template_metrics: Mapping[str, Sequence[float]],
                      families: Sequence[str], weights: ScoreConfig
                      ) -> tuple[tuple[float, ...], dict[str, dict[str, float]]]:
    """``(values, per-objective per-family means)``: each of :data:`MULTI_OBJECTIVES` as the
    paired family-balanced difference of the trial's episodes to the template's (module
    docstring), minimised.

    Episodes where either value is not finite are left out of that objective (a family left
    with none drops out of its mean); an objective left with no episode is ``nan``.
    ``objective.aggregate = cvar`` takes the mean of the worst (largest) ``cvar_alpha``
    fraction of the family means.
    """
    values, by_objective = [], {}
    for name in MULTI_OBJECTIVES:
        d = (np.asarray(trial_metrics[name], dtype=float)
             - np.asarray(template_metrics[name], dtype=float))
        keep = np.isfinite(d)
        by_family = family_means(d[keep], [f for f, k in zip(families, keep) if k])
        by_objective[name] = by_family
        if not by_family:
            values.append(math.nan)
            continue
        # the worst families of a minimised objective are its largest means
        values.append(-aggregate({f: -v for f, v in by_family.items()}, weights))
    return tuple(values), by_objective


# ------------------------------------------------------------- template cache
def template_identity(env_id: str, env_kwargs: Mapping[str, Any], reference: Proposal,
                      space: SearchSpace, seed: int) -> dict[str, Any]:
    """What the cached template results depend on besides the episodes."""
    return {"env_id": env_id, "env_kwargs": to_mapping(dict(env_kwargs)),
            "curves": reference.curves.to_dict(), "form": reference.form,
            "active": list(space.active), "seed": seed}


def compute_template(env_id: str, env_kwargs: Mapping[str, Any], reference: Proposal,
                     space: SearchSpace, specs: Sequence[EpisodeSpec], seed: int,
                     weights: ScoreConfig) -> dict[str, Any]:
    """Play the template curves ``reference`` (what ships when no trial beats them) on every
    racing episode (one batch); the cache record."""
    rows = play_proposal(env_id, env_kwargs, reference, space, specs, seed)
    return {"identity": template_identity(env_id, env_kwargs, reference, space, seed),
            "episodes": episode_keys(specs, seed),
            "score": [round(float(v), 12) for v in episode_scores(rows, weights)],
            "success": [float(r["success"]) for r in rows],
            "metrics": {name: [_finite_or_none(v) for v in values]
                        for name, values in episode_objectives(rows).items()},
            "summary": train_summary(rows)}


def template_metrics(template: Mapping[str, Any]) -> dict[str, list[float]]:
    """The template's :data:`MULTI_OBJECTIVES` per racing episode from its cache record
    (``nan`` where the episode had none).

    Raises:
        RuntimeError: the cache predates them (a study begun in single-objective mode).
    """
    stored = template.get("metrics")
    if not stored or any(name not in stored for name in MULTI_OBJECTIVES):
        raise RuntimeError("the cached template results hold no per-episode objectives; "
                           "start the multi-objective study under another --study-name")
    return {name: [math.nan if v is None else float(v) for v in stored[name]]
            for name in MULTI_OBJECTIVES}


def _finite_or_none(value: float) -> float | None:
    """JSON-safe: a storage keeps ``None``, not ``nan``."""
    return float(value) if math.isfinite(value) else None


def ensure_template(study: optuna.Study, env_id: str, env_kwargs: Mapping[str, Any],
                    reference: Proposal, space: SearchSpace, specs: Sequence[EpisodeSpec],
                    seed: int, weights: ScoreConfig) -> bool:
    """Compute and store the template cache unless the study has it; True if computed.

    The coordinating process calls this before any worker starts; workers only read it
    (:func:`load_template`). Two coordinators starting one study at the same instant would
    both compute it and store the same numbers (the episodes and seeds are fixed).

    Raises:
        ConfigError: the stored cache was made with other template curves, env or episodes.
    """
    stored = study.user_attrs.get(TEMPLATE_ATTR)
    identity = _plain(template_identity(env_id, env_kwargs, reference, space, seed))
    if stored is not None:
        if _plain(stored.get("identity")) != identity:
            raise ConfigError("curves.template: the study's cached template results were made "
                              "with other template curves or env settings; use another "
                              "--study-name to start a new study")
        if stored.get("episodes") != episode_keys(specs, seed):
            raise ConfigError("racing: the study's cached template results cover other "
                              "episodes; use another --study-name to start a new study")
        return False
    study.set_user_attr(TEMPLATE_ATTR, compute_template(env_id, env_kwargs, reference, space,
                                                        specs, seed, weights))
    return True


def load_template(study: optuna.Study) -> dict[str, Any]:
    """The template cache of ``study`` (stored by :func:`ensure_template`).

    Raises:
        RuntimeError: there is none (a worker started on a study no coordinator prepared).
    """
    stored = study.user_attrs.get(TEMPLATE_ATTR)
    if stored is None:
        raise RuntimeError(f"study {study.study_name!r} has no cached template results "
                           f"({TEMPLATE_ATTR!r}); start it with follow-tune, which computes "
                           "them before any worker runs")
    return stored


def _plain(value: Any) -> Any:
    import json

    return json.loads(json.dumps(value, sort_keys=True, default=str))


# ---------------------------------------------------------------------- pruner
class RacingPruner(BasePruner):
    """Successive halving at fixed rungs, the template curves a competitor at each.

    At the end of rung ``k`` (the trial's last reported step is ``steps[k]``, not the last
    rung) the trial goes on only if its value is at least ``min_difference`` (if set) and
    among the best ``ceil(keep n)`` of the ``n`` values at that step: its own, those of
    every other trial that reported that step (complete, pruned or running; asynchronous
    successive halving), and the template's 0 (a trial that *is* the template is not
    counted twice). Ties go on.

    Args:
        steps: total episodes at the end of each rung (the ``step`` of ``trial.report``).
        keep: fraction of the trials at a rung that go on, in (0, 1].
        min_difference: floor of the paired difference, or None.
    """

    def __init__(self, steps: Sequence[int], keep: float,
                 min_difference: float | None = 0.0) -> None:
        if not steps or list(steps) != sorted(set(steps)):
            raise ValueError(f"steps: must be increasing, got {list(steps)}")
        if not 0.0 < keep <= 1.0:
            raise ValueError(f"keep: must be in (0, 1], got {keep}")
        self.steps = tuple(int(s) for s in steps)
        self.keep = float(keep)
        self.min_difference = min_difference

    def prune(self, study: optuna.Study, trial: FrozenTrial) -> bool:
        step = trial.last_step
        if step is None or step not in self.steps[:-1]:
            return False
        value = trial.intermediate_values[step]
        if not math.isfinite(value):
            return True
        if self.min_difference is not None and value < self.min_difference:
            return True
        states = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING)
        others = [t.intermediate_values[step] for t in study.get_trials(deepcopy=False,
                                                                        states=states)
                  if t.number != trial.number and step in t.intermediate_values
                  and not t.user_attrs.get(IS_TEMPLATE_ATTR)]
        competing = [v for v in others if math.isfinite(v)] + [value]
        if not trial.user_attrs.get(IS_TEMPLATE_ATTR):
            competing.append(0.0)  # the template
        kept = max(1, math.ceil(self.keep * len(competing) - 1e-9))
        threshold = sorted(competing, reverse=True)[kept - 1]
        return value < threshold


# ------------------------------------------ multi-objective promotion (module docstring)
def dominates(a: Sequence[float], b: Sequence[float]) -> bool:
    """``a`` dominates ``b`` (all objectives minimised): no worse on any, better on one."""
    return (all(x <= y for x, y in zip(a, b, strict=True))
            and any(x < y for x, y in zip(a, b)))


def pareto_front(trials: Sequence[FrozenTrial]) -> list[FrozenTrial]:
    """Complete trials not dominated by another (all objectives minimised), by their
    values."""
    done = [t for t in trials if t.state == TrialState.COMPLETE and t.values]
    return sorted((t for t in done if not any(dominates(o.values, t.values) for o in done)),
                  key=lambda t: tuple(t.values))


def nondominated_ranks(points: Sequence[Sequence[float]]) -> np.ndarray:
    """Non-dominated rank of each point, shape ``(n,)``: 0 for the points no other
    dominates, 1 for those only rank-0 points dominate, ... (NSGA-II's fronts)."""
    x = np.asarray(points, dtype=float).reshape(len(points), -1)
    # beats[i, j]: point i dominates point j
    beats = (np.all(x[:, None, :] <= x[None, :, :], axis=2)
             & np.any(x[:, None, :] < x[None, :, :], axis=2))
    ranks = np.full(len(x), -1)
    left = np.ones(len(x), dtype=bool)
    rank = 0
    while left.any():
        front = _front(beats, left)
        ranks[front] = rank
        left &= ~front
        rank += 1
    return ranks


def _front(beats: np.ndarray, left: np.ndarray) -> np.ndarray:
    """The points of ``left`` that no other point of ``left`` dominates."""
    dominated = np.any(beats & left[:, None], axis=0)
    return left & ~dominated


def crowding_distances(points: Sequence[Sequence[float]]) -> np.ndarray:
    """NSGA-II's crowding distance of each point within its set, shape ``(n,)``: per
    objective, the gap between the nearest *distinct* values below and above the point's,
    over that objective's range, summed; a point at an objective's smallest or largest value
    gets ``inf``, an objective with one value adds nothing. (Tied values share their
    neighbours, so the distance does not depend on the order of the points.)"""
    x = np.asarray(points, dtype=float).reshape(len(points), -1)
    out = np.zeros(len(x))
    for j in range(x.shape[1]):
        distinct = np.unique(x[:, j])
        if distinct.size < 2:
            continue
        span = distinct[-1] - distinct[0]
        at = np.searchsorted(distinct, x[:, j])
        edge = (at == 0) | (at == distinct.size - 1)
        inner = ~edge
        out[edge] = np.inf
        out[inner] += (distinct[at[inner] + 1] - distinct[at[inner] - 1]) / span
    return out


def nsga2_order(points: Sequence[Sequence[float]]) -> list[tuple[int, float]]:
    """``(rank, -crowding)`` of each point, smaller first: NSGA-II's order of a population
    (crowding computed within each rank's front)."""
    ranks = nondominated_ranks(points)
    crowd = np.zeros(len(points))
    for r in np.unique(ranks):
        idx = np.flatnonzero(ranks == r)
        crowd[idx] = crowding_distances([points[i] for i in idx])
    return [(int(r), -float(c)) for r, c in zip(ranks, crowd)]


def promoted(values: Sequence[float], others: Sequence[Sequence[float]], keep: float,
             template: bool = True, stop_dominated: bool = True) -> tuple[bool, int]:
    """The multi-objective promotion rule at one rung (module docstring).

    Args:
        values: the trial's objectives at the rung (minimised; the template is at 0).
        others: those of every other trial that reached the rung (not the template trial).
        keep: fraction of the points that go on, in (0, 1].
        template: the template's point ``(0, ..., 0)`` competes (False for the template's
            own trial, so it is counted once).
        stop_dominated: a trial the template dominates stops (``racing.min_difference: 0``).

    Returns:
        ``(goes on, number of competing points)``.
    """
    own = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in own):
        return False, 1 + len(others) + int(template)
    zero = (0.0,) * len(own)
    points = [own, *(tuple(map(float, o)) for o in others
                     if all(math.isfinite(v) for v in o))]
    if template:
        points.append(zero)
    if template and stop_dominated and dominates(zero, own):
        return False, len(points)
    kept = max(1, math.ceil(keep * len(points) - 1e-9))
    order = nsga2_order(points)
    return order[0] <= sorted(order)[kept - 1], len(points)


def rung_values(trial: FrozenTrial, episodes: int) -> tuple[float, ...] | None:
    """A multi-objective trial's values at the rung of ``episodes`` (its :data:`RACE_ATTR`
    record), or None if it did not reach it."""
    for rung in trial.user_attrs.get(RACE_ATTR) or ():
        if rung.get("episodes") == episodes and "values" in rung:
            return tuple(float(v) for v in rung["values"])
    return None


def reached(trial: FrozenTrial) -> list[int]:
    """Total episodes at the end of every rung a raced trial finished, either mode."""
    if trial.intermediate_values:
        return sorted(trial.intermediate_values)
    return [int(r["episodes"]) for r in trial.user_attrs.get(RACE_ATTR) or ()]


Race = Generator[tuple[Proposal, list[EpisodeSpec]], list[dict[str, Any]], Any]
"""A trial's race (:meth:`RacingObjective.race`): yields ``(proposal, specs)`` to play, is
sent their rows, returns the objective's value (or raises ``optuna.TrialPruned``)."""


def run_race(race: Race, play: Callable[[Proposal, Sequence[EpisodeSpec]],
                                        list[dict[str, Any]]]) -> Any:
    """Drive ``race`` to its end, playing each request with ``play``; its value."""
    try:
        request = next(race)
        while True:
            request = race.send(play(*request))
    except StopIteration as stop:
        return stop.value


# ------------------------------------------------------------------ objective
class RacingObjective:
    """The Optuna objective with racing: rung by rung, the paired family-balanced difference
    to the template (module docstring), reported with ``step`` = episodes played.

    Each rung's new episodes play as one batch on a vector env built with the trial's
    curves and form (:func:`tuning.objective.play_proposal`). A trial that is the template
    itself reads its rows from the cache instead (value 0 at every rung).

    Args:
        env_id, env_kwargs: the env.
        reference: the template curves and form the cache holds.
        space: the search space.
        rungs: the episodes each rung adds (:func:`rung_specs`).
        seed: offset of the env seeds.
        weights: score weights and aggregate.
        template: the cache record (:func:`load_template`).
    """

    def __init__(self, env_id: str, env_kwargs: Mapping[str, Any], reference: Proposal,
                 space: SearchSpace, rungs: Sequence[Sequence[EpisodeSpec]], seed: int,
                 weights: ScoreConfig, template: Mapping[str, Any]) -> None:
        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs)
        self.reference = reference
        self.space = space
        self.rungs = [list(r) for r in rungs]
        self.seed = seed
        self.weights = weights
        keys = episode_keys([s for r in self.rungs for s in r], seed)
        if template.get("episodes") != keys:
            raise RuntimeError("the cached template results cover other episodes than this "
                               "worker's rungs; the study and the config disagree")
        self.template = self.template_results(template)
        self.template_summary = dict(template.get("summary") or {})

    # ---------------------------------------------------- what a mode measures
    def template_results(self, template: Mapping[str, Any]) -> dict[str, list[float]]:
        """The template's per-episode results this mode compares (from the cache)."""
        return {"score": [float(v) for v in template["score"]]}

    def results(self, rows: Sequence[Mapping[str, Any]]) -> dict[str, list[float]]:
        """A trial's per-episode results, the same keys as :meth:`template_results`."""
        return {"score": episode_scores(rows, self.weights)}

    def rung_record(self, results: Mapping[str, Sequence[float]],
                    families: Sequence[str]) -> dict[str, Any]:
        """The value at a rung of the trial's results on its first ``len(families)``
        episodes against the template's."""
        n = len(families)
        value, by_family = paired_value(results["score"], self.template["score"][:n],
                                        families, self.weights)
        return {"episodes": n, "value": value, "families": by_family}

    def goes_on(self, trial: optuna.trial.Trial, record: dict[str, Any], last: bool) -> bool:
        """Report the rung to Optuna and ask its pruner (:class:`RacingPruner`)."""
        trial.report(record["value"], step=record["episodes"])
        return last or not trial.should_prune()

    def stopped(self, record: Mapping[str, Any]) -> str:
        """Why a trial stops after ``record``'s rung (the ``TrialPruned`` message)."""
        return f"paired difference {record['value']:+.4f} after {record['episodes']} episodes"

    def returned(self, record: Mapping[str, Any]) -> Any:
        """What the objective returns after the last rung."""
        return record["value"]

    # ---------------------------------------------------------------- the race
    def __call__(self, trial: optuna.trial.Trial) -> Any:
        """Race ``trial`` alone: each rung's episodes played as one batch on a vector env of
        the trial's curves and form (:func:`tuning.objective.play_proposal`)."""
        def play(proposal: Proposal, specs: Sequence[EpisodeSpec]) -> list[dict[str, Any]]:
            return play_proposal(self.env_id, self.env_kwargs, proposal, self.space, specs,
                                 self.seed)

        return run_race(self.race(trial), play)

    def race(self, trial: optuna.trial.Trial) -> Race:
        """The race of ``trial`` as a generator: it yields ``(proposal, specs)``, the
        episodes each rung adds, and is sent their metrics rows (in ``specs`` order, as
        :func:`tuning.objective.play_proposal` plays them); it returns the objective's value
        or raises ``optuna.TrialPruned``. :meth:`__call__` plays it alone,
        :func:`tuning.workers.run_worker` several at once in one batch (``concurrent``)."""
        proposal = sample_proposal(trial, self.space)
        is_template = (proposal.form == self.reference.form
                       and proposal.curves == self.reference.curves)
        if is_template:
            trial.set_user_attr(IS_TEMPLATE_ATTR, True)
            trial.set_user_attr("train", self.template_summary)
        results: dict[str, list[float]] = {name: [] for name in self.template}
        specs: list[EpisodeSpec] = []
        rows: list[dict[str, Any]] = []
        record: list[dict[str, Any]] = []
        for k, new in enumerate(self.rungs):
            done = len(specs)
            if is_template:
                got = {name: v[done:done + len(new)] for name, v in self.template.items()}
            else:
                played = yield proposal, list(new)
                rows += played
                got = self.results(played)
            for name, values in got.items():
                results[name] += values
            specs += new
            rung = self.rung_record(results, [s.family for s in specs])
            record.append(rung)
            trial.set_user_attr(RACE_ATTR, record)
            trial.set_user_attr(EPISODES_ATTR, episode_keys(specs, self.seed))
            on = self.goes_on(trial, rung, k == len(self.rungs) - 1)
            if "goes_on" in rung:  # the decision, where the mode keeps it
                trial.set_user_attr(RACE_ATTR, record)
            if not on:
                self._finish(trial, rows)
                return self.stop(trial, rung)
        self._finish(trial, rows)
        return self.returned(record[-1])

    def stop(self, trial: optuna.trial.Trial, record: Mapping[str, Any]) -> Any:
        """End a trial the race stopped after ``record``'s rung: pruned (Optuna's
        intermediate values hold its rungs)."""
        raise optuna.TrialPruned(self.stopped(record))

    def _finish(self, trial: optuna.trial.Trial, rows: Sequence[Mapping[str, Any]]) -> None:
        if rows:
            trial.set_user_attr("train", train_summary(rows))


class MultiObjectiveRacing(RacingObjective):
    """Racing in multi-objective mode: the three paired objectives at every rung
    (:func:`paired_objectives`), the promotion rule :func:`promoted` against the points of
    the other trials at the rung (their :data:`RACE_ATTR`); a stopped trial completes
    with its values at that rung (:meth:`stop`).

    Args:
        (those of :class:`RacingObjective`, and)
        keep: fraction of the points at a rung that go on (``1 / racing.eta``).
        stop_dominated: a trial the template dominates stops (``racing.min_difference: 0``).
    """

    def __init__(self, env_id: str, env_kwargs: Mapping[str, Any], reference: Proposal,
                 space: SearchSpace, rungs: Sequence[Sequence[EpisodeSpec]], seed: int,
                 weights: ScoreConfig, template: Mapping[str, Any], keep: float,
                 stop_dominated: bool = True) -> None:
        if not 0.0 < keep <= 1.0:
            raise ValueError(f"keep: must be in (0, 1], got {keep}")
        self.keep = float(keep)
        self.stop_dominated = stop_dominated
        super().__init__(env_id, env_kwargs, reference, space, rungs, seed, weights, template)

    def template_results(self, template: Mapping[str, Any]) -> dict[str, list[float]]:
        return template_metrics(template)

    def results(self, rows: Sequence[Mapping[str, Any]]) -> dict[str, list[float]]:
        return episode_objectives(rows)

    def rung_record(self, results: Mapping[str, Sequence[float]],
                    families: Sequence[str]) -> dict[str, Any]:
        n = len(families)
        values, by_objective = paired_objectives(
            results, {k: v[:n] for k, v in self.template.items()}, families, self.weights)
        return {"episodes": n, "values": list(values), "families": by_objective}

    def goes_on(self, trial: optuna.trial.Trial, record: dict[str, Any], last: bool) -> bool:
        """The promotion rule (:func:`promoted`); its decision is kept in ``record``."""
        if last:
            return True
        n = record["episodes"]
        is_template = bool(trial.user_attrs.get(IS_TEMPLATE_ATTR))
        states = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING)
        others = []
        for t in trial.study.get_trials(deepcopy=False, states=states):
            if t.number == trial.number or t.user_attrs.get(IS_TEMPLATE_ATTR):
                continue
            v = rung_values(t, n)
            if v is not None:
                others.append(v)
        on, competing = promoted(record["values"], others, self.keep,
                                 template=not is_template,
                                 stop_dominated=self.stop_dominated)
        record["goes_on"], record["competitors"] = on, competing
        record["dominated_by_template"] = (self.stop_dominated and not is_template and dominates(
            (0.0,) * len(MULTI_OBJECTIVES), record["values"]))
        return on

    def stopped(self, record: Mapping[str, Any]) -> str:
        text = ", ".join(f"{name} {v:+.4f}" for name, v in zip(MULTI_OBJECTIVES,
                                                               record["values"]))
        why = ("dominated by the template" if record.get("dominated_by_template")
               else f"not among the best of {record['competitors']} at the rung")
        return f"paired differences {text} after {record['episodes']} episodes: {why}"

    def returned(self, record: Mapping[str, Any]) -> tuple[float, ...]:
        """The three objectives at ``record``'s rung; an undefined one (no finite episode)
        becomes a large value (``1e3``), as without racing."""
        return tuple(float(v) if math.isfinite(v) else 1e3 for v in record["values"])

    def stop(self, trial: optuna.trial.Trial, record: Mapping[str, Any]) -> tuple[float, ...]:
        """A stopped trial completes with its objectives at the rung where it stopped, that
        rung's episodes kept in :data:`STOPPED_ATTR` (module docstring: so that it fills
        NSGA-II's generation and can be a parent); :meth:`stopped` says why."""
        trial.set_user_attr(STOPPED_ATTR, int(record["episodes"]))
        trial.set_user_attr("race_stop", self.stopped(record))
        return self.returned(record)


def played_every_rung(trial: FrozenTrial) -> bool:
    """A multi-objective raced trial that is a result: complete with values and not stopped
    at a rung (:data:`STOPPED_ATTR`)."""
    return (trial.state == TrialState.COMPLETE and bool(trial.values)
            and trial.user_attrs.get(STOPPED_ATTR) is None)


class RaceNSGAIISampler(optuna.samplers.NSGAIISampler):
    """``NSGAIISampler`` whose children inherit conditional parameters as well.

    A parameter outside NSGA-II's relative search space (the intersection of the complete
    trials' parameters), asked for by a trial of generation 1 on, is copied from one of the
    generation's parents that has it with the same distribution: among those, the parent
    the child's earlier parameters of the same group (the name up to the first ``.``: one
    curve) were copied from, so a curve's parameters come from one parent; at random if
    several qualify. With the mutation probability ``1 / n`` (``n`` the parent's number of
    parameters, Optuna's default) or no such parent it is drawn at random, as before. The
    parameters of the relative search space are NSGA-II's (crossover and mutation).
    """

    @functools.wraps(optuna.samplers.NSGAIISampler.__init__)  # its options, its signature
    def __init__(self, *args: Any, **options: Any) -> None:
        super().__init__(*args, **options)
        seed = inspect.signature(super().__init__).bind(*args, **options).arguments.get("seed")
        self._inherit_rng = np.random.RandomState(seed)  # which parent, whether to mutate

    def reseed_rng(self) -> None:
        super().reseed_rng()
        self._inherit_rng.seed()

    def sample_independent(self, study: optuna.Study, trial: FrozenTrial, param_name: str,
                           param_distribution: Any) -> Any:
        generation = self.get_trial_generation(study, trial)
        if generation > 0 and param_name not in self.infer_relative_search_space(study, trial):
            parent = self._donor(study, trial, generation, param_name, param_distribution)
            if parent is not None and self._inherit_rng.rand() >= 1.0 / len(parent.params):
                return parent.params[param_name]
        return super().sample_independent(study, trial, param_name, param_distribution)

    def _donor(self, study: optuna.Study, trial: FrozenTrial, generation: int,
               param_name: str, distribution: Any) -> FrozenTrial | None:
        """The parent to copy ``param_name`` from, or None."""
        having = [p for p in self.get_parent_population(study, generation)
                  if param_name in p.params and p.distributions[param_name] == distribution]
        if not having:
            return None
        group = param_name.split(".")[0]
        siblings = {k: v for k, v in trial.params.items() if k.split(".")[0] == group}
        same = [p for p in having
                if all(p.params.get(k, object()) == v for k, v in siblings.items())]
        pool = same or having
        return pool[self._inherit_rng.randint(len(pool))]


class RaceElitism:
    """NSGA-II's elite selection for raced trials (``NSGAIISampler``'s
    ``elite_population_selection_strategy``; module docstring).

    Of the candidates (the complete trials of a generation and that generation's parents)
    keep ``population_size``: those that reached the highest rung first, then the next
    rung's, ...; within the trials whose last rung is the same (the same episodes), by
    non-dominated rank, then crowding distance, larger first (:func:`nsga2_order`, the
    promotion rule's order), then trial number.

    Args:
        population_size: parents kept (the sampler's ``population_size``).
    """

    def __init__(self, population_size: int) -> None:
        self.population_size = int(population_size)

    def __call__(self, study: optuna.Study, population: list[FrozenTrial]) -> list[FrozenTrial]:
        by_rung: dict[int, list[FrozenTrial]] = {}
        seen: set[int] = set()
        for t in population:
            if t.values is None or t.number in seen:
                continue
            seen.add(t.number)
            steps = reached(t)
            by_rung.setdefault(steps[-1] if steps else 0, []).append(t)
        elite: list[FrozenTrial] = []
        for n in sorted(by_rung, reverse=True):
            group = by_rung[n]
            order = nsga2_order([t.values for t in group])
            ranked = sorted(range(len(group)), key=lambda i: (order[i], group[i].number))
            elite += [group[i] for i in ranked[:self.population_size - len(elite)]]
            if len(elite) >= self.population_size:
                break
        return elite


def highest_rung(trial: FrozenTrial) -> tuple[int, float]:
    """``(episodes of the highest rung reached, value there)`` of a raced trial."""
    if not trial.intermediate_values:
        return 0, -math.inf
    step = max(trial.intermediate_values)
    value = trial.intermediate_values[step]
    return step, value if math.isfinite(value) else -math.inf
