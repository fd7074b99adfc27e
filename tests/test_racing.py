"""Racing over episodes (``tuning.racing``) and the search-space presets of ``follow-tune``.

The patent's "take measurements ... keep the better one" [0082] as successive halving on
common episodes, each trial scored by its paired, family-balanced difference to the template
curves. Fast tests pin the rungs, the objective and the pruner against hand-computed numbers
(the episodes replaced by rows whose scores are known); the ``slow`` ones run tiny real
studies.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import optuna
import pytest
import yaml

from follow_env.controller.curves import GainCurves, default_curves
from follow_env.evaluation import env_seed
from tuning import racing
from tuning.objective import ScoreConfig, env_kwargs_of, episode_scores
from tuning.racing import (
    RacingConfig,
    RacingObjective,
    RacingPruner,
    cvar,
    family_means,
    paired_value,
    rung_specs,
)
from tuning.search_space import Proposal, preset_space, sample_proposal
from tuning.tune import main
from tuning.workers import run_worker

optuna.logging.set_verbosity(optuna.logging.WARNING)
ACTIVE = ("k_x", "k_rz")
WEIGHTS = ScoreConfig()


def row(family: str, seed: int, success: float, tracking: float) -> dict:
    """An episode row with the metrics the score reads; its score is
    ``success - 0.06 * tracking / 2 - 0.03 * 10 / 20``."""
    return {"family": family, "seed": seed, "difficulty": 0.5, "success": float(success),
            "collisions": float(1 - success), "tracking_error_m": tracking, "rms_jerk": 10.0,
            "min_clearance_m": 0.2, "seen_fraction": 1.0, "path_efficiency": 1.0,
            "rms_accel": 0.5, "setpoint_jump": 0.1, "oscillation_per_m": 0.0, "return": 0.0}


# ----------------------------------------------------------------------- rungs
@pytest.mark.parametrize("cfg, episodes, expected", [
    (RacingConfig(), 8, (1, 2, 4, 8)),
    (RacingConfig(min_episodes=1, eta=3), 8, (1, 3, 8)),
    (RacingConfig(min_episodes=2, eta=2), 5, (2, 4, 5)),
    (RacingConfig(), 1, (1,)),
])
def test_rungs_grow_by_eta_up_to_episodes(cfg, episodes, expected) -> None:
    assert cfg.rungs(episodes) == expected
    assert cfg.keep == pytest.approx(1.0 / cfg.eta)


def test_rung_k_is_a_prefix_of_rung_k_plus_1() -> None:
    families = ["pillars", "open", "slalom"]
    added = rung_specs("train", families, (1, 2, 4), None)
    assert [len(a) for a in added] == [3, 3, 6]
    played = [s for a in added for s in a]
    for k, n in enumerate((1, 2, 4)):
        rung = played[:3 * n]
        # every family equally often, its first n training seeds: the same for every trial
        for family in families:
            seeds = [s.seed for s in rung if s.family == family]
            assert seeds == [3 * i for i in range(n)]  # train seeds are 3 * index
        if k:
            assert played[:3 * (1, 2, 4)[k - 1]] == rung[:3 * (1, 2, 4)[k - 1]]
    # each rung's new episodes are interleaved by family
    assert [s.family for s in added[2]] == families * 2
    assert rung_specs("train", families, (1, 2, 4), None) == added  # reproducible


# --------------------------------------------------------------- the objective
def test_family_balanced_paired_difference_by_hand() -> None:
    # pillars: differences +0.1, -0.2, +0.4 -> mean +0.1; open: -0.3 -> -0.3
    template = [0.5, 0.5, 0.5, 0.5]
    trial = [0.6, 0.3, 0.9, 0.2]
    families = ["pillars", "pillars", "pillars", "open"]
    value, by_family = paired_value(trial, template, families, WEIGHTS)
    assert by_family == pytest.approx({"pillars": 0.1, "open": -0.3})
    assert value == pytest.approx((0.1 - 0.3) / 2)  # -0.1; pooled it would be 0.0
    assert np.mean(np.subtract(trial, template)) == pytest.approx(0.0)


def test_episode_scores_are_the_one_episode_score() -> None:
    rows = [row("open", 0, 1, 0.5), row("open", 3, 0, 1.0)]
    assert episode_scores(rows, WEIGHTS) == pytest.approx(
        [1 - 0.06 * 0.25 - 0.03 * 0.5, 0 - 0.06 * 0.5 - 0.03 * 0.5])


@pytest.mark.parametrize("alpha, expected", [
    (0.25, -0.5),                        # the worst 1 of 4
    (0.5, (-0.5 - 0.1) / 2),             # the worst 2
    (0.3, (-0.5 + 0.2 * -0.1) / 1.2),    # 1.2 families: the worst, and 0.2 of the next
    (1.0, (0.3 - 0.1 + 0.2 - 0.5) / 4),  # the mean
])
def test_cvar_by_hand(alpha, expected) -> None:
    values = [0.3, -0.1, 0.2, -0.5]
    assert cvar(values, alpha) == pytest.approx(expected)
    by_family = dict(zip("abcd", values))
    weights = ScoreConfig(aggregate="cvar", cvar_alpha=alpha)
    assert racing.aggregate(by_family, weights) == pytest.approx(expected)


def test_cvar_objective_of_a_rung_by_hand() -> None:
    """Three families, differences +0.2 (a), -0.1 (b), -0.4 (c); cvar at 1/3: family c."""
    families = ["a", "b", "c", "a", "b", "c"]
    template = [0.0] * 6
    trial = [0.1, -0.1, -0.5, 0.3, -0.1, -0.3]
    assert family_means(np.subtract(trial, template), families) == pytest.approx(
        {"a": 0.2, "b": -0.1, "c": -0.4})
    weights = ScoreConfig(aggregate="cvar", cvar_alpha=1 / 3)
    assert paired_value(trial, template, families, weights)[0] == pytest.approx(-0.4)
    assert paired_value(trial, template, families, WEIGHTS)[0] == pytest.approx(-0.1)


# ------------------------------------------------------------------ the pruner
def _reported(study: optuna.Study, value: float, step: int) -> bool:
    trial = study.ask()
    trial.report(value, step)
    return trial.should_prune()


def test_pruner_keeps_the_best_fraction_and_never_below_the_template() -> None:
    study = optuna.create_study(direction="maximize",
                                pruner=RacingPruner([9, 18, 36], keep=0.5))
    assert _reported(study, -0.01, 9)        # worse than the template: pruned at rung 0
    assert not _reported(study, 0.05, 9)     # better: goes on ([0.05, 0, -0.01]: best 2)
    assert not _reported(study, 0.02, 9)     # [0.05, 0.02, 0, -0.01]: the best 2 go on
    assert not _reported(study, 0.03, 9)     # 5 values: the best 3 (0.05, 0.03, 0.02)
    assert _reported(study, 0.01, 9)         # 6 values, best 3: 0.01 beats the template
    assert not _reported(study, 0.01, 18)    # ... but is alone at rung 1 so far
    assert not _reported(study, -0.5, 36)    # the last rung never prunes
    # keep everything: only the floor prunes; without the floor nothing does
    floor = optuna.create_study(direction="maximize", pruner=RacingPruner([9, 18], keep=1.0))
    assert _reported(floor, -0.01, 9) and not _reported(floor, 0.0, 9)
    rank = optuna.create_study(direction="maximize",
                               pruner=RacingPruner([9, 18], keep=1.0, min_difference=None))
    assert not _reported(rank, -0.01, 9)


def test_pruner_counts_the_template_once() -> None:
    study = optuna.create_study(direction="maximize",
                                pruner=RacingPruner([4, 8], keep=1 / 3))
    template_trial = study.ask()
    template_trial.set_user_attr(racing.IS_TEMPLATE_ATTR, True)
    template_trial.report(0.0, 4)
    assert not template_trial.should_prune()  # alone with itself: goes on
    assert not _reported(study, 0.05, 4)      # [0.05, 0]: the best 1 of 2
    # [0.05, 0.01, 0] (the template once): ceil(3 / 3) = 1 goes on, 0.01 stops; had the
    # template trial been counted as well, [0.05, 0.01, 0, 0] would keep 2
    assert _reported(study, 0.01, 4)


# ------------------------------------------------------- objective with fake play
class FakePlay:
    """Episode rows whose score depends on the trial's ``k_x``: tracking error
    ``|k_x - 0.5|`` [m], success unless ``k_x < -1``; counts the calls and the episodes."""

    def __init__(self) -> None:
        self.calls: list[tuple[float, list]] = []

    def __call__(self, env_id, env_kwargs, proposal, space, specs, seed):
        k = float(proposal.curves.k_x.value)
        self.calls.append((k, [(s.family, s.seed, env_seed(s, seed)) for s in specs]))
        return [row(s.family, s.seed, 0.0 if k < -1.0 else 1.0, abs(k - 0.5)) for s in specs]


def _raced_study(monkeypatch, values: list[float]) -> tuple[optuna.Study, FakePlay]:
    fake = FakePlay()
    monkeypatch.setattr(racing, "play_proposal", fake)
    template = default_curves()  # k_x = -0.1
    space = preset_space(template, ACTIVE, "small")
    reference = Proposal(template, "patent")
    families = ["pillars", "open"]
    rungs = rung_specs("train", families, (1, 2, 4), None)
    steps = [2, 4, 8]
    study = optuna.create_study(direction="maximize",
                                pruner=RacingPruner(steps, keep=0.5))
    specs = [s for r in rungs for s in r]
    assert racing.ensure_template(study, "FollowEnv/PersonFollow-v0", {}, reference, space,
                                  specs, 0, WEIGHTS)
    # a second coordinator (a resumed run, another machine) finds the cache: no replay
    assert not racing.ensure_template(study, "FollowEnv/PersonFollow-v0", {}, reference, space,
                                      specs, 0, WEIGHTS)
    warm = space.template_params()
    for v in values:
        study.enqueue_trial(warm | {"k_x.value": v})
    objective = RacingObjective("FollowEnv/PersonFollow-v0", {}, reference, space, rungs, 0,
                                WEIGHTS, racing.load_template(study))
    run_worker(study, objective)
    return study, fake


def test_template_cache_once_worse_pruned_at_rung_0_better_goes_on(monkeypatch) -> None:
    study, fake = _raced_study(monkeypatch, [-0.1, 0.4, -0.6, 0.45])
    # one call for the template over all 8 episodes, then the trials' rungs; the template
    # trial itself (k_x = -0.1) reads the cache
    assert fake.calls[0][0] == pytest.approx(-0.1) and len(fake.calls[0][1]) == 8
    assert all(k != pytest.approx(-0.1) for k, _ in fake.calls[1:])
    t = {round(tr.params["k_x.value"], 3): tr for tr in study.trials}
    assert t[-0.1].user_attrs["is_template"] and t[-0.1].intermediate_values == {
        2: 0.0, 4: 0.0, 8: 0.0}
    # k_x = 0.4 tracks 0.1 m off instead of 0.6 m: +0.06 * 0.5 / 2 = +0.015 per episode
    assert t[0.4].state == optuna.trial.TrialState.COMPLETE
    assert t[0.4].value == pytest.approx(0.06 * (0.6 - 0.1) / 2)
    assert sorted(t[0.4].intermediate_values) == [2, 4, 8]
    # k_x = -0.6 tracks 1.1 m off: worse than the template at rung 0, pruned there
    assert t[-0.6].state == optuna.trial.TrialState.PRUNED
    assert list(t[-0.6].intermediate_values) == [2]
    assert t[-0.6].intermediate_values[2] == pytest.approx(-0.06 * (1.1 - 0.6) / 2)
    # k_x = 0.45 beats the template and 0.4: goes on
    assert t[0.45].state == optuna.trial.TrialState.COMPLETE
    # every trial played the same episodes and env seeds, rung by rung
    template_keys = study.user_attrs[racing.TEMPLATE_ATTR]["episodes"]
    for tr in study.trials:
        keys = tr.user_attrs[racing.EPISODES_ATTR]
        assert keys == template_keys[:len(keys)]
        assert [r["episodes"] for r in tr.user_attrs[racing.RACE_ATTR]] == sorted(
            tr.intermediate_values)
    played = [keys for k, keys in fake.calls if k == pytest.approx(0.4)]
    assert [len(p) for p in played] == [2, 2, 4]  # the new episodes of each rung, as batches
    assert [list(e) for p in played for e in p] == template_keys


def test_a_worker_without_the_cache_refuses_to_start() -> None:
    study = optuna.create_study(direction="maximize")
    with pytest.raises(RuntimeError, match="no cached template results"):
        racing.load_template(study)


def test_a_changed_template_is_refused_on_resume(monkeypatch) -> None:
    study, _ = _raced_study(monkeypatch, [])
    space = preset_space(default_curves(), ACTIVE, "small")
    other = Proposal(default_curves(), "directional")
    specs = [s for r in rung_specs("train", ["pillars", "open"], (1, 2, 4), None) for s in r]
    from follow_env.config import ConfigError

    with pytest.raises(ConfigError, match="cached template results were made with other"):
        racing.ensure_template(study, "FollowEnv/PersonFollow-v0", {}, other, space, specs, 0,
                               WEIGHTS)


# ------------------------------------------------------------ search spaces
def test_preset_dimensions_on_the_differential_base() -> None:
    template = default_curves()
    small, medium, large = (preset_space(template, ACTIVE, p) for p in
                            ("small", "medium", "large"))
    assert small.dimension == (3, 3, 3) and small.categorical == {}
    assert medium.dimension == (6, 8, 10)
    assert medium.categorical == {"k_x.family": ["constant", "power"],
                                  "k_rz.family": ["power", "constant"]}
    assert [n for n, _, _ in medium.field] == ["d0", "vanish_width"]
    assert large.dimension == (7, 13, 27)
    assert large.categorical["form"] == ["patent", "directional"]
    assert large.categorical["k_rz.family"] == ["power", "constant", "piecewise_linear",
                                                "monotone"]
    # every preset's warm start is the template itself
    for space in (small, medium, large):
        assert space.is_template(space.proposal(space.template_params()))


def test_define_by_run_draws_only_the_chosen_family() -> None:
    space = preset_space(default_curves(), ACTIVE, "large")
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=3))
    seen = set()
    for _ in range(40):
        trial = study.ask()
        proposal = sample_proposal(trial, space)
        family = trial.params["k_rz.family"]
        seen.add(family)
        assert proposal.curves.k_rz.family == family
        own = [n for n in trial.params if n.startswith("k_rz.") and n != "k_rz.family"]
        assert len(own) == proposal.curves.k_rz.n_params()
        assert proposal.form == trial.params["form"]
        assert space.proposal(trial.params) == proposal  # replayed from the stored params
        study.tell(trial, 0.0)
    assert seen == {"constant", "power", "piecewise_linear", "monotone"}


@pytest.mark.parametrize("family", ["constant", "power", "piecewise_linear", "monotone"])
def test_every_family_writes_a_loadable_curve_file(tmp_path: Path, family: str) -> None:
    from tuning.report import write_best_curves

    space = preset_space(default_curves(), ACTIVE, "large")
    params = space.template_params() | {"k_rz.family": family, "d0": 0.9}
    drawn = space.build(lambda n, lo, hi: params.get(n, 0.25 * lo + 0.75 * hi),
                        lambda n, c: params[n])
    write_best_curves(tmp_path / "best.yaml", drawn.curves, "test")
    loaded = GainCurves.from_yaml(tmp_path / "best.yaml")
    assert loaded == drawn.curves and loaded.k_rz.family == family and loaded.d0 == 0.9


def test_form_and_d0_reach_each_trials_env(monkeypatch) -> None:
    """The trial's env is built with its curves as the template (d0 included) and its form."""
    from tuning import objective

    made = []
    real = objective.make_envs

    def spy(env_id, env_kwargs, curves, active, num_envs):
        envs = real(env_id, env_kwargs, curves, active, num_envs)
        made.append((envs.unwrapped.template, envs.unwrapped.controller_config.avoidance.form))
        return envs

    monkeypatch.setattr(objective, "make_envs", spy)
    space = preset_space(default_curves(), ACTIVE, "large")
    params = space.template_params() | {"d0": 1.1, "form": "directional"}
    proposal = space.proposal(params)
    specs = rung_specs("train", ["open"], (1,), None)[0]
    rows = objective.play_proposal("FollowEnv/PersonFollow-v0", {}, proposal, space, specs, 0)
    assert len(rows) == 1
    assert made[0][0].d0 == 1.1 and made[0][1] == "directional"
    assert env_kwargs_of({}, "patent", "patent") == {}
    assert env_kwargs_of({"lost_timeout": 3}, "directional", "patent") == {
        "lost_timeout": 3, "controller": {"avoidance": {"form": "directional"}}}


