"""The SB3 callbacks of a training run: episode log, periodic validation (best model),
atomic checkpoints, progress bar.

The periodic validation plays fixed scenarios through
:func:`follow_env.evaluation.run_episodes`, the one evaluation path of the repository: the
same scenarios and env seeds (``seed + spec.seed``) at every evaluation, the same rule as the
final evaluation and ``follow-eval``, so a policy scores here what it scores there.
"""

from __future__ import annotations

import csv
import math
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

from follow_env.evaluation import EpisodeSpec, run_episodes, summarize
from tuning.policies import CHECKPOINT_DIR, TrainedPolicy, checkpoint_name
from tuning.train.config import PROG, TrainConfig
from tuning.train.model import save_model_folder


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


EVAL_COLUMNS = ("timesteps", "mean_return", "std_return", "success_rate", "collision_rate",
                "tracking_error_m", "min_clearance_m", "mean_length", "best")


class ValidationCallback(BaseCallback):
    """Scores the policy on fixed validation scenarios and keeps the best one in ``OUT/best/``.

    Every ``freq_calls`` callback calls (``eval.freq`` environment steps) and once before the
    first step of a new run (the initial policy), the policy plays ``specs`` with
    :func:`follow_env.evaluation.run_episodes` on ``envs``, observations normalised by the
    training ``VecNormalize`` statistics of that moment (as :class:`tuning.policies.TrainedPolicy`
    does for a saved model). A higher mean return than before writes ``OUT/best/``. Each
    evaluation appends a row to ``evaluations.csv``, the episode returns and lengths to
    ``evaluations.npz`` (SB3's ``EvalCallback`` layout), and records ``eval/*`` in TensorBoard.

    Args:
        envs: the vector env of :func:`tuning.train.envs.make_eval_envs` (None with
            ``freq_calls`` 0: nothing is played).
        specs: the scenarios of one evaluation.
        seed: base of the env seeds (episode ``spec`` plays with ``seed + spec.seed``).
        freq_calls: evaluate every this many callback calls; 0 = never.
        run: the run folder.
        algo: ``ppo`` or ``sac`` (for the saved best model).
        echo: print one line per evaluation.
    """

    def __init__(self, envs: Any, specs: Sequence[EpisodeSpec], seed: int, freq_calls: int,
                 run: Path, algo: str, echo: bool = True) -> None:
        super().__init__()
        self.envs = envs
        self.specs = list(specs)
        self.seed = int(seed)
        self.eval_freq = int(freq_calls)
        self.algo = algo
        self.echo = echo
        self.csv_path = Path(run) / "evaluations.csv"
        self.npz_path = Path(run) / "evaluations.npz"
        self.best_folder = Path(run) / "best"
        self.best_mean_reward = -math.inf
        self.evaluations_timesteps: list[int] = []
        self.evaluations_results: list[list[float]] = []
        self.evaluations_length: list[list[int]] = []
        self.evaluations_successes: list[list[float]] = []

    def _init_callback(self) -> None:
        if not self.csv_path.exists():
            with self.csv_path.open("w", newline="") as handle:
                csv.writer(handle).writerow(EVAL_COLUMNS)

    def _on_training_start(self) -> None:
        if self.num_timesteps == 0 and self.eval_freq > 0:
            self.evaluate()

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.evaluate()
        return True

    def policy(self) -> TrainedPolicy:
        """The model as it is now, with the training normaliser's current statistics."""
        return TrainedPolicy(self.model, self.model.get_vec_normalize_env(), self.algo)

    def evaluate(self) -> dict[str, Any]:
        """Play the scenarios now; log, keep the best model; return the ``evaluations.csv`` row."""
        rows = run_episodes(self.envs, self.policy(), self.specs, seed=self.seed)
        summary = summarize(rows)
        returns = [float(r["return"]) for r in rows]
        lengths = [int(r["steps"]) for r in rows]
        mean_return = float(np.mean(returns))
        best = mean_return > self.best_mean_reward
        if best:
            self.best_mean_reward = mean_return
            save_model_folder(self.model, self.best_folder, self.algo,
                              extra={"mean_reward": mean_return})
        self.evaluations_timesteps.append(int(self.num_timesteps))
        self.evaluations_results.append(returns)
        self.evaluations_length.append(lengths)
        self.evaluations_successes.append([float(r["success"]) for r in rows])
        self._save_npz()
        row = {
            "timesteps": int(self.num_timesteps), "mean_return": mean_return,
            "std_return": float(np.std(returns)), "success_rate": summary["success_rate"],
            "collision_rate": summary["collision_rate"],
            "tracking_error_m": summary["tracking_error_m"],
            "min_clearance_m": summary["min_clearance_m"],
            "mean_length": float(np.mean(lengths)), "best": int(best),
        }
        with self.csv_path.open("a", newline="") as handle:
            csv.writer(handle).writerow([row[c] for c in EVAL_COLUMNS])
        self.logger.record("eval/mean_reward", mean_return)
        self.logger.record("eval/mean_ep_length", row["mean_length"])
        for key in ("success_rate", "collision_rate", "tracking_error_m", "min_clearance_m"):
            self.logger.record(f"eval/{key}", row[key])
        self.logger.dump(self.num_timesteps)
        if self.echo:
            flag = "  new best" if best else ""
            print(f"{PROG}: eval {row['timesteps']:>9d} steps  return {mean_return:8.1f}  "
                  f"success {row['success_rate']:.2f}  collisions {row['collision_rate']:.2f}  "
                  f"tracking {row['tracking_error_m']:.2f} m{flag}", flush=True)
        return row

    def _save_npz(self) -> None:
        np.savez(self.npz_path, timesteps=np.asarray(self.evaluations_timesteps),
                 results=np.asarray(self.evaluations_results),
                 ep_lengths=np.asarray(self.evaluations_length),
                 successes=np.asarray(self.evaluations_successes))

    def restore(self, until: int, best_mean_reward: float) -> None:
        """Continue a resumed run's logs: keep the evaluations up to ``until`` timesteps."""
        self.best_mean_reward = best_mean_reward
        if self.npz_path.is_file():
            with np.load(self.npz_path) as data:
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


