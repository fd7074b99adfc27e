"""The curves of finished ``follow-tune`` runs on many fresh scenes, paired to the hand-set curves.

A run's own test report scores its result on the first ``test.episodes`` seeds of every family
of the test split (270 episodes by default): a paired success difference there has a standard
error of about 0.017 of its own. This script replays the results of one or several run folders
and the template curves (the hand-set ones the runs started from) on a larger batch of another
split, every controller on the same scenarios and env seeds, optionally with the privileged
reference driver as each family's ceiling, and prints:

* per run: success, the paired success difference to the template with its 95 % interval and
  McNemar's p (``tuning.paired``);
* per family: every controller's success rate;
* the failure causes of every controller (docs/design.md §7.1).

Each run folder contributes its ``best_curves.yaml`` and, when the run searched the field's
form, ``best_env.yaml`` (the form is a controller setting, not part of a curve file); its
``config.yaml`` names the env, the families and the seed. All runs must share the env, its
kwargs and the template (they are compared with one template).

Usage::

    python benchmarks/fresh_scenes.py runs/tune --episodes 120            # validation split
    python benchmarks/fresh_scenes.py RUN_A RUN_B --split test --start 30 --episodes 40 --ceiling
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from follow_env.baselines import ReferenceController
from follow_env.controller.curves import GainCurves
from follow_env.evaluation import episode_specs
from follow_env.failure import count_causes
from tuning.paired import paired_difference
from tuning.report import CEILING, play_many
from tuning.search_space import Proposal
from tuning.tune import TuneConfig, config_from_mapping, prepare

TEMPLATE = "template"


def run_config(folder: Path) -> TuneConfig:
    """The resolved config a run folder was made with (``config.yaml``)."""
    return config_from_mapping(yaml.safe_load((folder / "config.yaml").read_text()),
                               str(folder / "config.yaml"))


def run_result(folder: Path, template_form: str) -> Proposal:
    """What a run shipped: ``best_curves.yaml`` with the form of ``best_env.yaml`` (the
    template's form when the run did not search it)."""
    curves = GainCurves.from_yaml(folder / "best_curves.yaml")
    env = folder / "best_env.yaml"
    form = template_form
    if env.is_file():
        kwargs = yaml.safe_load(env.read_text()).get("env_kwargs") or {}
        form = kwargs.get("controller", {}).get("avoidance", {}).get("form", template_form)
    return Proposal(curves, str(form))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="follow-tune output folders")
    parser.add_argument("--split", default="validation", choices=["validation", "test"])
    parser.add_argument("--episodes", type=int, default=120, help="per family")
    parser.add_argument("--start", type=int, default=0, help="first seed index of the split")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--ceiling", action="store_true",
                        help="also play the privileged reference driver")
    args = parser.parse_args(argv)

    configs = [run_config(folder) for folder in args.runs]
    first = configs[0]
    for folder, cfg in zip(args.runs, configs):
        for key in ("env_id", "env_kwargs", "curves", "families"):
            if getattr(cfg, key) != getattr(first, key):
                parser.error(f"{folder}: its {key} differs from {args.runs[0]}'s; compare "
                             "runs of one env, template and family list")
    cfg = dataclasses.replace(first, workers=args.workers)
    setup = prepare(cfg)
    space = setup.space
    template = Proposal(setup.base, space.template_form)
    labelled = {TEMPLATE: template} | {
        str(folder): run_result(folder, space.template_form) for folder in args.runs}
    if args.ceiling:
        labelled[CEILING] = template
    specs = episode_specs(args.split, cfg.families, args.episodes, start=args.start)
    rows = play_many(cfg, labelled, space, specs, "fresh scenes", progress=False,
                     drivers={CEILING: ReferenceController({}, CEILING, "reference")
                              .env_kwargs()})

    print(f"{len(specs)} episodes ({args.episodes} each of {', '.join(cfg.families)}; "
          f"{args.split} seeds from index {args.start}, env seeds offset {cfg.seed}), the same "
          "for every controller")
    success = {label: np.array([r["success"] for r in v], dtype=float)
               for label, v in rows.items()}
    width = max(len(label) for label in labelled)
    print(f"{'controller':<{width}}  success   minus the template [95 % interval]  McNemar p")
    for label, values in success.items():
        if label == TEMPLATE:
            print(f"{label:<{width}}  {values.mean():7.3f}")
            continue
        d = paired_difference(success[TEMPLATE], values, "success")
        print(f"{label:<{width}}  {values.mean():7.3f}   {d.mean:+.3f} [{d.low:+.3f}, "
              f"{d.high:+.3f}]            {d.p_value:.2g}")
    families = list(dict.fromkeys(s.family for s in specs))
    print("success by family")
    print(f"{'controller':<{width}}  " + " ".join(f"{f[:8]:>8}" for f in families))
    for label, values in success.items():
        rates = [values[[s.family == f for s in specs]].mean() for f in families]
        print(f"{label:<{width}}  " + " ".join(f"{r:8.2f}" for r in rates))
    print("failure causes")
    for label, v in rows.items():
        causes = count_causes(r.get("failure") for r in v)
        print(f"{label:<{width}}  " + (", ".join(f"{k} {n}" for k, n in causes.items()
                                                  if n and k != "none") or "none"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
