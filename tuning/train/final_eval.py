"""The evaluation after training: the trained policies beside the template curves.

The final and the best policy, the template (default) curves and any ``compare_curves`` files
play the same scenarios with the same env seeds through
:func:`follow_env.evaluation.run_episodes` (the seeding rule of ``follow-eval``); the result is
``OUT/evaluation.json`` and ``OUT/evaluation.csv``.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from follow_env.evaluation import ConstantPolicy, episode_specs, run_episodes, summarize
from tuning.cli import write_json
from tuning.policies import TrainedPolicy
from tuning.train.config import TrainConfig
from tuning.train.envs import eval_kwargs, make_eval_envs, template_action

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
        envs = make_eval_envs(cfg, env_kwargs, len(specs))
        try:
            player = policy if policy is not None else ConstantPolicy(template_action(envs))
            rows = run_episodes(envs, player, specs, seed=cfg.seed)
        finally:
            envs.close()
        results[name] = {"summary": summarize(rows), "episodes": rows}
    report = {"split": f.split, "env_id": cfg.env_id, "env_kwargs": kwargs,
              "specs": [dataclasses.asdict(s) for s in specs], "results": results}
    write_json(run / "evaluation.json", report)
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
