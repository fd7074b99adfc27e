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
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna
from optuna.pruners import BasePruner
from optuna.trial import FrozenTrial, TrialState

from follow_env.config import ConfigError, require, to_mapping
from follow_env.evaluation import EpisodeSpec, env_seed, episode_specs
from tuning.objective import (
    ScoreConfig,
    episode_scores,
    interleave,
    play_proposal,
    train_summary,
)
from tuning.search_space import Proposal, SearchSpace, sample_proposal

TEMPLATE_ATTR = "racing_template"
"""Study user attribute: the template curves' per-episode scores on every racing episode."""
RACE_ATTR = "race"
"""Trial user attribute: per rung the episodes played, the value and the per-family means."""
EPISODES_ATTR = "race_episodes"
"""Trial user attribute: ``[family, scenario seed, env seed]`` of every episode played, in
play order (rung ``k``'s are the first ``F r_k``)."""
IS_TEMPLATE_ATTR = "is_template"
"""Trial user attribute: the trial's curves and form are the template's (its results are the
cached ones; the pruner counts the template once, not twice)."""


@dataclass(frozen=True)
class RacingConfig:
    """Successive halving over episodes (module docstring).

    Attributes:
        enabled: race the trials (single-objective mode); False = every trial plays its
            ``episodes`` in chunks, scored on its own (the median pruner's mode).
        min_episodes: episodes per family of rung 0.
        eta: each rung plays ``eta`` times the episodes of the one before (the last is
            ``episodes``) and keeps the best ``1 / eta`` of the trials that reached it.
        min_difference: a trial whose paired difference to the template is below this at
            a rung stops there (0 = not worse than the template); None = by rank only.
    """

    enabled: bool = True
    min_episodes: int = 1
    eta: int = 2
    min_difference: float | None = 0.0

    def __post_init__(self) -> None:
        require(isinstance(self.min_episodes, int) and self.min_episodes >= 1,
                "racing.min_episodes", f"must be an integer >= 1, got {self.min_episodes!r}")
        require(isinstance(self.eta, int) and self.eta >= 2, "racing.eta",
                f"must be an integer >= 2, got {self.eta!r}")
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
            "summary": train_summary(rows)}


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
        self.template_scores = [float(v) for v in template["score"]]
        self.template_summary = dict(template.get("summary") or {})

    def __call__(self, trial: optuna.trial.Trial) -> float:
        proposal = sample_proposal(trial, self.space)
        is_template = (proposal.form == self.reference.form
                       and proposal.curves == self.reference.curves)
        if is_template:
            trial.set_user_attr(IS_TEMPLATE_ATTR, True)
            trial.set_user_attr("train", self.template_summary)
        scores: list[float] = []
        specs: list[EpisodeSpec] = []
        rows: list[dict[str, Any]] = []
        record: list[dict[str, Any]] = []
        value = math.nan
        for k, new in enumerate(self.rungs):
            if is_template:
                got = self.template_scores[len(scores):len(scores) + len(new)]
            else:
                played = play_proposal(self.env_id, self.env_kwargs, proposal, self.space,
                                       new, self.seed)
                rows += played
                got = episode_scores(played, self.weights)
            scores += got
            specs += new
            n = len(scores)
            value, by_family = paired_value(scores, self.template_scores[:n],
                                            [s.family for s in specs], self.weights)
            record.append({"episodes": n, "value": value, "families": by_family})
            trial.set_user_attr(RACE_ATTR, record)
            trial.set_user_attr(EPISODES_ATTR, episode_keys(specs, self.seed))
            trial.report(value, step=n)
            if k < len(self.rungs) - 1 and trial.should_prune():
                self._finish(trial, rows)
                raise optuna.TrialPruned(f"paired difference {value:+.4f} after {n} episodes")
        self._finish(trial, rows)
        return value

    def _finish(self, trial: optuna.trial.Trial, rows: Sequence[Mapping[str, Any]]) -> None:
        if rows:
            trial.set_user_attr("train", train_summary(rows))


def highest_rung(trial: FrozenTrial) -> tuple[int, float]:
    """``(episodes of the highest rung reached, value there)`` of a raced trial."""
    if not trial.intermediate_values:
        return 0, -math.inf
    step = max(trial.intermediate_values)
    value = trial.intermediate_values[step]
    return step, value if math.isfinite(value) else -math.inf
