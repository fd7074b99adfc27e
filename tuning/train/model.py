"""The SB3 model of a run: algorithm options, a new model, saving, restoring a checkpoint.

A saved folder (checkpoint, ``best/``, the run folder's final files) is written by
:func:`tuning.policies.write_artifacts`: every file under a temporary name, a SHA-256
manifest (``meta.json``) last, so a killed process never leaves a folder that looks whole.
"""

from __future__ import annotations

import inspect
import os
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from follow_env.config import ConfigError, merge
from tuning.policies import (
    MODEL_FILE,
    NORMALIZER_FILE,
    REPLAY_BUFFER_FILE,
    CheckpointError,
    algo_class,
    load_model,
    load_normalizer,
    write_artifacts,
)
from tuning.train.config import RESERVED_OPTIONS, TrainConfig
from tuning.train.schedules import resolve_schedules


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
    """The algorithm's keyword arguments, checked against its signature, with the schedule
    mappings resolved (:func:`tuning.train.schedules.resolve_schedules`: SB3's callables, or
    the start value of a coefficient :func:`coefficient_schedules` sets during the run)."""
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
    options, _ = resolve_schedules(cfg.algo, options)
    return _resolve_policy_kwargs(options, cfg.algo)


def coefficient_schedules(cfg: TrainConfig) -> dict[str, Any]:
    """The scheduled coefficients SB3 takes only as numbers (PPO's ``ent_coef``): option
    name -> schedule, set before every rollout by
    :class:`tuning.train.schedules.CoefficientSchedule`."""
    return resolve_schedules(cfg.algo, cfg.algo_options)[1]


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


def restore_checkpoint(cfg: TrainConfig, venv: Any, checkpoint: Path, manifest: Mapping[str, Any],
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


def configure_torch(cfg: TrainConfig) -> None:
    """Torch threads and determinism of the training process."""
    import torch

    torch.set_num_threads(cfg.torch_threads)
    torch.use_deterministic_algorithms(cfg.deterministic_torch)
