"""What a trial measures: fixed curves run on reproducible batches of training scenarios.

A trial's proposal (curves and field form, :func:`tuning.search_space.sample_proposal`) is
held constant for whole episodes (:class:`~follow_env.evaluation.ConstantPolicy`: the
fixed-curve controller) on a native vector env built with the trial's curves as its template
(``d0``, taper and families included) and its form (:func:`play_proposal`). With racing (the
default) the episodes and the objective are those of :mod:`tuning.racing`: the same episodes
for every trial, the paired difference to the template. Without racing
(:class:`CurveObjective`) a trial plays ``episodes`` scenarios of every family of its batch, a
pure function of the trial's *batch index*: its slot (equal to its trial number in a fresh
study; a re-queued trial keeps the slot of the trial it replaces) modulo ``batches``
(``batches = 1``: every trial on the same scenarios; ``None``: a new batch each). Either way a
trial can be replayed exactly::

    specs = episode_specs(split, families, episodes, start=batch * episodes)

and the env seed (sensor noise) of each episode is ``seed + spec.seed``. The episodes are
interleaved by family and played in chunks; after every chunk the running score is reported to
Optuna (step = episodes played) so a pruner can stop a hopeless trial.

Single-objective score (maximised), from the docs/design.md §7 means over the trial's episodes::

    score = success_rate
            - w_tracking   * min(tracking_error_m / tracking_ref, 1)     tracking_ref [m]
            - w_jerk       * min(rms_jerk / jerk_ref, 1)                 jerk_ref [m/s^3]

With the defaults (``w_tracking = 0.06``, ``tracking_ref = 2 m``, ``w_jerk = 0.03``,
``jerk_ref = 20 m/s^3``) the two tie-breakers together weigh less than 0.09, less than one more
successful episode in a batch of up to 11 episodes, so success rate comes first, then tracking
error, then jerk.

Multi-objective mode minimises ``(collision_rate, tracking_error_m, rms_jerk)``; with racing
each of the three is the trial's paired, family-balanced difference to the template on the
episodes it played (:func:`episode_objectives` per episode, :mod:`tuning.racing`), without
racing the batch means (:func:`multi_objective_values`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Literal

import numpy as np
import optuna

from follow_env.config import choice, merge, require
from follow_env.controller.curves import GainCurves
from follow_env.evaluation import (
    ConstantPolicy,
    EpisodeSpec,
    episode_specs,
    run_episodes,
    summarize,
)
from tuning.search_space import Proposal, SearchSpace, sample_proposal

MULTI_OBJECTIVES = ("collision_rate", "tracking_error_m", "rms_jerk")
"""Minimised in multi-objective mode, in this order."""
SUMMARY_KEYS = ("episodes", "success_rate", "collision_rate", "tracking_error_m",
                "min_clearance_m", "seen_fraction", "path_efficiency", "rms_accel", "rms_jerk",
                "setpoint_jump", "oscillation_per_m", "return")
"""Metrics kept with each trial (user attribute ``"train"``) and in the validation table."""
SELECTION_START = 10**6
"""First training-seed index of the selection batch; trial batches stay below it."""
BATCH_ATTR = "slot"
"""User attribute: the batch index of a trial (see the module docstring)."""


@dataclass(frozen=True)
class ScoreConfig:
    """Weights of the single-objective score (formula in the module docstring).

    Attributes:
        w_tracking: weight of the tracking-error term.
        tracking_ref: tracking error at which that term saturates [m].
        w_jerk: weight of the RMS-jerk term.
        jerk_ref: RMS jerk at which that term saturates [m/s^3].
        aggregate: how the racing objective (:mod:`tuning.racing`) combines the families'
            mean paired differences: ``mean`` over families, or ``cvar``, the mean of the
            worst ``cvar_alpha`` fraction of them (:func:`tuning.racing.cvar`).
        cvar_alpha: that fraction, in (0, 1].
    """

    w_tracking: float = 0.06
    tracking_ref: float = 2.0
    w_jerk: float = 0.03
    jerk_ref: float = 20.0
    aggregate: Literal["mean", "cvar"] = "mean"
    cvar_alpha: float = 0.25

    RENAMED_KEYS: ClassVar[dict[str, str]] = {"w_smoothness": "w_jerk"}
    """Old key -> new key: ``w_smoothness`` weighed the RMS jerk, hence ``w_jerk``."""

    def __post_init__(self) -> None:
        for name in ("w_tracking", "w_jerk"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, name, f"must be >= 0, got {value}")
        for name in ("tracking_ref", "jerk_ref"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0.0, name, f"must be > 0, got {value}")
        choice(self.aggregate, "aggregate", ("mean", "cvar"))
        require(math.isfinite(self.cvar_alpha) and 0.0 < self.cvar_alpha <= 1.0, "cvar_alpha",
                f"must be in (0, 1] (the worst fraction of families), got {self.cvar_alpha}")


def _saturated(value: float, ref: float) -> float:
    """``min(value / ref, 1)``; a missing (NaN) value counts as saturated."""
    return 1.0 if not math.isfinite(value) else min(max(value, 0.0) / ref, 1.0)


def score(summary: Mapping[str, float], weights: ScoreConfig) -> float:
    """The single-objective score of a batch summary (see the module docstring)."""
    return (float(summary["success_rate"])
            - weights.w_tracking * _saturated(summary["tracking_error_m"], weights.tracking_ref)
            - weights.w_jerk * _saturated(summary["rms_jerk"], weights.jerk_ref))


def episode_scores(rows: Sequence[Mapping[str, Any]], weights: ScoreConfig) -> list[float]:
    """The score of each episode on its own (:func:`score` of a one-episode summary)."""
    return [score(summarize([row]), weights) for row in rows]


def multi_objective_values(summary: Mapping[str, float]) -> tuple[float, float, float]:
    """``(collision_rate, tracking_error_m, rms_jerk)``; a missing value becomes a large one."""
    return tuple(float(summary[k]) if math.isfinite(summary[k]) else 1e3
                 for k in MULTI_OBJECTIVES)  # type: ignore[return-value]


def episode_objectives(rows: Sequence[Mapping[str, Any]]) -> dict[str, list[float]]:
    """Each of :data:`MULTI_OBJECTIVES` per episode, in ``rows`` order: ``collision_rate`` is
    1.0 for an episode with a collision, else 0.0 (its mean is the batch's collision rate);
    ``tracking_error_m`` [m] and ``rms_jerk`` [m/s^3] as the episode's metrics (``nan`` for an
    episode without steps)."""
    return {"collision_rate": [float(r["collisions"] > 0) for r in rows],
            "tracking_error_m": [float(r["tracking_error_m"]) for r in rows],
            "rms_jerk": [float(r["rms_jerk"]) for r in rows]}


def interleave(specs: Sequence[EpisodeSpec]) -> list[EpisodeSpec]:
    """Round-robin the families, so every chunk of a trial mixes them."""
    by_family: dict[str, list[EpisodeSpec]] = {}
    for spec in specs:
        by_family.setdefault(spec.family, []).append(spec)
    out = []
    for i in range(max((len(v) for v in by_family.values()), default=0)):
        out += [v[i] for v in by_family.values() if i < len(v)]
    return out


def batch_specs(split: str, families: Sequence[str], episodes: int, batch: int,
                difficulty: float | None) -> list[EpisodeSpec]:
    """The scenarios of batch ``batch``: ``episodes`` per family, interleaved."""
    return interleave(episode_specs(split, families, episodes, start=batch * episodes,
                                    difficulty=difficulty))


def make_envs(env_id: str, env_kwargs: Mapping[str, Any], curves: GainCurves,
              active: Sequence[str] | None, num_envs: int) -> Any:
    """The native vector env of ``env_id`` (``num_envs`` sub-envs, slots refilled by
    :func:`~follow_env.evaluation.run_episodes`) whose action template is ``curves`` with
    ``active`` curves (``None``: the env's own choice, those of its DOFs)."""
    import gymnasium as gym

    import follow_env  # noqa: F401  (registers the ids)

    kwargs = dict(env_kwargs, curves=curves.to_dict())
    if active is not None:
        kwargs["active_curves"] = list(active)
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        autoreset_mode="Disabled", **kwargs)


