"""``follow-train``: learn gain scheduling with stable-baselines3 (PPO, or SAC with ``--algo``).

The env's action is the set of gain curves ``k_x(d), k_y(d), k_rz(d)`` (docs/design.md
§4.5); a policy that changes it at every control step schedules the patent's potential-field
gains with the situation, where the Optuna tuner finds one fixed set. Run
``follow-train --help`` for every option and its default. A run:

1. reads the YAML config (``--config``, merged over the defaults of :class:`TrainConfig`, the
   same values as ``configs/train/ppo.yaml``), then the command-line flags and
   ``--set KEY=VALUE`` overrides; checks everything (keys, values, env id and kwargs,
   algorithm options) before any process starts, and stops with one error line and exit code
   2 if something is wrong;
2. trains on ``n_envs`` copies of the env (``SubprocVecEnv``, ``DummyVecEnv`` for one) on the
   **train** split, optionally behind ``VecNormalize``;
3. every ``eval.freq`` steps scores the policy on fixed **validation** scenarios
   (``EvalCallback``), keeps the best one in ``OUT/best/``, and every ``checkpoint.freq``
   steps writes ``OUT/checkpoints/step_NNNNNNNNN/`` atomically (temporary folder, then one
   rename: a SIGKILL never leaves a half-written checkpoint that ``--resume`` would load);
4. saves ``model.zip`` and ``vecnormalize.pkl`` into ``OUT``, then evaluates the final and the
   best policy and the template (default) curves on the same validation scenarios with
   :mod:`follow_env.evaluation` (``evaluation.json``) and plots the learning curve.

``--resume OUT`` (or a checkpoint folder) continues the same run: the model's timestep
counter, optimiser state, normaliser statistics (and SAC's replay buffer) come from the
checkpoint and training goes on to ``total_timesteps``.

Exit codes: 0 done, 1 unexpected error, 2 bad config, option or checkpoint, 130 interrupted
(a checkpoint of the current state was written; ``--resume OUT`` continues).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import inspect
import json
import math
import os
import shlex
import shutil
import sys
import textwrap
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    EvalCallback,
)

import follow_env
from follow_env.config import (
    ConfigError,
    from_mapping,
    merge,
    read_yaml,
    require,
    require_fraction_or_none,
    to_mapping,
)
from follow_env.evaluation import (
    ConstantPolicy,
    EpisodeSpec,
    episode_specs,
    run_episodes,
    summarize,
)
from follow_env.registration import ENTRY_POINT
from follow_env.scenarios import FAMILIES
from tuning.cli import (
    OneLineErrorParser,
    config_keys,
    load_config_file,
    parse_assignment,
    parse_command_line,
    parse_value,
    run_guarded,
    set_dotted,
    show,
)
from tuning.policies import (
    CHECKPOINT_DIR,
    MODEL_FILE,
    NORMALIZER_FILE,
    REPLAY_BUFFER_FILE,
    CheckpointError,
    TrainedPolicy,
    algo_class,
    checkpoint_name,
    latest_checkpoint,
    load_model,
    load_normalizer,
    read_manifest,
    remove_stale_temporaries,
    write_artifacts,
)

PROG = "follow-train"
EXIT_OK, EXIT_FAILED, EXIT_CONFIG, EXIT_INTERRUPTED = 0, 1, 2, 130
ALL_FAMILIES = tuple(FAMILIES)

PPO_DEFAULTS: dict[str, Any] = {
    "learning_rate": 3.0e-4,
    "n_steps": 1024,          # per env: a rollout is n_steps * n_envs transitions
    "batch_size": 128,
    "n_epochs": 10,
    "gamma": 0.99,            # horizon ~ 1 / (1 - gamma) = 100 control steps = 5 s
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
    "policy_kwargs": {"net_arch": [64, 64], "activation_fn": "tanh", "log_std_init": -1.0},
}
"""PPO options (``stable_baselines3.PPO`` keywords) of the default config."""

SAC_DEFAULTS: dict[str, Any] = {
    "learning_rate": 3.0e-4,
    "buffer_size": 200_000,
    "learning_starts": 5_000,
    "batch_size": 256,
    "tau": 0.005,
    "gamma": 0.99,
    "train_freq": 1,
    "gradient_steps": 1,
    "ent_coef": "auto",
    "policy_kwargs": {"net_arch": [64, 64], "activation_fn": "relu", "log_std_init": -1.0},
}
"""SAC options (``stable_baselines3.SAC`` keywords) of the default config."""

RESERVED_OPTIONS = {"policy": "policy", "env": "env_id", "seed": "seed", "device": "device",
                    "tensorboard_log": "tensorboard", "verbose": "verbose"}
"""Algorithm keywords the trainer sets itself -> the config key that controls them."""

FROZEN_ON_RESUME = ("algo", "env_id", "env_kwargs", "n_envs", "policy", "ppo", "sac",
                    "normalize", "init_action", "seed")
"""Keys that define the model and its data: a resumed run must keep them."""


# ---------------------------------------------------------------------- config
@dataclass(frozen=True)
class NormalizeConfig:
    """``VecNormalize`` settings (saved with the model as ``vecnormalize.pkl``).

    Attributes:
        enabled: wrap the training envs in ``VecNormalize``.
        norm_obs: running mean / std normalisation of the observations.
        norm_reward: scale rewards by the running std of the discounted return (training only).
        clip_obs: clip normalised observations to +-clip_obs.
        clip_reward: clip normalised rewards to +-clip_reward.
    """

    enabled: bool = True
    norm_obs: bool = True
    norm_reward: bool = True
    clip_obs: float = 10.0
    clip_reward: float = 10.0

    def __post_init__(self) -> None:
        require(self.clip_obs > 0, "normalize.clip_obs", f"must be > 0, got {self.clip_obs}")
        require(self.clip_reward > 0, "normalize.clip_reward",
                f"must be > 0, got {self.clip_reward}")


def _check_families(families: tuple[str, ...], key: str) -> None:
    require(len(families) > 0, key, "name at least one scenario family")
    for i, name in enumerate(families):
        require(name in FAMILIES, f"{key}[{i}]",
                f"unknown value {name!r}; choose from {sorted(FAMILIES)}")


@dataclass(frozen=True)
class EvalConfig:
    """The periodic evaluation during training (``EvalCallback``; picks ``OUT/best/``).

    Attributes:
        split: scenario split; never the training split.
        families: scenario families.
        episodes: episodes per family (the same scenarios and env seeds at every evaluation).
        start: index of the first scenario seed in the split; the default keeps these
            scenarios apart from the final evaluation's (``final_eval.start = 0``), so the
            best-model choice does not peek at the scenarios it is reported on.
        difficulty: fixed difficulty in [0, 1]; None = drawn per scenario from its seed.
        freq: evaluate every this many environment steps (all envs together); 0 = never.
    """

    split: Literal["train", "validation", "test"] = "validation"
    families: tuple[str, ...] = ALL_FAMILIES
    episodes: int = 1
    start: int = 100
    difficulty: float | None = None
    freq: int = 20_000

    def __post_init__(self) -> None:
        _check_families(self.families, "eval.families")
        require(self.episodes >= 1, "eval.episodes", f"must be >= 1, got {self.episodes}")
        require(self.start >= 0, "eval.start", f"must be >= 0, got {self.start}")
        require(self.freq >= 0, "eval.freq", f"must be >= 0 [steps], got {self.freq}")
        require_fraction_or_none(self.difficulty, "eval.difficulty")


@dataclass(frozen=True)
class CheckpointConfig:
    """Periodic checkpoints in ``OUT/checkpoints/`` (what ``--resume`` reads).

    Attributes:
        freq: write one every this many environment steps (all envs together); 0 = never
            (the final model and an interrupted run still write one).
        keep: how many of the newest checkpoints to keep; 0 = all.
        replay_buffer: SAC: include the replay buffer, so a resumed run keeps its data.
    """

    freq: int = 20_000
    keep: int = 3
    replay_buffer: bool = True

    def __post_init__(self) -> None:
        require(self.freq >= 0, "checkpoint.freq", f"must be >= 0 [steps], got {self.freq}")
        require(self.keep >= 0, "checkpoint.keep", f"must be >= 0, got {self.keep}")


@dataclass(frozen=True)
class FinalEvalConfig:
    """The evaluation after training, written to ``OUT/evaluation.json``.

    The final policy, the best policy (if any) and the template (default) curves play the
    same scenarios with the same env seeds (``follow_env.evaluation``); so do the curve files
    in ``compare_curves`` (e.g. ``runs/tune/best_curves.yaml`` of ``follow-tune``).

    Attributes:
        split: scenario split; never the training split.
        families: scenario families.
        episodes: episodes per family; 0 = skip the evaluation.
        start: index of the first scenario seed (0 = the same scenarios ``follow-tune``
            validates on).
        difficulty: fixed difficulty in [0, 1]; None = drawn per scenario from its seed.
        baseline: also play the template curves of the env (the hand-set defaults).
        compare_curves: more curve files to play as fixed curves.
    """

    split: Literal["train", "validation", "test"] = "validation"
    families: tuple[str, ...] = ALL_FAMILIES
    episodes: int = 3
    start: int = 0
    difficulty: float | None = None
    baseline: bool = True
    compare_curves: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _check_families(self.families, "final_eval.families")
        require(self.episodes >= 0, "final_eval.episodes", f"must be >= 0, got {self.episodes}")
        require(self.start >= 0, "final_eval.start", f"must be >= 0, got {self.start}")
        require_fraction_or_none(self.difficulty, "final_eval.difficulty")
        for i, path in enumerate(self.compare_curves):
            require(Path(path).is_file(), f"final_eval.compare_curves[{i}]",
                    f"curve file not found: {path}")


@dataclass(frozen=True)
class TrainConfig:
    """Every setting of a training run (YAML keys; ``--set KEY=VALUE`` changes any of them).

    Attributes:
        algo: ``ppo`` or ``sac``.
        env_id: Gymnasium id of a follow-env environment.
        env_kwargs: ``gym.make`` keyword arguments (deep-merged into the env defaults by the
            env). The default adds an alive bonus of 1 per control step: every other reward
            term is a penalty, so without it an episode that ends early in a collision
            (-20) returns more than one that follows the person to the end (about -250 over
            600 steps with the default curves) and the agent learns to crash.
        n_envs: environment copies stepped together.
        vec_env: ``native`` (the vector env: every sub-env in this process, stepped in
            lockstep), ``subproc`` (one single env per process), ``dummy`` (single envs in
            this process) or ``auto`` (native).
        total_timesteps: environment steps of the whole run (a resumed run counts on).
        seed: seeds torch, numpy, the action space and the envs (env i gets seed + i).
        policy: SB3 policy name.
        init_action: ``template``: the policy's initial mean action is the env's template
            curves (the hand-set defaults), so training starts from them; ``zero``: SB3's
            initialisation (mean action 0, the middle of every parameter's bounds).
        device: torch device.
        torch_threads: torch CPU threads in the training process (the envs use the rest).
        deterministic_torch: ``torch.use_deterministic_algorithms(True)``.
        normalize: ``VecNormalize`` settings.
        ppo: ``stable_baselines3.PPO`` keyword arguments.
        sac: ``stable_baselines3.SAC`` keyword arguments.
        eval: periodic validation (best model).
        checkpoint: periodic checkpoints.
        final_eval: the evaluation after training.
        out: the run folder.
        tensorboard: write TensorBoard logs to ``OUT/tb``.
        progress: show the progress bar.
        plots: write ``OUT/learning_curve.png``.
        verbose: SB3 verbosity (0 quiet, 1 training tables).
    """

    algo: Literal["ppo", "sac"] = "ppo"
    env_id: str = "FollowEnv/PersonFollow-v0"
    env_kwargs: dict[str, Any] = field(default_factory=lambda: {"reward": {"alive": 1.0}})
    n_envs: int = 2
    vec_env: Literal["auto", "native", "subproc", "dummy"] = "auto"
    total_timesteps: int = 200_000
    seed: int = 0
    policy: str = "MlpPolicy"
    init_action: Literal["template", "zero"] = "template"
    device: str = "cpu"
    torch_threads: int = 1
    deterministic_torch: bool = False
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    ppo: dict[str, Any] = field(default_factory=lambda: merge(PPO_DEFAULTS, {}))
    sac: dict[str, Any] = field(default_factory=lambda: merge(SAC_DEFAULTS, {}))
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    final_eval: FinalEvalConfig = field(default_factory=FinalEvalConfig)
    out: str = "runs/train"
    tensorboard: bool = True
    progress: bool = True
    plots: bool = True
    verbose: int = 0

    def __post_init__(self) -> None:
        require(1 <= self.n_envs <= 256, "n_envs", f"must be in [1, 256], got {self.n_envs}")
        require(self.total_timesteps >= 1, "total_timesteps",
                f"must be >= 1, got {self.total_timesteps}")
        require(self.seed >= 0, "seed", f"must be >= 0, got {self.seed}")
        require(self.torch_threads >= 1, "torch_threads",
                f"must be >= 1, got {self.torch_threads}")
        require(bool(self.out.strip()), "out", "must not be empty")
        require(self.verbose in (0, 1, 2), "verbose", f"must be 0, 1 or 2, got {self.verbose}")
        split = self.env_kwargs.get("split", "train")
        for key, other in (("eval.split", self.eval.split),
                           ("final_eval.split", self.final_eval.split)):
            require(other != split, key, f"must differ from the training split {split!r} "
                    "(env_kwargs.split)")

    @property
    def algo_options(self) -> dict[str, Any]:
        """The keyword arguments of the chosen algorithm (``ppo`` or ``sac``)."""
        return dict(self.ppo if self.algo == "ppo" else self.sac)

    @property
    def vec_env_kind(self) -> str:
        """``native``, ``subproc`` or ``dummy`` (``auto`` is ``native``: every sub-env in
        this process, stepped in lockstep by the vector env)."""
        return "native" if self.vec_env == "auto" else self.vec_env


MERGED_KEYS = ("env_kwargs", "ppo", "sac")
"""Mapping-valued keys whose YAML / ``--set`` entries are deep-merged into the defaults (so
``--set ppo.learning_rate=1e-4`` keeps the other PPO options)."""


def config_from_mapping(data: Mapping[str, Any], source: str = "config") -> TrainConfig:
    """Build and check a :class:`TrainConfig`; errors name the key (and the file).

    The entries of ``env_kwargs``, ``ppo`` and ``sac`` are merged into the default mappings.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: expected a mapping of settings, got {type(data).__name__}")
    defaults = TrainConfig()
    data = dict(data)
    for key in MERGED_KEYS:
        if key in data:
            value = data[key]
            if not isinstance(value, Mapping):
                raise ConfigError(f"{key}: expected a mapping, got {value!r}")
            data[key] = merge(getattr(defaults, key), value)
    return from_mapping(TrainConfig, data)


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
    a("--config", metavar="YAML",
      help="Training config file, merged over the built-in defaults (default: none, i.e. the "
           "values of configs/train/ppo.yaml; configs/train/sac.yaml is the SAC variant).")
    a("--algo", help=f"Algorithm: ppo or sac (default: {d.algo}).")
    a("--env-id", help=f"Gymnasium id of a follow-env environment (default: {d.env_id}).")
    a("--env-kwargs", metavar="YAML", type=parse_value,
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
    a("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
      help="Set any config key (dotted, value in YAML), e.g. --set ppo.learning_rate=3e-4 "
           "--set env_kwargs.scenario=pillars; repeatable (default: none).")
    a("--no-progress", action="store_true", help="Hide the progress bar (default: shown).")
    a("--debug", action="store_true", help="Show tracebacks instead of one-line errors.")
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
    raw: dict[str, Any] = merge(base, {}) if base is not None else (
        load_config_file(args.config) if args.config else {})
    source = args.config or "config"
    for dest, key in FLAG_KEYS.items():
        value = getattr(args, dest)
        if value is not None:
            set_dotted(raw, key, value)
    if args.env_kwargs is not None:
        if not isinstance(args.env_kwargs, dict):
            raise ConfigError(f"--env-kwargs: expected a YAML mapping, got {args.env_kwargs!r}")
        raw["env_kwargs"] = merge(raw.get("env_kwargs", {}), args.env_kwargs)
    for text in args.overrides:
        set_dotted(raw, *parse_assignment(text))
    if args.no_progress:
        raw["progress"] = False
    return config_from_mapping(raw, source)


# ---------------------------------------------------------------- environments
def check_env_id(env_id: str) -> None:
    """Raise a ConfigError unless ``env_id`` is a registered follow-env environment."""
    ours = sorted(k for k, spec in gym.registry.items() if spec.entry_point == ENTRY_POINT)
    if env_id not in gym.registry:
        raise ConfigError(f"env_id: unknown id {env_id!r}; choose from {ours}")
    if gym.registry[env_id].entry_point != ENTRY_POINT:
        raise ConfigError(f"env_id: {env_id!r} is not a follow-env environment; "
                          f"choose from {ours}")


def make_env(env_id: str, env_kwargs: Mapping[str, Any]) -> gym.Env:
    """One monitored env (module level so ``SubprocVecEnv`` can pickle it by reference)."""
    from stable_baselines3.common.monitor import Monitor

    follow_env.register_envs()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        env = gym.make(env_id, **env_kwargs)
    return Monitor(env)


class SpecCycle(gym.Wrapper):
    """Plays a fixed list of scenarios in order, from the first one after :meth:`restart`.

    The evaluation env of :class:`ValidationEvalCallback`: every evaluation replays the same
    scenarios with the same env seeds, so evaluations differ only by the policy.
    """

    def __init__(self, env: gym.Env, specs: Sequence[EpisodeSpec], seed: int) -> None:
        super().__init__(env)
        self.specs = list(specs)
        self.seed = int(seed)
        self._next = 0

    def restart(self) -> None:
        """The next reset plays the first scenario, with the env reseeded."""
        self._next = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        index = self._next % len(self.specs)
        self._next += 1
        reseed = self.seed if index == 0 else None
        return self.env.reset(seed=reseed, options=self.specs[index].options())


def build_train_env(cfg: TrainConfig) -> Any:
    """The training VecEnv (not yet normalised), seeded: env i gets ``seed + i``.

    ``native``: the vector env, every sub-env in this process (:class:`tuning.vec_env.
    FollowVecEnv` under SB3's ``VecMonitor``); ``subproc`` / ``dummy``: one single env per
    sub-env, each under ``Monitor``, in processes or here.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from tuning.vec_env import FollowVecEnv

    if cfg.vec_env_kind == "native":
        venv = VecMonitor(FollowVecEnv(cfg.env_id, cfg.n_envs, dict(cfg.env_kwargs)))
    else:
        factory = partial(make_env, cfg.env_id, dict(cfg.env_kwargs))
        fns = [factory] * cfg.n_envs
        venv = DummyVecEnv(fns) if cfg.vec_env_kind == "dummy" else SubprocVecEnv(fns)
    venv.seed(cfg.seed)
    return venv


def eval_kwargs(cfg: TrainConfig, split: str) -> dict[str, Any]:
    """The training env kwargs with the scenario split replaced."""
    return {**cfg.env_kwargs, "split": split}


def build_eval_env(cfg: TrainConfig, train_env: Any) -> tuple[Any, int]:
    """The validation VecEnv of the ``EvalCallback`` (normalised like ``train_env``) and the
    number of scenarios one evaluation plays."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    e = cfg.eval
    specs = episode_specs(e.split, e.families, e.episodes, start=e.start, difficulty=e.difficulty)
    env_kwargs = eval_kwargs(cfg, e.split)
    venv = DummyVecEnv([lambda: SpecCycle(make_env(cfg.env_id, env_kwargs), specs,
                                          seed=cfg.seed + 10_000)])
    if isinstance(train_env, VecNormalize):
        venv = VecNormalize(venv, training=False, norm_obs=train_env.norm_obs,
                            norm_reward=False, clip_obs=train_env.clip_obs,
                            gamma=train_env.gamma)
    return venv, len(specs)


# ---------------------------------------------------------------- the model
def _resolve_policy_kwargs(options: dict[str, Any], key: str) -> dict[str, Any]:
    import torch.nn as nn

    options = merge(options, {})
    policy_kwargs = options.get("policy_kwargs")
    if policy_kwargs is None:
        return options
    if not isinstance(policy_kwargs, dict):
        raise ConfigError(f"{key}.policy_kwargs: expected a mapping, got {policy_kwargs!r}")
    name = policy_kwargs.get("activation_fn")
    if isinstance(name, str):
        classes = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
        if name not in classes:
            raise ConfigError(f"{key}.policy_kwargs.activation_fn: unknown value {name!r}; "
                              f"choose from {sorted(classes)}")
        policy_kwargs["activation_fn"] = classes[name]
    if isinstance(policy_kwargs.get("net_arch"), dict):
        policy_kwargs["net_arch"] = dict(policy_kwargs["net_arch"])
    options["policy_kwargs"] = policy_kwargs
    return options


def algo_options(cfg: TrainConfig) -> dict[str, Any]:
    """The algorithm's keyword arguments, checked against its signature."""
    cls = algo_class(cfg.algo)
    options = cfg.algo_options
    allowed = sorted(set(inspect.signature(cls.__init__).parameters) - {"self"})
    for name in options:
        if name in RESERVED_OPTIONS:
            raise ConfigError(f"{cfg.algo}.{name}: set by the trainer; use the config key "
                              f"{RESERVED_OPTIONS[name]!r} instead")
        if name not in allowed:
            raise ConfigError(f"{cfg.algo}.{name}: unknown {cls.__name__} option; allowed "
                              f"{sorted(set(allowed) - set(RESERVED_OPTIONS))}")
    if isinstance(options.get("train_freq"), list):
        options["train_freq"] = tuple(options["train_freq"])
    return _resolve_policy_kwargs(options, cfg.algo)


def template_action(env: Any) -> np.ndarray:
    """The env's template curves as its normalised action, shape (n,)."""
    base = env.unwrapped
    return np.asarray(base.template.to_vector(base.active_curves), dtype=np.float32)


def start_from_action(model: Any, algo: str, action: np.ndarray) -> None:
    """Make ``action`` the initial mean action of the policy (bias of its last layer).

    PPO's action layer is initialised with gain 0.01, so its output is its bias; SAC squashes
    its mean with tanh, so the bias is ``atanh(action)`` (kept off +-1).
    """
    import torch

    with torch.no_grad():
        if algo == "ppo":
            model.policy.action_net.bias.copy_(torch.as_tensor(action))
        else:
            layer = model.actor.mu
            layer = layer[0] if isinstance(layer, torch.nn.Sequential) else layer
            clipped = np.clip(action, -0.95, 0.95)
            layer.bias.copy_(torch.as_tensor(np.arctanh(clipped), dtype=torch.float32))


def new_model(cfg: TrainConfig, venv: Any, run: Path, action: np.ndarray) -> Any:
    """A freshly initialised model on ``venv``."""
    cls = algo_class(cfg.algo)
    model = cls(cfg.policy, venv, seed=cfg.seed, device=cfg.device, verbose=cfg.verbose,
                tensorboard_log=str(run / "tb") if cfg.tensorboard else None,
                **algo_options(cfg))
    if cfg.init_action == "template":
        start_from_action(model, cfg.algo, action)
    return model


def save_model_folder(model: Any, folder: Path, algo: str, replay_buffer: bool = False,
                      extra: Mapping[str, Any] | None = None) -> Path:
    """Write model (+ normaliser, + SAC replay buffer) atomically into ``folder``."""
    writers = {MODEL_FILE: lambda path: model.save(path)}
    normalizer = model.get_vec_normalize_env()
    if normalizer is not None:
        writers[NORMALIZER_FILE] = lambda path: normalizer.save(path)
    if replay_buffer and getattr(model, "replay_buffer", None) is not None:
        writers[REPLAY_BUFFER_FILE] = lambda path: model.save_replay_buffer(path)
    meta = {"algo": algo, "num_timesteps": int(model.num_timesteps),
            "written_at": time.strftime("%Y-%m-%dT%H:%M:%S"), **(extra or {})}
    return write_artifacts(folder, writers, meta)


def save_final(model: Any, run: Path, algo: str) -> None:
    """``model.zip``, ``vecnormalize.pkl`` and ``meta.json`` in the run folder itself.

    Each file is written to a temporary name and renamed, the manifest last; a crash between
    two renames leaves a manifest that no longer matches, which :func:`load_policy` reports.
    """
    folder = run / f".tmp-final-{os.getpid()}"
    save_model_folder(model, folder, algo)
    for name in (MODEL_FILE, NORMALIZER_FILE, "meta.json"):
        if (folder / name).is_file():
            os.replace(folder / name, run / name)
    shutil.rmtree(folder, ignore_errors=True)


# ------------------------------------------------------------------ callbacks
class AtomicCheckpointCallback(CheckpointCallback):
    """``CheckpointCallback`` that writes whole checkpoint folders atomically.

    A checkpoint is taken whenever ``num_timesteps`` passes a multiple of ``save_freq``
    environment steps (not callback calls, so a resumed run keeps the same grid). Only the
    newest ``keep`` are kept (0 = all).
    """

    def __init__(self, save_freq: int, save_path: str, algo: str, keep: int = 3,
                 save_replay_buffer: bool = False, best: BaseCallback | None = None) -> None:
        super().__init__(save_freq, save_path, save_replay_buffer=save_replay_buffer,
                         save_vecnormalize=True)
        self.algo = algo
        self.keep = keep
        self.best = best
        self._next = 0

    def _on_training_start(self) -> None:
        if self.save_freq > 0:
            self._next = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def save(self) -> Path:
        """Write a checkpoint of the current state; return its folder."""
        extra = {"best_mean_reward": getattr(self.best, "best_mean_reward", -math.inf)}
        extra["best_mean_reward"] = float(extra["best_mean_reward"])
        folder = Path(self.save_path) / checkpoint_name(self.num_timesteps)
        save_model_folder(self.model, folder, self.algo, self.save_replay_buffer, extra)
        self._prune()
        return folder

    def _prune(self) -> None:
        if self.keep <= 0:
            return
        folders = sorted(p for p in Path(self.save_path).glob("step_*") if p.is_dir())
        for old in folders[:-self.keep]:
            shutil.rmtree(old, ignore_errors=True)

    def _on_step(self) -> bool:
        if self.save_freq > 0 and self.num_timesteps >= self._next:
            self.save()
            while self._next <= self.num_timesteps:
                self._next += self.save_freq
        return True


class SaveBestCallback(BaseCallback):
    """Called by the ``EvalCallback`` on a new best: writes ``OUT/best/`` atomically."""

    def __init__(self, folder: Path, algo: str) -> None:
        super().__init__()
        self.folder = Path(folder)
        self.algo = algo

    def _on_step(self) -> bool:
        reward = float(getattr(self.parent, "best_mean_reward", math.nan))
        save_model_folder(self.model, self.folder, self.algo, extra={"mean_reward": reward})
        return True


EVAL_COLUMNS = ("timesteps", "mean_return", "std_return", "success_rate", "collision_rate",
                "tracking_error_m", "min_clearance_m", "mean_length", "best")


class ValidationEvalCallback(EvalCallback):
    """``EvalCallback`` on fixed validation scenarios, logging the docs/design.md §7 metrics too.

    Before each evaluation the scenario cycle restarts, so every evaluation plays the same
    scenarios with the same env seeds; an evaluation also runs before the first step of a
    new run (the initial policy). Each evaluation appends a row to ``evaluations.csv`` and
    records ``eval/collision_rate``, ``eval/tracking_error_m`` in TensorBoard.
    """

    def __init__(self, eval_env: Any, n_episodes: int, freq_calls: int, run: Path,
                 on_new_best: BaseCallback, echo: bool = True) -> None:
        super().__init__(eval_env, callback_on_new_best=on_new_best, n_eval_episodes=n_episodes,
                         eval_freq=freq_calls, log_path=str(run), best_model_save_path=None,
                         deterministic=True, verbose=0, warn=False)
        self.csv_path = run / "evaluations.csv"
        self.echo = echo
        self._episodes: list[dict[str, Any]] = []

    def _init_callback(self) -> None:
        super()._init_callback()
        if not self.csv_path.exists():
            with self.csv_path.open("w", newline="") as handle:
                csv.writer(handle).writerow(EVAL_COLUMNS)

    def _on_training_start(self) -> None:
        if self.model.num_timesteps == 0 and self.eval_freq > 0:
            self._evaluate_now()

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        if locals_["done"]:
            self._episodes.append(dict(locals_["info"].get("episode_metrics", {})))

    def _evaluate_now(self) -> bool:
        self.eval_env.env_method("restart")
        self._episodes = []
        before = self.best_mean_reward
        saved, self.n_calls = self.n_calls, 0
        try:
            keep_going = super()._on_step()
        finally:
            self.n_calls = saved
        self._record(self.best_mean_reward > before)
        return keep_going

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            return self._evaluate_now()
        return True

    def _record(self, best: bool) -> None:
        rows = self._episodes
        returns = self.evaluations_results[-1] if self.evaluations_results else [math.nan]
        lengths = self.evaluations_length[-1] if self.evaluations_length else [math.nan]

        def mean(key: str) -> float:
            values = [float(r[key]) for r in rows if key in r and math.isfinite(float(r[key]))]
            return float(np.mean(values)) if values else math.nan

        row = {
            "timesteps": int(self.num_timesteps),
            "mean_return": float(np.mean(returns)), "std_return": float(np.std(returns)),
            "success_rate": mean("success"),
            "collision_rate": float(np.mean([r.get("collisions", 0) > 0 for r in rows]))
            if rows else math.nan,
            "tracking_error_m": mean("tracking_error_m"),
            "min_clearance_m": mean("min_clearance_m"),
            "mean_length": float(np.mean(lengths)), "best": int(best),
        }
        with self.csv_path.open("a", newline="") as handle:
            csv.writer(handle).writerow([row[c] for c in EVAL_COLUMNS])
        for key in ("collision_rate", "tracking_error_m", "min_clearance_m"):
            self.logger.record(f"eval/{key}", row[key])
        self.logger.dump(self.num_timesteps)
        if self.echo:
            flag = "  new best" if best else ""
            print(f"{PROG}: eval {row['timesteps']:>9d} steps  return {row['mean_return']:8.1f}  "
                  f"success {row['success_rate']:.2f}  collisions {row['collision_rate']:.2f}  "
                  f"tracking {row['tracking_error_m']:.2f} m{flag}", flush=True)

    def restore(self, until: int, best_mean_reward: float) -> None:
        """Continue a resumed run's logs: keep evaluations up to ``until`` timesteps."""
        self.best_mean_reward = best_mean_reward
        npz = Path(f"{self.log_path}.npz")
        if npz.is_file():
            with np.load(npz) as data:
                keep = data["timesteps"] <= until
                self.evaluations_timesteps = data["timesteps"][keep].tolist()
                self.evaluations_results = data["results"][keep].tolist()
                self.evaluations_length = data["ep_lengths"][keep].tolist()
                if "successes" in data:
                    self.evaluations_successes = data["successes"][keep].tolist()
        truncate_csv(self.csv_path, until)


EPISODE_COLUMNS = ("timesteps", "env", "return", "length", "collisions", "success")


class EpisodeLogCallback(BaseCallback):
    """Appends every finished training episode to ``training_episodes.csv``.

    Columns: ``timesteps`` (the model's counter when the episode ended), ``env`` (index),
    ``return`` (unnormalised, from ``Monitor``), ``length`` [steps], ``collisions``,
    ``success``. This, unlike Monitor's wall-clock files, continues exactly on resume.
    """

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = Path(path)
        self._handle: Any = None

    def _on_training_start(self) -> None:
        new = not self.path.exists()
        self._handle = self.path.open("a", newline="")
        self._writer = csv.writer(self._handle)
        if new:
            self._writer.writerow(EPISODE_COLUMNS)

    def _on_step(self) -> bool:
        for index, (done, info) in enumerate(zip(self.locals["dones"], self.locals["infos"])):
            if not done or "episode" not in info:
                continue
            metrics = info.get("episode_metrics", {})
            self._writer.writerow([int(self.num_timesteps), index,
                                   round(float(info["episode"]["r"]), 4),
                                   int(info["episode"]["l"]),
                                   int(metrics.get("collisions", info.get("collisions", 0))),
                                   int(bool(info.get("is_success", False)))])
        self._handle.flush()
        return True

    def _on_training_end(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


def truncate_csv(path: Path, until: int) -> None:
    """Drop the rows of a log CSV whose ``timesteps`` exceed ``until`` (resume)."""
    if not path.is_file():
        return
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    if not rows:
        return
    kept = [rows[0]] + [r for r in rows[1:] if r and int(float(r[0])) <= until]
    with path.open("w", newline="") as handle:
        csv.writer(handle).writerows(kept)


# -------------------------------------------------------------- run folders
def prepare_run(cfg: TrainConfig, argv: Sequence[str], resuming: bool) -> Path:
    """Create (or reopen) the run folder; write the resolved config and the command line."""
    run = Path(cfg.out)
    occupied = (run / MODEL_FILE).exists() or latest_checkpoint(run) is not None
    if occupied and not resuming:
        raise ConfigError(f"out: {run} already holds a run; continue it with --resume {run} "
                          "or choose another --out")
    run.mkdir(parents=True, exist_ok=True)
    (run / "config.yaml").write_text(
        "# resolved follow-train config of this run (read back by --resume)\n"
        + yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    with (run / "command.txt").open("a") as handle:
        handle.write(shlex.join([PROG, *argv]) + "\n")
    return run


def locate_checkpoint(path: str) -> tuple[Path, Path]:
    """``--resume PATH`` -> (checkpoint folder, run folder).

    Raises:
        CheckpointError: nothing at ``path``, or a run folder without any checkpoint.
    """
    target = Path(path)
    if not target.exists():
        raise CheckpointError(f"resume: checkpoint not found: {target}")
    if (target / "config.yaml").is_file():  # a run folder: its newest checkpoint
        checkpoint = latest_checkpoint(target)
        if checkpoint is None:
            raise CheckpointError(f"resume: {target} has no complete checkpoint in "
                                  f"{target / CHECKPOINT_DIR}")
        return checkpoint, target
    if target.parent.name != CHECKPOINT_DIR or not (target.parent.parent / "config.yaml"
                                                    ).is_file():
        raise CheckpointError(f"resume: {target} is not a checkpoint of a follow-train run "
                              f"(expected RUN/{CHECKPOINT_DIR}/step_NNNNNNNNN or RUN)")
    return target, target.parent.parent


def saved_config(run: Path) -> dict[str, Any]:
    """A run's ``config.yaml`` as a mapping."""
    try:
        data = read_yaml(run / "config.yaml", "resume")
    except ConfigError as err:
        raise CheckpointError(str(err)) from None
    if not isinstance(data, dict):
        raise CheckpointError(f"resume: {run / 'config.yaml'} is not a mapping")
    return data


def check_resume_config(saved: TrainConfig, new: TrainConfig, run: Path) -> None:
    """A resumed run keeps the keys that define its model and data, and its folder."""
    for key in FROZEN_ON_RESUME:
        if to_mapping(getattr(saved, key)) != to_mapping(getattr(new, key)):
            raise ConfigError(f"{key}: cannot change when resuming (the run has "
                              f"{to_mapping(getattr(saved, key))!r}); start a new run instead")
    if Path(new.out).resolve() != run.resolve():
        raise ConfigError(f"out: a resumed run writes into its own folder {run}; drop --out")


# ---------------------------------------------------------------- evaluation
def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


TABLE_COLUMNS = ("success_rate", "collision_rate", "tracking_error_m", "min_clearance_m",
                 "rms_jerk", "oscillation_per_m", "return")


def final_evaluation(cfg: TrainConfig, run: Path, policies: Mapping[str, TrainedPolicy]
                     ) -> dict[str, Any]:
    """Play the trained policies, the template curves and ``compare_curves`` on the same
    validation scenarios and env seeds (:func:`follow_env.evaluation.run_episodes`, the seeding
    rule of ``follow-eval``); write ``evaluation.json`` and ``evaluation.csv``."""
    f = cfg.final_eval
    specs = episode_specs(f.split, f.families, f.episodes, start=f.start, difficulty=f.difficulty)
    kwargs = eval_kwargs(cfg, f.split)
    players: list[tuple[str, dict[str, Any], Any]] = [
        (name, kwargs, policy) for name, policy in policies.items()]
    if f.baseline:
        players.append(("default_curves", kwargs, None))
    players += [(f"curves:{Path(path).name}", {**kwargs, "curves": path}, None)
                for path in f.compare_curves]
    results: dict[str, Any] = {}
    for name, env_kwargs, policy in players:
        # the evaluator's path and seeding rule (follow-eval scores the same noise)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            envs = gym.make_vec(cfg.env_id, num_envs=min(32, len(specs)),
                                vectorization_mode="vector_entry_point",
                                autoreset_mode="Disabled", **env_kwargs)
        player = policy if policy is not None else ConstantPolicy(template_action(envs))
        rows = run_episodes(envs, player, specs, seed=cfg.seed)
        envs.close()
        results[name] = {"summary": summarize(rows), "episodes": rows}
    report = {"split": f.split, "env_id": cfg.env_id, "env_kwargs": kwargs,
              "specs": [dataclasses.asdict(s) for s in specs], "results": results}
    (run / "evaluation.json").write_text(json.dumps(_jsonable(report), indent=2) + "\n")
    with (run / "evaluation.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["policy", "episodes", *TABLE_COLUMNS])
        for name, result in results.items():
            s = result["summary"]
            writer.writerow([name, int(s["episodes"]), *(s.get(c, math.nan)
                                                         for c in TABLE_COLUMNS)])
    return report


def format_table(report: Mapping[str, Any]) -> str:
    """The final evaluation as a fixed-width text table (mean +- standard error)."""
    head = f"{'policy':<22}" + "".join(f"{c:>20}" for c in TABLE_COLUMNS)
    lines = [head, "-" * len(head)]
    for name, result in report["results"].items():
        s = result["summary"]
        cells = "".join(f"{s.get(c, math.nan):>11.3f} +-{s.get(c + '_se', 0.0):<7.3f}"
                        for c in TABLE_COLUMNS)
        lines.append(f"{name[:22]:<22}{cells}".rstrip())
    return "\n".join(lines)


# ------------------------------------------------------------------ plotting
def _read_csv(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        return {}
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        return {}
    return {k: np.asarray([float(r[k]) for r in rows]) for k in rows[0]}


def plot_learning_curve(run: Path, out: Path, window: int = 20, title: str | None = None
                        ) -> Path | None:
    """Return and collision rate vs timesteps: training episodes (rolling mean over
    ``window`` episodes) and the periodic validation evaluations (mean, +-1 std band).

    Args:
        run: run folder with ``training_episodes.csv`` and/or ``evaluations.csv``.
        out: PNG path.
        window: episodes per rolling mean.
        title: figure title; None = the run folder's name.

    Returns:
        ``out``, or None if there is nothing to plot.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train = _read_csv(run / "training_episodes.csv")
    evals = _read_csv(run / "evaluations.csv")
    if not train and not evals:
        return None
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
    if train:
        order = np.argsort(train["timesteps"], kind="stable")
        steps = train["timesteps"][order]
        kernel = np.ones(min(window, len(steps))) / min(window, len(steps))
        smooth = partial(np.convolve, v=kernel, mode="valid")
        x = steps[len(kernel) - 1:]
        top.plot(x, smooth(train["return"][order]), color="tab:blue", lw=1.2,
                 label=f"training episodes (mean of {len(kernel)})")
        bottom.plot(x, smooth((train["collisions"][order] > 0).astype(float)), color="tab:blue",
                    lw=1.2, label=f"training episodes (mean of {len(kernel)})")
    if evals:
        x, mean, std = evals["timesteps"], evals["mean_return"], evals["std_return"]
        top.fill_between(x, mean - std, mean + std, color="tab:orange", alpha=0.15, lw=0)
        top.plot(x, mean, color="tab:orange", marker="o", ms=4, lw=1.2,
                 label="validation (fixed scenarios, +-1 std)")
        bottom.plot(evals["timesteps"], evals["collision_rate"], color="tab:orange",
                    marker="o", ms=4, lw=1.2, label="validation (fixed scenarios)")
    top.set_ylabel("episode return")
    bottom.set_ylabel("collision rate")
    bottom.set_xlabel("environment steps")
    bottom.set_ylim(-0.02, 1.02)
    for axis in (top, bottom):
        axis.grid(alpha=0.3)
        axis.legend(loc="best", fontsize=8)
    top.set_title(title or f"{run.name}: learning curve")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# ---------------------------------------------------------------------- run
@dataclass
class Session:
    """What a run (new or resumed) trains with."""

    cfg: TrainConfig
    run: Path
    model: Any
    train_env: Any
    eval_env: Any
    n_eval: int
    checkpoint: Path | None = None
    best_mean_reward: float = -math.inf


def _configure_torch(cfg: TrainConfig) -> None:
    import torch

    torch.set_num_threads(cfg.torch_threads)
    torch.use_deterministic_algorithms(cfg.deterministic_torch)


def _wrap_normalize(cfg: TrainConfig, venv: Any) -> Any:
    from stable_baselines3.common.vec_env import VecNormalize

    if not cfg.normalize.enabled:
        return venv
    n = cfg.normalize
    return VecNormalize(venv, norm_obs=n.norm_obs, norm_reward=n.norm_reward,
                        clip_obs=n.clip_obs, clip_reward=n.clip_reward,
                        gamma=float(cfg.algo_options.get("gamma", 0.99)))


def _check_progress(cfg: TrainConfig) -> None:
    if not cfg.progress:
        return
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        raise ConfigError("progress: the progress bar needs tqdm and rich (pip install rich); "
                          "or pass --no-progress") from None


def _check_tensorboard(cfg: TrainConfig) -> None:
    if not cfg.tensorboard:
        return
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        raise ConfigError("tensorboard: needs the tensorboard package (pip install "
                          "tensorboard); or --set tensorboard=false") from None


def open_session(cfg: TrainConfig, argv: Sequence[str], checkpoint: Path | None,
                 run: Path | None) -> Session:
    """Check everything that can be checked cheaply, then build envs and the model."""
    check_env_id(cfg.env_id)
    _check_progress(cfg)
    _check_tensorboard(cfg)
    algo_options(cfg)
    manifest = read_manifest(checkpoint) if checkpoint is not None else None
    probe = make_env(cfg.env_id, eval_kwargs(cfg, cfg.eval.split))  # bad env kwargs fail here
    action = template_action(probe)
    probe.close()
    if manifest is not None and manifest.get("algo") != cfg.algo:
        raise CheckpointError(f"resume: {checkpoint} holds a {manifest.get('algo')} model, "
                              f"the run config says {cfg.algo}")
    run = prepare_run(cfg, argv, resuming=checkpoint is not None)
    _configure_torch(cfg)
    venv = build_train_env(cfg)
    try:
        if checkpoint is None:
            venv = _wrap_normalize(cfg, venv)
            model = new_model(cfg, venv, run, action)
            best = -math.inf
        else:
            venv, model = _restore(cfg, venv, checkpoint, manifest, run)
            best = float(manifest.get("best_mean_reward", -math.inf))
        eval_env, n_eval = build_eval_env(cfg, venv)
    except BaseException:
        _close_quietly(venv)
        raise
    return Session(cfg, run, model, venv, eval_env, n_eval, checkpoint, best)


def _restore(cfg: TrainConfig, venv: Any, checkpoint: Path, manifest: Mapping[str, Any],
             run: Path) -> tuple[Any, Any]:
    """Load model, normaliser and replay buffer of a checkpoint onto ``venv``."""
    files = manifest["files"]
    if NORMALIZER_FILE in files:
        stats = load_normalizer(checkpoint / NORMALIZER_FILE)
        stats.set_venv(venv)
        stats.training = True
        stats.norm_reward = cfg.normalize.norm_reward
        venv = stats
    elif cfg.normalize.enabled:
        raise CheckpointError(f"resume: {checkpoint} has no {NORMALIZER_FILE} but the run "
                              "normalises observations")
    model = load_model(checkpoint / MODEL_FILE, cfg.algo, env=venv, device=cfg.device)
    if REPLAY_BUFFER_FILE in files:
        try:
            model.load_replay_buffer(checkpoint / REPLAY_BUFFER_FILE)
        except Exception as err:  # an unusable buffer file, whatever the unpickler raised
            raise CheckpointError(f"{checkpoint / REPLAY_BUFFER_FILE}: damaged replay buffer "
                                  f"({type(err).__name__})") from None
    if int(model.num_timesteps) != int(manifest.get("num_timesteps", -1)):
        raise CheckpointError(f"resume: {checkpoint}: model has {model.num_timesteps} steps, "
                              f"manifest says {manifest.get('num_timesteps')}")
    model.tensorboard_log = str(run / "tb") if cfg.tensorboard else None
    model.verbose = cfg.verbose
    model.set_random_seed(cfg.seed + int(model.num_timesteps))
    venv.seed(cfg.seed + int(model.num_timesteps))
    return venv, model


def build_callbacks(session: Session) -> tuple[list[BaseCallback], AtomicCheckpointCallback]:
    """Episode log, validation (best model), checkpoints, progress bar."""
    from stable_baselines3.common.callbacks import ProgressBarCallback

    cfg, run = session.cfg, session.run
    best = SaveBestCallback(run / "best", cfg.algo)
    freq_calls = max(cfg.eval.freq // cfg.n_envs, 1) if cfg.eval.freq > 0 else 0
    evaluation = ValidationEvalCallback(session.eval_env, session.n_eval, freq_calls, run, best)
    if session.checkpoint is not None:
        evaluation.restore(int(session.model.num_timesteps), session.best_mean_reward)
        truncate_csv(run / "training_episodes.csv", int(session.model.num_timesteps))
    checkpoints = AtomicCheckpointCallback(
        cfg.checkpoint.freq, str(run / CHECKPOINT_DIR), cfg.algo, keep=cfg.checkpoint.keep,
        save_replay_buffer=cfg.algo == "sac" and cfg.checkpoint.replay_buffer, best=evaluation)
    callbacks: list[BaseCallback] = [EpisodeLogCallback(run / "training_episodes.csv"),
                                     evaluation, checkpoints]
    if cfg.progress:
        callbacks.append(ProgressBarCallback())
    return callbacks, checkpoints


def train(session: Session) -> tuple[float, int]:
    """Run ``learn`` up to ``total_timesteps``; return (wall time [s], steps done here)."""
    cfg, model = session.cfg, session.model
    start_steps = int(model.num_timesteps)
    remaining = cfg.total_timesteps - start_steps
    callbacks, checkpoints = build_callbacks(session)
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


def run(cfg: TrainConfig, argv: Sequence[str], checkpoint: Path | None = None,
        run_folder: Path | None = None) -> int:
    """Train, save, evaluate, plot; print a summary. Returns the exit code."""
    session = open_session(cfg, argv, checkpoint, run_folder)
    run_dir = session.run
    origin = f"resumed from {checkpoint} at {session.model.num_timesteps} steps" \
        if checkpoint else "new run"
    print(f"{PROG}: {cfg.algo} on {cfg.env_id}, {cfg.n_envs} env(s) ({cfg.vec_env_kind}), "
          f"{cfg.total_timesteps} steps, seed {cfg.seed}, {origin} -> {run_dir}", flush=True)
    try:
        wall, steps = train(session)
    finally:
        _close_quietly(session.train_env)
        _close_quietly(session.eval_env)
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
    (run_dir / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    return EXIT_OK


def _quiet() -> None:
    warnings.filterwarnings("ignore", category=UserWarning, module="gymnasium")
    warnings.filterwarnings("ignore", category=UserWarning, module="stable_baselines3")
    try:
        from tqdm import TqdmExperimentalWarning

        warnings.filterwarnings("ignore", category=TqdmExperimentalWarning)
    except ImportError:
        pass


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
        return run(cfg, argv, checkpoint, run_folder)

    return run_guarded(PROG, args.debug, body, interrupted=(EXIT_INTERRUPTED, None))


if __name__ == "__main__":
    raise SystemExit(main())