# ----------------------------------------------------------------- end to end
TINY = ["--families", "pillars", "open", "--episodes", "2", "--validation-episodes", "0",
        "--test-episodes", "0", "--no-progress", "--set", "plots=false", "--workers", "1"]


@pytest.mark.slow
def test_a_raced_study_plays_common_episodes_and_caches_the_template_once(
        tmp_path: Path, template_plays, capsys) -> None:
    calls = template_plays
    out = tmp_path / "out"
    argv = ["--out", str(out), "--trials", "4", *TINY, "--set", "selection.episodes=1"]
    assert main(argv) == 0
    assert len(calls) == 1
    study = optuna.load_study(study_name="follow-tune", storage=f"sqlite:///{out}/study.db")
    cache = study.user_attrs[racing.TEMPLATE_ATTR]
    assert [e[0] for e in cache["episodes"]] == ["pillars", "open"] * 2  # rungs of 1, 2
    for t in study.trials:
        keys = t.user_attrs[racing.EPISODES_ATTR]
        assert keys == cache["episodes"][:len(keys)] and sorted(t.intermediate_values) in (
            [2], [2, 4])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["racing"]["steps"] == [2, 4] and summary["racing"]["reached"][0] == 4
    assert "racing: rungs of 2, 4 episodes" in capsys.readouterr().out
    # a resumed study (a larger budget) reuses the cache
    assert main([*argv[:2], "--trials", "5", *argv[4:]]) == 0
    assert len(calls) == 1
    again = optuna.load_study(study_name="follow-tune", storage=f"sqlite:///{out}/study.db")
    assert again.user_attrs[racing.TEMPLATE_ATTR] == cache
    assert len(again.trials) == 5