def build_callbacks(cfg: TrainConfig, run: Path, model: Any, eval_envs: Any,
                    eval_specs: Sequence[EpisodeSpec], resumed: bool,
                    best_mean_reward: float = -math.inf
                    ) -> tuple[list[BaseCallback], AtomicCheckpointCallback]:
    """Episode log, validation (best model), checkpoints, progress bar; and the checkpoint
    callback (the run writes a last checkpoint through it on Ctrl-C and at the end).

    A resumed run (``resumed``) continues the logs of its checkpoint: the rows after the
    checkpoint's timestep (written before the run was killed) are dropped.
    """
    from stable_baselines3.common.callbacks import ProgressBarCallback

    freq_calls = max(cfg.eval.freq // cfg.n_envs, 1) if cfg.eval.freq > 0 else 0
    evaluation = ValidationCallback(eval_envs, eval_specs, cfg.seed, freq_calls, run, cfg.algo)
    if resumed:
        evaluation.restore(int(model.num_timesteps), best_mean_reward)
        truncate_csv(run / "training_episodes.csv", int(model.num_timesteps))
    checkpoints = AtomicCheckpointCallback(
        cfg.checkpoint.freq, str(run / CHECKPOINT_DIR), cfg.algo, keep=cfg.checkpoint.keep,
        save_replay_buffer=cfg.algo == "sac" and cfg.checkpoint.replay_buffer, best=evaluation)
    callbacks: list[BaseCallback] = [EpisodeLogCallback(run / "training_episodes.csv"),
                                     evaluation, checkpoints]
    if cfg.progress:
        callbacks.append(ProgressBarCallback())
    return callbacks, checkpoints
