"""Compare the controller against its golden record, re-record it, or time it per batch size.

The record is ``tests/data/controller_golden.npz`` (see ``tests/test_controller_speed.py``).
Its observations, actions and episode structure were made from env roll-outs; re-recording
keeps them and replaces only what the controller computes (the ``cmd_*`` command fields, the
odometry twist ``odom_twist`` and the obstacle reading ``ob_r`` / ``ob_point``), by replaying
the observations through the working tree's single-robot controller.

Usage::

    python benchmarks/record_controller_golden.py --compare   # max abs diff per field
    python benchmarks/record_controller_golden.py --record    # rewrite the record
    python benchmarks/record_controller_golden.py --time      # us per tick, N = 1 .. 256
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from test_controller_speed import (  # noqa: E402  (the test module owns the record format)
    COMMAND_ARRAYS,
    COMMAND_SCALARS,
    GOLDEN,
    _diff,
    _platform,
    load_cases,
)

from follow_env.config import to_mapping  # noqa: E402


def replay_outputs() -> list[dict[str, np.ndarray]]:
    """Each case's controller outputs from the working tree, in the record's layout."""
    out = []
    for case in load_cases():
        fields: dict[str, list] = {f"cmd_{k}": [] for k in COMMAND_ARRAYS + COMMAND_SCALARS}
        fields |= {"odom_twist": [], "ob_r": [], "ob_point": []}
        for _, command, ctrl in case.replay():
            for key in COMMAND_ARRAYS + COMMAND_SCALARS:
                fields[f"cmd_{key}"].append(getattr(command, key))
            fields["odom_twist"].append(np.array(ctrl.last_perception.twist, dtype=float))
            fields["ob_r"].append(np.array(ctrl.last_obstacle.r, dtype=float))
            fields["ob_point"].append(np.array(ctrl.last_obstacle.point, dtype=float))
        arrays = {}
        for key, values in fields.items():
            scalar = key[4:] in COMMAND_SCALARS
            arrays[key] = np.array(values) if scalar else np.array(values, dtype=float)
        out.append(arrays)
    return out


def compare() -> float:
    """Print the largest abs difference of every field to the record; return the largest."""
    worst = 0.0
    with np.load(GOLDEN) as data:
        for i, arrays in enumerate(replay_outputs()):
            for key, value in arrays.items():
                expected = data[f"c{i}__{key}"]
                if value.dtype == bool:
                    diff = float(np.count_nonzero(value != expected))
                    label = "flips"
                else:
                    diff = _diff(value, expected)
                    label = "max |diff|"
                    worst = max(worst, diff)
                print(f"case {i} {key:20s} {label} {diff:.3g}")
    print(f"largest abs difference of any float field: {worst:.3g}")
    return worst


def record() -> None:
    """Rewrite the record's controller outputs with the working tree's."""
    with np.load(GOLDEN) as data:
        arrays = {k: data[k] for k in data.files}
    for i, (case, outputs) in enumerate(zip(load_cases(), replay_outputs())):
        for key, value in outputs.items():
            arrays[f"c{i}__{key}"] = value
        arrays[f"c{i}__config"] = np.array(json.dumps(to_mapping(case.config)))
    arrays["platform"] = np.array(_platform())
    np.savez_compressed(GOLDEN, **arrays)
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size / 1024:.0f} kB)")


def time_batches(sizes=(1, 8, 64, 256), ticks: int = 100) -> None:
    """us per controller tick (and per robot) for batches of the first case's observations."""
    from follow_env.controller import PatentController
    from follow_env.controller.readings import stack

    case = load_cases()[0]
    for n in sizes:
        ctrl = PatentController(case.config, case.template, n_robots=n)
        batches = [stack([obs] * n) for obs in case.observations[:ticks]]
        start = time.perf_counter()
        for batch in batches:
            ctrl.step(batch)
        us = 1e6 * (time.perf_counter() - start) / len(batches)
        print(f"N = {n:4d}: {us:8.1f} us per tick, {us / n:7.2f} us per robot")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--compare", action="store_true")
    group.add_argument("--record", action="store_true")
    group.add_argument("--time", action="store_true")
    args = parser.parse_args()
    if args.compare:
        compare()
    elif args.record:
        record()
    else:
        time_batches()
