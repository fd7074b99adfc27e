"""The ``follow-train`` settings: :class:`TrainConfig` and its parts, read from YAML mappings.

:func:`config_from_mapping` builds and checks a config; every bad key or value is one
:class:`~follow_env.config.ConfigError` naming the key and what is allowed. The defaults are the
values of ``configs/train/ppo.yaml`` (a test keeps the two equal).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from follow_env.config import (
    ConfigError,
    from_mapping,
    merge,
    require,
    require_fraction_or_none,
    to_mapping,
)
from follow_env.scenarios import FAMILIES

PROG = "follow-train"
"""The command's name: the start of every line it prints."""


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
    """The periodic evaluation during training (``ValidationCallback``; picks ``OUT/best/``).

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
        processes: worker processes of the ``native`` vector env: 1 = every sub-env in the
            training process; k > 1 = the sub-envs split into k contiguous blocks, each
            stepped in lockstep in its own process (:class:`tuning.vec_env.
            SubprocFollowVecEnv`; the same transitions as with 1).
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
    processes: int = 1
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
        require(1 <= self.processes <= self.n_envs, "processes",
                f"must be in [1, n_envs = {self.n_envs}], got {self.processes}")
        require(self.processes == 1 or self.vec_env in ("auto", "native"), "processes",
                f"splits the native vector env; vec_env {self.vec_env!r} takes 1")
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


def check_resume_config(saved: TrainConfig, new: TrainConfig, run: Path) -> None:
    """A resumed run keeps the keys that define its model and data, and its folder."""
    for key in FROZEN_ON_RESUME:
        if to_mapping(getattr(saved, key)) != to_mapping(getattr(new, key)):
            raise ConfigError(f"{key}: cannot change when resuming (the run has "
                              f"{to_mapping(getattr(saved, key))!r}); start a new run instead")
    if Path(new.out).resolve() != run.resolve():
        raise ConfigError(f"out: a resumed run writes into its own folder {run}; drop --out")
