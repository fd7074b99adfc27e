"""What a tuning run leaves behind: best curves, summary, validation and test tables, figures.

Files in the output folder:

=========================  ===========================================================
file                        content
=========================  ===========================================================
``best_curves.yaml``        the chosen curves (``GainCurves.from_yaml``; env kwarg
                            ``curves=PATH``; the evaluator's curve file)
``best_env.yaml``           with a space that searches the field form (``large``): the
                            env settings of those curves, ``env_kwargs: {controller:
                            {avoidance: {form: ...}}}`` (``follow-eval --config PATH``);
                            the form is a controller setting, not part of a curve file
``summary.json``            study, trial counts by state, timing (trials/min), racing
                            (rungs, trials per rung), best trial (parameters, action,
                            training metrics), selection, guard, Pareto front
                            (multi-objective; with racing each member re-scored on
                            the fresh batch), validation and test summaries, files
``validation.csv``          the table: metric, default, tuned, change, standard errors
``validation.json``         both summaries, the episode specs and env seeds, every episode,
                            the counts of failure causes per label (``failures``; also in
                            ``summary.json`` and printed under the table) and the paired
                            differences per family (``paired``)
``test.csv``, ``test.json`` the same on the test split (``test.episodes > 0``), with the
                            privileged reference driver's episodes (``ceiling``: what
                            each family allows) and, in ``summary.json``, per family the
                            success left below it and the family that blocks most
``plots/*.png``             optimisation history, parameter importances, best vs default
                            ``k(d)`` curves, Pareto front (multi-objective)
=========================  ===========================================================

The best curves are chosen by :func:`select`: the best trials (with racing: by the highest
rung reached, then the value there; multi-objective racing: the whole Pareto front,
:func:`race_front`) and the template curves are re-played on one fresh batch of training
scenarios, the best paired difference to the template there is chosen,
and it ships only if it beats the template there, paired by episode (:func:`template_guard`:
significantly more successes by McNemar's test, or as many and a better score on the other
terms); otherwise ``best_curves.yaml`` holds the template curves and one line says so. The
validation (and the test split) then compare the result with the template (default)
curves -- never searched on -- with identical scenarios and env seeds for both: a metric
table, the failure causes, and per family and overall the paired score and success
differences with 95 % intervals (:func:`paired_rows`).

In multi-objective racing the fresh batch also re-scores every front member on each
objective (:func:`rescore_front`): its paired, family-balanced difference to the template
there, the paired 95 % interval (McNemar's p for the collision rate), whether the whole
interval lies below 0 (it beats the template on that objective) and whether it stays
non-dominated among the re-scored members and the template; ``summary.json``
(``pareto_front``) and the printed front table hold them.
"""

from __future__ import annotations

import csv
import math
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

from follow_env.baselines import ReferenceController
from follow_env.config import merge
from follow_env.controller.curves import CURVE_NAMES, GainCurves
from follow_env.evaluation import EpisodeSpec, env_seed, episode_specs, summarize
from follow_env.failure import CAUSES, count_causes
from tuning.cli import write_json
from tuning.objective import (
    MAX_BATCH,
    MULTI_OBJECTIVES,
    SUMMARY_KEYS,
    env_kwargs_of,
    episode_objectives,
    episode_scores,
    evaluate_curves,
    evaluate_job,
    score,
    spec_dicts,
)
from tuning.paired import PairedDifference, paired_difference
from tuning.racing import (
    IS_TEMPLATE_ATTR,
    dominates,
    highest_rung,
    paired_objectives,
    paired_value,
    pareto_front,
    played_every_rung,
    reached,
)
from tuning.search_space import ACTION_ATTR, Proposal
from tuning.storage import redact, warn

TABLE_METRICS: tuple[tuple[str, str], ...] = (
    ("score", "higher"),
    ("success_rate", "higher"),
    ("collision_rate", "lower"),
    ("tracking_error_m", "lower"),
    ("min_clearance_m", "higher"),
    ("seen_fraction", "higher"),
    ("path_efficiency", "closer to 1"),
    ("rms_accel", "lower"),
    ("rms_jerk", "lower"),
    ("setpoint_jump", "lower"),
    ("oscillation_per_m", "lower"),
)
"""Rows of the validation table and which direction is better."""
CEILING = "ceiling"
"""Label of the privileged reference driver in a final comparison (its ``ceiling`` key)."""


# ------------------------------------------------------------------ selection
def race_front(trials: Sequence[FrozenTrial]) -> list[FrozenTrial]:
    """The Pareto front of multi-objective racing: trials that played every rung
    (:func:`tuning.racing.played_every_rung`; a stopped trial is complete with the values of
    a shorter rung and is never a member) other than the template's own, dominated neither
    by another of them nor by the template, whose values are the paired differences to it
    (the point 0); by collision rate, then tracking error, then jerk."""

    done = [t for t in trials if played_every_rung(t)
            and not t.user_attrs.get(IS_TEMPLATE_ATTR)]
    zero = (0.0,) * len(MULTI_OBJECTIVES)
    front = [t for t in done if not dominates(zero, t.values)
             and not any(dominates(o.values, t.values) for o in done)]
    return sorted(front, key=lambda t: (tuple(t.values), t.number))


def counts(trials: Sequence[FrozenTrial]) -> dict[str, int]:
    """Number of trials per state name (lower case)."""
    out = {s.name.lower(): 0 for s in TrialState}
    for t in trials:
        out[t.state.name.lower()] += 1
    return out


# ---------------------------------------------------------------- validation
def validation_specs(cfg: Any) -> list[EpisodeSpec]:
    """The validation scenarios (same for both controllers)."""
    v = cfg.validation
    return episode_specs(v.split, v.families or cfg.families, v.episodes, start=0,
                         difficulty=v.difficulty)


