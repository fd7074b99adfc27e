"""The ``follow-train`` command line: options, config precedence, ``main``.

Precedence, last wins: the defaults of :class:`~tuning.train.config.TrainConfig` (the values
of ``configs/train/ppo.yaml``), the ``--config`` file (or, with ``--resume``, the run's own
``config.yaml``), the flags, ``--env-kwargs``, ``--set KEY=VALUE``. Exit codes are
:class:`tuning.cli.ExitCode`'s.
"""

from __future__ import annotations

import argparse
import dataclasses
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

from follow_env.config import ConfigError, merge
from tuning.cli import (
    EXIT_INTERRUPTED,
    OneLineErrorParser,
    add_common_options,
    config_keys,
    gather_settings,
    parse_command_line,
    parse_value,
    quiet_warnings,
    run_guarded,
    show,
)
from tuning.policies import CHECKPOINT_DIR, remove_stale_temporaries
from tuning.train.config import PROG, TrainConfig, check_resume_config, config_from_mapping
from tuning.train.folders import locate_checkpoint, saved_config
from tuning.train.run import run_training

RUN_FOLDER_HELP = """\
run folder (--out): model.zip, vecnormalize.pkl, meta.json (final model, SHA-256 manifest),
  best/ (best validation model), checkpoints/step_NNNNNNNNN/ (what --resume reads),
  config.yaml (resolved config), command.txt (every command line of the run),
  evaluations.csv/.npz (periodic validation), training_episodes.csv (every training
  episode: timesteps, return, length, collisions, success), evaluation.json and
  evaluation.csv (final policy vs default curves), learning_curve.png, tb/ (TensorBoard).
load a trained policy for follow_env.evaluation: tuning.policies.load_policy(OUT)."""

EXIT_HELP = """\
exit codes: 0 done, 1 unexpected error, 2 bad config, option or damaged checkpoint (one
  error line), 130 interrupted (a checkpoint of the current state is written first;
  continue with --resume OUT)."""


def build_parser() -> argparse.ArgumentParser:
    """The ``follow-train`` argument parser (defaults shown are :class:`TrainConfig`'s)."""
    d = TrainConfig()
    keys = "\n".join(f"  {k} = {show(v)}" for k, v in config_keys(d, expand=("ppo", "sac")))
    description = textwrap.fill(
        "Train a stable-baselines3 policy (PPO, or SAC) that schedules the patent "
        "controller's gain curves at every control step, on the training scenarios, with "
        "periodic validation, atomic checkpoints and a final comparison with the default "
        "curves on the validation split.", 92)
    epilog = (f"{RUN_FOLDER_HELP}\n\n{EXIT_HELP}\n\nconfig keys and their defaults (YAML "
              "file or --set KEY=VALUE;\nentries of env_kwargs, ppo and sac merge into the "
              f"defaults; sac.* are used with --algo sac):\n{keys}")
    p = OneLineErrorParser(prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
                description=description, epilog=epilog)
    a = p.add_argument
    a("--algo", help=f"Algorithm: ppo or sac (default: {d.algo}).")
    a("--env-id", help=f"Gymnasium id of a follow-env environment (default: {d.env_id}).")
    a("--env-kwargs", metavar="YAML",
      help="gym.make keyword arguments as a YAML mapping, merged into env_kwargs, e.g. "
           "'{scenario: pillars, difficulty: 0.5}' (default: {reward: {alive: 1.0}}).")
    a("--n-envs", type=int, help=f"Environment copies stepped together (default: {d.n_envs}).")
    a("--timesteps", type=int, metavar="N",
      help=f"Total environment steps of the run (default: {d.total_timesteps}).")
    a("--seed", type=int, help=f"Seed of torch, numpy and the envs (default: {d.seed}).")
    a("--out", metavar="DIR", help=f"Run folder (default: {d.out}).")
    a("--normalize", action=argparse.BooleanOptionalAction, default=None,
      help="Normalise observations and rewards with VecNormalize, saved with the model "
           f"(default: {show(d.normalize.enabled)}).")
    a("--eval-freq", type=int, metavar="STEPS",
      help=f"Validate every this many steps; 0 never (default: {d.eval.freq}).")
    a("--eval-episodes", type=int, metavar="N",
      help=f"Validation episodes per family at each evaluation (default: {d.eval.episodes}).")
    a("--checkpoint-freq", type=int, metavar="STEPS",
      help=f"Checkpoint every this many steps; 0 never (default: {d.checkpoint.freq}).")
    a("--final-episodes", type=int, metavar="N",
      help="Episodes per family of the final evaluation; 0 skips it "
           f"(default: {d.final_eval.episodes}).")
    a("--compare-curves", nargs="+", metavar="YAML",
      help="Curve files (e.g. follow-tune's best_curves.yaml) to play beside the trained "
           "policy and the default curves in the final evaluation (default: none).")
    a("--resume", metavar="PATH",
      help="Continue a run from a checkpoint folder, or from the newest checkpoint of a run "
           "folder; its config.yaml is the base config (default: start a new run).")
    add_common_options(
        p, config_help="Training config file, merged over the built-in defaults (default: none, "
                       "i.e. the values of configs/train/ppo.yaml; configs/train/sac.yaml is "
                       "the SAC variant).",
        set_help="Set any config key, e.g. --set ppo.learning_rate=3e-4 --set "
                 "env_kwargs.scenario=pillars")
    return p


