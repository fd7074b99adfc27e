"""Trained policies on disk: the saved-artifact format of ``follow-train`` and loading it back.

A saved policy is a folder (a run folder, ``best/`` or a checkpoint) holding

=====================  ==========================================================================
``model.zip``           the stable-baselines3 model (weights, optimiser state, ``num_timesteps``)
``vecnormalize.pkl``    the ``VecNormalize`` statistics, when the run normalised observations
``replay_buffer.pkl``   SAC checkpoints only: the replay buffer, so a resumed run keeps its data
``meta.json``           the manifest, written last: algorithm, ``num_timesteps``, SHA-256 of
                        every file above (a damaged or half-copied folder is detected on load)
=====================  ==========================================================================

Checkpoints are written into a hidden temporary folder and renamed into place in one
``os.replace``; a process killed half-way leaves only the temporary folder, which
:func:`latest_checkpoint` never returns and ``follow-train`` deletes on resume.

:func:`load_policy` turns any of these (or a bare SB3 ``.zip``, e.g. from rl_zoo3) into a
predictor with SB3's ``predict(obs, state, episode_start, deterministic)``, normalising the
observations exactly as ``VecNormalize`` did in training, so ``follow_env.evaluation`` scores
a trained policy, the default curves and the tuned curves alike.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import shutil
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from follow_env.config import ConfigError

MODEL_FILE = "model.zip"
NORMALIZER_FILE = "vecnormalize.pkl"
REPLAY_BUFFER_FILE = "replay_buffer.pkl"
MANIFEST_FILE = "meta.json"
CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_PATTERN = re.compile(r"^step_(\d{9,})$")
TEMP_PREFIX = ".tmp-"
ALGOS = ("ppo", "sac")

__all__ = [
    "ALGOS",
    "CheckpointError",
    "TrainedPolicy",
    "algo_class",
    "checkpoint_name",
    "latest_checkpoint",
    "load_policy",
    "newest_good_checkpoint",
    "read_manifest",
    "remove_stale_temporaries",
    "write_artifacts",
]


class CheckpointError(ConfigError):
    """A saved policy or checkpoint is missing, incomplete or damaged; the message says which."""


def algo_class(algo: str) -> Any:
    """``"ppo"`` / ``"sac"`` -> the stable-baselines3 class (imported lazily)."""
    import stable_baselines3

    classes = {"ppo": stable_baselines3.PPO, "sac": stable_baselines3.SAC}
    if algo not in classes:
        raise ConfigError(f"algo: unknown value {algo!r}; choose from {sorted(classes)}")
    return classes[algo]


# ------------------------------------------------------------------- writing
def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_artifacts(folder: Path, writers: Mapping[str, Callable[[Path], None]],
                    meta: Mapping[str, Any]) -> Path:
    """Write a saved-policy folder atomically: everything appears at once or not at all.

    The files are written into ``.tmp-<name>-<pid>`` beside ``folder``, synced, the manifest
    (with their SHA-256) written last, then the temporary folder is renamed to ``folder``. An
    existing ``folder`` is swapped out and deleted only after the new one is in place.

    Args:
        folder: the final folder, e.g. ``RUN/checkpoints/step_000020000`` or ``RUN/best``.
        writers: file name -> function writing that file to the path it is given.
        meta: manifest entries (algorithm, ``num_timesteps``, ...); ``files`` is added.

    Returns:
        ``folder``.
    """
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    temp = folder.parent / f"{TEMP_PREFIX}{folder.name}-{os.getpid()}"
    if temp.exists():
        shutil.rmtree(temp)
    temp.mkdir()
    digests = {}
    for name, write in writers.items():
        path = temp / name
        write(path)
        _fsync(path)
        digests[name] = _sha256(path)
    manifest = {**meta, "files": digests}
    (temp / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    _fsync(temp / MANIFEST_FILE)
    old = None
    if folder.exists():
        old = folder.parent / f"{TEMP_PREFIX}{folder.name}-old-{os.getpid()}"
        os.replace(folder, old)
    os.replace(temp, folder)
    _fsync(folder.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return folder


def checkpoint_name(num_timesteps: int) -> str:
    """Folder name of the checkpoint taken at ``num_timesteps`` (sorts by time)."""
    return f"step_{int(num_timesteps):09d}"


def remove_stale_temporaries(parent: Path) -> list[Path]:
    """Delete the ``.tmp-*`` folders a killed writer left in ``parent``; return them."""
    parent = Path(parent)
    if not parent.is_dir():
        return []
    stale = [p for p in parent.iterdir() if p.name.startswith(TEMP_PREFIX)]
    for path in stale:
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    return stale


def latest_checkpoint(run: Path) -> Path | None:
    """The newest complete checkpoint of a run folder (one with a manifest), or None."""
    folder = Path(run) / CHECKPOINT_DIR
    if not folder.is_dir():
        return None
    found = [(int(m.group(1)), p) for p in folder.iterdir()
             if (m := CHECKPOINT_PATTERN.match(p.name)) and (p / MANIFEST_FILE).is_file()]
    return max(found)[1] if found else None


def newest_good_checkpoint(run: Path, exclude: Path | None = None) -> Path | None:
    """The newest checkpoint of a run folder whose files all match their manifest, or None.

    Args:
        run: the run folder.
        exclude: a checkpoint to pass over (the damaged one being reported).
    """
    folder = Path(run) / CHECKPOINT_DIR
    if not folder.is_dir():
        return None
    found = sorted(((int(m.group(1)), p) for p in folder.iterdir()
                    if (m := CHECKPOINT_PATTERN.match(p.name))), reverse=True)
    for _, path in found:
        if exclude is not None and path.resolve() == Path(exclude).resolve():
            continue
        try:
            _read_manifest(path, verify=True)
        except CheckpointError:
            continue
        return path
    return None


def _resume_hint(folder: Path) -> str:
    """For a damaged checkpoint ``RUN/checkpoints/step_N``: where to resume from instead."""
    if folder.parent.name != CHECKPOINT_DIR:
        return ""
    run = folder.parent.parent
    good = newest_good_checkpoint(run, exclude=folder)
    if good is None:
        return f"; no other checkpoint of {run} is intact"
    return (f"; the newest good checkpoint is {good}: resume from it with "
            f"follow-train --resume {good}")


# ------------------------------------------------------------------- reading
def read_manifest(folder: Path, verify: bool = True) -> dict[str, Any]:
    """Read and check a saved-policy folder's manifest.

    Args:
        folder: a folder written by :func:`write_artifacts`.
        verify: recompute every file's SHA-256 and compare with the manifest.

    Raises:
        CheckpointError: no folder, no or unreadable manifest, a listed file missing or changed;
            for a damaged checkpoint of a run the message also names the newest intact
            checkpoint to resume from (:func:`newest_good_checkpoint`).
    """
    folder = Path(folder)
    try:
        return _read_manifest(folder, verify)
    except CheckpointError as err:
        if not folder.is_dir():
            raise
        raise CheckpointError(f"{err}{_resume_hint(folder)}") from None


def _read_manifest(folder: Path, verify: bool) -> dict[str, Any]:
    """:func:`read_manifest` without the resume hint."""
    if not folder.is_dir():
        raise CheckpointError(f"{folder}: not found")
    path = folder / MANIFEST_FILE
    if not path.is_file():
        raise CheckpointError(f"{folder}: damaged or incomplete, no {MANIFEST_FILE} manifest")
    try:
        manifest = json.loads(path.read_text())
        files = dict(manifest["files"])
    except (ValueError, KeyError, TypeError) as err:
        raise CheckpointError(f"{path}: damaged manifest ({type(err).__name__}: {err})") from None
    if verify:
        for name, digest in files.items():
            file = folder / name
            if not file.is_file():
                raise CheckpointError(f"{folder}: damaged, {name} is missing")
            if _sha256(file) != digest:
                raise CheckpointError(f"{folder}: damaged, {name} does not match its SHA-256 "
                                      f"in {MANIFEST_FILE} (truncated or modified)")
    return manifest


def load_normalizer(path: Path) -> Any:
    """Unpickle a ``VecNormalize`` (statistics only, no env attached), set to evaluation."""
    try:
        with Path(path).open("rb") as handle:
            normalizer = pickle.load(handle)
    except Exception as err:  # any unpickling failure means the file is unusable
        raise CheckpointError(f"{path}: damaged normaliser ({type(err).__name__}: {err})"
                              ) from None
    if not hasattr(normalizer, "normalize_obs"):
        raise CheckpointError(f"{path}: not a VecNormalize file (got {type(normalizer).__name__})")
    normalizer.training = False
    normalizer.norm_reward = False
    return normalizer


def detect_algo(model_path: Path) -> str:
    """The algorithm of an SB3 ``.zip`` (from the policy class recorded inside it)."""
    try:
        with zipfile.ZipFile(model_path) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, zipfile.BadZipFile, KeyError, ValueError) as err:
        raise CheckpointError(f"{model_path}: damaged model ({type(err).__name__}: {err})"
                              ) from None
    policy = json.dumps(data.get("policy_class", {}))
    if "stable_baselines3.sac." in policy:
        return "sac"
    if "clip_range" in data and "n_epochs" in data:  # PPO's own hyperparameters
        return "ppo"
    raise CheckpointError(f"{model_path}: cannot tell the algorithm; it is not one of {ALGOS}")


def load_model(model_path: Path, algo: str, env: Any = None, device: str = "cpu") -> Any:
    """``PPO.load`` / ``SAC.load`` with damaged-file errors turned into :class:`CheckpointError`."""
    cls = algo_class(algo)
    try:
        return cls.load(model_path, env=env, device=device)
    except (OSError, EOFError, ValueError, KeyError, RuntimeError, zipfile.BadZipFile,
            pickle.UnpicklingError) as err:
        message = str(err).splitlines()[0] if str(err) else ""
        raise CheckpointError(f"{model_path}: damaged model ({type(err).__name__}: {message})"
                              ) from None


@dataclass
class TrainedPolicy:
    """A trained SB3 model plus the observation normalisation it was trained with.

    Attributes:
        model: the SB3 model (``PPO`` or ``SAC``).
        normalizer: the training ``VecNormalize`` (statistics only) or None.
        algo: ``"ppo"`` or ``"sac"``.
        source: the folder or file it was loaded from.
    """

    model: Any
    normalizer: Any = None
    algo: str = "ppo"
    source: str = ""

    @property
    def num_timesteps(self) -> int:
        """Environment steps the model was trained for."""
        return int(self.model.num_timesteps)

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        """Observation(s) as the network saw them in training, shape unchanged."""
        if self.normalizer is None:
            return np.asarray(observation, dtype=np.float32)
        normed = self.normalizer.normalize_obs(np.asarray(observation, dtype=np.float32))
        return np.asarray(normed, dtype=np.float32)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3's ``predict`` on the normalised observation: (action(s), recurrent state)."""
        return self.model.predict(self.normalize(observation), state=state,
                                  episode_start=episode_start, deterministic=deterministic)