def play_many(cfg: Any, labelled: Mapping[str, Proposal], space: Any,
              specs: Sequence[EpisodeSpec], desc: str, progress: bool,
              drivers: Mapping[str, Mapping[str, Any]] | None = None
              ) -> dict[str, list[dict[str, Any]]]:
    """Episode rows of every labelled proposal (curves and form) on the same ``specs`` and
    env seeds; ``drivers`` maps a label to env kwargs merged over that proposal's (e.g.
    ``{"driver": "reference"}``: the privileged driver plays instead of the controller).

    With ``cfg.workers > 1`` the episodes are spread over that many ``spawn`` processes.
    """
    from tqdm import tqdm

    kwargs = {label: merge(env_kwargs_of(cfg.env_kwargs, p.form, space.template_form),
                           (drivers or {}).get(label))
              for label, p in labelled.items()}
    bar = tqdm(total=len(labelled) * len(specs), desc=desc, unit="episode",
               disable=not progress, dynamic_ncols=True)
    try:
        if cfg.workers <= 1:
            return {label: evaluate_curves(
                        cfg.env_id, kwargs[label], p.curves, space.active, specs, cfg.seed,
                        on_episode=lambda _row: bar.update(), num_envs=MAX_BATCH)
                    for label, p in labelled.items()}
        return _play_parallel(cfg, labelled, kwargs, space, specs, bar)
    finally:
        bar.close()


def _play_parallel(cfg: Any, labelled: Mapping[str, Proposal],
                   kwargs: Mapping[str, Mapping[str, Any]], space: Any,
                   specs: Sequence[EpisodeSpec], bar: Any) -> dict[str, list[dict]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    parts = max(1, math.ceil(cfg.workers / len(labelled)))
    chunks = [list(c) for c in np.array_split(np.arange(len(specs)), parts) if len(c)]
    jobs, keys = [], []
    for label, p in labelled.items():
        for chunk in chunks:
            jobs.append((cfg.env_id, kwargs[label], p.curves.to_dict(), list(space.active),
                         spec_dicts([specs[i] for i in chunk]), cfg.seed))
            keys.append(label)
    out: dict[str, list[dict]] = {label: [] for label in labelled}
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=cfg.workers, mp_context=ctx) as pool:
        for label, rows in zip(keys, pool.map(evaluate_job, jobs)):
            out[label] += rows
            bar.update(len(rows))
    return out


# ------------------------------------------------------------------- ceiling
def ceiling_rows(episodes: Mapping[str, Sequence[Mapping[str, Any]]]
                 ) -> list[dict[str, Any]]:
    """Per family and overall, on the same episodes: the success rates of the template
    (``default``), the result (``tuned``) and the privileged reference driver (``ceiling``:
    what the family allows, :class:`follow_env.baselines.ReferenceController`), the success
    ``left`` below the ceiling (``ceiling - tuned``), the share of the template's gap the
    result ``closed`` (``(tuned - default) / (ceiling - default)``; None where the template
    is at the ceiling already) and the result's failure causes (docs/design.md §7.1)."""
    default, tuned, top = episodes["default"], episodes["tuned"], episodes[CEILING]
    families = list(dict.fromkeys(r["family"] for r in default))
    rows = []
    for family in [*families, "overall"]:
        idx = [i for i, r in enumerate(default) if family in ("overall", r["family"])]
        a, b, c = (float(np.mean([rows_[i]["success"] for i in idx]))
                   for rows_ in (default, tuned, top))
        causes = count_causes(tuned[i].get("failure") for i in idx)
        rows.append({"family": family, "episodes": len(idx), "default": a, "tuned": b,
                     "ceiling": c, "left": c - b,
                     "closed": (b - a) / (c - a) if c - a > 1e-12 else None,
                     "failures": {k: n for k, n in causes.items() if n and k != "none"}})
    return rows


def blocking_families(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The :func:`ceiling_rows` rows of the families with the most success left below their
    ceiling (several when they leave equal success), in table order; empty when the result
    reaches every family's ceiling."""
    left = [r for r in rows if r["family"] != "overall" and r["left"] > 1e-12]
    most = max((r["left"] for r in left), default=0.0)
    return [r for r in left if r["left"] >= most - 1e-12]


def format_ceiling(rows: Sequence[Mapping[str, Any]]) -> str:
    """:func:`ceiling_rows` as fixed-width text, with a line naming each blocking family."""
    lines = [f"{'success':<16}{'episodes':>9}{'default':>9}{'tuned':>9}{'ceiling':>9}"
             f"{'left':>8}{'closed':>8}   failures of the tuned curves"]
    for r in rows:
        closed = "-" if r["closed"] is None else f"{100 * r['closed']:.0f} %"
        causes = ", ".join(f"{k} {n}" for k, n in r["failures"].items()) or "-"
        lines.append(f"{r['family']:<16}{r['episodes']:>9}{r['default']:>9.3f}"
                     f"{r['tuned']:>9.3f}{r['ceiling']:>9.3f}{r['left']:>8.3f}{closed:>8}"
                     f"   {causes}")
    blocks = blocking_families(rows)
    if not blocks:
        lines.append("blocks: none (the tuned curves reach the ceiling in every family)")
    for block in blocks:
        causes = ", ".join(f"{n} {k}" for k, n in block["failures"].items())
        lines.append(f"blocks most: {block['family']} (tuned {block['tuned']:.3f}, ceiling "
                     f"{block['ceiling']:.3f}, {block['left']:.3f} left"
                     + (f"; failures: {causes})" if causes else ")"))
    return "\n".join(lines)


# ----------------------------------------------------------------- selection
def candidates(study: optuna.Study, multi_objective: bool, k: int,
               racing: bool = False, floor: float | None = None) -> list[FrozenTrial]:
    """The ``k`` best trials: with racing, complete or pruned trials other than the template
    itself by the highest rung reached, then the value there
    (:func:`tuning.racing.highest_rung`), leaving out those whose value there is below
    ``floor`` (``racing.min_difference``: a trial that finished its race behind the template
    is no candidate); else complete trials by score; multi-objective: the first ``k`` of the
    Pareto front by collision rate, then tracking error, then jerk; multi-objective racing:
    the whole :func:`race_front`."""

    trials = study.get_trials(deepcopy=False)
    if multi_objective and racing:
        return race_front(trials)
    if multi_objective:
        return pareto_front(trials)[:k]
    if racing:
        raced = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)
                 and t.intermediate_values and not t.user_attrs.get(IS_TEMPLATE_ATTR)]
        if floor is not None:
            behind = [t for t in raced if highest_rung(t)[1] < floor]
            raced = [t for t in raced if highest_rung(t)[1] >= floor]
            if behind and not raced:
                return []
        order = sorted(raced, key=lambda t: (-highest_rung(t)[0], -highest_rung(t)[1],
                                             t.number))
        if order:
            return order[:k]
        # no raced trial but the template itself (or none reported): by value, as without
    done = [t for t in trials if t.state == TrialState.COMPLETE and t.value is not None]
    return sorted(done, key=lambda t: (-t.value, t.number))[:k]