@pytest.mark.slow
@pytest.mark.parametrize("space", ["small", "medium", "large"])
def test_each_space_preset_on_a_tiny_budget(tmp_path: Path, space: str) -> None:
    out = tmp_path / "out"
    argv = ["--out", str(out), "--trials", "3", "--space", space, *TINY,
            "--set", "selection.episodes=0", "--set", "sampler=random"]
    assert main(argv) == 0
    best = GainCurves.from_yaml(out / "best_curves.yaml")
    summary = json.loads((out / "summary.json").read_text())
    study = optuna.load_study(study_name="follow-tune", storage=f"sqlite:///{out}/study.db")
    chosen = study.trials[summary["best_trial"]["number"]]
    from tuning.tune import config_from_mapping, prepare_light

    setup = prepare_light(config_from_mapping({"space": space, "families": ["open"]}))
    assert best == setup.space.proposal(chosen.params).curves
    env = gym.make("FollowEnv/PersonFollow-v0", curves=str(out / "best_curves.yaml"))
    assert env.unwrapped.template == best
    env.close()
    assert ("k_x.family" in chosen.params) == (space != "small")
    if space == "large":
        extra = yaml.safe_load((out / "best_env.yaml").read_text())
        assert extra["env_kwargs"]["controller"]["avoidance"]["form"] == chosen.params["form"]
        assert summary["best_form"] == chosen.params["form"]
    else:
        assert not (out / "best_env.yaml").exists()


