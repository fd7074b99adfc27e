"""Paired differences (``tuning.paired``) and follow-eval's paired table."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.scenarios import CircleObstacle, PersonSpec, Scenario, save_scenario
from tuning.evaluate import main as follow_eval
from tuning.paired import mcnemar_p, paired_difference


def test_mcnemar_by_hand():
    # b wins episodes 2 and 3, loses episode 1: binomial(2 of 3, 1/2) two-sided -> 1.0
    assert mcnemar_p([1, 1, 0, 0, 1], [1, 0, 1, 1, 1]) == pytest.approx(1.0)
    # 8 wins, no loss: 2 * 0.5**8
    assert mcnemar_p([0] * 8 + [1] * 4, [1] * 12) == pytest.approx(2 * 0.5**8)
    assert mcnemar_p([1, 0], [1, 0]) == 1.0  # no discordant pair


def test_constant_differences_have_a_point_interval():
    d = paired_difference([0] * 8, [1] * 8)
    assert (d.mean, d.low, d.high, d.n) == (1.0, 1.0, 1.0, 8)
    assert d.above_zero and not d.below_zero
    assert d.p_value == pytest.approx(2 * 0.5**8)
    four = paired_difference([0] * 4, [1] * 4)  # p = 0.125: not enough episodes to tell
    assert four.low == 1.0 and not four.above_zero
    same = paired_difference([1, 0, 1], [1, 0, 1])
    assert (same.mean, same.low, same.high, same.p_value) == (0.0, 0.0, 0.0, 1.0)
    assert not same.above_zero and not same.below_zero


def test_interval_brackets_the_mean_and_tells_a_clear_win():
    rng = np.random.default_rng(0)
    a = (rng.random(200) < 0.5).astype(float)
    b = np.maximum(a, (rng.random(200) < 0.4).astype(float))  # b never worse, often better
    d = paired_difference(a, b)
    assert d.low <= d.mean <= d.high
    assert d.mean == pytest.approx(b.mean() - a.mean())
    assert d.above_zero and d.p_value < 1e-6
    noise = paired_difference(a, rng.permutation(a))
    assert noise.low < 0.0 < noise.high  # no difference: the interval holds 0
    few = paired_difference([0.0] * 3 + [1.0] * 27, [1.0] * 30)  # 3 wins, no loss
    assert few.low > 0.0 and few.p_value == pytest.approx(0.25)
    assert not few.above_zero  # the exact test does not reject with 3 discordant episodes


def test_non_finite_pairs_are_dropped_and_bad_input_named():
    d = paired_difference([1.0, np.nan, 2.0], [2.0, 5.0, np.inf], metric="tracking_error_m")
    assert d.n == 1 and d.mean == 1.0 and d.p_value is None
    with pytest.raises(ValueError, match=r"^a, b: need two 1-D sequences of one length"):
        paired_difference([1, 2], [1])
    with pytest.raises(ValueError, match=r"^confidence: must be in \(0, 1\)"):
        paired_difference([1, 2], [1, 2], confidence=1.0)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=2, max_size=40))
def test_mean_is_the_difference_of_rates_and_swapping_negates_it(pairs):
    a = [float(x) for x, _ in pairs]
    b = [float(y) for _, y in pairs]
    forward, backward = paired_difference(a, b), paired_difference(b, a)
    assert forward.mean == pytest.approx(np.mean(b) - np.mean(a))
    assert backward.mean == pytest.approx(-forward.mean)
    assert forward.p_value == pytest.approx(backward.p_value)
    assert forward.low <= forward.mean + 1e-12 and forward.mean <= forward.high + 1e-12


def test_follow_eval_prints_and_writes_the_paired_table(tmp_path, capsys):
    short = tmp_path / "short.yaml"  # a 6 s walk past a pillar: two quick episodes
    save_scenario(Scenario(name="short", duration=6.0, person=PersonSpec(
        waypoints=((2.0, 0.0), (6.0, 0.0)), speed=0.9),
        obstacles=(CircleObstacle(center=(3.5, 0.9), radius=0.3),)), short)
    code = follow_eval(["--controllers", "default,follow-only", "--scenarios", str(short),
                        "--episodes", "2", "--plots", "0", "--no-progress",
                        "--out", str(tmp_path)])
    assert code == 0
    text = capsys.readouterr().out
    assert "success minus default's, paired by episode" in text
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["paired_to"] == "default"
    paired = data["controllers"]["follow-only"]["paired"]["overall"]
    rows = {label: [e["success"] for e in data["controllers"][label]["episodes"]]
            for label in ("default", "follow-only")}
    assert paired["n"] == 2
    assert paired["mean"] == pytest.approx(np.mean(rows["follow-only"]) - np.mean(rows["default"]))
    assert data["controllers"]["default"]["paired"] == {}
    assert follow_eval(["--controllers", "default", "--scenarios", str(short), "--episodes", "1",
                        "--paired-to", "tuned", "--no-progress", "--out", str(tmp_path)]) != 0
    assert "--paired-to: no controller labelled 'tuned'; choose from ['default']" in (
        capsys.readouterr().err)