def selection_specs(cfg: Any) -> list[EpisodeSpec]:
    """Training scenarios no trial batch uses (indices from ``SELECTION_START`` on)."""
    from tuning.objective import SELECTION_START

    return episode_specs(cfg.split, cfg.families, cfg.selection.episodes,
                         start=SELECTION_START, difficulty=cfg.difficulty)


TEMPLATE = "template"
"""Label of the template curves among the selection candidates."""


def template_guard(template: Sequence[Mapping[str, Any]], chosen: Sequence[Mapping[str, Any]],
                   weights: Any, confidence: float = 0.95) -> dict[str, Any]:
    """Does the chosen trial beat the template curves on the same episodes?

    Paired by episode (:mod:`tuning.paired`), the chosen curves ship when

    * their success is above the template's (McNemar's test rejects "no difference" and the
      interval lies above 0) and their score difference is positive, or
    * they succeed in at least as many episodes (the difference is not significant either
      way), their mean score difference is positive and, on the episodes where both
      succeeded or both failed, the paired bootstrap interval of the score difference
      (tracking and jerk there) lies above 0;

    otherwise the template is the result (fewer successes are never bought with better
    tracking). Success is tested by McNemar's exact test, not by a
    bootstrap of 0/1 data alone: a few discordant episodes all one way put such an interval
    above 0 while the exact test does not reject.

    Returns:
        ``{"ships": bool, "episodes": n, "confidence": level, "success", "score",
        "score_concordant"}``, the last three :class:`~tuning.paired.PairedDifference` fields.
    """
    a, b = episode_scores(template, weights), episode_scores(chosen, weights)
    won = [r["success"] for r in template], [r["success"] for r in chosen]
    success = paired_difference(*won, "success", confidence)
    score_diff = paired_difference(a, b, "score", confidence)
    same = [i for i, (x, y) in enumerate(zip(*won)) if x == y]
    concordant = paired_difference([a[i] for i in same], [b[i] for i in same], "score",
                                   confidence)
    if success.above_zero:
        ships = score_diff.mean > 0.0
    else:
        ships = (not success.significant and success.mean >= 0.0 and score_diff.mean > 0.0
                 and concordant.above_zero)
    return {"ships": ships, "episodes": len(chosen), "confidence": confidence,
            "success": asdict(success), "score": asdict(score_diff),
            "score_concordant": asdict(concordant)}


def select(cfg: Any, space: Any, study: optuna.Study, base: GainCurves
           ) -> tuple[FrozenTrial | None, list[dict], dict[str, Any] | None]:
    """Re-play the best trials and the template curves on a fresh batch of training
    scenarios; return the winner, the re-scoring records and the template guard
    (:func:`template_guard`).

    The candidates (:func:`candidates`) and the template are played on one common batch of
    ``selection.episodes`` per family that no trial played (never the validation split);
    the best paired, family-balanced difference to the template there
    (:func:`tuning.racing.paired_value`, the racing objective) wins, and the guard says
    whether it beats the template there, paired by episode. With racing, a trial whose
    paired difference at the highest rung it reached is below ``racing.min_difference`` is
    no candidate, and when every raced trial is, the template ships without a replay (the
    guard's ``behind`` names the leader). With ``selection.episodes = 0`` the best trial is
    taken as it is, unguarded.
    """

    # guarded (selection.episodes > 0): a trial that finished its race behind the template
    # is no candidate
    floor = (cfg.racing.min_difference if cfg.racing_active and cfg.selection.episodes > 0
             else None)
    found = candidates(study, cfg.multi_objective, max(cfg.selection.candidates, 1),
                       racing=cfg.racing_active, floor=floor)
    if not found and floor is not None and not cfg.multi_objective:
        leader = candidates(study, False, 1, racing=True)
        if leader:  # every raced trial finished behind the template: it ships
            episodes, value = highest_rung(leader[0])
            return leader[0], [], {"ships": False, "episodes": 0, "behind": {
                "trial": leader[0].number, "episodes": episodes, "value": value}}
    if not found or cfg.selection.episodes == 0:
        return (found[0] if found else None), [], None
    specs = selection_specs(cfg)
    labelled = {TEMPLATE: Proposal(base, space.template_form)} | {
        str(t.number): space.proposal(t.params) for t in found}
    rows = play_many(cfg, labelled, space, specs, "selection", cfg.progress)
    template_scores = episode_scores(rows[TEMPLATE], cfg.objective)
    families = [s.family for s in specs]
    records = []
    for t in found:
        summary = summarize(rows[str(t.number)])
        value, by_family = paired_value(episode_scores(rows[str(t.number)], cfg.objective),
                                        template_scores, families, cfg.objective)
        records.append({"trial": t.number, "values": t.values, "state": t.state.name,
                        "selection_difference": value, "selection_families": by_family,
                        "selection_score": score(summary, cfg.objective),
                        "selection": {k: summary[k] for k in SUMMARY_KEYS if k in summary}})
    if cfg.multi_objective and cfg.racing_active:
        rescore_front(records, rows, families, cfg.objective)
    best = max(records, key=lambda r: (r["selection_difference"], -r["trial"]))
    chosen = next(t for t in found if t.number == best["trial"])
    guard = template_guard(rows[TEMPLATE], rows[str(chosen.number)], cfg.objective)
    guard["template_score"] = score(summarize(rows[TEMPLATE]), cfg.objective)
    return chosen, records, guard


def rescore_front(records: list[dict[str, Any]], rows: Mapping[str, Sequence[Mapping]],
                  families: Sequence[str], weights: Any, confidence: float = 0.95) -> None:
    """Add to each front member's selection record its objectives on the fresh batch.

    Per member (``records``: :func:`select`'s, rows by trial number and :data:`TEMPLATE`):
    ``fresh`` the three paired, family-balanced differences to the template
    (:func:`tuning.racing.paired_objectives`, the racing objectives); ``paired`` per
    objective the paired difference with its ``confidence`` interval
    (:func:`tuning.paired.paired_difference` over the episodes; the batch has equal
    episodes per family, so its mean is the family-balanced one when no value is missing);
    ``beats_template`` per objective, the whole interval below 0 (for the collision rate
    McNemar's test rejecting as well); ``non_dominated``: no other member and not the
    template dominates its ``fresh`` values.
    """

    base = episode_objectives(rows[TEMPLATE])
    for r in records:
        mine = episode_objectives(rows[str(r["trial"])])
        values, _ = paired_objectives(mine, base, families, weights)
        paired = {name: paired_difference(base[name], mine[name], name, confidence)
                  for name in MULTI_OBJECTIVES}
        r["fresh"] = list(values)
        r["paired"] = {name: asdict(d) for name, d in paired.items()}
        r["beats_template"] = {name: d.below_zero for name, d in paired.items()}
    zero = (0.0,) * len(MULTI_OBJECTIVES)
    for r in records:
        r["non_dominated"] = not dominates(zero, r["fresh"]) and not any(
            dominates(o["fresh"], r["fresh"]) for o in records if o is not r)


