"""``follow-tune``: search the gain curves k_x(d), k_y(d), k_rz(d) with Optuna.

The patent ([0082]) says the curves "must be found by debugging on the real robot"; this
command finds them by search over scenario distributions and writes a curve file that the
controller, the env (``curves=PATH``) and the evaluator read.

Run ``follow-tune --help`` for every option and its default. A run:

1. reads the YAML config (``--config``, merged over the defaults of :class:`TuneConfig`, the
   same values as ``configs/tune/default.yaml``), then the command-line options and
   ``--set KEY=VALUE`` overrides;
2. checks everything (config keys and values, env id, env kwargs, search space, storage)
   and stops with one error line and exit code 2 before any trial runs if something is wrong;
3. creates or resumes the study (same ``--storage`` and ``--study-name`` = same study; the
   total budget is ``--trials``), fails and re-queues the trials of dead workers, plays the
   template curves on the racing episodes once and stores the results in the study
   (:func:`tuning.racing.ensure_template`), queues the missing trial slots
   (:mod:`tuning.workers`);
4. runs the trials in this process (``--workers 1``) or in N worker processes;
5. writes the results to ``--out`` and prints the validation table (:mod:`tuning.report`).

Exit codes (:class:`tuning.cli.ExitCode`): 0 done, 1 no trial completed or an unexpected
error, 2 bad config or option, 130 interrupted (the running trials are re-queued; rerun
the same command to resume).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shlex
import textwrap
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from follow_env.config import (
    ConfigError,
    choice,
    from_mapping,
    require,
    require_fraction_or_none,
    to_mapping,
)
from follow_env.controller.curves import CURVE_NAMES, GainCurves, default_curves
from tuning.cli import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    OneLineErrorParser,
    add_common_options,
    config_keys,
    gather_settings,
    make_folder,
    parse_command_line,
    quiet_warnings,
    run_guarded,
    show,
    split_words,
)
from tuning.objective import MULTI_OBJECTIVES, SELECTION_START, ScoreConfig
from tuning.racing import RacingConfig
from tuning.search_space import SPACES, SearchSpace

PROG = "follow-tune"
SAMPLERS = ("auto", "tpe", "cmaes", "random", "nsga2")
PRUNERS = ("auto", "racing", "median", "halving", "none")
SPLITS = ("train", "validation", "test")
MAX_SEED = 2**31 - 1
"""Largest ``seed``: the samplers take seeds below 2**32, env seeds add the scenario seed."""


# ---------------------------------------------------------------------- config
@dataclass(frozen=True)
class CurvesConfig:
    """What is searched.

    Attributes:
        template: curve file (families, knots, bounds, starting values); None = the hand-set
            defaults (``configs/curves/default.yaml``). These are also the "default" curves
            of the validation table.
        active: the curves a trial changes; None = the env's (those of its DOFs).
        parameterisation: per-curve replacement ``{family, knots, bounds}`` applied to the
            template before the search (see :mod:`tuning.search_space`).
        field_params: field parameters searched too, ``{d0: [low, high], vanish_width:
            [low, high]}`` [m] (:data:`tuning.search_space.FIELD_PARAMS`); empty = the
            space preset's (none for ``small``). A non-empty box replaces the preset's.
        knots: knot count of the knot families the ``large`` space chooses from.
    """

    template: str | None = None
    active: tuple[str, ...] | None = None
    parameterisation: dict[str, Any] = field(default_factory=dict)
    field_params: dict[str, Any] = field(default_factory=dict)
    knots: int = 4

    def __post_init__(self) -> None:
        require(isinstance(self.knots, int) and self.knots >= 2, "curves.knots",
                f"must be an integer >= 2, got {self.knots!r}")
        if self.active is not None:
            require(len(self.active) > 0, "curves.active", f"name at least one of {CURVE_NAMES}")
            for i, name in enumerate(self.active):
                choice(name, f"curves.active[{i}]", CURVE_NAMES)


@dataclass(frozen=True)
class ValidationConfig:
    """The final comparison of the best curves with the template (default) curves.

    Attributes:
        split: scenario split, never the one searched on.
        episodes: episodes per family (0 = no validation).
        families: None = the families of the search.
        difficulty: fixed difficulty in [0, 1]; None = drawn per scenario from its seed.
        ceiling: also play the privileged reference driver on the same episodes
            (:class:`follow_env.baselines.ReferenceController`: what each family allows)
            and report per family how much of the gap to it the result closed and which
            family blocks it most.
    """

    split: Literal["train", "validation", "test"] = "validation"
    episodes: int = 8
    families: tuple[str, ...] | None = None
    difficulty: float | None = None
    ceiling: bool = False

    def __post_init__(self) -> None:
        require(self.episodes >= 0, "validation.episodes", f"must be >= 0, got {self.episodes}")
        require_fraction_or_none(self.difficulty, "validation.difficulty")


@dataclass(frozen=True)
class TestSplitConfig(ValidationConfig):
    """The end-of-run scoring of ``best_curves.yaml`` against the template on the test split
    (paired by episode, per family and overall; nothing is chosen by it); same keys as
    :class:`ValidationConfig` (0 episodes: skipped), the ceiling on by default."""

    split: Literal["train", "validation", "test"] = "test"
    episodes: int = 30
    ceiling: bool = True

    def __post_init__(self) -> None:
        require(self.episodes >= 0, "test.episodes", f"must be >= 0, got {self.episodes}")
        require_fraction_or_none(self.difficulty, "test.difficulty")


@dataclass(frozen=True)
class SelectionConfig:
    """How ``best_curves.yaml`` is chosen among the best trials.

    Attributes:
        candidates: how many of the best trials (with racing: by the highest rung reached,
            then the value there; without racing in multi-objective mode, the first Pareto
            members) are re-scored with the template curves; 1 = take the best trial as it
            is. Multi-objective racing re-scores the whole Pareto front.
        episodes: episodes per family of that fresh batch (training split, scenarios no
            trial played); 0 = take the best trial as it is, unguarded.
    """

    candidates: int = 3
    episodes: int = 23

    def __post_init__(self) -> None:
        require(self.candidates >= 1, "selection.candidates",
                f"must be >= 1, got {self.candidates}")
        require(self.episodes >= 0, "selection.episodes", f"must be >= 0, got {self.episodes}")


@dataclass(frozen=True)
class TuneConfig:
    """Every setting of a tuning run (YAML keys; ``--set KEY=VALUE`` changes any of them).

    Attributes:
        env_id: Gymnasium id of a follow-env environment.
        env_kwargs: ``gym.make`` keyword arguments (deep-merged into the env defaults by the env).
        space: the search-space preset (:func:`tuning.search_space.preset_space`): ``small``
            (the template's curve families), ``medium`` (+ ``d0``, ``vanish_width``, each
            curve's family constant or power), ``large`` (+ knot families, the field form).
        curves: the template and its changes (:class:`CurvesConfig`).
        families: scenario families of every trial's batch (default: all of them).
        split: scenario split of the batches.
        difficulty: fixed difficulty in [0, 1]; None = drawn per scenario from its seed.
        episodes: episodes per family per trial (with racing: of the last rung).
        racing: successive halving over common episodes, paired to the template
            (:class:`tuning.racing.RacingConfig`; in multi-objective mode by non-dominated
            rank and crowding, :class:`tuning.racing.MultiObjectiveRacing`).
        chunk: without racing, episodes between two pruning points; None = one per family.
        batches: without racing, the number of distinct scenario batches the trials cycle
            through (trial slot ``k`` plays batch ``k % batches``); None = a new batch for
            every trial; 1 = every trial on the same scenarios. Racing needs 1.
        trials: total number of finished (complete + pruned) trials of the study.
        timeout: stop starting trials after this long [s]; None = no limit.
        workers: worker processes (1 = run in this process).
        storage: Optuna storage URL; None = ``OUT/study.db`` (1 worker) or
            ``journal:OUT/study.journal`` (several), or whichever of the two exists.
        study_name: the study to create or resume.
        sampler: auto (tpe, or nsga2 with multi_objective), tpe, cmaes, random or nsga2.
        sampler_options: keyword arguments of the sampler class.
        pruner: auto (racing with racing on, median without, none with multi_objective:
            Optuna prunes no multi-objective trial, the racing rule stops them itself),
            racing (:class:`tuning.racing.RacingPruner`), median, halving or none.
        pruner_options: keyword arguments of the pruner class (racing: none, its settings
            are ``racing.*``).
        seed: sampler seed (worker i uses seed + i) and env-seed offset.
        out: output folder.
        multi_objective: minimise (collision rate, tracking error, RMS jerk) instead.
        objective: weights of the single-objective score.
        selection: how the best trials are re-scored before one is chosen.
        validation: the final best-vs-default comparison.
        test: the end-of-run paired scoring on the test split (0 episodes = skipped).
        warm_start: run the template curves as the first trial.
        heartbeat_interval: heartbeat period of running trials on database storages [s].
        grace_period: a trial without heartbeat this long is failed [s]; None = 2 x interval.
        max_retry: how often a failed (killed) trial is re-queued.
        progress: show the progress bar.
        plots: write the PNG figures.
    """

    env_id: str = "FollowEnv/PersonFollow-v0"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    space: Literal["small", "medium", "large"] = "large"
    curves: CurvesConfig = field(default_factory=CurvesConfig)
    families: tuple[str, ...] = ("open", "pillars", "corridor", "doorway", "u_trap", "clutter",
                                 "crossing", "slalom", "crowd")
    split: Literal["train", "validation", "test"] = "train"
    difficulty: float | None = None
    episodes: int = 8
    racing: RacingConfig = field(default_factory=RacingConfig)
    chunk: int | None = None
    batches: int | None = 1
    trials: int = 200
    timeout: float | None = 150
    workers: int = 2
    storage: str | None = None
    study_name: str = "follow-tune"
    sampler: Literal["auto", "tpe", "cmaes", "random", "nsga2"] = "auto"
    sampler_options: dict[str, Any] = field(default_factory=dict)
    pruner: Literal["auto", "racing", "median", "halving", "none"] = "auto"
    pruner_options: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    out: str = "runs/tune"
    multi_objective: bool = False
    objective: ScoreConfig = field(default_factory=ScoreConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    test: TestSplitConfig = field(default_factory=TestSplitConfig)
    warm_start: bool = True
    heartbeat_interval: int = 10
    grace_period: int | None = None
    max_retry: int = 3
    progress: bool = True
    plots: bool = True

    def __post_init__(self) -> None:
        require(len(self.families) > 0, "families", "name at least one scenario family")
        require(self.episodes >= 1, "episodes", f"must be >= 1 per family, got {self.episodes}")
        require(self.chunk is None or self.chunk >= 1, "chunk", f"must be >= 1, got {self.chunk}")
        require(self.batches is None or self.batches >= 1, "batches",
                f"must be >= 1 or null, got {self.batches}")
        require(self.trials >= 1, "trials", f"must be >= 1, got {self.trials}")
        choice(self.space, "space", SPACES)
        if self.racing_active:
            require(self.episodes < SELECTION_START, "episodes",
                    f"must stay below {SELECTION_START} (the seeds of the selection batch)")
            require(self.racing.min_episodes <= self.episodes, "racing.min_episodes",
                    f"must be <= episodes = {self.episodes} (rung 0 is at most the last rung)")
            require(self.batches == 1, "batches",
                    f"racing plays every trial on the same episodes: set batches: 1, or "
                    f"racing.enabled: false for another batch per trial (got {self.batches})")
            require(self.chunk is None, "chunk",
                    "racing reports after each rung, not after chunks: leave chunk null, or "
                    "set racing.enabled: false")
        else:
            require(self.trials * self.episodes < SELECTION_START, "trials",
                    f"trials * episodes must stay below {SELECTION_START} (the seeds of the "
                    "selection batch)")
            require(self.pruner != "racing", "pruner",
                    "racing needs racing.enabled: true and single-objective mode; choose "
                    "median, halving, none or auto")
        require(self.timeout is None or (math.isfinite(self.timeout) and self.timeout > 0),
                "timeout", f"must be > 0 [s] or null, got {self.timeout}")
        require(1 <= self.workers <= 256, "workers", f"must be in [1, 256], got {self.workers}")
        require(bool(self.study_name.strip()), "study_name", "must not be empty")
        require(bool(self.out.strip()), "out", "must not be empty")
        require(self.heartbeat_interval >= 1, "heartbeat_interval",
                f"must be >= 1 [s], got {self.heartbeat_interval}")
        require(self.grace_period is None or self.grace_period > self.heartbeat_interval,
                "grace_period", f"must be > heartbeat_interval = {self.heartbeat_interval} [s], "
                f"got {self.grace_period}")
        require(self.max_retry >= 0, "max_retry", f"must be >= 0, got {self.max_retry}")
        require(0 <= self.seed <= MAX_SEED, "seed",
                f"must be in [0, {MAX_SEED}] (the samplers' and the env's seeds derive from "
                f"it), got {self.seed}")
        require_fraction_or_none(self.difficulty, "difficulty")
        require(self.validation.episodes == 0 or self.validation.split != self.split,
                "validation.split", f"must differ from the search split {self.split!r}")
        require(self.test.episodes == 0 or self.test.split != self.split,
                "test.split", f"must differ from the search split {self.split!r}")
        for key in ("curves", "active_curves"):
            instead = "curves.template" if key == "curves" else "curves.active"
            require(key not in self.env_kwargs, f"env_kwargs.{key}",
                    f"set the search space with {instead} instead")
        if self.multi_objective:
            require(self.sampler != "cmaes", "sampler",
                    "cmaes is single-objective; use nsga2, tpe, random or auto")
            require(self.pruner in ("auto", "none"), "pruner",
                    f"Optuna cannot prune multi-objective trials; use none or auto, "
                    f"got {self.pruner!r}")
            require(not self.racing_active or self.racing.min_difference in (0.0, None),
                    "racing.min_difference",
                    "multi-objective racing stops the trials the template dominates (0) or "
                    f"ranks only (null); a margin of one unit cannot apply to collision rate, "
                    f"tracking error and jerk alike, got {self.racing.min_difference}")

    # ----------------------------------------------------------- derived values
    @property
    def sampler_name(self) -> str:
        """The sampler ``auto`` resolves to."""
        if self.sampler == "auto":
            return "nsga2" if self.multi_objective else "tpe"
        return self.sampler

    @property
    def racing_active(self) -> bool:
        """Trials race (racing enabled; either mode)."""
        return self.racing.enabled

    @property
    def concurrent(self) -> int:
        """Trials a worker races at once (``racing.concurrent``; 1 without racing)."""
        return self.racing.concurrent if self.racing_active else 1

    @property
    def rungs(self) -> tuple[int, ...]:
        """Episodes per family at each rung (one rung of ``episodes`` without racing)."""
        return self.racing.rungs(self.episodes) if self.racing_active else (self.episodes,)

    @property
    def pruner_name(self) -> str:
        """The pruner ``auto`` resolves to."""
        if self.pruner == "auto":
            if self.multi_objective:
                return "none"
            return "racing" if self.racing_active else "median"
        return self.pruner

    @property
    def chunk_size(self) -> int:
        """Episodes between two pruning points."""
        return self.chunk or len(self.families)

    @property
    def storage_url(self) -> str:
        """The storage URL, defaulted inside the output folder."""
        from tuning.storage import default_storage_url

        return self.storage or default_storage_url(Path(self.out), self.workers)

    def batch_description(self) -> dict[str, Any]:
        """What defines a trial's scenarios and score (must not change when resuming)."""
        return {"env_id": self.env_id, "env_kwargs": to_mapping(self.env_kwargs),
                "families": list(self.families), "split": self.split,
                "difficulty": self.difficulty, "episodes": self.episodes,
                "batches": self.batches, "seed": self.seed,
                **({"rungs": list(self.rungs)} if self.racing_active else {}),
                "multi_objective": self.multi_objective,
                "objective": list(MULTI_OBJECTIVES) if self.multi_objective
                else to_mapping(self.objective)}


def config_from_mapping(data: Mapping[str, Any], source: str = "config") -> TuneConfig:
    """Build and check a :class:`TuneConfig`; errors name the key (and the file)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: expected a mapping of settings, got {type(data).__name__}")
    allowed = [f.name for f in dataclasses.fields(TuneConfig)]
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r}; allowed keys are "
                          f"{sorted(allowed)}")
    return from_mapping(TuneConfig, data)


SCORE_HELP = """\
score of an episode (docs/design.md §7):
  score = success
          - w_tracking   * min(tracking_error_m / tracking_ref, 1)
          - w_jerk       * min(rms_jerk / jerk_ref, 1)
  defaults w_tracking=0.06, tracking_ref=2 m, w_jerk=0.03, jerk_ref=20 m/s^3: the two
  tie-breakers weigh < 0.09 together, so success comes first, then tracking, then jerk.
racing (default, single objective): every trial plays rung 0 (racing.min_episodes per
  family), then racing.eta times more per family while it stays among the best 1/eta of
  the trials at that rung and not below the template (racing.min_difference), up to
  `episodes` per family. Every trial plays the same episodes and env seeds; the template
  curves' results on them are computed once and kept in the study. A trial's value is its
  paired difference to the template, balanced over families: the mean over families of
  the family's mean score difference (objective.aggregate=mean), or the mean of the worst
  objective.cvar_alpha fraction of families (aggregate=cvar).
without racing (racing.enabled=false): a trial's value is the score of its own batch, with
  a report after each chunk (median pruner).
multi-objective (--multi-objective): minimise (collision_rate, tracking_error_m, rms_jerk)
  with NSGA-II on the same racing episodes, each objective the paired, family-balanced
  difference to the template (the template at 0). At each rung a trial goes on only if the
  template does not dominate it and it is among the best 1/eta of the trials at that rung
  by non-dominated rank, then crowding distance. A stopped trial is complete with its
  values at that rung (race_stopped_at: its episodes), so it fills NSGA-II's generation;
  parents are chosen by the rung reached, then NSGA-II's order among trials of that rung.
  The Pareto front of the trials that played every rung is re-scored with the template on
  the fresh selection batch (paired 95 % intervals per objective; summary.json,
  plots/pareto_front.png).
best_curves.yaml: the selection.candidates best trials (by the highest rung reached, then
  the value there; the whole Pareto front in multi-objective mode) and the template curves are
  re-played on a fresh batch of training scenarios (selection.episodes per family); the
  best paired difference there is chosen, and ships only if the template guard says it
  beats the template on those episodes (else best_curves.yaml holds the template)."""


def build_parser() -> argparse.ArgumentParser:
    """The ``follow-tune`` argument parser (defaults shown are :class:`TuneConfig`'s)."""
    d = TuneConfig()
    keys = "\n".join(f"  {k} = {show(v) if not isinstance(v, dict) else v}"
                     for k, v in config_keys(d))
    results = textwrap.fill(
        "results in --out: best_curves.yaml (GainCurves.from_yaml, env kwarg curves=PATH), "
        "summary.json, validation.csv/.json, plots/*.png, config.yaml (resolved config), "
        "command.txt (command line). Rerunning the same command resumes the study.", 92)
    epilog = (f"{SCORE_HELP}\n\n{results}\n\n"
              f"config keys and their defaults (YAML file or --set KEY=VALUE):\n{keys}")
    description = textwrap.fill(
        "Tune the patent controller's gain curves k_x(d), k_y(d), k_rz(d) with Optuna on "
        "batches of training scenarios, then compare the best curves with the default ones "
        "on the validation split.", 92)
    p = OneLineErrorParser(prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
                description=description, epilog=epilog)
    a = p.add_argument
    a("--trials", type=int, help=f"Total finished trials of the study (default: {d.trials}).")
    a("--timeout", type=float, metavar="SECONDS",
      help="Stop starting new trials after this many seconds; queued trials wait for a rerun "
           f"(default: {show(d.timeout)}).")
    a("--episodes", type=int,
      help="Episodes per scenario family in each trial; with racing, those of the last rung "
           f"(default: {d.episodes}).")
    a("--space", choices=SPACES,
      help="Search-space preset: small (the template's curve families), medium (+ d0, "
           "vanish_width, each curve's family constant or power), large (+ piecewise_linear "
           f"and monotone curves, the field form) (default: {d.space}).")
    a("--workers", type=int,
      help=f"Worker processes; 1 runs in this process (default: {d.workers}).")
    a("--storage", metavar="URL",
      help="Optuna storage: sqlite:///PATH.db, postgresql://USER@HOST:PORT/DB, journal:PATH "
           "or a journal file path (default: OUT/study.db with 1 worker, "
           "journal:OUT/study.journal with several; if one of them exists, it is resumed).")
    a("--study-name", help=f"Study to create or resume (default: {d.study_name}).")
    a("--sampler", choices=SAMPLERS,
      help="Sampler; auto is tpe, or nsga2 with --multi-objective "
           f"(default: {d.sampler}).")
    a("--pruner", choices=PRUNERS,
      help="Pruner; auto is racing (median with racing.enabled=false, none with "
           f"--multi-objective) (default: {d.pruner}).")
    a("--seed", type=int,
      help="Seed of the samplers (mixed with the worker index and the study's trial count) "
           f"and offset of the env seeds (default: {d.seed}).")
    a("--out", metavar="DIR", help=f"Output folder (default: {d.out}).")
    a("--env-id", help=f"Gymnasium id of the env to tune (default: {d.env_id}).")
    a("--families", nargs="+", metavar="FAMILY",
      help=f"Scenario families of each trial's batch (default: {show(d.families)}).")
    a("--multi-objective", action=argparse.BooleanOptionalAction, default=None,
      help="Minimise (collision rate, tracking error, RMS jerk) and keep the Pareto front "
           f"(default: {show(d.multi_objective)}).")
    a("--validation-episodes", type=int, metavar="N",
      help="Validation episodes per family for the final best-vs-default table; 0 skips it "
           f"(default: {d.validation.episodes}).")
    a("--test-episodes", type=int, metavar="N",
      help="Test-split episodes per family for the end-of-run paired scoring of the result "
           f"against the template curves; 0 skips it (default: {d.test.episodes}).")
    add_common_options(
        p, config_help="Tuning config file, merged over the built-in defaults (default: none, "
                       "i.e. the values of configs/tune/default.yaml).",
        set_help="Set any config key, e.g. --set objective.w_tracking=0.1 "
                 "--set env_kwargs.lost_timeout=3")
    return p


FLAG_KEYS = {
    "trials": "trials", "timeout": "timeout", "episodes": "episodes", "workers": "workers",
    "storage": "storage", "study_name": "study_name", "sampler": "sampler", "pruner": "pruner",
    "seed": "seed", "out": "out", "env_id": "env_id", "families": "families",
    "multi_objective": "multi_objective", "validation_episodes": "validation.episodes",
    "space": "space", "test_episodes": "test.episodes",
}
"""argparse dest -> config key."""


def resolve_config(args: argparse.Namespace) -> tuple[TuneConfig, dict[str, Any]]:
    """Defaults <- config file <- flags <- ``--set``; returns the config and the raw mapping."""
    if args.families is not None:
        args = argparse.Namespace(**{**vars(args), "families": split_words(args.families)})
    raw = gather_settings(args, FLAG_KEYS)
    return config_from_mapping(raw, args.config or "config"), raw


# ----------------------------------------------------------------------- set-up
@dataclass
class Setup:
    """Everything checked before any trial runs.

    Attributes:
        config: the resolved config.
        base: the template (default) curves, before any re-parameterisation.
        space: the search space (re-parameterised template, active curves).
        storage_url: the storage URL (defaulted inside the output folder).
    """

    config: TuneConfig
    base: GainCurves
    space: SearchSpace
    storage_url: str


def load_base_curves(cfg: TuneConfig) -> GainCurves:
    """The template (default) curves: the curve file, or the hand-set defaults."""
    if cfg.curves.template is None:
        return default_curves()
    try:
        return GainCurves.from_yaml(Path(cfg.curves.template))
    except FileNotFoundError:
        raise ConfigError(f"curves.template: file not found: {cfg.curves.template}") from None
    except ConfigError as err:
        raise ConfigError(f"curves.template ({cfg.curves.template}): {err}") from None


def check_env(cfg: TuneConfig, template: GainCurves) -> tuple[tuple[str, ...], str]:
    """Make the env once (id, kwargs, families); return its active curves and the field's
    form (``controller.avoidance.form``, the template's)."""
    import gymnasium as gym

    import follow_env
    from follow_env.scenarios import FAMILIES
    from tuning.objective import make_envs

    for i, family in enumerate(cfg.families):
        choice(family, f"families[{i}]", FAMILIES)
    for i, family in enumerate(cfg.validation.families or ()):
        choice(family, f"validation.families[{i}]", FAMILIES)
    for i, family in enumerate(cfg.test.families or ()):
        choice(family, f"test.families[{i}]", FAMILIES)
    if cfg.env_id not in gym.registry:
        raise ConfigError(f"env_id: unknown environment {cfg.env_id!r}; choose from "
                          f"{sorted(follow_env.ENV_IDS)}")
    try:
        env = make_envs(cfg.env_id, cfg.env_kwargs, template, cfg.curves.active, 1)
    except ConfigError as err:
        raise ConfigError(f"env_kwargs: {err}") from None
    except (TypeError, ValueError) as err:
        raise ConfigError(f"env_kwargs: {cfg.env_id} rejects them: {err}") from None
    unwrapped = env.unwrapped
    env.close()
    if not hasattr(unwrapped, "template") or not hasattr(unwrapped, "active_curves"):
        raise ConfigError(f"env_id: {cfg.env_id!r} is not a follow-env environment "
                          f"(no gain-curve action); choose from {sorted(follow_env.ENV_IDS)}")
    return tuple(unwrapped.active_curves), str(unwrapped.controller_config.avoidance.form)


def check_sampler_and_pruner(cfg: TuneConfig) -> None:
    """Build the sampler and pruner once, so a bad option fails now (exit 2)."""
    sampler_of(cfg, cfg.seed)
    pruner_of(cfg)


def build_space(cfg: TuneConfig, template: GainCurves, active: Sequence[str],
                form: str) -> SearchSpace:
    """The search space of ``cfg.space`` over ``template`` (errors name the field)."""
    from tuning.search_space import preset_space

    return preset_space(template, active, cfg.space, cfg.curves.field_params,
                        cfg.curves.knots, form)


def prepare(cfg: TuneConfig) -> Setup:
    """All checks that need no trial (raises ConfigError)."""
    from tuning.search_space import parameterised
    from tuning.storage import storage_kind

    base = load_base_curves(cfg)
    template = parameterised(base, cfg.curves.parameterisation)
    active, form = check_env(cfg, template)
    space = build_space(cfg, template, active, form)
    check_sampler_and_pruner(cfg)
    url = cfg.storage_url
    storage_kind(url)
    return Setup(cfg, base, space, url)


# ------------------------------------------------------------ samplers, pruners
def _sampler_classes() -> dict[str, Any]:
    import optuna

    return {"tpe": optuna.samplers.TPESampler, "cmaes": optuna.samplers.CmaEsSampler,
            "random": optuna.samplers.RandomSampler, "nsga2": optuna.samplers.NSGAIISampler}


def _pruner_classes() -> dict[str, Any]:
    import optuna

    return {"median": optuna.pruners.MedianPruner,
            "halving": optuna.pruners.SuccessiveHalvingPruner,
            "none": optuna.pruners.NopPruner}


SAMPLER_DEFAULTS: dict[str, dict[str, Any]] = {
    "tpe": {"multivariate": True, "group": True, "n_startup_trials": 30},
    "nsga2": {"population_size": 16},
}
"""Options used unless ``sampler_options`` says otherwise (TPE's ``group``: the conditional
parameters of a curve's family are modelled together; it needs ``multivariate``; 30 random
trials before TPE models the space: with 10 a 200-trial study of the large space sometimes
settled near the template and shipped little or nothing, README "follow-tune")."""


def _build(kind: str, cls: Any, options: Mapping[str, Any]) -> Any:
    import inspect

    allowed = sorted(p for p in inspect.signature(cls).parameters if p != "self")
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ConfigError(f"{kind}_options: unknown option {unknown[0]!r} for {cls.__name__}; "
                          f"allowed {allowed}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return cls(**options)
    except ImportError as err:
        raise ConfigError(f"{kind}: {cls.__name__} needs a package that is not installed "
                          f"({err}); e.g. pip install cmaes") from None
    except (TypeError, ValueError) as err:
        if "seed" in str(err).lower():  # the seed is the config's (make_sampler sets it)
            raise ConfigError(f"seed: {cls.__name__} rejects seed {options.get('seed')!r}: "
                              f"{err}") from None
        raise ConfigError(f"{kind}_options: {cls.__name__} rejects them: {err}") from None


def make_sampler(name: str, seed: int, options: Mapping[str, Any]) -> Any:
    """String -> Optuna sampler (``tpe``, ``cmaes``, ``random``, ``nsga2``), seeded."""
    classes = _sampler_classes()
    choice(name, "sampler", classes)
    merged = {**SAMPLER_DEFAULTS.get(name, {}), **options, "seed": seed}
    if name == "tpe" and not merged.get("multivariate") and "group" not in options:
        merged.pop("group", None)
    if name == "cmaes":
        try:
            import cmaes  # noqa: F401
        except ImportError:
            raise ConfigError("sampler: cmaes needs the 'cmaes' package (pip install cmaes)"
                              ) from None
    return _build("sampler", classes[name], merged)


def sampler_of(cfg: TuneConfig, seed: int) -> Any:
    """The run's sampler (:func:`make_sampler`). NSGA-II in multi-objective racing is
    :class:`tuning.racing.RaceNSGAIISampler` (children inherit a curve family's own
    parameters too) choosing its parents with :class:`tuning.racing.RaceElitism` (the rung
    reached first: stopped trials complete with a shorter rung's values)."""
    if not (cfg.multi_objective and cfg.racing_active and cfg.sampler_name == "nsga2"):
        return make_sampler(cfg.sampler_name, seed, cfg.sampler_options)
    from tuning.racing import RaceElitism, RaceNSGAIISampler

    merged = {**SAMPLER_DEFAULTS["nsga2"], **cfg.sampler_options, "seed": seed}
    size = merged.get("population_size")
    if isinstance(size, int) and not isinstance(size, bool):
        merged["elite_population_selection_strategy"] = RaceElitism(size)
    return _build("sampler", RaceNSGAIISampler, merged)


def make_pruner(name: str, options: Mapping[str, Any], chunk: int,
                reduction_factor: int = 3) -> Any:
    """String -> Optuna pruner (``median``, ``halving``, ``none``); steps are episodes.

    ``chunk`` is the first pruning step (``halving``'s ``min_resource``).
    """
    classes = _pruner_classes()
    choice(name, "pruner", classes)
    defaults: dict[str, Any] = {
        "median": {"n_startup_trials": 5, "n_warmup_steps": 0},
        "halving": {"min_resource": chunk, "reduction_factor": reduction_factor},
        "none": {},
    }[name]
    return _build("pruner", classes[name], {**defaults, **options})


def pruner_of(cfg: TuneConfig) -> Any:
    """The run's pruner: :class:`tuning.racing.RacingPruner` at the rungs (steps = total
    episodes at each rung's end, keep ``1 / eta``), or :func:`make_pruner`'s (with racing,
    ``halving`` starts at rung 0 with ``reduction_factor = eta``)."""
    from tuning.racing import RacingPruner

    if cfg.pruner_name == "racing":
        if cfg.pruner_options:
            raise ConfigError("pruner_options: the racing pruner takes its settings from "
                              "racing.min_episodes, racing.eta and racing.min_difference")
        steps = [n * len(cfg.families) for n in cfg.rungs]
        return RacingPruner(steps, cfg.racing.keep, cfg.racing.min_difference)
    if cfg.racing_active:
        return make_pruner(cfg.pruner_name, cfg.pruner_options,
                           cfg.rungs[0] * len(cfg.families), cfg.racing.eta)
    return make_pruner(cfg.pruner_name, cfg.pruner_options, cfg.chunk_size)


# ---------------------------------------------------------------------- studies
def open_study(setup: Setup, worker: int, repair: bool) -> Any:
    """Create (coordinator, ``worker == 0``) or load the study, with this worker's sampler."""
    import optuna

    from tuning.storage import make_storage

    cfg = setup.config
    storage = make_storage(setup.storage_url, heartbeat_interval=cfg.heartbeat_interval,
                           grace_period=cfg.grace_period, max_retry=cfg.max_retry,
                           repair=repair)
    pruner = pruner_of(cfg)
    if worker == 0 and repair:
        directions = (["minimize"] * len(MULTI_OBJECTIVES) if cfg.multi_objective
                      else ["maximize"])
        study = optuna.create_study(storage=storage, study_name=cfg.study_name,
                                    directions=directions, pruner=pruner, load_if_exists=True)
    else:
        try:
            study = optuna.load_study(study_name=cfg.study_name, storage=storage, pruner=pruner)
        except KeyError:
            raise ConfigError(f"study_name: no study {cfg.study_name!r} in "
                              f"{setup.storage_url}") from None
    existing = len(study.get_trials(deepcopy=False))
    study.sampler = sampler_of(cfg, sampler_seed(cfg.seed, worker, existing))
    return study


def sampler_seed(seed: int, worker: int, existing: int) -> int:
    """Sampler seed of worker ``worker`` opening a study that holds ``existing`` trials.

    Mixing in the worker index and the trial count keeps parallel workers and resumed runs
    from drawing the same random samples again, while a run stays reproducible.
    """
    return (int(seed) + 1009 * worker + 7919 * existing) % (2**31 - 1)


def coordinate(setup: Setup, study: Any) -> tuple[int, list[int]]:
    """Check a resumed study matches, recover dead workers' trials, queue missing slots.

    Returns:
        (slots queued, numbers of the trials failed and re-queued).
    """
    from tuning.storage import fail_stale_trials, heartbeat_interval, recover_trials
    from tuning.workers import top_up

    cfg = setup.config
    expected = {"search_space": setup.space.describe(), "batch": cfg.batch_description()}
    n_dir = len(MULTI_OBJECTIVES) if cfg.multi_objective else 1
    if len(study.directions) != n_dir:
        mode = "multi" if len(study.directions) > 1 else "single"
        raise ConfigError(f"study_name: study {cfg.study_name!r} is {mode}-objective; use "
                          "another --study-name (or --storage) for this mode")
    for key, value in expected.items():
        stored = study.user_attrs.get(key)
        if stored is None:
            study.set_user_attr(key, value)
        elif _plain(stored) != _plain(value):
            raise ConfigError(f"study_name: study {cfg.study_name!r} was created with another "
                              f"{key.replace('_', ' ')} ({_diff(stored, value)}); use another "
                              "--study-name to start a new study")
    recovered = recover_trials(study, cfg.max_retry)
    if heartbeat_interval(study._storage):
        fail_stale_trials(study)
    if cfg.racing_active:
        prepare_template(setup, study)
    warm = setup.space.template_params() if cfg.warm_start else None
    return top_up(study, cfg.trials, warm), recovered


def racing_rungs(cfg: TuneConfig) -> list[list[Any]]:
    """The episodes each rung adds (:func:`tuning.racing.rung_specs`)."""
    from tuning.racing import rung_specs

    return rung_specs(cfg.split, cfg.families, cfg.rungs, cfg.difficulty)


def prepare_template(setup: Setup, study: Any) -> bool:
    """The template curves' results on every racing episode, computed once and stored in
    the study (:func:`tuning.racing.ensure_template`); True if computed now."""
    from tuning.racing import ensure_template

    cfg = setup.config
    specs = [s for rung in racing_rungs(cfg) for s in rung]
    return ensure_template(study, cfg.env_id, cfg.env_kwargs, reference_of(setup),
                           setup.space, specs, cfg.seed, cfg.objective)


def reference_of(setup: Setup) -> Any:
    """The template curves (before any re-parameterisation: what ships when no trial beats
    them) with the env's form: what racing, the selection and the guard compare against."""
    from tuning.search_space import Proposal

    return Proposal(setup.base, setup.space.template_form)


def _plain(value: Any) -> Any:
    import json

    return json.loads(json.dumps(value, sort_keys=True, default=str))


def _diff(stored: Mapping[str, Any], value: Mapping[str, Any]) -> str:
    a, b = _plain(stored), _plain(value)
    keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    if not keys:
        return "different"
    k = keys[0]
    return f"{k}: stored {a.get(k)!r}, now {b.get(k)!r}"


def build_objective(setup: Setup, study: Any) -> Any:
    """The trial objective of this process: racing (the template cache read from
    ``study``; multi-objective: :class:`tuning.racing.MultiObjectiveRacing`) or per-trial
    batches in chunks."""
    from tuning.objective import CurveObjective
    from tuning.racing import MultiObjectiveRacing, RacingObjective, load_template

    cfg = setup.config
    if cfg.racing_active and cfg.multi_objective:
        return MultiObjectiveRacing(cfg.env_id, cfg.env_kwargs, reference_of(setup),
                                    setup.space, racing_rungs(cfg), cfg.seed, cfg.objective,
                                    load_template(study), cfg.racing.keep,
                                    stop_dominated=cfg.racing.min_difference is not None)
    if cfg.racing_active:
        return RacingObjective(cfg.env_id, cfg.env_kwargs, reference_of(setup), setup.space,
                               racing_rungs(cfg), cfg.seed, cfg.objective,
                               load_template(study))
    return CurveObjective(cfg.env_id, cfg.env_kwargs, setup.space, cfg.split, cfg.families,
                          cfg.episodes, cfg.chunk_size, cfg.difficulty, cfg.seed,
                          cfg.objective, cfg.multi_objective, cfg.batches)


# ---------------------------------------------------------------------- the run
def write_run_files(cfg: TuneConfig, argv: Sequence[str]) -> Path:
    """The run folder gets the resolved config and the command line."""
    out = make_folder(cfg.out, "out")
    (out / "config.yaml").write_text(
        "# follow-tune: resolved config of the last run (defaults <- --config <- options)\n"
        + yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    (out / "command.txt").write_text(shlex.join([PROG, *argv]) + "\n")
    return out


def worker_main(raw: dict[str, Any], index: int, deadline: float | None,
                run_id: str | None = None) -> None:
    """Entry point of a worker process (``spawn``): rebuild, load the study, run slots
    (recording ``run_id``, the invocation that started it)."""
    from tuning.workers import parent_watch, run_worker

    _quiet()
    cfg = config_from_mapping(raw)
    setup = prepare_light(cfg)
    study = open_study(setup, worker=index, repair=False)
    objective = build_objective(setup, study)
    try:
        run_worker(study, objective, deadline, cfg.max_retry, should_stop=parent_watch(),
                   run_id=run_id, concurrent=cfg.concurrent)
    except KeyboardInterrupt:
        raise SystemExit(EXIT_INTERRUPTED) from None
    raise SystemExit(EXIT_OK)  # failed trials were reported one line each


def prepare_light(cfg: TuneConfig) -> Setup:
    """What a worker needs (the coordinator already checked the rest)."""
    from tuning.search_space import parameterised

    base = load_base_curves(cfg)
    template = parameterised(base, cfg.curves.parameterisation)
    active, form = check_env(cfg, template)
    return Setup(cfg, base, build_space(cfg, template, active, form), cfg.storage_url)


def _quiet() -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    quiet_warnings(optuna.exceptions.ExperimentalWarning)


def run(cfg: TuneConfig, argv: Sequence[str]) -> int:
    """Checks, study, trials, report. Returns the exit code.

    Several invocations may share one study (same ``--storage`` and ``--study-name``): each
    records its id with the trials it runs (``this run`` counts only those), and when its
    queue is empty it waits for the trials the others still run
    (:func:`tuning.workers.wait_for_others`), so ``summary.json`` and ``best_curves.yaml``
    are written from the finished study. If the waiting stops early (``timeout`` or Ctrl-C)
    one line says so; rerunning the same command afterwards rewrites the files.
    """
    import uuid

    from tuning import report
    from tuning.storage import warn
    from tuning.workers import Progress, run_processes, run_worker, wait_for_others

    setup = prepare(cfg)
    out = write_run_files(cfg, argv)
    study = open_study(setup, worker=0, repair=True)
    _queued, recovered = coordinate(setup, study)
    if recovered:
        warn(f"trial(s) {recovered} of dead workers failed and re-queued")
    run_id = uuid.uuid4().hex
    started = time.time()
    deadline = started + cfg.timeout if cfg.timeout else None
    progress = Progress(study, cfg.trials, cfg.multi_objective, enabled=cfg.progress)
    objective: list[Any] = []

    def run_here_now() -> None:
        if not objective:
            objective.append(build_objective(setup, study))
        run_worker(study, objective[0], deadline, cfg.max_retry, on_trial=progress.update,
                   run_id=run_id, concurrent=cfg.concurrent)

    def announce(running: list[int]) -> None:
        warn(f"waiting for trial(s) {running} that other processes are running, so that the "
             "results cover the whole study (Ctrl-C writes them now)")

    try:
        run_here = cfg.workers == 1
        if not run_here:
            resolved = to_mapping(dataclasses.replace(cfg, storage=setup.storage_url))
            args = [(resolved, i, deadline, run_id) for i in range(cfg.workers)]
            codes = run_processes(worker_main, args, study, on_poll=progress.update,
                                  max_retry=cfg.max_retry)
            # a worker died after the others had finished: run its re-queued trial here
            run_here = any(code != 0 for code in codes) and _queued_left(study)
        if run_here:
            run_here_now()
        still_running = wait_for_others(study, run_here_now, deadline, cfg.max_retry,
                                        on_poll=progress.update, announce=announce)
    finally:
        progress.close()
    elapsed = time.time() - started
    return report.finish(setup, study, out, started, elapsed, argv, run_id=run_id,
                         still_running=still_running)


def _queued_left(study: Any) -> bool:
    from optuna.trial import TrialState

    return bool(study.get_trials(deepcopy=False, states=(TrialState.WAITING,)))


def main(argv: Sequence[str] | None = None) -> int:
    """``follow-tune`` entry point; returns the exit code (see the module docstring)."""
    args, argv = parse_command_line(build_parser(), argv)
    if isinstance(args, int):
        return args
    _quiet()

    def body() -> int:
        cfg, _ = resolve_config(args)
        return run(cfg, argv)

    return run_guarded(PROG, args.debug, body, interrupted=(
        EXIT_INTERRUPTED,
        "interrupted; running trials were re-queued, rerun the same command to resume"))


if __name__ == "__main__":
    raise SystemExit(main())
