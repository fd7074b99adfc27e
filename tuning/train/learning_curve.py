"""``OUT/learning_curve.png``: return, success and collision rate of a run against its
timesteps."""

from __future__ import annotations

import csv
from functools import partial
from pathlib import Path

import numpy as np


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
    """Return (top) and success and collision rates (bottom) vs timesteps: training episodes
    (rolling mean over ``window`` episodes) and the periodic validation evaluations (mean,
    +-1 std band).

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
        if "success" in train:
            bottom.plot(x, smooth(train["success"][order]), color="tab:blue", lw=1.2,
                        label=f"success, training episodes (mean of {len(kernel)})")
        bottom.plot(x, smooth((train["collisions"][order] > 0).astype(float)), color="tab:blue",
                    lw=0.8, ls="--", alpha=0.7, label="collision, training episodes")
    if evals:
        x, mean, std = evals["timesteps"], evals["mean_return"], evals["std_return"]
        top.fill_between(x, mean - std, mean + std, color="tab:orange", alpha=0.15, lw=0)
        top.plot(x, mean, color="tab:orange", marker="o", ms=4, lw=1.2,
                 label="validation (fixed scenarios, +-1 std)")
        if "success_rate" in evals:
            bottom.plot(evals["timesteps"], evals["success_rate"], color="tab:orange",
                        marker="o", ms=4, lw=1.2, label="success, validation")
        bottom.plot(evals["timesteps"], evals["collision_rate"], color="tab:orange",
                    marker="x", ms=4, lw=0.8, ls="--", label="collision, validation")
    top.set_ylabel("episode return")
    bottom.set_ylabel("success / collision rate")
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
