"""The run folder: created or reopened, its config and command line, ``--resume`` targets.

``OUT/config.yaml`` is the resolved config of the run (what ``--resume`` reads back) and
``OUT/command.txt`` every command line that worked on it; ``--resume`` takes the run folder
(its newest complete checkpoint) or one checkpoint folder ``OUT/checkpoints/step_NNNNNNNNN``.
"""

from __future__ import annotations

import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from follow_env.config import ConfigError, read_yaml, to_mapping
from tuning.policies import CHECKPOINT_DIR, MODEL_FILE, CheckpointError, latest_checkpoint
from tuning.train.config import PROG, TrainConfig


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
