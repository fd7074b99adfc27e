"""The template guard of ``follow-tune``: the tuned curves ship only if they beat the template
curves on the same episodes (``tuning.report.template_guard``), else the template ships."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from follow_env.controller.curves import GainCurves, default_curves
from follow_env.evaluation import summarize
from tuning.objective import ScoreConfig, score
from tuning.report import episode_scores, template_guard
from tuning.tune import main

WEIGHTS = ScoreConfig()


def rows(success, tracking, jerk=10.0) -> list[dict]:
    """Episode rows with the metrics the score reads (the others ``nan``)."""
    out = []
    for s, t in zip(success, tracking):
        out.append({"success": float(s), "collisions": float(1 - s), "tracking_error_m": t,
                    "rms_jerk": jerk, "min_clearance_m": 0.2, "seen_fraction": 1.0,
                    "path_efficiency": 1.0, "rms_accel": 0.5, "setpoint_jump": 0.1,
                    "oscillation_per_m": 0.0, "return": 0.0})
    return out


def test_episode_score_is_the_score_of_a_one_episode_summary():
    one = rows([1], [0.5], jerk=12.0)
    by_hand = 1.0 - 0.06 * (0.5 / 2.0) - 0.03 * (12.0 / 20.0)
    assert episode_scores(one, WEIGHTS) == [pytest.approx(by_hand)]
    assert episode_scores(one, WEIGHTS)[0] == score(summarize(one), WEIGHTS)


def test_equal_curves_do_not_ship():
    template = rows([1, 0, 1, 1] * 10, [0.4] * 40)
    guard = template_guard(template, template, WEIGHTS)
    assert not guard["ships"]
    assert guard["score"]["mean"] == 0.0 and guard["success"]["p_value"] == 1.0


def test_a_clear_win_ships():
    rng = np.random.default_rng(1)
    tracking = list(rng.uniform(0.3, 0.8, 40))
    template = rows([1] * 30 + [0] * 10, tracking)
    better = rows([1] * 40, [t - 0.1 for t in tracking])  # wins the 10, tracks better
    guard = template_guard(template, better, WEIGHTS)
    assert guard["ships"] and guard["score"]["low"] > 0.0
    assert guard["success"]["mean"] == pytest.approx(0.25) and guard["episodes"] == 40


def test_better_tracking_does_not_buy_worse_success():
    """Tracking 0.3 m better in every episode (+0.009 score each) while losing 10 of 40
    episodes that the template won: the score falls, the success test rejects: no ship."""
    template = rows([1] * 40, [0.6] * 40)
    worse = rows([1] * 30 + [0] * 10, [0.3] * 40)
    guard = template_guard(template, worse, WEIGHTS)
    assert not guard["ships"]
    assert guard["success"]["high"] < 0.0 and guard["success"]["p_value"] < 0.01


def test_fewer_successes_do_not_ship_on_better_tracking_elsewhere():
    """Two episodes fewer of 40 (McNemar p = 0.5, not significant) and 0.3 m better tracking
    on the other 38: the concordant interval is above 0, but success is lower: no ship."""
    template = rows([1] * 40, [0.6] * 40)
    worse = rows([0, 0] + [1] * 38, [0.3] * 40)
    guard = template_guard(template, worse, WEIGHTS)
    assert guard["success"]["mean"] == pytest.approx(-0.05)
    assert guard["success"]["p_value"] == pytest.approx(0.5)
    assert guard["score_concordant"]["low"] > 0.0
    assert not guard["ships"]
    # the same tracking gain with as many successes ships
    level = rows([0, 0] + [1] * 38, [0.6] * 40), rows([0, 0] + [1] * 38, [0.3] * 40)
    assert template_guard(*level, WEIGHTS)["ships"]


def test_a_few_lucky_episodes_do_not_ship():
    """Three more successes in 30 episodes and nothing else: McNemar p = 0.25, no ship
    (a bootstrap interval of 0/1 data alone would put it above 0)."""
    template = rows([0] * 3 + [1] * 27, [0.5] * 30)
    lucky = rows([1] * 30, [0.5] * 30)
    guard = template_guard(template, lucky, WEIGHTS)
    assert guard["success"]["p_value"] == pytest.approx(0.25)
    assert not guard["ships"]


@pytest.mark.slow
def test_a_study_that_finds_nothing_better_ships_the_template(tmp_path: Path, capsys):
    """One trial, and it is the warm start: the hand-set curves themselves (racing: paired
    difference 0 to the cached template results). It cannot beat itself, so the tuner says
    so in one line, writes the template and exits 0."""
    out = tmp_path / "out"
    code = main(["--out", str(out), "--families", "open", "--episodes", "1", "--trials", "1",
                 "--validation-episodes", "0", "--test-episodes", "0",
                 "--no-progress", "--workers", "1",
                 "--set", "plots=false", "--set", "selection.episodes=2"])
    assert code == 0
    text = capsys.readouterr().out
    assert "no trial beat the template curves on 2 common training episodes" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["guard"]["ships"] is False
    # a racing study: the one trial is the template itself, its value 0 read from the cache
    assert summary["racing"]["steps"] == [1] and summary["racing"]["reached"] == [1]
    assert summary["best_trial"]["train"]["episodes"] == 1.0
    assert GainCurves.from_yaml(out / "best_curves.yaml") == default_curves()
    assert "the template curves" in (out / "best_curves.yaml").read_text().splitlines()[0]


def test_a_trial_that_finished_its_race_behind_the_template_is_no_candidate() -> None:
    """Selection candidates with racing: by the highest rung reached, then the value there,
    leaving out trials whose paired difference there is below racing.min_difference; when
    every raced trial is behind, there is none (the template ships)."""
    import optuna
    from optuna.distributions import FloatDistribution
    from optuna.trial import TrialState, create_trial

    from tuning.report import candidates

    def raced(number: int, values: dict[int, float], state: TrialState) -> object:
        trial = create_trial(
            state=state, value=values[max(values)] if state == TrialState.COMPLETE else None,
            params={"x": 0.5}, distributions={"x": FloatDistribution(0.0, 1.0)},
            intermediate_values=values)
        trial.number = number
        return trial

    behind_at_last = raced(0, {9: 0.02, 18: 0.01, 36: 0.005, 72: -0.05}, TrialState.COMPLETE)
    ahead_at_last = raced(1, {9: 0.01, 18: 0.02, 36: 0.01, 72: 0.004}, TrialState.COMPLETE)
    stopped_ahead = raced(2, {9: 0.03, 18: 0.01}, TrialState.PRUNED)
    stopped_behind = raced(3, {9: -0.02}, TrialState.PRUNED)
    study = optuna.create_study(direction="maximize")
    for t in (behind_at_last, ahead_at_last, stopped_ahead, stopped_behind):
        study.add_trial(t)
    numbers = [t.number for t in candidates(study, False, 3, racing=True, floor=0.0)]
    assert numbers == [1, 2]
    # by rank only (min_difference null): the trial behind at the last rung leads
    assert [t.number for t in candidates(study, False, 3, racing=True)] == [1, 0, 2]
    losing = optuna.create_study(direction="maximize")
    for t in (behind_at_last, stopped_behind):
        losing.add_trial(t)
    assert candidates(losing, False, 3, racing=True, floor=0.0) == []