def format_front(records: Sequence[Mapping[str, Any]], race_episodes: int,
                 fresh_episodes: int) -> str:
    """The re-scored Pareto front (:func:`rescore_front`) as fixed-width text: the racing
    values, then per objective the fresh batch's paired difference and interval, then
    whether the member stays non-dominated there."""
    widths = (36, 28, 28)
    lines = [f"Pareto front: {len(records)} trials, member - template on the {race_episodes} "
             f"racing episodes and on {fresh_episodes} fresh training episodes (mean [95 % "
             "interval]; * = the whole interval below 0: beats the template)",
             f"{'':<7}{'racing episodes':<30}| fresh training episodes",
             f"{'trial':<7}{'collision':>10}{'track [m]':>10}{'jerk':>10} | "
             + "".join(f"{h:<{w}}" for h, w in zip(
                 ("collision", "tracking [m]", "jerk [m/s^3]"), widths))
             + "non-dominated"]
    for r in records:
        race = "".join(f"{v:>+10.4f}" for v in r["values"])
        fresh = ""
        for name, w in zip(MULTI_OBJECTIVES, widths):
            d = PairedDifference(**r["paired"][name])
            cell = d.text(digits=3) + (" *" if r["beats_template"][name] else "")
            fresh += f"{cell:<{w - 1}} "  # a long p-value still leaves a space
        lines.append(f"#{r['trial']:<6}{race} | {fresh}"
                     + ("yes" if r["non_dominated"] else "no"))
    return "\n".join(lines)


def paired_rows(default: Sequence[Mapping[str, Any]], tuned: Sequence[Mapping[str, Any]],
                weights: Any, confidence: float = 0.95) -> list[dict[str, Any]]:
    """Per family and overall: the paired score and success differences (tuned - default)
    with their intervals (:func:`tuning.paired.paired_difference`, McNemar's p for success).

    Rows ``{"family", "episodes", "score", "success"}`` (the last two as dicts of
    :class:`~tuning.paired.PairedDifference`); the ``overall`` row pools every episode
    (equal episodes per family: the family-balanced mean).
    """
    a, b = episode_scores(default, weights), episode_scores(tuned, weights)
    families = list(dict.fromkeys(r["family"] for r in default))
    out = []
    for family in [*families, "overall"]:
        idx = [i for i, r in enumerate(default) if family in ("overall", r["family"])]
        out.append({
            "family": family, "episodes": len(idx),
            "score": asdict(paired_difference([a[i] for i in idx], [b[i] for i in idx],
                                              "score", confidence)),
            "success": asdict(paired_difference([default[i]["success"] for i in idx],
                                                [tuned[i]["success"] for i in idx],
                                                "success", confidence))})
    return out


def format_paired(rows: Sequence[Mapping[str, Any]]) -> str:
    """:func:`paired_rows` as fixed-width text."""
    lines = [f"{'tuned - default':<16}{'episodes':>9}   {'score [95 % interval]':<30}"
             "success [95 % interval] McNemar p"]
    for r in rows:
        lines.append(f"{r['family']:<16}{r['episodes']:>9}   {_diff_text(r['score']):<30}"
                     f"{_diff_text(r['success'])}")
    return "\n".join([*lines, paired_verdict(rows)])


def paired_verdict(rows: Sequence[Mapping[str, Any]]) -> str:
    """One line on :func:`paired_rows`' success differences: overall, whether its 95 %
    interval lies above 0, below 0 or across it, and the families whose whole interval lies
    below 0 (worse by more than their interval), else the worst family."""
    overall = next(r["success"] for r in rows if r["family"] == "overall")
    families = [r for r in rows if r["family"] != "overall"]
    if overall["low"] > 0.0:
        head = "the tuned curves succeed more often"
    elif overall["high"] < 0.0:
        head = "the tuned curves succeed less often"
    else:
        head = "no success difference at 95 %"
    text = f"{head}: {_diff_text(overall)} overall"
    worse = [r for r in families if r["success"]["high"] < 0.0]
    if worse:
        return text + "; worse beyond the interval in " + ", ".join(
            f"{r['family']} {_diff_text(r['success'])}" for r in worse)
    if not families:
        return text
    worst = min(families, key=lambda r: r["success"]["mean"])
    return (text + "; no family worse beyond its interval (the lowest: "
            f"{worst['family']} {_diff_text(worst['success'])})")


def table(summaries: Mapping[str, Mapping[str, float]]) -> list[dict[str, Any]]:
    """Rows ``{metric, better, default, tuned, change, default_se, tuned_se}``."""
    rows = []
    for metric, better in TABLE_METRICS:
        a = summaries["default"].get(metric, math.nan)
        b = summaries["tuned"].get(metric, math.nan)
        rows.append({"metric": metric, "better": better, "default": a, "tuned": b,
                     "change": b - a,
                     "default_se": summaries["default"].get(f"{metric}_se", math.nan),
                     "tuned_se": summaries["tuned"].get(f"{metric}_se", math.nan)})
    return rows