FLAG_KEYS = {
    "algo": "algo", "env_id": "env_id", "n_envs": "n_envs", "timesteps": "total_timesteps",
    "seed": "seed", "out": "out", "normalize": "normalize.enabled", "eval_freq": "eval.freq",
    "eval_episodes": "eval.episodes", "checkpoint_freq": "checkpoint.freq",
    "final_episodes": "final_eval.episodes", "compare_curves": "final_eval.compare_curves",
}
"""argparse dest -> config key."""


def resolve_config(args: argparse.Namespace, base: Mapping[str, Any] | None = None
                   ) -> TrainConfig:
    """Defaults <- ``base`` (a resumed run's config) or config file <- flags <- ``--set``."""
    if base is not None and args.config:
        raise ConfigError("--config: not allowed with --resume (the run's config.yaml is used; "
                          "change single keys with --set)")
    source = args.config or "config"

    def merge_env_kwargs(raw: dict[str, Any]) -> None:
        if args.env_kwargs is None:
            return
        value = parse_value(args.env_kwargs, "--env-kwargs")
        if not isinstance(value, dict):
            raise ConfigError(f"--env-kwargs: expected a YAML mapping, got {value!r}")
        raw["env_kwargs"] = merge(raw.get("env_kwargs", {}), value)

    raw = gather_settings(args, FLAG_KEYS, base, between=merge_env_kwargs)
    return config_from_mapping(raw, source)


def _quiet() -> None:
    try:
        from tqdm import TqdmExperimentalWarning
    except ImportError:
        extra: tuple[type[Warning], ...] = ()
    else:
        extra = (TqdmExperimentalWarning,)
    quiet_warnings(*extra, modules=("stable_baselines3",))


def main(argv: Sequence[str] | None = None) -> int:
    """``follow-train`` entry point; returns the exit code (see the module docstring)."""
    args, argv = parse_command_line(build_parser(), argv)
    if isinstance(args, int):
        return args
    _quiet()

    def body() -> int:
        checkpoint = run_folder = None
        base = None
        if args.resume:
            checkpoint, run_folder = locate_checkpoint(args.resume)
            base = saved_config(run_folder)
            base.setdefault("out", str(run_folder))
            remove_stale_temporaries(run_folder / CHECKPOINT_DIR)
            remove_stale_temporaries(run_folder)
        cfg = resolve_config(args, base)
        if run_folder is not None:
            if args.out is None:
                cfg = dataclasses.replace(cfg, out=str(run_folder))
            check_resume_config(config_from_mapping(base), cfg, run_folder)
        return run_training(cfg, argv, checkpoint, run_folder)

    return run_guarded(PROG, args.debug, body, interrupted=(EXIT_INTERRUPTED, None))
