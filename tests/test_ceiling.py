"""The ceiling table of a final comparison: the template, the result and the privileged
reference driver on the same episodes, by hand."""

from __future__ import annotations

import pytest

from tuning.report import CEILING, blocking_families, ceiling_rows, format_ceiling


def row(family: str, success: float, failure: str = "none") -> dict:
    return {"family": family, "success": success, "failure": failure}


# two families, two episodes each; the ceiling succeeds everywhere
EPISODES = {
    "default": [row("u_trap", 1), row("u_trap", 0, "hit_static"),
                row("slalom", 0, "stuck"), row("slalom", 0, "hit_static")],
    "tuned": [row("u_trap", 1), row("u_trap", 1),
              row("slalom", 0, "hit_static"), row("slalom", 1)],
    CEILING: [row("u_trap", 1), row("u_trap", 1), row("slalom", 1), row("slalom", 1)],
}


def test_ceiling_rows_by_hand() -> None:
    rows = {r["family"]: r for r in ceiling_rows(EPISODES)}
    assert list(rows) == ["u_trap", "slalom", "overall"]
    u, s, o = rows["u_trap"], rows["slalom"], rows["overall"]
    assert (u["default"], u["tuned"], u["ceiling"], u["left"]) == (0.5, 1.0, 1.0, 0.0)
    assert u["closed"] == 1.0 and u["failures"] == {}
    # slalom: 0 -> 0.5 of a gap of 1: half closed, 0.5 left, one wall hit
    assert (s["default"], s["tuned"], s["ceiling"], s["left"]) == (0.0, 0.5, 1.0, 0.5)
    assert s["closed"] == 0.5 and s["failures"] == {"hit_static": 1}
    # overall: 0.25 -> 0.75 of a gap of 0.75: two thirds closed
    assert (o["default"], o["tuned"], o["ceiling"], o["episodes"]) == (0.25, 0.75, 1.0, 4)
    assert o["closed"] == pytest.approx(2 / 3) and o["left"] == 0.25


def test_the_family_with_most_left_below_its_ceiling_blocks() -> None:
    rows = ceiling_rows(EPISODES)
    assert [r["family"] for r in blocking_families(rows)] == ["slalom"]
    text = format_ceiling(rows)
    assert text.splitlines()[-1] == ("blocks most: slalom (tuned 0.500, ceiling 1.000, "
                                     "0.500 left; failures: 1 hit_static)")
    assert "  67 %" in text.splitlines()[3]  # overall: two thirds of the gap closed


def test_families_that_leave_equal_success_below_the_ceiling_block_together() -> None:
    tied = {"default": [row("u_trap", 0, "hit_static"), row("slalom", 1)],
            "tuned": [row("u_trap", 0, "hit_static"), row("slalom", 0, "lost_out_of_view")],
            CEILING: [row("u_trap", 1), row("slalom", 1)]}
    rows = ceiling_rows(tied)
    assert [r["family"] for r in blocking_families(rows)] == ["u_trap", "slalom"]
    assert format_ceiling(rows).splitlines()[-2:] == [
        "blocks most: u_trap (tuned 0.000, ceiling 1.000, 1.000 left; failures: 1 hit_static)",
        "blocks most: slalom (tuned 0.000, ceiling 1.000, 1.000 left; failures: 1 "
        "lost_out_of_view)"]
    assert rows[1]["closed"] is None  # the template was at the ceiling in slalom


def test_no_family_blocks_at_the_ceiling_and_closed_is_undefined_without_a_gap() -> None:
    at_top = {label: [row("open", 1), row("open", 1)]
              for label in ("default", "tuned", CEILING)}
    rows = ceiling_rows(at_top)
    assert blocking_families(rows) == []
    assert rows[0]["closed"] is None and rows[0]["left"] == 0.0
    text = format_ceiling(rows)
    assert text.splitlines()[-1] == ("blocks: none (the tuned curves reach the ceiling in "
                                     "every family)")
    assert text.splitlines()[1].split()[6] == "-"


@pytest.mark.slow
def test_fresh_scenes_replays_a_run_with_its_form_against_the_template(tmp_path) -> None:
    """``benchmarks/fresh_scenes.py`` on a run folder (its config, curves and form): the
    template, the run's curves with the run's field form and the ceiling play the same
    episodes; the run's success is what its curves and form give on those episodes alone."""
    import subprocess
    import sys
    from pathlib import Path

    import numpy as np
    import yaml

    from follow_env.controller.curves import GainCurves
    from follow_env.evaluation import episode_specs
    from tuning.objective import evaluate_curves
    from tuning.tune import TuneConfig, write_run_files

    repo = Path(__file__).resolve().parents[1]
    run = tmp_path / "run"
    cfg = TuneConfig(out=str(run), families=("pillars", "slalom"))
    write_run_files(cfg, [])
    curves = GainCurves.from_yaml(repo / "configs/curves/default.yaml")
    (run / "best_curves.yaml").write_text(curves.to_yaml())
    form = {"controller": {"avoidance": {"form": "directional"}}}
    (run / "best_env.yaml").write_text(yaml.safe_dump({"env_kwargs": form}))
    out = subprocess.run(
        [sys.executable, str(repo / "benchmarks/fresh_scenes.py"), str(run), "--episodes",
         "2", "--workers", "1", "--ceiling"], capture_output=True, text=True, check=True,
        cwd=repo).stdout
    lines = out.splitlines()
    assert lines[0].startswith("4 episodes (2 each of pillars, slalom; validation seeds "
                               "from index 0, env seeds offset 0)")
    specs = episode_specs("validation", ["pillars", "slalom"], 2)
    alone = evaluate_curves(cfg.env_id, form, curves, ["k_x", "k_rz"], specs, 0)
    expected = np.mean([r["success"] for r in alone])
    row = next(line for line in lines if line.startswith(str(run)))
    assert float(row.split()[1]) == pytest.approx(expected)
    # on these episodes the form decides (patent 3 of 4, directional 4 of 4), so the run's
    # row proves its best_env.yaml was applied and the template's that it was not
    assert float(lines[2].split()[1]) == pytest.approx(0.75) and expected == 1.0
    assert [line.split()[0] for line in lines[2:5]] == ["template", str(run), "ceiling"]
    assert "success by family" in lines and "failure causes" in lines


def _paired(family: str, mean: float, low: float, high: float) -> dict:
    return {"family": family, "success": {"mean": mean, "low": low, "high": high,
                                          "p_value": 0.5}}


def test_paired_verdict_names_the_overall_interval_and_families_worse_beyond_theirs() -> None:
    from tuning.report import paired_verdict

    rows = [_paired("pillars", 0.2, 0.1, 0.37), _paired("clutter", -0.033, -0.167, 0.0),
            _paired("overall", 0.044, 0.015, 0.081)]
    assert paired_verdict(rows) == (
        "the tuned curves succeed more often: +0.044 [+0.015, +0.081] p=0.5 overall; no "
        "family worse beyond its interval (the lowest: clutter -0.033 [-0.167, +0.000] p=0.5)")
    rows[1] = _paired("clutter", -0.2, -0.3, -0.05)
    rows[2] = _paired("overall", 0.01, -0.02, 0.04)
    assert paired_verdict(rows) == (
        "no success difference at 95 %: +0.010 [-0.020, +0.040] p=0.5 overall; worse beyond "
        "the interval in clutter -0.200 [-0.300, -0.050] p=0.5")
    rows[2] = _paired("overall", -0.1, -0.2, -0.01)
    assert paired_verdict(rows).startswith("the tuned curves succeed less often: -0.100")