MAX_BATCH = 128
"""Most sub-envs of one vector env: a batch of more episodes refills the slots."""


def env_kwargs_of(env_kwargs: Mapping[str, Any], form: str, template_form: str
                  ) -> dict[str, Any]:
    """``env_kwargs`` with the field's ``form`` (``controller.avoidance.form``) when it is not
    the template's (the template's run with ``env_kwargs`` exactly)."""
    if form == template_form:
        return dict(env_kwargs)
    return merge(dict(env_kwargs), {"controller": {"avoidance": {"form": form}}})


def play_proposal(env_id: str, env_kwargs: Mapping[str, Any], proposal: Proposal,
                  space: SearchSpace, specs: Sequence[EpisodeSpec], seed: int
                  ) -> list[dict[str, Any]]:
    """Metrics rows of a trial's curves and form on ``specs``, as one batch: a native vector
    env of up to :data:`MAX_BATCH` sub-envs built with the trial's curves as its template
    (``d0``, taper, families included) and its form, driven by the constant action that
    reproduces them exactly."""
    kwargs = env_kwargs_of(env_kwargs, proposal.form, space.template_form)
    return evaluate_curves(env_id, kwargs, proposal.curves, space.active, specs, seed,
                           num_envs=MAX_BATCH)


def play(envs: Any, action: np.ndarray, specs: Sequence[EpisodeSpec], seed: int,
         on_episode: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run the constant ``action`` on every spec, as batches on ``envs``; one metrics row per
    episode, in ``specs`` order (env seeds by :func:`~follow_env.evaluation.env_seed`)."""
    def report(index: int, row: dict[str, Any]) -> None:
        if on_episode is not None:
            on_episode(row)

    return run_episodes(envs, ConstantPolicy(action), specs, seed, on_episode=report)


def evaluate_curves(env_id: str, env_kwargs: Mapping[str, Any], curves: GainCurves,
                    active: Sequence[str], specs: Sequence[EpisodeSpec], seed: int,
                    on_episode: Callable[[dict[str, Any]], None] | None = None,
                    num_envs: int = 32) -> list[dict[str, Any]]:
    """Metrics rows of ``curves`` held fixed on ``specs`` (an env built with them as template,
    so the action reproduces them exactly), up to ``num_envs`` episodes at a time."""
    envs = make_envs(env_id, env_kwargs, curves, active, max(1, min(num_envs, len(specs))))
    try:
        return play(envs, curves.to_vector(active), specs, seed, on_episode)
    finally:
        envs.close()


def evaluate_job(job: tuple) -> list[dict[str, Any]]:
    """Picklable wrapper of :func:`evaluate_curves` for process pools.

    ``job = (env_id, env_kwargs, curves_mapping, active, [spec mappings], seed)``.
    """
    env_id, env_kwargs, curves, active, specs, seed = job
    return evaluate_curves(env_id, env_kwargs, GainCurves.from_dict(curves), active,
                           [EpisodeSpec(**s) for s in specs], seed, num_envs=MAX_BATCH)


def spec_dicts(specs: Sequence[EpisodeSpec]) -> list[dict[str, Any]]:
    """Specs as plain mappings (for process pools and result files)."""
    return [asdict(s) for s in specs]


def train_summary(rows: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """The :data:`SUMMARY_KEYS` of ``summarize(rows)`` plus the number of physics faults."""
    full = summarize(rows)
    out = {k: float(full[k]) for k in SUMMARY_KEYS if k in full}
    out["sim_faults"] = float(sum(1 for r in rows if r.get("sim_fault")))
    return out


class CurveObjective:
    """The Optuna objective without racing: a trial's curves -> score (or the three
    objectives) on its own batch, played in chunks with a report after each.

    Args:
        env_id, env_kwargs: the env; each trial's vector env is built with its curves as the
            template (``d0``, taper, families) and its form (:func:`play_proposal`), each
            chunk of its episodes played on it as one batch.
        space: the search space.
        split: scenario split of the batches (``train``).
        families: scenario families of a batch.
        episodes: episodes per family per trial.
        chunk: episodes between two intermediate reports (pruning points).
        difficulty: fixed family difficulty, or None (drawn per scenario from its seed).
        seed: offset of the env seeds.
        weights: score weights.
        multi_objective: return :data:`MULTI_OBJECTIVES` instead of the score (no pruning:
            Optuna cannot prune multi-objective trials).
        batches: distinct batches the trials cycle through; None = one per trial.
    """

    def __init__(self, env_id: str, env_kwargs: Mapping[str, Any], space: SearchSpace,
                 split: str, families: Sequence[str], episodes: int, chunk: int,
                 difficulty: float | None, seed: int, weights: ScoreConfig,
                 multi_objective: bool, batches: int | None = None) -> None:
        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs or {})
        self.space = space
        self.split = split
        self.families = tuple(families)
        self.episodes = episodes
        self.chunk = max(1, chunk)
        self.difficulty = difficulty
        self.seed = seed
        self.weights = weights
        self.multi_objective = multi_objective
        self.batches = batches

    def batch_of(self, trial: optuna.trial.Trial) -> int:
        """The trial's batch index: its slot (else its number), modulo ``batches``."""
        slot = int(trial.user_attrs.get(BATCH_ATTR, trial.number))
        return slot % self.batches if self.batches else slot

    def __call__(self, trial: optuna.trial.Trial) -> float | tuple[float, float, float]:
        proposal = sample_proposal(trial, self.space)
        specs = batch_specs(self.split, self.families, self.episodes, self.batch_of(trial),
                            self.difficulty)
        kwargs = env_kwargs_of(self.env_kwargs, proposal.form, self.space.template_form)
        envs = make_envs(self.env_id, kwargs, proposal.curves, self.space.active,
                         min(self.chunk, len(specs)))
        action = self.space.action(proposal.curves)
        rows: list[dict[str, Any]] = []
        try:
            for start in range(0, len(specs), self.chunk):
                part = specs[start:start + self.chunk]
                if len(part) < envs.num_envs:  # a short last chunk: no idle sub-envs
                    envs.close()
                    envs = make_envs(self.env_id, kwargs, proposal.curves, self.space.active,
                                     len(part))
                rows += play(envs, action, part, self.seed)
                summary = train_summary(rows)
                if self.multi_objective:
                    continue
                value = score(summary, self.weights)
                trial.report(value, step=len(rows))
                if len(rows) < len(specs) and trial.should_prune():
                    trial.set_user_attr("train", summary)
                    raise optuna.TrialPruned(f"score {value:.4f} after {len(rows)} episodes")
        finally:
            envs.close()
        summary = train_summary(rows)
        value = score(summary, self.weights)
        trial.set_user_attr("train", summary)
        trial.set_user_attr("score", value)
        if self.multi_objective:
            return multi_objective_values(summary)
        return value
