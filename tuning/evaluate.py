"""``follow-eval``: run controllers on identical scenarios and print every docs/design.md §7 metric.

Every controller (see :mod:`follow_env.baselines`: ``follow-only``, ``default``, ``apf``,
``curves:PATH``, ``ppo:PATH``) plays the same episodes: the same scenario (family, seed,
difficulty, or scenario file) and the same env seed ``seed + spec.seed`` (sensor noise), so the
differences in the table are the controllers'. Example::

    follow-eval --controllers follow-only,default,apf,tuned=curves:configs/curves/tuned.yaml \\
        --split test --episodes 20 --workers 2 --out runs/eval --video

prints, for every scenario family and overall, each metric's mean with its 95 % confidence
interval (Student's t for means, ``(low-high)`` Wilson intervals for the rates), a success
matrix (family x controller), plain notes when every controller fails a family, and a failure
cause table (per controller and family: ``count (share)`` of each cause of
:mod:`follow_env.failure` that occurred), and writes to ``--out``:

==================  ==========================================================================
file                 content
==================  ==========================================================================
results.json         ``{"controllers": {NAME: {"overall": {metric: ..., metric_se: ...,
                     metric_ci_low: ..., metric_ci_high: ...}, "per_scenario": {family: {...}},
                     "failures": {family or "overall": {cause: {"count": n, "share": s}}},
                     "episodes": [row, ...]}}, "specs": [...], ...}`` (also ``--json PATH``)
results.csv          one row per (controller, family or ``overall``): mean, se, CI per metric,
                     then ``failure_CAUSE`` (count) and ``failure_CAUSE_share`` per cause
episodes.csv         one row per (controller, episode): every metric, its ``failure`` cause,
                     scenario, env seed
table.md             the printed tables (markdown)
plots/               trajectory plots (first ``--plots`` episodes of each family), ``k(d)``
                     curves, success rate per family
videos/              with ``--video``: a GIF (or MP4) of each plotted episode per controller
command.txt          the command line
==================  ==========================================================================

Exit codes (:class:`tuning.cli.ExitCode`): 0 done, 1 unexpected error, 2 bad option, config
file, controller spec or file (one line).

**Settings.** ``--config FILE`` is a YAML mapping of the options (``controllers``,
``split``, ``families``, ``episodes``, ``seed``, ``workers``, ``out``, ...: the option names,
``-`` or ``_``) plus ``env_kwargs`` (a mapping, what ``--set`` sets); the command line wins
over the file, and ``--set KEY=VALUE`` over ``env_kwargs``. For example::

    controllers: [follow-only, default, apf]
    split: validation
    episodes: 5
    env_kwargs: {lost_timeout: 3.0}

**One env per table.** Every controller plays on the same env (id and kwargs), printed in the
first line and recorded in ``results.json``; a trained model plays only on the env it was
trained on (:func:`resolve_env`). **Scenario files** must be feasible
(:func:`follow_env.scenarios.load_scenario`); ``--allow-infeasible`` runs infeasible ones on
purpose.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import shlex
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from follow_env.baselines import (
    CONTROLLERS,
    DEFAULT_ENV_ID,
    EvaluatedController,
    make_controller,
    make_controllers,
    register_controller,
)
from follow_env.config import ConfigError, merge, read_yaml
from follow_env.evaluation import (
    EpisodeSpec,
    Policy,
    env_seed,
    episode_specs,
    run_episode,
    run_episodes,
    scenario_file_specs,
    summarize,
)
from follow_env.failure import CAUSES, count_causes
from tuning.cli import (
    EXIT_OK,
    OneLineErrorParser,
    add_common_options,
    apply_assignments,
    make_folder,
    options_from_file,
    parse_command_line,
    quiet_warnings,
    run_guarded,
    split_words,
    write_json,
)
from tuning.paired import PairedDifference, paired_difference

PROG = "follow-eval"
OVERALL = "overall"
DEFAULT_CONTROLLERS = "follow-only,default,apf"
MAX_SEED = 2**31 - 1
"""Largest ``--seed`` (env seeds are ``seed + scenario seed``)."""


# ------------------------------------------------------------------ PPO kind
class PPOController(EvaluatedController):
    """A trained policy from ``follow-train`` (``ppo:RUN``, ``ppo:RUN/best``, a checkpoint
    folder or an SB3 ``.zip``), loaded by :func:`tuning.policies.load_policy` (observations
    normalised as in training). The env is built with the run's own ``env_id`` and
    ``env_kwargs`` (from the run folder's ``config.yaml``), so the observation and action
    spaces are those it was trained on; ``--set`` overrides apply on top.

    Args:
        path: what ``load_policy`` accepts.
        label, text: see :class:`~follow_env.baselines.EvaluatedController`.
    """

    kind = "ppo"

    def __init__(self, path: Path, label: str, text: str) -> None:
        super().__init__(label, text)
        self.path = path
        self.run_config = self._run_config(path)
        self._loaded: Any = None

    @staticmethod
    def _run_config(path: Path) -> dict[str, Any]:
        """The ``config.yaml`` of the run the model belongs to ({} for a bare model)."""
        folder = path if path.is_dir() else path.parent
        for candidate in (folder, folder.parent, folder.parent.parent):
            config = candidate / "config.yaml"
            if config.is_file():
                data = read_yaml(config, "ppo")
                return data if isinstance(data, dict) else {}
        return {}

    def loaded(self) -> Any:
        """The :class:`tuning.policies.TrainedPolicy` (loaded once)."""
        if self._loaded is None:
            try:
                from tuning.policies import load_policy
            except ImportError as err:
                raise ConfigError(f"ppo: cannot load trained policies ({err}); install the rl "
                                  "extra: pip install 'follow-env[rl]'") from None
            self._loaded = load_policy(self.path)
        return self._loaded

    def env_id(self, default: str = DEFAULT_ENV_ID) -> str:
        """The env id the model was trained on (its run's ``config.yaml``), else ``default``.

        ``follow-eval`` never lets the model play on another id than the other controllers:
        :func:`resolve_env` makes this the id of the whole table, or refuses the mix.
        """
        return str(self.run_config.get("env_id") or default)

    def trained_env(self) -> tuple[str, dict[str, Any]] | None:
        """``(env_id, env_kwargs)`` of the run the model was trained in, or None when the
        model comes without a run ``config.yaml`` (a bare ``.zip``)."""
        if not self.run_config.get("env_id") and not self.run_config.get("env_kwargs"):
            return None
        return (str(self.run_config.get("env_id") or DEFAULT_ENV_ID),
                dict(self.run_config.get("env_kwargs") or {}))

    def env_kwargs(self, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
        return merge(dict(self.run_config.get("env_kwargs") or {}), dict(base or {}))

    def policy(self, env: Any) -> Policy:
        policy = self.loaded()
        model = getattr(policy, "model", None)
        for name in ("observation_space", "action_space"):
            theirs = getattr(model, name, None)
            # a vector env (the batches follow-eval plays) gives one sub-env's space
            ours = getattr(env, f"single_{name}", None) or getattr(env, name)
            if theirs is not None and theirs.shape != ours.shape:
                raise ConfigError(f"ppo: {self.path} was trained with {name} shape "
                                  f"{theirs.shape}, the env has {ours.shape}; evaluate it on "
                                  "the env it was trained on")
        return policy

    def describe(self) -> dict[str, Any]:
        return super().describe() | {"path": str(self.path)}


def _ppo(argument: str | None, params: dict[str, str], label: str,
         text: str) -> EvaluatedController:
    if not argument:
        raise ConfigError("controller 'ppo': give the model folder, e.g. ppo:runs/train/ppo")
    path = Path(argument)
    if not path.exists():
        raise ConfigError(f"ppo: model not found: {path}")
    return PPOController(path, label, text)


register_controller("ppo", _ppo)


# ------------------------------------------------------------------ the table
@dataclass(frozen=True)
class Column:
    """One metric column: summary key, header, interval kind, decimals."""

    key: str
    header: str
    rate: bool
    digits: int


COLUMNS: tuple[Column, ...] = (
    Column("success_rate", "success", True, 2),
    Column("collision_rate", "collided", True, 2),
    Column("tracking_error_m", "track err [m]", False, 2),
    Column("min_clearance_m", "min clear [m]", False, 3),
    Column("seen_fraction", "seen", False, 3),
    Column("longest_lost_s", "max lost [s]", False, 2),
    Column("path_efficiency", "path eff", False, 2),
    Column("rms_accel", "RMS acc [m/s2]", False, 2),
    Column("rms_jerk", "RMS jerk [m/s3]", False, 1),
    Column("setpoint_jump", "p12 jump", False, 2),
    Column("oscillation_per_m", "osc [1/m]", False, 2),
)
"""The docs/design.md §7 metrics in the printed table (``p12 jump``: m for X, rad for Rz)."""


def cell(summary: Mapping[str, float], column: Column) -> str:
    """``"0.85 (0.64-0.95)"`` for a rate, ``"0.42 ±0.05"`` (95 % half-width) for a mean."""
    mean = summary.get(column.key, math.nan)
    if not math.isfinite(mean):
        return "n/a"
    d = column.digits
    low = summary.get(f"{column.key}_ci_low", math.nan)
    high = summary.get(f"{column.key}_ci_high", math.nan)
    if column.rate:
        return f"{mean:.{d}f} ({low:.{d}f}-{high:.{d}f})"
    half = 0.5 * (high - low) if math.isfinite(low) and math.isfinite(high) else math.nan
    return f"{mean:.{d}f} ±{half:.{d}f}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A pipe table with padded columns (reads in a terminal, renders on GitHub)."""
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(header)]
    lines = ["| " + " | ".join(str(h).ljust(w) for h, w in zip(header, widths)) + " |",
             "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    lines += ["| " + " | ".join(str(c).ljust(w) for c, w in zip(r, widths)) + " |" for r in rows]
    return "\n".join(lines)


# ----------------------------------------------------------------- the result
@dataclass
class EvalResult:
    """Episode rows of every controller on the same specs, plus what was recorded.

    Attributes:
        controllers: label -> :meth:`EvaluatedController.describe` data.
        specs: the episodes, in order.
        rows: label -> metrics rows (``run_episode`` output plus ``env_seed``), spec order.
        trajectories: spec index -> label -> :class:`tuning.plots.Trajectory`.
        videos: paths of the written videos.
        env_id, env_kwargs, seed: how the envs were built and seeded.
    """

    controllers: dict[str, dict[str, Any]]
    specs: list[EpisodeSpec]
    rows: dict[str, list[dict[str, Any]]]
    trajectories: dict[int, dict[str, Any]] = field(default_factory=dict)
    videos: list[str] = field(default_factory=list)
    env_id: str = DEFAULT_ENV_ID
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    seed: int = 0

    @property
    def labels(self) -> list[str]:
        """Controller labels, in the order given."""
        return list(self.rows)

    @property
    def groups(self) -> list[str]:
        """Scenario groups (families or scenario names), in spec order."""
        return list(dict.fromkeys(s.family for s in self.specs))

    def summaries(self) -> dict[str, dict[str, dict[str, float]]]:
        """label -> group (each family and ``"overall"``) -> :func:`summarize` dict."""
        out: dict[str, dict[str, dict[str, float]]] = {}
        for label, rows in self.rows.items():
            per = {g: summarize([r for r, s in zip(rows, self.specs) if s.family == g])
                   for g in self.groups}
            per[OVERALL] = summarize(rows)
            out[label] = per
        return out

    def failures(self) -> dict[str, dict[str, dict[str, int]]]:
        """label -> group (each family and ``"overall"``) -> cause -> episodes
        (:func:`follow_env.failure.count_causes` of the rows' ``failure``)."""
        out: dict[str, dict[str, dict[str, int]]] = {}
        for label, rows in self.rows.items():
            per = {g: count_causes(r.get("failure") for r, s in zip(rows, self.specs)
                                   if s.family == g) for g in self.groups}
            per[OVERALL] = count_causes(r.get("failure") for r in rows)
            out[label] = per
        return out

    def failure_table(self, title: str = "") -> str:
        """The failure cause table: one row per (controller, group), ``count (share)`` of
        each cause that occurred in any row (docs/design.md §7)."""
        failures = self.failures()
        used = [c for c in CAUSES if any(per[g][c] for per in failures.values() for g in per)]
        rows = []
        for label in self.labels:
            for group in [*self.groups, OVERALL]:
                counts = failures[label][group]
                total = sum(counts.values())
                rows.append([label, group, str(total),
                             *(f"{counts[c]} ({counts[c] / total:.2f})" if total else "0"
                               for c in used)])
        return (f"### {title}failure causes (episodes: count (share))\n\n"
                + markdown_table(["controller", "scenario", "episodes", *used], rows))

    def paired(self, baseline: str, metric: str = "success"
               ) -> dict[str, dict[str, PairedDifference]]:
        """label -> group (each family and ``"overall"``) -> the paired difference
        ``label - baseline`` of ``metric`` over the same episodes (:mod:`tuning.paired`)."""
        if baseline not in self.rows:
            raise ConfigError(f"--paired-to: no controller labelled {baseline!r}; choose from "
                              f"{self.labels}")
        base = self.rows[baseline]
        out: dict[str, dict[str, PairedDifference]] = {}
        for label in self.labels:
            if label == baseline:
                continue
            rows, per = self.rows[label], {}
            for group in [*self.groups, OVERALL]:
                index = [i for i, s in enumerate(self.specs)
                         if group == OVERALL or s.family == group]
                per[group] = paired_difference([base[i][metric] for i in index],
                                               [rows[i][metric] for i in index], metric)
            out[label] = per
        return out

    def paired_table(self, baseline: str, title: str = "") -> str:
        """Success of every controller minus ``baseline``'s, per group, paired by episode."""
        diffs = self.paired(baseline)
        rows = [[group, *(diffs[label][group].text() for label in diffs)]
                for group in [*self.groups, OVERALL]]
        return (f"### {title}success minus {baseline}'s, paired by episode (mean [95 % "
                "interval] McNemar p)\n\n"
                + markdown_table(["scenario", *diffs], rows))

    def to_json(self, split: str | None = None, command: str | None = None,
                baseline: str | None = None) -> dict[str, Any]:
        """The results file content (format of the module docstring)."""
        summaries = self.summaries()
        failures = self.failures()
        paired = self.paired(baseline) if baseline else {}
        return {
            "paired_to": baseline,
            "split": split,
            "env_id": self.env_id,
            "env_kwargs": self.env_kwargs,
            "seed": self.seed,
            "command": command,
            "specs": [asdict(s) | {"env_seed": env_seed(s, self.seed)} for s in self.specs],
            "controllers": {
                label: {**self.controllers[label],
                        "overall": summaries[label][OVERALL],
                        "per_scenario": {g: summaries[label][g] for g in self.groups},
                        "failures": {g: _shares(counts)
                                     for g, counts in failures[label].items()},
                        "paired": {g: asdict(d) for g, d in paired.get(label, {}).items()},
                        "episodes": self.rows[label]}
                for label in self.labels},
        }

    def format(self, title: str = "", baseline: str | None = None) -> str:
        """Every table: one per group and overall, the success matrix, the paired differences
        to ``baseline`` (if given), the notes and the failure causes."""
        summaries = self.summaries()
        n_eps = {g: sum(1 for s in self.specs if s.family == g) for g in self.groups}
        blocks = []
        for group in [*self.groups, OVERALL]:
            n = len(self.specs) if group == OVERALL else n_eps[group]
            heading = f"### {title}{group} ({n} episodes per controller)"
            rows = [[label, *(cell(summaries[label][group], c) for c in COLUMNS)]
                    for label in self.labels]
            blocks.append(heading + "\n\n" + markdown_table(
                ["controller", *(c.header for c in COLUMNS)], rows))
        matrix = [[g, *(f"{summaries[label][g]['success_rate']:.2f}" for label in self.labels)]
                  for g in [*self.groups, OVERALL]]
        blocks.append(f"### {title}success rate by scenario\n\n"
                      + markdown_table(["scenario", *self.labels], matrix))
        if baseline is not None and len(self.labels) > 1:
            blocks.append(self.paired_table(baseline, title))
        notes = self.notes(summaries)
        if notes:
            blocks.append("\n".join(f"- {n}" for n in notes))
        blocks.append(self.failure_table(title))
        return "\n\n".join(blocks) + "\n"

    def notes(self, summaries: Mapping[str, Mapping[str, Mapping[str, float]]] | None = None
              ) -> list[str]:
        """Plain statements about groups that no controller masters."""
        summaries = summaries or self.summaries()
        notes = []
        for group in self.groups:
            rates = [summaries[label][group]["success_rate"] for label in self.labels]
            if all(r == 0.0 for r in rates):
                notes.append(f"{group}: every controller failed every episode.")
            elif all(r < 1.0 for r in rates):
                notes.append(f"{group}: every controller failed at least one episode "
                             f"(best success rate {max(rates):.2f}).")
        return notes


def _shares(counts: Mapping[str, int]) -> dict[str, dict[str, float]]:
    """cause -> ``{"count": n, "share": n / episodes}`` (share ``nan`` with no episode)."""
    total = sum(counts.values())
    return {c: {"count": n, "share": n / total if total else math.nan}
            for c, n in counts.items()}


# ----------------------------------------------------------------- the runs
@dataclass(frozen=True)
class Job:
    """Episodes of one controller, run in one env (picklable for worker processes)."""

    controller: str
    env_id: str
    env_kwargs: dict[str, Any]
    items: tuple[tuple[int, EpisodeSpec], ...]
    seed: int
    record: frozenset[int] = frozenset()
    video: frozenset[int] = frozenset()
    video_dir: str | None = None
    video_format: str = "gif"


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "controller"


def run_job(job: Job, controller: EvaluatedController | None = None,
            on_episode: Callable[[], None] | None = None) -> list[tuple[int, dict, Any, Any]]:
    """Play the job's episodes; ``(spec index, row, trajectory or None, video path or None)``.

    The episodes are played as batches on the native vector env (up to
    :data:`BATCH_SIZE` at a time, slots refilled as episodes end); the few whose trajectory is
    kept or that are filmed run alone in a single env. A sub-env plays exactly what a single
    env plays with the same scenario and env seed, so a row depends only on its spec and env
    seed, never on the other episodes (order, batching and ``--workers`` cannot change a
    number).
    """
    ctrl = controller or make_controller(job.controller)
    out = []
    alone = [(i, s) for i, s in job.items if i in job.record or i in job.video]
    batched = [(i, s) for i, s in job.items if i not in job.record and i not in job.video]
    if batched:
        envs = ctrl.make_envs(job.env_id, job.env_kwargs, min(BATCH_SIZE, len(batched)))
        try:
            def done(k: int, row: dict[str, Any]) -> None:
                if on_episode is not None:
                    on_episode()

            rows = run_episodes(envs, ctrl.policy(envs), [s for _, s in batched], job.seed,
                                on_episode=done)
        finally:
            envs.close()
        for (index, spec), row in zip(batched, rows):
            row["env_seed"] = env_seed(spec, job.seed)
            out.append((index, row, None, None))
    for index, spec in alone:
        out.append((index, *_play_one(ctrl, job, index, spec)))
        if on_episode is not None:
            on_episode()
    return sorted(out, key=lambda item: item[0])


BATCH_SIZE = 32
"""Episodes one vector env of ``follow-eval`` plays at a time."""


def _play_one(ctrl: EvaluatedController, job: Job, index: int, spec: EpisodeSpec
              ) -> tuple[dict, Any, str | None]:
    """One episode in a fresh env: (row, trajectory or None, video path or None)."""
    from tuning.plots import FrameRecorder, TrajectoryRecorder, write_video

    filmed = index in job.video and job.video_dir is not None
    env = ctrl.make_env(job.env_id, job.env_kwargs, render_mode="rgb_array" if filmed else None)
    recorder = TrajectoryRecorder() if index in job.record else None
    frames = FrameRecorder() if filmed else None
    hooks = [h for h in (recorder, frames) if h is not None]

    def on_step(e: Any, info: dict) -> None:
        for hook in hooks:
            hook(e, info)

    seed = env_seed(spec, job.seed)
    try:
        row = run_episode(env, ctrl.policy(env), spec, seed=seed,
                          on_step=on_step if hooks else None)
        fps = env.metadata.get("render_fps", 20)
    finally:
        env.close()
    row["env_seed"] = seed
    trajectory = recorder.finish(ctrl.label, row) if recorder is not None else None
    video = None
    if frames is not None:
        name = f"{_safe(ctrl.label)}_{_safe(spec.family)}_{spec.seed}.{job.video_format}"
        video = str(write_video(frames.frames, Path(str(job.video_dir)) / name,
                                fps / frames.every))
    return row, trajectory, video


def _quiet() -> None:
    quiet_warnings(DeprecationWarning)


def _run_job_quiet(job: Job) -> list[tuple[int, dict, Any, Any]]:
    _quiet()
    return run_job(job)


def _chunks(n: int, parts: int) -> list[list[int]]:
    return [list(c) for c in np.array_split(np.arange(n), max(1, min(parts, n))) if len(c)]


def _robot_kwargs(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` without what a controller itself is made of (its curves, its
    avoidance law ``controller.avoidance``, the reference ``driver`` and its gains): what must
    be equal for a fair comparison."""
    out = {k: v for k, v in kwargs.items() if k not in ("curves", "driver", "reference")}
    controller = dict(out.get("controller") or {})
    controller.pop("avoidance", None)
    if controller:
        out["controller"] = controller
    else:
        out.pop("controller", None)
    return out


def evaluate(controllers: Sequence[EvaluatedController | str], specs: Sequence[EpisodeSpec],
             env_id: str | None = None, env_kwargs: Mapping[str, Any] | None = None,
             seed: int = 0, workers: int = 1, progress: bool = False,
             record: Sequence[int] = (), video: Sequence[int] = (),
             video_dir: str | Path | None = None, video_format: str = "gif") -> EvalResult:
    """Run every controller on every spec (identical scenarios and env seeds).

    Args:
        controllers: :class:`EvaluatedController` objects or spec texts (``"apf"``,
            ``"curves:PATH"``).
        specs: the episodes (e.g. :func:`follow_env.evaluation.episode_specs`).
        env_id: Gymnasium id; ``None``: a PPO model's training env, else the default id
            (:func:`resolve_env`).
        env_kwargs: ``gym.make`` kwargs for every controller (deep-merged under theirs; on
            top of a PPO model's training kwargs).
        seed: env-seed offset; episode ``spec`` runs with ``seed + spec.seed``.
        workers: processes; 1 runs here. Results do not depend on it.
        progress: show a progress bar (stderr).
        record: spec indices whose trajectories are kept (for plots).
        video: spec indices to film (needs ``video_dir``).
        video_dir: folder of the videos.
        video_format: ``"gif"`` or ``"mp4"``.

    Returns:
        The :class:`EvalResult`; ``rows[label][i]`` is episode ``specs[i]``.
    """
    from tqdm import tqdm

    ctrls = [make_controller(c) if isinstance(c, str) else c for c in controllers]
    labels = [c.label for c in ctrls]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"controllers: labels must be unique, got {labels}")
    env_id, kwargs = resolve_env(ctrls, env_id, dict(env_kwargs or {}))
    for ctrl in ctrls:  # one env per table (see resolve_env)
        if ctrl.env_id(env_id) != env_id:
            raise ConfigError(f"controllers: {ctrl.label!r} plays on {ctrl.env_id(env_id)}, "
                              f"not {env_id}; one table compares controllers on one env "
                              "(see resolve_env)")
        own = _robot_kwargs(ctrl.env_kwargs(kwargs))
        if own != _robot_kwargs(kwargs):
            raise ConfigError(f"controllers: {ctrl.label!r} plays with other env_kwargs "
                              f"({_first_difference(kwargs, own)}); one table compares "
                              "controllers on one env (see resolve_env)")
    video_set = frozenset(video) if video_dir is not None else frozenset()
    items = tuple(enumerate(specs))
    # several chunks per controller: the workers stay busy and the progress bar moves
    parts = 1 if workers <= 1 else max(math.ceil(4 * workers / len(ctrls)),
                                       math.ceil(len(items) / 20))
    jobs: list[tuple[EvaluatedController, Job]] = []
    for ctrl in ctrls:
        for chunk in _chunks(len(items), parts):
            jobs.append((ctrl, Job(ctrl.text, env_id, kwargs, tuple(items[i] for i in chunk),
                                   int(seed), frozenset(record), video_set,
                                   str(video_dir) if video_dir is not None else None,
                                   video_format)))
    rows: dict[str, list[Any]] = {label: [None] * len(items) for label in labels}
    trajectories: dict[int, dict[str, Any]] = {}
    videos: list[str] = []
    bar = tqdm(total=len(items) * len(ctrls), desc="episodes", unit="ep", disable=not progress,
               dynamic_ncols=True, file=sys.stderr)

    def collect(ctrl: EvaluatedController, results: list[tuple[int, dict, Any, Any]]) -> None:
        for index, row, trajectory, path in results:
            rows[ctrl.label][index] = row
            if trajectory is not None:
                trajectories.setdefault(index, {})[ctrl.label] = trajectory
            if path is not None:
                videos.append(path)

    try:
        if workers <= 1:
            for ctrl, job in jobs:
                collect(ctrl, run_job(job, ctrl, on_episode=bar.update))
        else:
            _run_parallel(jobs, workers, bar, collect)
    finally:
        bar.close()
    ordered = {i: {lab: trajectories[i][lab] for lab in labels if lab in trajectories[i]}
               for i in sorted(trajectories)}
    return EvalResult(controllers={c.label: c.describe() for c in ctrls}, specs=list(specs),
                      rows=rows, trajectories=ordered, videos=sorted(videos), env_id=env_id,
                      env_kwargs=kwargs, seed=int(seed))


def _run_parallel(jobs: Sequence[tuple[EvaluatedController, Job]], workers: int, bar: Any,
                  collect: Callable[[EvaluatedController, list], None]) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(_run_job_quiet, job): (ctrl, job) for ctrl, job in jobs}
        for future in as_completed(futures):
            ctrl, job = futures[future]
            collect(ctrl, future.result())
            bar.update(len(job.items))


# ----------------------------------------------------------------- the specs
def build_specs(split: str, families: Sequence[str], scenarios: Sequence[str], episodes: int,
                difficulty: float | None = None, start: int = 0) -> list[EpisodeSpec]:
    """``episodes`` per family (seeds ``start..`` of ``split``) and per scenario file.

    Raises:
        ConfigError: unknown family, ``episodes < 1``, a missing, unreadable, bad or
            infeasible scenario file (infeasible ones pass inside
            :func:`follow_env.scenarios.allowing_infeasible`).
    """
    from follow_env.scenarios import FAMILIES

    if episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1, got {episodes}")
    for family in families:
        if family not in FAMILIES:
            raise ConfigError(f"--families: unknown family {family!r}; choose from "
                              f"{list(FAMILIES)}")
    from follow_env.scenarios import load_scenario

    for path in scenarios:
        try:
            load_scenario(path)
        except ConfigError as err:
            message = str(err).removeprefix("scenario: ")
            raise ConfigError(f"--scenarios: {message}") from None
    specs = episode_specs(split, families, episodes, start=start, difficulty=difficulty)
    return specs + scenario_file_specs(scenarios, episodes)


def record_indices(specs: Sequence[EpisodeSpec], per_group: int) -> list[int]:
    """Indices of the first ``per_group`` specs of each family / scenario file."""
    seen: dict[str, int] = {}
    out = []
    for i, spec in enumerate(specs):
        if seen.get(spec.family, 0) < per_group:
            out.append(i)
            seen[spec.family] = seen.get(spec.family, 0) + 1
    return out


def scenario_of(spec: EpisodeSpec) -> Any:
    """The :class:`~follow_env.scenarios.Scenario` a spec plays."""
    options = spec.options()
    if "scenario" in options:
        return options["scenario"]
    from follow_env.scenarios import generate

    return generate(spec.family, spec.seed, spec.difficulty)


# ----------------------------------------------------------------- the files
def write_csvs(result: EvalResult, out: Path) -> tuple[Path, Path]:
    """``results.csv`` (controller x group summaries) and ``episodes.csv`` (every episode)."""
    summaries = result.summaries()
    metrics = [k for k in summaries[result.labels[0]][OVERALL] if k != "episodes"
               and not k.endswith(("_se", "_ci_low", "_ci_high"))]
    header = ["controller", "scenario", "episodes"]
    for m in metrics:
        header += [m, f"{m}_se", f"{m}_ci_low", f"{m}_ci_high"]
    failures = result.failures()
    for c in CAUSES:
        header += [f"failure_{c}", f"failure_{c}_share"]
    results_path = out / "results.csv"
    with open(results_path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for label in result.labels:
            for group in [*result.groups, OVERALL]:
                s = summaries[label][group]
                line: list[Any] = [label, group, int(s["episodes"])]
                for m in metrics:
                    line += [_num(s.get(k, math.nan)) for k in
                             (m, f"{m}_se", f"{m}_ci_low", f"{m}_ci_high")]
                for share in _shares(failures[label][group]).values():
                    line += [share["count"], _num(share["share"])]
                writer.writerow(line)
    episodes_path = out / "episodes.csv"
    keys = list(dict.fromkeys(k for rows in result.rows.values() for r in rows for k in r))
    with open(episodes_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["controller", *keys])
        writer.writeheader()
        for label, rows in result.rows.items():
            for r in rows:
                writer.writerow({"controller": label,
                                 **{k: _num(v) if isinstance(v, float) else v
                                    for k, v in r.items()}})
    return results_path, episodes_path


def _num(value: float) -> str:
    return f"{value:.6g}" if math.isfinite(value) else ""


def active_curves(ctrls: Sequence[EvaluatedController], result: EvalResult) -> tuple[str, ...]:
    """The curves the env's base uses (``k_x, k_rz`` differential, ``k_x, k_y`` omni)."""
    for ctrl in ctrls:
        if ctrl.curves() is not None:
            env = ctrl.make_env(result.env_id, result.env_kwargs)
            try:
                return tuple(env.unwrapped.active_curves)
            finally:
                env.close()
    return ("k_x", "k_y", "k_rz")


def write_plots(result: EvalResult, ctrls: Sequence[EvaluatedController], out: Path) -> list[Path]:
    """Trajectory plots of the recorded specs, the ``k(d)`` curves, the success bars."""
    from tuning import plots

    written = []
    folder = out / "plots"
    for index, trajectories in result.trajectories.items():
        spec = result.specs[index]
        scenario = scenario_of(spec)
        difficulty = "" if spec.scenario_file else f", difficulty {spec.difficulty:.2f}"
        title = f"{spec.family} (seed {spec.seed}{difficulty})"
        name = f"trajectories_{_safe(spec.family)}_{spec.seed}.png"
        written.append(plots.plot_trajectories(scenario, list(trajectories.values()),
                                               folder / name, title))
    curves = {c.label: c.curves() for c in ctrls if c.curves() is not None}
    if curves:
        colours = {c.label: plots.COLOURS[i % len(plots.COLOURS)] for i, c in enumerate(ctrls)}
        written.append(plots.plot_curves(curves, folder / "curves.png",
                                         active_curves(ctrls, result), colours))
    written.append(plots.plot_success(result.summaries(), [*result.groups, OVERALL],
                                      folder / "success.png"))
    return written


# -------------------------------------------------------------------- the CLI
def build_parser() -> argparse.ArgumentParser:
    """The ``follow-eval`` argument parser."""
    from follow_env.scenarios import FAMILIES

    p = OneLineErrorParser(prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
                description="Run controllers on identical scenarios (same scenario seeds and "
                            "env seeds) and print every episode metric (docs/design.md §7) "
                            "with a 95% confidence interval, per scenario family and overall.",
                epilog="controllers: follow-only, default, apf[:eta=V,rho0=V,d_min=V,"
                       "max_offset=V], curves:PATH, ppo:PATH; LABEL=SPEC renames one.\n"
                       "files in --out: results.json, results.csv, episodes.csv, table.md, "
                       "plots/, videos/, command.txt.")
    a = p.add_argument
    a("--controllers", nargs="+", default=[DEFAULT_CONTROLLERS], metavar="SPEC",
      help="Controllers to compare, comma- or space-separated (default: "
           f"{DEFAULT_CONTROLLERS}).")
    a("--split", choices=("train", "validation", "test"), default="test",
      help="Scenario split the family seeds come from (default: test).")
    a("--families", nargs="+", metavar="FAMILY",
      help=f"Scenario families, comma- or space-separated (default: all of {list(FAMILIES)}, "
           "or none when --scenarios is given).")
    a("--scenarios", nargs="+", default=[], metavar="FILE",
      help="Scenario YAML files to run as well (each --episodes times with different env "
           "seeds).")
    a("--allow-infeasible", action="store_true",
      help="Run --scenarios files that fail the feasibility check on purpose (default: refuse "
           "them with the problem).")
    a("--episodes", type=int, default=10,
      help="Episodes per family and per scenario file (default: 10).")
    a("--difficulty", type=float,
      help="Fixed family difficulty in [0, 1] (default: drawn per scenario from its seed).")
    a("--start", type=int, default=0,
      help="Index of the first seed of the split to use (default: 0).")
    a("--seed", type=int, default=0,
      help="Env-seed offset: episode of scenario seed s runs with env seed SEED + s "
           "(default: 0).")
    a("--env-id", default=None,
      help=f"Gymnasium id of every controller's env (default: the env a ppo: model was trained "
           f"on, else {DEFAULT_ENV_ID}); a model trained on another env is refused.")
    a("--workers", type=int, default=1,
      help="Worker processes; the results do not depend on it (default: 1).")
    a("--out", default="runs/eval", metavar="DIR", help="Output folder (default: runs/eval).")
    a("--json", metavar="PATH", help="Also write the results JSON here (default: "
                                     "OUT/results.json only).")
    a("--plots", type=int, default=1, metavar="N",
      help="Trajectory plots of the first N episodes of each family or file; 0 for none "
           "(default: 1).")
    a("--paired-to", default="auto", metavar="LABEL",
      help="Controller the others are compared with, episode by episode (success difference, "
           "95%% interval, McNemar p); 'none' for no such table (default: 'default' when it "
           "is among the controllers).")
    a("--video", action="store_true",
      help="Also film each plotted episode for every controller (default: off).")
    a("--video-format", choices=("gif", "mp4"), default="gif",
      help="Video format; mp4 needs imageio[ffmpeg] (default: gif).")
    add_common_options(
        p, config_help="YAML file of these options (option names as keys, e.g. episodes: 5) "
                       "and env_kwargs (a mapping of env keyword arguments for every "
                       "controller); the command line wins over the file (default: none).",
        set_help="Env keyword argument for every controller, over the file's env_kwargs, e.g. "
                 "--set lost_timeout=3 --set sensors.lidar.noise_std=0.02")
    return p


def _first_difference(a: Any, b: Any, path: str = "") -> str:
    """Dotted key of the first difference of two (nested) mappings, and both values."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        for key in sorted(set(a) | set(b), key=str):
            if a.get(key) != b.get(key):
                return _first_difference(a.get(key), b.get(key),
                                         f"{path}.{key}" if path else str(key))
    return f"{path or 'env_kwargs'}: {a!r} vs {b!r}"


def resolve_env(ctrls: Sequence[EvaluatedController], env_id: str | None,
                overrides: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    """The one env every controller of the table plays on: ``(env_id, env_kwargs)``.

    A table compares controllers, so all of them play the same robot, sensors and scenarios.
    A trained model (``ppo:RUN``) can only play the env it was trained on (observation and
    action spaces, robot), so that env becomes the table's: its ``env_id``, and its training
    ``env_kwargs`` for every controller (``--set`` overrides on top). Running the model on
    its env and the others on ``--env-id`` in one table -- what an env per row would show --
    compares robots rather than controllers, and a table read without its env column tells
    the wrong story; so the mix is refused with one line saying what to run instead (one
    evaluation per env).

    Args:
        ctrls: the controllers.
        env_id: ``--env-id``, or None when not given.
        overrides: the ``--set`` env kwargs.

    Raises:
        ConfigError: ``--env-id`` differs from a model's training env, or two models were
            trained on different envs.
    """
    trained = [(c, env) for c in ctrls if isinstance(c, PPOController)
               and (env := c.trained_env()) is not None]
    if not trained:
        return env_id or DEFAULT_ENV_ID, dict(overrides)
    first, (first_id, first_kwargs) = trained[0]
    for ctrl, (other_id, other_kwargs) in trained[1:]:
        if other_id != first_id:
            raise ConfigError(f"--controllers: {first.label!r} was trained on {first_id} and "
                              f"{ctrl.label!r} on {other_id}; one table compares controllers "
                              "on one env: evaluate them in separate runs")
        if other_kwargs != first_kwargs:
            raise ConfigError(f"--controllers: {first.label!r} and {ctrl.label!r} were "
                              "trained with different env_kwargs ("
                              f"{_first_difference(first_kwargs, other_kwargs)}); one table "
                              "compares controllers on one env: evaluate them in separate runs")
    if env_id is not None and env_id != first_id:
        raise ConfigError(f"--env-id: {first.label!r} was trained on {first_id}, not {env_id}; "
                          "one table compares controllers on one env: drop --env-id to "
                          f"evaluate every controller on {first_id}, or leave {first.label!r} "
                          "out")
    return first_id, merge(first_kwargs, overrides)


def build_controllers(texts: Sequence[str]) -> list[EvaluatedController]:
    """:func:`~follow_env.baselines.make_controllers`, every error naming its spec.

    A ``curves:PATH`` file is read by :func:`~follow_env.config.read_yaml` first,
    so a directory, a binary file, a YAML error or a duplicate key is one line naming the
    file; a bad curve inside the file is prefixed with the spec, so with several ``curves:``
    controllers the message says which file it is.
    """
    from follow_env.baselines import split_list, split_spec

    items = split_list(",".join(texts))
    for item in items:
        try:
            _label, kind, argument, _params = split_spec(item)
        except ConfigError:
            continue  # make_controllers reports it
        if kind == "curves" and argument:
            read_yaml(argument, f"--controllers {item}")
            try:
                make_controller(item)
            except ConfigError as err:
                if argument in str(err):
                    raise
                raise ConfigError(f"--controllers {item}: {err}") from None
            except (OSError, UnicodeDecodeError) as err:
                raise ConfigError(f"--controllers {item}: {argument}: {err}") from None
    return make_controllers(",".join(items)) if items else make_controllers("")


def check_envs(ctrls: Sequence[EvaluatedController], env_id: str,
               env_kwargs: Mapping[str, Any]) -> None:
    """Build each controller's env and policy once: bad kwargs or models fail before any
    episode runs."""
    import gymnasium as gym

    for ctrl in ctrls:
        try:
            env = ctrl.make_env(env_id, env_kwargs)
        except gym.error.Error as err:
            raise ConfigError(f"--env-id: {err}") from None
        try:
            ctrl.policy(env)
        finally:
            env.close()


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Everything after parsing; returns the exit code."""
    from follow_env.scenarios import FAMILIES, allowing_infeasible

    if not 0 <= args.seed <= MAX_SEED:
        raise ConfigError(f"--seed: must be in [0, {MAX_SEED}], got {args.seed}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} is a file, not a folder")
    ctrls = build_controllers(args.controllers)
    if args.families is None:
        families = [] if args.scenarios else list(FAMILIES)
    else:
        families = split_words(args.families)
    if args.difficulty is not None and not 0.0 <= args.difficulty <= 1.0:
        raise ConfigError(f"--difficulty: must be in [0, 1], got {args.difficulty}")
    if args.workers < 1:
        raise ConfigError(f"--workers: must be >= 1, got {args.workers}")
    if args.plots < 0:
        raise ConfigError(f"--plots: must be >= 0, got {args.plots}")
    with allowing_infeasible(args.allow_infeasible):
        return _run(args, argv, ctrls, families, out)


def _run(args: argparse.Namespace, argv: Sequence[str], ctrls: Sequence[EvaluatedController],
         families: list[str], out: Path) -> int:
    """:func:`run` after the option checks (inside ``--allow-infeasible``'s setting)."""
    specs = build_specs(args.split, families, args.scenarios, args.episodes, args.difficulty,
                        args.start)
    if not specs:
        raise ConfigError("--families/--scenarios: nothing to evaluate")
    overrides = apply_assignments(merge(args.env_kwargs, {}), args.overrides)
    env_id, env_kwargs = resolve_env(ctrls, args.env_id, overrides)
    check_envs(ctrls, env_id, env_kwargs)
    make_folder(out, "--out")
    if args.json:
        make_folder(Path(args.json).parent, "--json")
        if Path(args.json).is_dir():
            raise ConfigError(f"--json: {args.json} is a folder, not a file")
    command = " ".join([PROG, *map(shlex.quote, argv)])
    (out / "command.txt").write_text(command + "\n")
    record = record_indices(specs, args.plots)
    labels = [c.label for c in ctrls]
    baseline = {"auto": "default" if "default" in labels else None,
                "none": None}.get(args.paired_to, args.paired_to)
    if baseline is not None and baseline not in labels:
        raise ConfigError(f"--paired-to: no controller labelled {baseline!r}; choose from "
                          f"{labels}, 'auto' or 'none'")
    result = evaluate(ctrls, specs, env_id, env_kwargs, args.seed, args.workers,
                      progress=not args.no_progress, record=record,
                      video=record if args.video else (),
                      video_dir=out / "videos" if args.video else None,
                      video_format=args.video_format)
    where = ", ".join(families + [Path(s).name for s in args.scenarios])
    text = (f"follow-eval: env {env_id}, split {args.split}, {args.episodes} episode(s) per "
            f"scenario group ({where}), env seed = {args.seed} + scenario seed\n\n"
            + result.format(title=f"{args.split} · ", baseline=baseline))
    print(text, end="")
    (out / "table.md").write_text(text)
    data = result.to_json(args.split, command, baseline)
    write_json(out / "results.json", data)
    if args.json:
        write_json(Path(args.json), data)
    write_csvs(result, out)
    figures = write_plots(result, ctrls, out)
    print(f"\nresults: {out}/results.json, results.csv, episodes.csv, table.md; "
          f"{len(figures)} figure(s) in {out}/plots; {len(result.videos)} video(s)"
          + (f" in {out}/videos" if result.videos else ""))
    return EXIT_OK


def settings(parser: argparse.ArgumentParser, args: argparse.Namespace,
             argv: Sequence[str]) -> argparse.Namespace:
    """The options with ``--config FILE`` applied: the file's values become the defaults and
    the command line is parsed again over them (so it wins); the file's ``env_kwargs`` are
    ``args.env_kwargs`` (``{}`` without a file).

    Raises:
        ConfigError: the file is unreadable, has an unknown key or a value of the wrong kind.
    """
    if not args.config:
        args.env_kwargs = {}
        return args
    defaults, extras = options_from_file(parser, args.config, extra=("env_kwargs",))
    env_kwargs = extras.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ConfigError(f"--config {args.config}: env_kwargs: expected a mapping, got "
                          f"{env_kwargs!r}")
    parser.set_defaults(**defaults)
    merged = parser.parse_args(argv)
    merged.env_kwargs = env_kwargs
    return merged


def main(argv: Sequence[str] | None = None) -> int:
    """``follow-eval`` entry point; returns the exit code (see the module docstring)."""
    parser = build_parser()
    args, argv = parse_command_line(parser, argv)
    if isinstance(args, int):
        return args
    _quiet()
    return run_guarded(PROG, args.debug, lambda: run(settings(parser, args, argv), argv),
                       bad_input=(ConfigError, FileNotFoundError))


__all__ = [
    "COLUMNS",
    "CONTROLLERS",
    "EvalResult",
    "PPOController",
    "build_controllers",
    "build_specs",
    "evaluate",
    "main",
    "make_controller",
    "make_controllers",
    "record_indices",
    "resolve_env",
]


if __name__ == "__main__":
    raise SystemExit(main())