def winner(row: Mapping[str, Any], tol: float = 1e-9) -> str:
    """``"tuned"``, ``"default"`` or ``"="`` for one table row."""
    a, b = row["default"], row["tuned"]
    if not (math.isfinite(a) and math.isfinite(b)):
        return "-"
    if row["better"] == "closer to 1":
        a, b = -abs(a - 1.0), -abs(b - 1.0)
    elif row["better"] == "lower":
        a, b = -a, -b
    if abs(a - b) <= tol * max(1.0, abs(a)):
        return "="
    return "tuned" if b > a else "default"


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The validation table as fixed-width text."""
    lines = [f"{'metric':<20}{'default':>10}{'tuned':>10}{'change':>10}   "
             f"{'better if':<13}winner"]
    for r in rows:
        change = r["change"] if abs(r["change"]) >= 5e-4 else 0.0  # no "-0.000"
        lines.append(f"{r['metric']:<20}{r['default']:>10.3f}{r['tuned']:>10.3f}"
                     f"{change:>+10.3f}   {r['better']:<13}{winner(r)}")
    return "\n".join(lines)


def failure_counts(episodes: Mapping[str, Sequence[Mapping[str, Any]]]
                   ) -> dict[str, dict[str, int]]:
    """label -> cause -> validation episodes with that failure cause (docs/design.md §7;
    every cause of :data:`follow_env.failure.CAUSES`, zeros included)."""
    return {label: count_causes(r.get("failure") for r in rows)
            for label, rows in episodes.items()}


def format_failures(counts: Mapping[str, Mapping[str, int]]) -> str:
    """The failure causes of the validation episodes as fixed-width text: one line per cause
    that occurred, episodes of each label."""
    labels = list(counts)
    used = [c for c in CAUSES if any(counts[label][c] for label in labels)]
    lines = [f"{'failure cause':<20}" + "".join(f"{label:>10}" for label in labels)]
    lines += [f"{c:<20}" + "".join(f"{counts[label][c]:>10d}" for label in labels)
              for c in used]
    return "\n".join(lines)


def _summaries(rows: Mapping[str, list[dict]], weights: Any) -> dict[str, dict[str, float]]:
    out = {}
    for label, episode_rows in rows.items():
        s = summarize(episode_rows)
        s["score"] = score(s, weights)
        s["score_se"] = math.nan
        out[label] = s
    return out


# --------------------------------------------------------------------- files
def write_best_curves(path: Path, curves: GainCurves, header: str) -> None:
    """The curve file, with a comment header naming the study and trial."""
    text = "".join(f"# {line}\n" for line in header.splitlines()) + curves.to_yaml()
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def write_validation(out: Path, split: str, rows: Sequence[Mapping[str, Any]],
                     episodes: Mapping[str, list[dict]], specs: Sequence[EpisodeSpec],
                     seed: int, summaries: Mapping[str, Any],
                     failures: Mapping[str, Mapping[str, int]] | None = None,
                     paired: Sequence[Mapping[str, Any]] | None = None,
                     name: str = "validation") -> None:
    """``NAME.csv`` (the table) and ``NAME.json`` (everything, with the counts of failure
    causes per label, :func:`failure_counts`, and the paired differences per family,
    :func:`paired_rows`); ``name`` is ``validation`` or ``test``."""
    with open(out / f"{name}.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    write_json(out / f"{name}.json", {
        "split": split,
        "specs": [dict(s, env_seed=env_seed(spec, seed))
                  for s, spec in zip(spec_dicts(specs), specs)],
        "summary": summaries,
        "table": list(rows),
        "failures": dict(failures) if failures is not None else failure_counts(episodes),
        "paired": list(paired or []),
        "episodes": episodes,
    })


# -------------------------------------------------------------------- figures
def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_history(study: optuna.Study, path: Path, multi_objective: bool,
                 racing: bool = False) -> None:
    """Value of every trial and the best so far (single objective), or each objective."""
    plt = _pyplot()
    trials = study.get_trials(deepcopy=False)
    done = [t for t in trials if t.state == TrialState.COMPLETE and t.values]
    if multi_objective:
        fig, axes = plt.subplots(len(MULTI_OBJECTIVES), 1, figsize=(7, 7), sharex=True)

        full = [t for t in done if not racing or played_every_rung(t)]
        stopped = [t for t in done if racing and not played_every_rung(t)]
        for i, (ax, name) in enumerate(zip(axes, MULTI_OBJECTIVES)):
            ax.plot([t.number for t in stopped], [t.values[i] for t in stopped], ".",
                    color="0.75", ms=3, label="stopped at a rung (its values there)")
            ax.plot([t.number for t in full], [t.values[i] for t in full], "o", ms=4,
                    label="every rung played" if racing else None)
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("trial")
        axes[0].set_title("objectives per trial (minimised)")
        if stopped:
            axes[0].legend(loc="upper right", fontsize=8)
    else:
        fig, ax = plt.subplots(figsize=(7, 4))
        xs = [t.number for t in done]
        ys = [t.value for t in done]
        ax.plot(xs, ys, "o", ms=4, label="complete trial")
        pruned = [t for t in trials if t.state == TrialState.PRUNED and t.intermediate_values]
        ax.plot([t.number for t in pruned],
                [t.intermediate_values[max(t.intermediate_values)] for t in pruned],
                "x", color="0.6", label="pruned (last report)")
        order = np.argsort(xs)
        ax.plot(np.asarray(xs)[order], np.maximum.accumulate(np.asarray(ys)[order]), "-",
                color="C3", label="best so far")
        ax.set_xlabel("trial")
        ax.set_ylabel("paired difference to the template" if racing
                      else "score (training batch)")
        ax.set_title("optimisation history")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_importances(study: optuna.Study, path: Path, multi_objective: bool,
                     racing: bool = False) -> bool:
    """Parameter importances (Optuna's default evaluator, PED-ANOVA: which parameters matter
    for reaching the best scores; per objective in multi-objective mode, with racing over
    the trials that played every rung: a stopped trial's values are of fewer episodes)."""
    plt = _pyplot()
    if multi_objective and racing:

        full = optuna.create_study(directions=study.directions)
        full.add_trials([t for t in study.get_trials(deepcopy=False) if played_every_rung(t)])
        study = full
    targets = ([(n, (lambda t, i=i: t.values[i])) for i, n in enumerate(MULTI_OBJECTIVES)]
               if multi_objective else [("score", None)])
    results = []
    for name, target in targets:
        try:
            with warnings.catch_warnings():  # objectives are minimised: what PED-ANOVA assumes
                warnings.simplefilter("ignore", UserWarning)
                results.append((name, optuna.importance.get_param_importances(study,
                                                                             target=target)))
        except (RuntimeError, ValueError, ZeroDivisionError) as err:
            warn(f"no parameter-importance plot: {err}")
            return False
    fig, axes = plt.subplots(1, len(results), figsize=(4 + 3 * len(results), 3.5), squeeze=False)
    for ax, (name, imp) in zip(axes[0], results):
        names = list(imp)[::-1]
        ax.barh(names, [imp[n] for n in names], color="C0")
        ax.set_xlabel(f"importance for {name}")
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle("parameter importances (PED-ANOVA)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def plot_curves(base: GainCurves, best: GainCurves, active: Sequence[str], path: Path) -> None:
    """``k(d)`` of the best curves against the default ones, one panel per curve."""
    plt = _pyplot()
    d0 = max(base.d0, best.d0)
    d = np.linspace(0.0, 1.15 * d0, 300)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, name in zip(axes, CURVE_NAMES):
        ax.plot(d, base.k(name, d), "--", color="0.4", label="default")
        ax.plot(d, best.k(name, d), "-", color="C3", label="tuned")
        ax.axvline(best.d0, color="0.8", lw=0.8)
        ax.set_title(f"{name}(d)" + ("" if name in active else "  (not tuned)"))
        ax.set_xlabel("d [m]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("gain")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_pareto(study: optuna.Study, path: Path, chosen: FrozenTrial | None,
                racing: bool = False) -> None:
    """Collision rate vs tracking error of every complete trial, coloured by jerk; front
    marked (with racing: the paired differences to the template, which sits at 0)."""
    plt = _pyplot()

    done = [t for t in study.get_trials(deepcopy=False)
            if t.state == TrialState.COMPLETE and t.values]
    front = race_front(done) if racing else pareto_front(done)
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    if racing:  # stopped trials: values of a shorter rung, drawn apart, never members
        stopped = [t for t in done if not played_every_rung(t)]
        done = [t for t in done if played_every_rung(t)]
        ax.plot([t.values[1] for t in stopped], [t.values[0] for t in stopped], ".",
                color="0.75", ms=4, label="stopped at a rung (its values there)")
    sc = ax.scatter([t.values[1] for t in done], [t.values[0] for t in done],
                    c=[t.values[2] for t in done], cmap="viridis", s=22)
    fig.colorbar(sc, ax=ax, label="rms_jerk [m/s^3]")
    ax.plot([t.values[1] for t in front], [t.values[0] for t in front], "o", mfc="none",
            mec="C3", ms=10, label="Pareto front")
    if chosen is not None:
        ax.plot([chosen.values[1]], [chosen.values[0]], "*", color="C3", ms=16,
                label=f"best_curves.yaml (trial {chosen.number})")
    if racing:
        ax.plot([0.0], [0.0], "s", color="0.3", ms=8, label="template")
    minus = " - template" if racing else ""
    ax.set_xlabel(f"tracking_error_m{minus} [m]")
    ax.set_ylabel(f"collision_rate{minus}")
    ax.set_title("multi-objective trials (all minimised)"
                 + (", paired on the racing episodes" if racing else ""))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_plots(study: optuna.Study, out: Path, base: GainCurves, best: GainCurves,
               active: Sequence[str], chosen: FrozenTrial, multi_objective: bool,
               racing: bool = False) -> list[str]:
    """All figures; returns the files written (relative to ``out``)."""
    plots = out / "plots"
    plots.mkdir(exist_ok=True)
    written = []
    plot_history(study, plots / "optimization_history.png", multi_objective, racing)
    written.append("plots/optimization_history.png")
    if plot_importances(study, plots / "param_importances.png", multi_objective, racing):
        written.append("plots/param_importances.png")
    plot_curves(base, best, active, plots / "curves.png")
    written.append("plots/curves.png")
    if multi_objective:
        plot_pareto(study, plots / "pareto_front.png", chosen, racing)
        written.append("plots/pareto_front.png")
    return written


# ------------------------------------------------------------------- the end
def trial_record(t: FrozenTrial) -> dict[str, Any]:
    """A trial as plain data for summary.json."""
    return {"number": t.number, "state": t.state.name, "values": t.values,
            "params": t.params, "action": t.user_attrs.get(ACTION_ATTR),
            "train": t.user_attrs.get("train"), "slot": t.user_attrs.get("slot"),
            "retry_of": t.system_attrs.get("failed_trial")}


def trials_of_run(trials: Sequence[FrozenTrial], run_id: str | None,
                  started: float | None = None) -> list[FrozenTrial]:
    """The finished (complete or pruned) trials one ``follow-tune`` invocation ran.

    With ``run_id`` those that recorded it (:func:`tuning.storage.record_worker`), whoever
    else works on the study; without, those finished since ``started`` (epoch [s]), which
    also counts the trials of other processes sharing the study.
    """
    from tuning.storage import run_of

    done = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    if run_id is not None:
        return [t for t in done if run_of(t) == run_id]
    start_dt = datetime.fromtimestamp(started or 0.0)
    return [t for t in done if t.datetime_complete is not None
            and t.datetime_complete >= start_dt]


def finish(setup: Any, study: optuna.Study, out: Path, started: float, elapsed: float,
           argv: Sequence[str], run_id: str | None = None,
           still_running: Sequence[int] = ()) -> int:
    """Write every result file, print the summary and the validation table; exit code.

    Args:
        setup: the run's :class:`tuning.tune.Setup`.
        study: the study (read again here, after every trial of this run ended).
        out: output folder.
        started, elapsed: start time (epoch [s]) and duration [s] of this run.
        argv: the command line.
        run_id: this invocation's id, to count its own trials (see :func:`trials_of_run`).
        still_running: trials other processes were still running when this one stopped
            waiting for them: the files then cover only the finished trials, which one line
            and ``summary.json`` (``"incomplete"``) say.
    """
    cfg = setup.config
    space = setup.space
    trials = study.get_trials(deepcopy=False)
    by_state = counts(trials)
    this_run = trials_of_run(trials, run_id, started)
    rate = len(this_run) / (elapsed / 60.0) if elapsed > 0 else math.nan
    waiting = by_state["waiting"]
    summary: dict[str, Any] = {
        "study_name": cfg.study_name,
        "storage": redact(setup.storage_url),
        "directions": [d.name.lower() for d in study.directions],
        "objective": list(MULTI_OBJECTIVES) if cfg.multi_objective else "score",
        "trials": by_state,
        "budget": cfg.trials,
        "this_run": {"finished_trials": len(this_run), "wall_time_s": elapsed,
                     "workers": cfg.workers, "trials_per_minute": rate},
        "search_space": space.describe(),
        "command": ["follow-tune", *argv],
        "files": ["best_curves.yaml", "summary.json", "config.yaml", "command.txt"],
    }
    mo_race = cfg.multi_objective and cfg.racing_active
    print(f"follow-tune: study {cfg.study_name!r} ({redact(setup.storage_url)}): "
          f"{by_state['complete']} complete, {by_state['pruned']} pruned, "
          f"{by_state['fail']} failed" + (f", {waiting} still queued" if waiting else ""))
    if mo_race:

        full = sum(played_every_rung(t) for t in trials)
        summary["played_every_rung"] = full
        print(f"  of the complete trials {full} played every rung, "
              f"{by_state['complete'] - full} stopped at a rung (complete with that rung's "
              "values)")
    took = f"{elapsed:.0f} s" if elapsed < 120 else f"{elapsed / 60.0:.1f} min"
    print(f"  this run: {len(this_run)} trials in {took} with "
          f"{cfg.workers} worker{'s' if cfg.workers > 1 else ''} ({rate:.1f} trials/min)")
    if waiting:
        print("  queued trials remain (timeout): rerun the same command to finish them")
    if still_running:
        summary["incomplete"] = {"running_trials": list(still_running)}
        print(f"follow-tune: note: other processes are still running trial(s) "
              f"{list(still_running)}; these files cover the "
              f"{by_state['complete'] + by_state['pruned']} finished trials; rerun the same "
              "command when they are done to rewrite them from the whole study",
              file=sys.stderr)
    chosen, selection, guard = select(cfg, space, study, setup.base)
    # multi-objective racing, every trial that played all rungs dominated by the template
    no_front = chosen is None and mo_race and summary["played_every_rung"] > 0
    if chosen is None and not no_front:
        write_json(out / "summary.json", summary)
        print("follow-tune: error: no trial completed; see the warnings above", file=sys.stderr)
        return 1
    default = Proposal(setup.base, space.template_form)
    if no_front:
        best = default
        header = ("follow-tune result: the template curves; it dominates every trial that "
                  "played all racing episodes\n"
                  "load with GainCurves.from_yaml(PATH) or gym.make(..., curves=PATH)")
        print("follow-tune: the template curves dominate every trial that played all racing "
              "episodes (empty Pareto front); best_curves.yaml holds the template curves")
    else:
        best = space.proposal(chosen.params)
        header = (f"follow-tune best curves: study {cfg.study_name!r}, trial {chosen.number}, "
                  f"{_values_text(chosen, cfg.multi_objective, cfg.racing_active)}\n"
                  "load with GainCurves.from_yaml(PATH) or gym.make(..., curves=PATH)")
    if guard is not None and not guard["ships"] and "behind" in guard:
        best, behind = default, guard["behind"]
        header = (f"follow-tune result: the template curves; every trial finished its race "
                  f"behind them (best: trial {chosen.number})\n"
                  "load with GainCurves.from_yaml(PATH) or gym.make(..., curves=PATH)")
        print(f"follow-tune: every trial finished its race behind the template curves (the "
              f"leader, trial #{behind['trial']}: {behind['value']:+.4f} over "
              f"{behind['episodes']} episodes); best_curves.yaml holds the template curves")
    elif guard is not None and not guard["ships"]:
        best = default
        header = (f"follow-tune result: the template curves; no trial beat them on the "
                  f"{guard['episodes']} selection episodes (best: trial {chosen.number})\n"
                  "load with GainCurves.from_yaml(PATH) or gym.make(..., curves=PATH)")
        print(f"follow-tune: no trial beat the template curves on {guard['episodes']} common "
              f"training episodes (trial #{chosen.number}: score "
              f"{_diff_text(guard['score'])}, success {_diff_text(guard['success'])}); "
              "best_curves.yaml holds the template curves")
    write_best_curves(out / "best_curves.yaml", best.curves, header)
    if space.forms:
        write_best_env(out / "best_env.yaml", cfg.env_kwargs, best.form, space.template_form)
        summary["files"].append("best_env.yaml")
    summary["best_trial"] = trial_record(chosen) if chosen is not None else None
    summary["best_form"] = best.form
    summary["selection"] = selection
    summary["guard"] = guard
    if cfg.racing_active:
        summary["racing"] = racing_summary(cfg, study)
        print(f"racing: rungs of {', '.join(str(n) for n in summary['racing']['steps'])} "
              "episodes; trials per rung reached: "
              + ", ".join(str(n) for n in summary["racing"]["reached"]))
    if mo_race:
        by_trial = {r["trial"]: r for r in selection}
        summary["pareto_front"] = [
            trial_record(t) | {"rescored": {k: by_trial[t.number][k] for k in (
                "fresh", "paired", "beats_template", "non_dominated")}
                if t.number in by_trial else None}
            for t in race_front(trials)]
        if selection:
            print(format_front(selection, summary["racing"]["steps"][-1],
                               len(selection_specs(cfg))))
        else:
            print(f"Pareto front: {len(summary['pareto_front'])} trials, not re-scored "
                  "(selection.episodes = 0)")
    elif cfg.multi_objective:
        summary["pareto_front"] = [trial_record(t) for t in pareto_front(trials)]
    if isinstance(study.sampler, optuna.samplers.NSGAIISampler):
        summary["nsga2"] = nsga2_summary(study)
        g = summary["nsga2"]
        print(f"NSGA-II: {g['generations']} generation(s) of {g['population_size']} complete "
              f"trials begun (complete trials per generation: {g['complete_per_generation']}"
              + (f"; of them played every rung: {g['every_rung_per_generation']}; parents "
                 f"that played every rung, generation 1 on: {g['every_rung_parents']}"
                 if mo_race else "") + ")")
    if selection:
        n = len(selection_specs(cfg))
        ranked = sorted(selection, key=lambda r: -r["selection_difference"])
        who = "Pareto-front members" if mo_race else "best trials"
        print(f"selection: the {len(selection)} {who} and the template re-played on "
              f"{n} fresh training episodes, paired difference to the template: "
              + ", ".join(f"#{r['trial']} {r['selection_difference']:+.4f}" for r in ranked)
              + (" -> ships" if guard["ships"] else " -> the template ships"))
    if chosen is not None:
        _print_best(chosen, space, cfg.multi_objective, cfg.racing_active)

    same = best.form == default.form and best.curves == default.curves
    for key, part in (("validation", cfg.validation), ("test", cfg.test)):
        if part.episodes <= 0:
            continue
        if same:  # the template against itself: every paired difference is 0
            summary[key] = {"split": part.split, "skipped": "the result is the template"}
            print(f"{part.split} split: skipped, the result is the template curves")
            continue
        specs = split_specs(cfg, part)
        labelled = {"default": default, "tuned": best} | ({CEILING: default}
                                                          if part.ceiling else {})
        episodes = play_many(cfg, labelled, space, specs, key, cfg.progress,
                             drivers={CEILING: ReferenceController({}, CEILING, "reference")
                                      .env_kwargs()})
        summaries = _summaries(episodes, cfg.objective)
        rows = table(summaries)
        failures = failure_counts(episodes)
        paired = paired_rows(episodes["default"], episodes["tuned"], cfg.objective)
        write_validation(out, part.split, rows, episodes, specs, cfg.seed,
                         {k: {m: v[m] for m in (*SUMMARY_KEYS, "score") if m in v}
                          for k, v in summaries.items()}, failures, paired, name=key)
        summary[key] = {"split": part.split, "episodes": len(specs),
                        "families": list(part.families or cfg.families),
                        "table": rows, "failures": failures, "paired": paired}
        if part.ceiling:
            summary[key]["ceiling"] = ceiling_rows(episodes)
        summary["files"] += [f"{key}.csv", f"{key}.json"]
        fams = ", ".join(part.families or cfg.families)
        who = ("the default and tuned curves and the reference driver" if part.ceiling
               else "default and tuned curves")
        print(f"{part.split} split: {len(specs)} episodes ({part.episodes} each of "
              f"{fams}), identical scenarios and env seeds for {who}")
        print(format_table(rows))
        print(format_failures(failures))
        print(format_paired(paired))
        if part.ceiling:
            print(format_ceiling(summary[key]["ceiling"]))
    if cfg.plots:
        summary["files"] += make_plots(study, out, setup.base, best.curves, space.active,
                                       chosen, cfg.multi_objective, cfg.racing_active)
    write_json(out / "summary.json", summary)
    print(f"results in {out}/: " + ", ".join(summary["files"]))
    return 0


def split_specs(cfg: Any, part: Any) -> list[EpisodeSpec]:
    """The scenarios of a final comparison (``validation`` or ``test``; the same for both
    controllers)."""
    return episode_specs(part.split, part.families or cfg.families, part.episodes, start=0,
                         difficulty=part.difficulty)


def racing_summary(cfg: Any, study: optuna.Study) -> dict[str, Any]:
    """Rung steps (total episodes) and how many trials reached each."""

    steps = [n * len(cfg.families) for n in cfg.rungs]
    done = [t for t in study.get_trials(deepcopy=False)
            if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    return {"rungs_per_family": list(cfg.rungs), "steps": steps, "keep": cfg.racing.keep,
            "min_difference": cfg.racing.min_difference,
            "reached": [sum(step in reached(t) for t in done) for step in steps]}


def nsga2_summary(study: optuna.Study) -> dict[str, Any]:
    """NSGA-II's progress: population size, generations begun, complete trials in each
    (its generations fill with complete trials only); of them, and of each generation's
    parents (the sampler's cache in the study's system attributes), how many played every
    racing rung (:func:`tuning.racing.played_every_rung`)."""

    sampler = study.sampler
    key = sampler._get_generation_key()
    trials = study.get_trials(deepcopy=False)
    per: dict[int, int] = {}
    full: dict[int, int] = {}
    for t in trials:
        g = t.system_attrs.get(key)
        if g is not None:
            per[int(g)] = per.get(int(g), 0) + (t.state == TrialState.COMPLETE)
            full[int(g)] = full.get(int(g), 0) + played_every_rung(t)
    prefix = sampler._get_parent_cache_key_prefix()
    cached = study._storage.get_study_system_attrs(study._study_id)
    by_id = {t._trial_id: t for t in trials}
    parents = {int(k[len(prefix):]): [by_id[i] for i in ids if i in by_id]
               for k, ids in cached.items() if k.startswith(prefix)}
    return {"population_size": sampler.population_size, "generations": len(per),
            "complete_per_generation": [per[g] for g in sorted(per)],
            "every_rung_per_generation": [full[g] for g in sorted(full)],
            "parents": {str(g): [t.number for t in parents[g]] for g in sorted(parents)},
            "every_rung_parents": [sum(played_every_rung(t) for t in parents[g])
                                   for g in sorted(parents)]}


def write_best_env(path: Path, env_kwargs: Mapping[str, Any], form: str,
                   template_form: str) -> None:
    """The env settings of the tuned curves for follow-eval (``--config PATH``): the field's
    ``form`` is a controller setting (``controller.avoidance.form``), not part of a curve
    file."""
    import yaml

    kwargs = env_kwargs_of(env_kwargs, form, template_form)
    kwargs = merge(kwargs, {"controller": {"avoidance": {"form": form}}})
    text = (f"# follow-tune: the env settings of best_curves.yaml (field form {form!r}; the "
            f"template's is {template_form!r})\n"
            "# follow-eval --config THIS_FILE --controllers tuned=curves:best_curves.yaml\n"
            + yaml.safe_dump({"env_kwargs": kwargs}, sort_keys=False))
    path.write_text(text)


def _diff_text(d: Mapping[str, Any]) -> str:
    """A paired difference record as ``+0.01 [-0.02, +0.04]`` (with McNemar's p)."""
    text = f"{d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]"
    return text + (f" p={d['p_value']:.2g}" if d.get("p_value") is not None else "")


def _values_text(t: FrozenTrial, multi_objective: bool, racing: bool = False) -> str:
    if multi_objective and racing:

        steps = reached(t)
        return ("paired differences to the template "
                + ", ".join(f"{n} {v:+.4f}" for n, v in zip(MULTI_OBJECTIVES, t.values))
                + f" over {steps[-1] if steps else 0} episodes")
    if multi_objective:
        return ", ".join(f"{n} {v:.4f}" for n, v in zip(MULTI_OBJECTIVES, t.values))
    if racing and t.intermediate_values:

        step, value = highest_rung(t)
        return f"paired difference to the template {value:+.4f} over {step} episodes"
    return f"score {t.value:.4f}"


def _print_best(t: FrozenTrial, space: Any, multi_objective: bool, racing: bool = False
                ) -> None:
    train = t.user_attrs.get("train") or {}
    extra = ""
    if train:
        extra = (f" (its {int(train.get('episodes', 0))} episodes: success "
                 f"{train.get('success_rate', math.nan):.2f}, tracking "
                 f"{train.get('tracking_error_m', math.nan):.2f} m, jerk "
                 f"{train.get('rms_jerk', math.nan):.1f} m/s^3)")
    print(f"best trial #{t.number}: {_values_text(t, multi_objective, racing)}{extra}")
    print("  " + "   ".join(f"{n} = {v:.4g}" if isinstance(v, float) else f"{n} = {v}"
                            for n, v in t.params.items()))