@pytest.mark.slow
def test_a_study_whose_trials_are_all_worse_ships_the_template(tmp_path: Path, capsys) -> None:
    """k_rz searched in a = [0, 0.01] (almost no turn away from obstacles; the template has
    a = 0.3) on pillars: a trial below the template at rung 0 stops there; every trial ends
    its race behind the hand-set curves, so none is a selection candidate and the racing
    study ships them."""
    out = tmp_path / "out"
    code = main(["--out", str(out), "--families", "pillars", "--episodes", "2", "--trials", "3",
                 "--validation-episodes", "0", "--test-episodes", "0", "--space", "small",
                 "--no-progress", "--workers", "1",
                 "--set", "plots=false", "--set", "warm_start=false",
                 "--set", "selection.episodes=4",
                 "--set", "curves.parameterisation={k_rz: {bounds: {a: [0.0, 0.01]}}}"])
    assert code == 0
    text = capsys.readouterr().out
    assert "every trial finished its race behind the template curves" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["guard"]["ships"] is False and summary["racing"]["steps"] == [1, 2]
    behind = summary["guard"]["behind"]
    assert behind["value"] < 0.0 and summary["selection"] == []
    assert GainCurves.from_yaml(out / "best_curves.yaml") == default_curves()
    assert "the template curves" in (out / "best_curves.yaml").read_text().splitlines()[0]
    study = optuna.load_study(study_name="follow-tune", storage=f"sqlite:///{out}/study.db")
    assert len(study.trials) == 3 and not any(t.user_attrs.get("is_template")
                                              for t in study.trials)
    for t in study.trials:
        assert 0.0 <= t.params["k_rz.a"] <= 0.01
        if t.intermediate_values[1] < 0.0:  # below the template at rung 0: stopped there
            assert t.state == optuna.trial.TrialState.PRUNED
            assert list(t.intermediate_values) == [1]
    assert behind["trial"] in {t.number for t in study.trials}
