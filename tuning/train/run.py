"""One training run, new or resumed: set-up, ``learn``, final files, evaluation, plot.

A new run checks everything that can be checked cheaply (env id and kwargs, algorithm options,
optional packages) before it creates the run folder. ``--resume`` loads the model, the
normaliser statistics (and SAC's replay buffer) of the newest complete checkpoint and trains
on to ``total_timesteps``; a run killed at any moment (even SIGKILL) resumes from its last
checkpoint, because checkpoints are written whole or not at all (:mod:`tuning.train.model`).
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import CallbackList

from follow_env.config import ConfigError
from follow_env.evaluation import EpisodeSpec, episode_specs
from tuning.cli import EXIT_OK, write_json
from tuning.policies import MODEL_FILE, CheckpointError, read_manifest
from tuning.train.callbacks import build_callbacks
from tuning.train.config import PROG, TrainConfig
from tuning.train.envs import (
    build_train_env,
    check_env_id,
    eval_kwargs,
    make_env,
    make_eval_envs,
    template_action,
    wrap_normalize,
)
from tuning.train.final_eval import final_evaluation, format_table
from tuning.train.folders import prepare_run
from tuning.train.learning_curve import plot_learning_curve
from tuning.train.model import (
    algo_options,
    coefficient_schedules,
    configure_torch,
    new_model,
    restore_checkpoint,
    save_final,
)
from tuning.train.schedules import CoefficientSchedule

OPTIONAL_PACKAGES = (
    ("progress", ("tqdm", "rich"),
     "progress: the progress bar needs tqdm and rich (pip install rich); or pass --no-progress"),
    ("tensorboard", ("tensorboard",),
     "tensorboard: needs the tensorboard package (pip install tensorboard); "
     "or --set tensorboard=false"),
)
"""(config key, the packages it needs when true, the error otherwise)."""


def check_optional_packages(cfg: TrainConfig) -> None:
    """Raise a ConfigError when a setting that is on needs a package that is not installed."""
    for key, modules, message in OPTIONAL_PACKAGES:
        if getattr(cfg, key) and any(importlib.util.find_spec(m) is None for m in modules):
            raise ConfigError(message)


@dataclass
class Session:
    """What a run (new or resumed) trains with."""

    cfg: TrainConfig
    run: Path
    model: Any
    train_env: Any
    eval_envs: Any  # None when eval.freq is 0
    eval_specs: list[EpisodeSpec]
    checkpoint: Path | None = None
    best_mean_reward: float = -math.inf


def open_session(cfg: TrainConfig, argv: Sequence[str], checkpoint: Path | None,
                 run: Path | None) -> Session:
    """Check everything that can be checked cheaply, then build envs and the model."""
    check_env_id(cfg.env_id)
    check_optional_packages(cfg)
    algo_options(cfg)
    manifest = read_manifest(checkpoint) if checkpoint is not None else None
    probe = make_env(cfg.env_id, eval_kwargs(cfg, cfg.eval.split))  # bad env kwargs fail here
    action = template_action(probe)
    probe.close()
    if manifest is not None and manifest.get("algo") != cfg.algo:
        raise CheckpointError(f"resume: {checkpoint} holds a {manifest.get('algo')} model, "
                              f"the run config says {cfg.algo}")
    run = prepare_run(cfg, argv, resuming=checkpoint is not None)
    configure_torch(cfg)
    venv = build_train_env(cfg)
    try:
        if checkpoint is None:
            venv = wrap_normalize(cfg, venv)
            model = new_model(cfg, venv, run, action)
            best = -math.inf
        else:
            venv, model = restore_checkpoint(cfg, venv, checkpoint, manifest, run)
            best = float(manifest.get("best_mean_reward", -math.inf))
        e = cfg.eval
        specs = episode_specs(e.split, e.families, e.episodes, start=e.start,
                              difficulty=e.difficulty)
        eval_envs = (make_eval_envs(cfg, eval_kwargs(cfg, e.split), len(specs))
                     if e.freq > 0 else None)  # eval.freq 0: no validation to play
    except BaseException:
        _close_quietly(venv)
        raise
    return Session(cfg, run, model, venv, eval_envs, specs, checkpoint, best)


def learn(session: Session) -> tuple[float, int]:
    """Run ``learn`` up to ``total_timesteps``; return (wall time [s], steps done here)."""
    cfg, model = session.cfg, session.model
    start_steps = int(model.num_timesteps)
    remaining = cfg.total_timesteps - start_steps
    callbacks, checkpoints = build_callbacks(
        cfg, session.run, model, session.eval_envs, session.eval_specs,
        resumed=session.checkpoint is not None, best_mean_reward=session.best_mean_reward)
    scheduled = coefficient_schedules(cfg)
    if scheduled:
        callbacks.append(CoefficientSchedule(scheduled, cfg.total_timesteps))
    start = time.perf_counter()
    if remaining > 0:
        try:
            model.learn(total_timesteps=remaining, callback=CallbackList(callbacks),
                        reset_num_timesteps=session.checkpoint is None, tb_log_name=cfg.algo,
                        progress_bar=False)
        except KeyboardInterrupt:
            folder = checkpoints.save()
            print(f"\n{PROG}: interrupted at {model.num_timesteps} steps; checkpoint "
                  f"{folder}; continue with --resume {session.run}", file=sys.stderr)
            raise
        checkpoints.save()  # the end state, so --resume RUN --timesteps MORE extends the run
    return time.perf_counter() - start, int(model.num_timesteps) - start_steps


def _close_quietly(venv: Any) -> None:
    """Close a VecEnv whose worker processes may already be gone (Ctrl-C reaches them too)."""
    with contextlib.suppress(BrokenPipeError, EOFError, ConnectionError):
        venv.close()


def run_training(cfg: TrainConfig, argv: Sequence[str], checkpoint: Path | None = None,
                 run_folder: Path | None = None) -> int:
    """Train, save, evaluate, plot; print a summary. Returns the exit code."""
    session = open_session(cfg, argv, checkpoint, run_folder)
    run_dir = session.run
    origin = f"resumed from {checkpoint} at {session.model.num_timesteps} steps" \
        if checkpoint else "new run"
    print(f"{PROG}: {cfg.algo} on {cfg.env_id}, {cfg.n_envs} env(s) ({cfg.vec_env_kind}), "
          f"{cfg.total_timesteps} steps, seed {cfg.seed}, {origin} -> {run_dir}", flush=True)
    try:
        wall, steps = learn(session)
    finally:
        _close_quietly(session.train_env)
        if session.eval_envs is not None:
            session.eval_envs.close()
    save_final(session.model, run_dir, cfg.algo)
    fps = steps / wall if wall > 0 else math.nan
    print(f"{PROG}: trained {steps} steps in {wall:.1f} s ({fps:.0f} steps/s); "
          f"model {run_dir / MODEL_FILE}", flush=True)
    summary = {"num_timesteps": int(session.model.num_timesteps), "steps_this_session": steps,
               "wall_time_s": wall, "fps": fps}
    if cfg.final_eval.episodes > 0:
        from tuning.policies import load_policy

        policies = {f"{cfg.algo}_final": load_policy(run_dir, device=cfg.device)}
        if (run_dir / "best" / "meta.json").is_file():
            policies[f"{cfg.algo}_best"] = load_policy(run_dir / "best", device=cfg.device)
        report = final_evaluation(cfg, run_dir, policies)
        print(f"{PROG}: final evaluation on {cfg.final_eval.split} "
              f"({len(report['specs'])} scenarios, same env seeds for every policy):")
        print(format_table(report))
        summary["evaluation"] = {k: v["summary"] for k, v in report["results"].items()}
    if cfg.plots:
        title = (f"{cfg.algo.upper()} on {cfg.env_id}: {cfg.n_envs} envs, seed {cfg.seed}, "
                 f"{session.model.num_timesteps} steps")
        figure = plot_learning_curve(run_dir, run_dir / "learning_curve.png", title=title)
        if figure is not None:
            print(f"{PROG}: learning curve {figure}")
    write_json(run_dir / "summary.json", summary)
    return EXIT_OK