def _find_normalizer(model_path: Path) -> Path | None:
    """``vecnormalize.pkl`` beside the model, or in ``<stem>/`` (the rl_zoo3 layout)."""
    for candidate in (model_path.parent / NORMALIZER_FILE,
                      model_path.parent / model_path.stem / NORMALIZER_FILE):
        if candidate.is_file():
            return candidate
    return None


def load_policy(path: str | Path, device: str = "cpu") -> TrainedPolicy:
    """Load a trained policy for evaluation.

    Args:
        path: a ``follow-train`` run folder (its final model), its ``best/`` folder, a
            checkpoint folder, or an SB3 model ``.zip`` (a ``vecnormalize.pkl`` beside it or in
            ``<stem>/``, the rl_zoo3 layout, is used when present).
        device: torch device.

    Returns:
        A predictor for ``follow_env.evaluation.run_episode``.

    Raises:
        CheckpointError: nothing loadable at ``path``, or a file is damaged.
    """
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: not found")
    if path.is_dir():
        if not (path / MODEL_FILE).is_file() and not (path / MANIFEST_FILE).is_file():
            raise CheckpointError(f"{path}: no {MODEL_FILE} in this folder")
        manifest = read_manifest(path)
        model_path = path / MODEL_FILE
        algo = str(manifest.get("algo") or detect_algo(model_path))
        normalizer_path = path / NORMALIZER_FILE if NORMALIZER_FILE in manifest["files"] else None
    else:
        model_path = path
        algo = detect_algo(model_path)
        normalizer_path = _find_normalizer(model_path)
    model = load_model(model_path, algo, device=device)
    normalizer = load_normalizer(normalizer_path) if normalizer_path is not None else None
    return TrainedPolicy(model=model, normalizer=normalizer, algo=algo, source=str(path))
