"""``follow-tune``: search space, score, config, CLI, workers, faults.

The patent ([0082]) says k_x(d), k_y(d), k_rz(d) "must be found by debugging on the real
robot"; the tuner finds them by search. Fast tests pin the formulas and the option checks;
the ``slow`` ones run real (tiny) studies end to end: one process on SQLite, two workers on a
journal file and on PostgreSQL, a worker killed with SIGKILL, a torn journal line.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import optuna
import pytest
import yaml
from conftest import requeued_of_dead_workers, sigkill_mid_trial, wait_for_running
from optuna.trial import TrialState

from follow_env.config import ConfigError
from follow_env.controller.curves import (
    Constant,
    GainCurves,
    Monotone,
    PiecewiseLinear,
    Power,
    default_curves,
)
from follow_env.evaluation import EpisodeSpec, env_seed
from tuning.objective import (
    ScoreConfig,
    batch_specs,
    episode_scores,
    interleave,
    multi_objective_values,
    score,
)
from tuning.racing import RacingConfig
from tuning.search_space import SearchSpace, parameterised, sample_curve_params
from tuning.storage import make_storage
from tuning.tune import (
    TuneConfig,
    build_parser,
    config_from_mapping,
    main,
    resolve_config,
    sampler_seed,
)
from tuning.workers import claim, top_up

REPO = Path(__file__).resolve().parents[1]
PG_ENV = "FOLLOW_TUNE_POSTGRES_URL"
optuna.logging.set_verbosity(optuna.logging.WARNING)

# A tiny but real study: 1 episode of the short "pillars" family per trial, in this process
# unless a test asks for more workers (argparse keeps the last --workers given).
TINY = ["--families", "pillars", "--episodes", "1", "--validation-episodes", "1",
        "--test-episodes", "0", "--space", "small",  # 3 parameters: k_x value, k_rz a and b
        "--no-progress", "--set", "plots=false", "--workers", "1"]
# Tests of storages, workers and faults do not look at how best_curves.yaml is chosen: the best
# trial as it is, without re-scoring the best 4 and the template on 3 episodes each (more
# episodes than the trials) and without the template guard.
NO_RESCORING = ["--set", "selection.episodes=0"]


def finished(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return [t for t in study.get_trials() if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]


def load(storage: str, name: str = "follow-tune") -> optuna.Study:
    return optuna.load_study(study_name=name, storage=make_storage(storage, repair=False))


def assert_exact_budget(study: optuna.Study, n: int) -> None:
    """n finished trials, one per slot 0..n-1: none lost, none duplicated."""
    done = finished(study)
    assert len(done) == n
    assert sorted(t.user_attrs["slot"] for t in done) == list(range(n))
    assert not [t for t in study.get_trials() if t.state == TrialState.WAITING]


# --------------------------------------------------------------------- score
def test_score_formula_by_hand() -> None:
    weights = ScoreConfig()
    # success 0.75, tracking 1.0 m -> 1/2, jerk 10 m/s^3 -> 10/20:
    # 0.75 - 0.06 * 0.5 - 0.03 * 0.5 = 0.75 - 0.03 - 0.015 = 0.705
    s = {"success_rate": 0.75, "tracking_error_m": 1.0, "rms_jerk": 10.0}
    assert score(s, weights) == pytest.approx(0.705)
    # saturation: tracking 5 m -> 1, jerk 50 -> 1: 0.5 - 0.06 - 0.03 = 0.41
    assert score({"success_rate": 0.5, "tracking_error_m": 5.0, "rms_jerk": 50.0},
                 weights) == pytest.approx(0.41)
    # a missing (NaN) metric counts as saturated
    assert score({"success_rate": 1.0, "tracking_error_m": math.nan, "rms_jerk": 0.0},
                 weights) == pytest.approx(0.94)


def test_success_comes_first_for_batches_up_to_11_episodes() -> None:
    """One more success out of 11 (1/11 = 0.0909) beats the worst tie-breakers (0.09)."""
    w = ScoreConfig()
    worse = {"success_rate": 5 / 11, "tracking_error_m": 0.0, "rms_jerk": 0.0}
    better = {"success_rate": 6 / 11, "tracking_error_m": 99.0, "rms_jerk": 999.0}
    assert score(better, w) > score(worse, w)


def test_multi_objective_values_order_and_nan() -> None:
    s = {"collision_rate": 0.25, "tracking_error_m": 0.8, "rms_jerk": math.nan}
    assert multi_objective_values(s) == (0.25, 0.8, 1e3)


def test_score_weights_are_checked() -> None:
    with pytest.raises(ConfigError, match="jerk_ref: must be > 0"):
        ScoreConfig(jerk_ref=0.0)


# ------------------------------------------------------------------- batches
def test_batches_are_reproducible_disjoint_and_interleaved() -> None:
    a = batch_specs("train", ["pillars", "open"], 2, batch=3, difficulty=None)
    assert a == batch_specs("train", ["pillars", "open"], 2, batch=3, difficulty=None)
    # batch 3 with 2 episodes per family: train seeds 3 * (6, 7) = 18, 21; families alternate
    assert [(s.family, s.seed) for s in a] == [("pillars", 18), ("open", 18),
                                                ("pillars", 21), ("open", 21)]
    b = batch_specs("train", ["pillars", "open"], 2, batch=4, difficulty=None)
    assert not {s.seed for s in a} & {s.seed for s in b}


@pytest.mark.parametrize("batches, expected", [(None, 7), (1, 0), (3, 1)])
def test_batch_of_a_trial(batches, expected) -> None:
    from tuning.objective import CurveObjective

    objective = CurveObjective(None, None, None, "train", ["open"], 1, 1, None, 0,
                               ScoreConfig(), False, batches)
    trial = optuna.trial.FixedTrial({})
    trial.set_user_attr("slot", 7)  # slot 7: 7 % 1 = 0, 7 % 3 = 1
    assert objective.batch_of(trial) == expected


def test_interleave_round_robin() -> None:
    specs = [EpisodeSpec(f, i, 0.5) for f in ("a", "b") for i in range(3)]
    specs.append(EpisodeSpec("c", 0, 0.5))
    assert [(s.family, s.seed) for s in interleave(specs)] == [
        ("a", 0), ("b", 0), ("c", 0), ("a", 1), ("b", 1), ("a", 2), ("b", 2)]


def test_selection_batch_is_no_trial_batch() -> None:
    from tuning.objective import SELECTION_START
    from tuning.report import selection_specs

    cfg = TuneConfig(families=("open",))
    sel = {s.seed for s in selection_specs(cfg)}
    # train seeds are 3 * index: the selection starts at index 10**6 -> seed 3_000_000
    assert min(sel) == 3 * SELECTION_START
    last_batch = batch_specs("train", ["open"], cfg.episodes, cfg.trials - 1, None)
    assert max(s.seed for s in last_batch) < min(sel)
    with pytest.raises(ConfigError, match="trials: trials \\* episodes must stay below"):
        TuneConfig(trials=600_000, episodes=2, racing=RacingConfig(enabled=False))
    # racing: every trial plays seeds 0 .. episodes - 1 of each family
    TuneConfig(trials=600_000, episodes=2)
    with pytest.raises(ConfigError, match="episodes: must stay below 1000000"):
        TuneConfig(episodes=SELECTION_START)


def test_env_seed_is_shared_by_every_controller() -> None:
    spec = EpisodeSpec("open", 12, 0.5)
    assert env_seed(spec, 0) == 12 and env_seed(spec, 5) == 17


def test_sampler_seed_differs_per_worker_and_resume() -> None:
    # 0 + 1009 * 1 + 7919 * 3 = 1009 + 23757 = 24766
    assert sampler_seed(0, 1, 3) == 24766
    assert len({sampler_seed(0, w, n) for w in range(4) for n in (0, 10, 60)}) == 12


# -------------------------------------------------------------- search space
def hand_curves() -> GainCurves:
    """A fixed template for the hand computations (independent of the shipped defaults)."""
    return GainCurves(
        k_x=Constant(-0.6, bounds={"value": (-5.0, 5.0)}),
        k_y=PiecewiseLinear((0.1, 0.3, 0.6), (3.0, 1.5, 0.5), bounds={"values": (-5.0, 5.0)}),
        k_rz=Power(0.4, 1.0, bounds={"a": (-5.0, 5.0), "b": (0.25, 4.0)}),
        d0=0.8, d_min=0.05, vanish_at_d0=True, vanish_width=0.2)


def test_search_space_of_a_template() -> None:
    space = SearchSpace(hand_curves(), ("k_x", "k_rz"))
    assert space.names == ["k_x.value", "k_rz.a", "k_rz.b"]
    assert space.bounds == [(-5.0, 5.0), (-5.0, 5.0), (0.25, 4.0)]
    assert space.template_params() == {"k_x.value": -0.6, "k_rz.a": 0.4, "k_rz.b": 1.0}


def test_sample_curve_params_records_the_action() -> None:
    space = SearchSpace(hand_curves(), ("k_x", "k_rz"))
    trial = optuna.trial.FixedTrial({"k_x.value": 2.5, "k_rz.a": -5.0, "k_rz.b": 4.0})
    curves = sample_curve_params(trial, space)
    assert curves.k_x.value == 2.5 and curves.k_rz.a == -5.0 and curves.k_rz.b == 4.0
    # normalised: 2 (v - lo) / (hi - lo) - 1 -> 2 * 7.5 / 10 - 1 = 0.5; -1; 1
    assert trial.user_attrs["action"] == [0.5, -1.0, 1.0]
    assert curves.k_y == hand_curves().k_y  # inactive curve kept


def test_parameterisation_piecewise_from_power_by_hand() -> None:
    """k_rz = 0.4 (0.8 - d) / 0.8 resampled at 4 knots on [d_min, d0 - vanish_width]."""
    base = hand_curves()
    t = parameterised(base, {"k_rz": {"family": "piecewise_linear", "knots": 4,
                                      "bounds": [-3.0, 3.0]}})
    assert isinstance(t.k_rz, PiecewiseLinear)
    # knots linspace(0.05, 0.6, 4) = 0.05, 0.2333, 0.4167, 0.6
    assert t.k_rz.knots == pytest.approx((0.05, 0.233333, 0.416667, 0.6), abs=1e-6)
    # values 0.4 * (0.8 - d) / 0.8 = 0.5 (0.8 - d): 0.375, 0.28333, 0.19167, 0.1
    assert t.k_rz.values == pytest.approx((0.375, 0.283333, 0.191667, 0.1), abs=1e-5)
    assert t.k_rz.bounds == {"values": (-3.0, 3.0)}
    assert SearchSpace(t, ("k_x", "k_rz")).names[1:] == [f"k_rz.values[{i}]" for i in range(4)]


def test_parameterisation_monotone_and_clipping() -> None:
    base = hand_curves()  # k_y values 3.0, 1.5, 0.5 at 0.1, 0.3, 0.6
    t = parameterised(base, {"k_y": {"family": "monotone", "knots": [0.1, 0.3, 0.6],
                                     "bounds": [0.0, 2.0]}})
    assert isinstance(t.k_y, Monotone)
    # 3.0 clipped to 2.0; |v| non-increasing: 2.0, 1.5, 0.5
    assert t.k_y.values == pytest.approx((2.0, 1.5, 0.5))


def test_parameterisation_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match=r"curves.parameterisation: unknown curve 'k_q'"):
        parameterised(default_curves(), {"k_q": {"family": "constant"}})
    with pytest.raises(ConfigError, match=r"k_rz.family: unknown value 'spline'"):
        parameterised(default_curves(), {"k_rz": {"family": "spline"}})
    with pytest.raises(ConfigError, match=r"k_x.knots: constant curves have no knots"):
        parameterised(default_curves(), {"k_x": {"family": "constant", "knots": 3}})
    with pytest.raises(ConfigError, match=r"k_y: unknown key 'knot'"):
        parameterised(default_curves(), {"k_y": {"knot": 3}})


# ------------------------------------------------------------------- config
def test_default_yaml_is_the_builtin_default() -> None:
    data = yaml.safe_load((REPO / "configs/tune/default.yaml").read_text())
    assert config_from_mapping(data) == TuneConfig()


def test_old_w_smoothness_key_names_w_jerk(tmp_path: Path) -> None:
    path = tmp_path / "old.yaml"
    path.write_text("objective: {w_smoothness: 0.03}\n")
    args = build_parser().parse_args(["--config", str(path)])
    with pytest.raises(ConfigError, match=r"objective\.w_smoothness: renamed to 'w_jerk'; "
                                          r"write objective\.w_jerk instead"):
        resolve_config(args)


def test_multi_objective_yaml_is_valid() -> None:
    data = yaml.safe_load((REPO / "configs/tune/multi_objective.yaml").read_text())
    cfg = config_from_mapping(data)
    assert cfg.multi_objective and cfg.sampler_name == "nsga2" and cfg.pruner_name == "none"


def test_precedence_defaults_file_flags_set(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("trials: 7\nepisodes: 3\nseed: 4\nobjective: {w_tracking: 0.2}\n")
    args = build_parser().parse_args(["--config", str(path), "--trials", "9", "--families",
                                      "open,pillars", "--set", "seed=11",
                                      "--set", "env_kwargs.lost_timeout=3.5"])
    cfg, _ = resolve_config(args)
    assert (cfg.trials, cfg.episodes, cfg.seed) == (9, 3, 11)
    assert cfg.objective.w_tracking == 0.2 and cfg.objective.w_jerk == 0.03
    assert cfg.families == ("open", "pillars")
    assert cfg.env_kwargs == {"lost_timeout": 3.5}


def test_auto_sampler_and_pruner() -> None:
    assert (TuneConfig().sampler_name, TuneConfig().pruner_name) == ("tpe", "racing")
    unraced = config_from_mapping({"racing": {"enabled": False}})
    assert unraced.pruner_name == "median" and not unraced.racing_active
    mo = TuneConfig(multi_objective=True)
    assert (mo.sampler_name, mo.pruner_name) == ("nsga2", "none")


def test_help_shows_every_default(capsys) -> None:
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    for flag, default in [("--trials", "200"), ("--episodes", "8"), ("--workers", "2"),
                          ("--study-name", "follow-tune"), ("--sampler", "auto"),
                          ("--pruner", "auto"), ("--seed", "0"), ("--out", "runs/tune"),
                          ("--timeout", "150"), ("--validation-episodes", "8"),
                          ("--test-episodes", "30"), ("--space", "large"),
                          ("--env-id", "FollowEnv/PersonFollow-v0")]:
        assert flag in text
        assert f"(default: {default})" in " ".join(text.split()), flag
    assert "score = success" in text and "paired difference to the template" in text
    assert "objective.w_tracking = 0.06" in text and "racing.eta = 2" in text


BAD = [
    (["--sampler", "annealing"],
     "argument --sampler: invalid choice: 'annealing'"),
    (["--trials", "-3"], "trials: must be >= 1, got -3"),
    (["--episodes", "0"], "episodes: must be >= 1 per family, got 0"),
    (["--env-id", "FollowEnv/Nope-v0"],
     "env_id: unknown environment 'FollowEnv/Nope-v0'; choose from"),
    (["--families", "moon"], "families[0]: unknown value 'moon'; choose from"),
    (["--set", "trails=5"], "unknown key 'trails'; allowed keys are"),
    (["--set", "sampler=annealing"], "sampler: unknown value 'annealing'; choose from"),
    (["--set", "sampler_options.n_startup=3"],
     "sampler_options: unknown option 'n_startup' for TPESampler"),
    (["--multi-objective", "--pruner", "median"],
     "pruner: Optuna cannot prune multi-objective trials"),
    (["--multi-objective", "--sampler", "cmaes"], "sampler: cmaes is single-objective"),
    (["--set", "env_kwargs.lost_timeout=-1"], "env_kwargs: lost_timeout: must be > 0"),
    (["--storage", "redis://127.0.0.1/0"], "storage: unknown storage 'redis://127.0.0.1/0'"),
    (["--set", "curves.template=/no/such/curves.yaml"],
     "curves.template: file not found: /no/such/curves.yaml"),
    (["--space", "huge"], "argument --space: invalid choice: 'huge'"),
    (["--set", "space=huge"], "space: unknown value 'huge'; choose from"),
    (["--set", "racing.eta=1"], "racing.eta: must be an integer >= 2, got 1"),
    (["--set", "racing.min_episodes=0"], "racing.min_episodes: must be an integer >= 1"),
    (["--episodes", "2", "--set", "racing.min_episodes=3"],
     "racing.min_episodes: must be <= episodes = 2"),
    (["--set", "batches=3"], "batches: racing plays every trial on the same episodes"),
    (["--set", "chunk=2"], "chunk: racing reports after each rung"),
    (["--set", "racing.enabled=false", "--pruner", "racing"],
     "pruner: racing needs racing.enabled: true"),
    (["--set", "pruner_options.keep=0.3"],
     "pruner_options: the racing pruner takes its settings from racing.min_episodes"),
    (["--set", "objective.aggregate=worst"], "aggregate: unknown value 'worst'"),
    (["--set", "objective.cvar_alpha=0"], "cvar_alpha: must be in (0, 1]"),
    (["--set", "curves.knots=1"], "curves.knots: must be an integer >= 2, got 1"),
]


@pytest.mark.parametrize("argv, message", BAD, ids=[b[1].split(":")[0] for b in BAD])
def test_bad_option_is_one_error_line_and_exit_2(tmp_path: Path, capsys, argv, message) -> None:
    out = tmp_path / "out"
    code = main([*argv, "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("follow-tune: error: ")
    assert message in err
    assert not (out / "study.db").exists()  # stopped before any trial


def test_unknown_key_in_config_file_names_the_file(tmp_path: Path, capsys) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("trials: 3\ntrails: 5\n")
    assert main(["--config", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"follow-tune: error: {path}: unknown key 'trails'")
    assert err.count("\n") == 1


def test_unreachable_storage_is_exit_2_before_any_trial(tmp_path: Path, capsys) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"postgresql+psycopg2://tuner@127.0.0.1:{port}/follow_tune"
    assert main(["--storage", url, "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"follow-tune: error: storage: cannot open {url}")
    assert err.count("\n") == 1


def test_resumed_study_with_another_search_space_is_refused(tmp_path: Path, capsys) -> None:
    url = f"sqlite:///{tmp_path}/s.db"
    study = optuna.create_study(storage=url, study_name="follow-tune", direction="maximize")
    study.set_user_attr("search_space", {"active": ["k_x"], "names": ["k_x.value"],
                                         "bounds": [[-1, 1]]})
    assert main(["--storage", url, "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "study_name: study 'follow-tune' was created with another search space" in err


# --------------------------------------------------------------- slot queue
def test_top_up_and_claim_give_an_exact_budget(tmp_path: Path) -> None:
    study = optuna.create_study(storage=make_storage(f"journal:{tmp_path}/q.journal"))
    assert top_up(study, 3, warm_start={"x": 0.5}) == 3
    assert top_up(study, 3) == 0  # idempotent: every slot is held
    trials = study.get_trials()
    assert [t.user_attrs["slot"] for t in trials] == [0, 1, 2]
    assert trials[0].system_attrs["fixed_params"] == {"x": 0.5}
    got = []
    while (trial := claim(study)) is not None:
        got.append(trial.user_attrs["slot"])
        study.tell(trial, trial.suggest_float("x", 0.0, 1.0))
    assert got == [0, 1, 2]
    assert study.trials[0].params == {"x": 0.5}
    assert top_up(study, 5) == 2  # a larger budget adds slots 3 and 4 only


# ----------------------------------------------------------------- end to end
def tune(tmp_path: Path, *extra: str) -> list[str]:
    return ["--out", str(tmp_path / "out"), *TINY, *extra]


@pytest.mark.slow
def test_single_process_sqlite_end_to_end(tmp_path: Path, capsys) -> None:
    argv = tune(tmp_path, "--trials", "3", "--set", "plots=true",
                "--set", "selection.episodes=3")
    assert main(argv) == 0
    text = capsys.readouterr().out
    out = tmp_path / "out"
    study = load(f"sqlite:///{out}/study.db")
    assert_exact_budget(study, 3)
    warm = SearchSpace(default_curves(), ("k_x", "k_rz")).template_params()
    assert study.trials[0].params == pytest.approx(warm)  # the hand-set curves run first

    best = GainCurves.from_yaml(out / "best_curves.yaml")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"]["complete"] + summary["trials"]["pruned"] == 3
    # the raced trials (all but the template itself) were re-played with the template on
    # fresh training scenarios; the best paired difference there won
    raced = {t.number for t in study.trials if not t.user_attrs.get("is_template")}
    selection = summary["selection"]
    assert {r["trial"] for r in selection} == raced
    assert summary["best_trial"]["number"] == max(
        selection, key=lambda r: (r["selection_difference"], -r["trial"]))["trial"]
    # the template guard: the winner ships only if it beats the template curves, paired on
    # the same selection episodes; otherwise best_curves.yaml is the template and one line
    # says so
    guard = summary["guard"]
    assert guard["episodes"] == 3  # selection.episodes = 3 of the one family
    if guard["ships"]:
        assert guard["score"]["mean"] > 0.0
        assert best.k_x.value == pytest.approx(summary["best_trial"]["params"]["k_x.value"])
    else:
        assert best == default_curves()
        assert "no trial beat the template curves" in text
    import gymnasium as gym

    env = gym.make("FollowEnv/PersonFollow-v0", curves=str(out / "best_curves.yaml"))
    assert env.unwrapped.template == best
    env.close()

    if guard["ships"]:
        assert (out / "validation.json").is_file()
    else:  # the template against itself would compare equal numbers: skipped, one line
        assert "validation split: skipped, the result is the template curves" in text
        assert summary["validation"]["skipped"] == "the result is the template"
    for name in ("optimization_history", "param_importances", "curves"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 1000
    assert yaml.safe_load((out / "config.yaml").read_text())["trials"] == 3
    assert (out / "command.txt").read_text().startswith("follow-tune --out ")

    # same command again: the study is complete, nothing runs; a larger budget adds trials
    assert main(argv) == 0
    assert len(finished(load(f"sqlite:///{out}/study.db"))) == 3
    assert main(tune(tmp_path, "--trials", "4")) == 0
    assert_exact_budget(load(f"sqlite:///{out}/study.db"), 4)


@pytest.mark.slow
def test_validation_and_test_split_tables_pair_the_result_with_the_template(
        tmp_path: Path, capsys) -> None:
    """Unguarded (selection.episodes = 0: the best raced trial as it is), the result is
    compared with the template on the validation and the test split: the same scenarios and
    env seeds for both, a metric table and per family and overall the paired differences."""
    argv = tune(tmp_path, "--trials", "3", "--families", "pillars", "open",
                "--test-episodes", "1", *NO_RESCORING)
    assert main(argv) == 0
    text = capsys.readouterr().out
    out = tmp_path / "out"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["guard"] is None
    for key, split in (("validation", "validation"), ("test", "test")):
        data = json.loads((out / f"{key}.json").read_text())
        assert data["split"] == split == summary[key]["split"]
        ep = data["episodes"]
        spec = [(r["family"], r["seed"], r["difficulty"]) for r in ep["default"]]
        assert spec == [(r["family"], r["seed"], r["difficulty"]) for r in ep["tuned"]]
        assert [s["env_seed"] for s in data["specs"]] == [s["seed"] for s in data["specs"]]
        paired = data["paired"]
        assert [r["family"] for r in paired] == ["pillars", "open", "overall"]
        assert [r["episodes"] for r in paired] == [1, 1, 2]
        scores = [episode_scores([r], ScoreConfig())[0] for r in ep["tuned"]]
        base = [episode_scores([r], ScoreConfig())[0] for r in ep["default"]]
        assert paired[-1]["score"]["mean"] == pytest.approx(np.mean(np.subtract(scores, base)))
        rows = (out / f"{key}.csv").read_text().splitlines()
        assert rows[0].startswith("metric,better,default,tuned,change") and len(rows) == 12
        # the privileged reference driver plays the test episodes too (test.ceiling: true by
        # default), on the same scenarios and env seeds; validation.ceiling is false
        if key == "test":
            assert [(r["family"], r["seed"]) for r in ep["ceiling"]] == [
                (r["family"], r["seed"]) for r in ep["default"]]
            ceiling = summary["test"]["ceiling"]
            assert [r["family"] for r in ceiling] == ["pillars", "open", "overall"]
            for r, a, b, c in zip(ceiling, ep["default"], ep["tuned"], ep["ceiling"]):
                assert (r["default"], r["tuned"], r["ceiling"]) == (
                    a["success"], b["success"], c["success"])
            assert ceiling[-1]["ceiling"] == np.mean([r["success"] for r in ep["ceiling"]])
            assert f"{split} split: 2 episodes (1 each of pillars, open), identical scenarios " \
                   "and env seeds for the default and tuned curves and the reference driver" \
                   in text
        else:
            assert "ceiling" not in ep and "ceiling" not in summary[key]
            assert f"{split} split: 2 episodes (1 each of pillars, open), identical scenarios " \
                   "and env seeds for default and tuned curves" in text
    assert text.count("tuned - default  episodes   score [95 % interval]") == 2
    assert text.count("failures of the tuned curves") == 1
    assert "success_rate" in text


@pytest.mark.slow
@pytest.mark.parametrize("sampler, pruner", [("random", "halving"), ("cmaes", "median"),
                                             ("nsga2", "none")])
def test_every_sampler_and_pruner_runs(tmp_path: Path, sampler: str, pruner: str) -> None:
    if sampler == "cmaes":
        pytest.importorskip("cmaes")
    argv = tune(tmp_path, "--trials", "3", "--sampler", sampler, "--pruner", pruner,
                "--families", "pillars", "open", "--validation-episodes", "0",
                "--set", "selection.episodes=0")
    assert main(argv) == 0
    assert_exact_budget(load(f"sqlite:///{tmp_path}/out/study.db"), 3)


@pytest.mark.slow
def test_multi_objective_keeps_the_pareto_front(tmp_path: Path) -> None:
    argv = tune(tmp_path, "--trials", "4", "--multi-objective", "--study-name", "mo",
                "--validation-episodes", "0", "--set", "plots=true",
                "--set", "sampler_options.population_size=2")
    assert main(argv) == 0
    out = tmp_path / "out"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["directions"] == ["minimize"] * 3
    front = summary["pareto_front"]
    assert front and summary["best_trial"]["number"] in [t["number"] for t in front]
    assert (out / "plots" / "pareto_front.png").is_file()


def _two_workers(tmp_path: Path, storage: str, name: str, capsys) -> optuna.Study:
    """Two worker processes race 6 trials (rungs of 1 and 2 episodes): the template's
    results were computed once by the coordinator, before the workers, and every trial of
    either worker played the same episodes and env seeds. Each worker races one trial at a
    time (with several in flight the first worker up can claim all six before the other
    starts)."""
    argv = tune(tmp_path, "--trials", "6", "--workers", "2", "--storage", storage,
                "--study-name", name, "--episodes", "2", "--set", "racing.concurrent=1",
                *NO_RESCORING)
    assert main(argv) == 0
    assert "2 workers" in capsys.readouterr().out
    study = load(storage, name)
    assert_exact_budget(study, 6)
    assert not [t for t in study.trials if t.state == TrialState.FAIL]
    pids = {t.user_attrs["worker"]["pid"] for t in finished(study)}
    assert len(pids) == 2 and os.getpid() not in pids
    cache = study.user_attrs["racing_template"]
    assert cache["episodes"] == [["pillars", 0, 0], ["pillars", 3, 3]]
    for t in finished(study):
        keys = t.user_attrs["race_episodes"]
        assert keys == cache["episodes"][:len(keys)]
        assert sorted(t.intermediate_values) == [1, 2][:len(keys)]
    return study


@pytest.mark.slow
def test_two_workers_on_a_journal_file(tmp_path: Path, capsys) -> None:
    _two_workers(tmp_path, f"journal:{tmp_path}/study.journal", "journal-2", capsys)


@pytest.mark.slow
def test_two_workers_on_postgresql(tmp_path: Path, capsys) -> None:
    url = os.environ.get(PG_ENV)
    if not url:
        pytest.skip(f"{PG_ENV} is not set: run `source .ci/postgres.sh` first (.ci/run does)")
    _two_workers(tmp_path, url, f"pg-{uuid.uuid4().hex[:8]}", capsys)


def finished_count(trials) -> int:
    return sum(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["journal", "sqlite"])
def test_sigkilled_worker_trial_fails_and_is_rerun(tmp_path: Path, kind: str, capsys,
                                                  monkeypatch) -> None:
    storage = (f"journal:{tmp_path}/study.journal" if kind == "journal"
               else f"sqlite:///{tmp_path}/study.db")
    argv = ["--out", str(tmp_path / "out"), "--families", "open", "--episodes", "2",
            "--trials", "4", "--storage", storage, "--study-name", "fault", "--pruner", "none",
            "--validation-episodes", "0", "--test-episodes", "0",
            "--no-progress", "--set", "plots=false",
            "--workers", "1", *NO_RESCORING]
    victim, pid = sigkill_mid_trial(argv, storage, "fault", REPO)
    assert victim.user_attrs["worker"]["pid"] == pid
    killed = load(storage, "fault")
    assert killed.get_trials()[victim.number].state == TrialState.RUNNING
    cache = killed.user_attrs["racing_template"]  # stored before the first trial ran
    before = {t.number: dict(t.intermediate_values) for t in finished(killed)}

    # the rerun runs in this process: only the killed run needs a process of its own; it
    # finds the racing state in the storage and does not play the template again
    from tuning import racing

    def no_replay(*args, **kwargs):
        raise AssertionError("the template was played again on resume")

    monkeypatch.setattr(racing, "compute_template", no_replay)
    capsys.readouterr()
    assert main(argv) == 0
    err = capsys.readouterr().err
    requeued = requeued_of_dead_workers(err)
    assert victim.number in requeued and "and re-queued" in err
    study = load(storage, "fault")
    trials = study.get_trials()
    assert trials[victim.number].state == TrialState.FAIL
    retries = [t for t in trials if t.system_attrs.get("failed_trial") == victim.number]
    assert len(retries) == 1 and retries[0].state == TrialState.COMPLETE
    # the retry keeps whatever the killed trial had sampled (all of it, unless the kill fell
    # between two suggestions)
    assert trials[victim.number].params.items() <= retries[0].params.items()
    assert retries[0].user_attrs["slot"] == victim.user_attrs["slot"]
    assert_exact_budget(study, 4)
    assert [t.number for t in trials if t.state == TrialState.FAIL] == requeued
    # racing state intact: the same cache, the trials finished before the kill unchanged,
    # every trial (the retry too) on the cached episodes, rungs of 1 and 2 episodes
    assert study.user_attrs["racing_template"] == cache
    assert all(trials[n].intermediate_values == v for n, v in before.items())
    for t in finished(study):
        assert t.user_attrs["race_episodes"] == cache["episodes"][:len(t.intermediate_values)]
    assert sorted(retries[0].intermediate_values) == [1, 2]


@pytest.mark.slow
def test_a_killed_worker_process_is_replaced_within_the_run(tmp_path: Path) -> None:
    """--workers 2, one worker SIGKILLed: the coordinator fails and re-queues its trial at
    once and the run still ends with the exact budget, without a rerun."""
    storage = f"journal:{tmp_path}/study.journal"
    argv = ["--out", str(tmp_path / "out"), "--families", "open", "--episodes", "2",
            "--trials", "6", "--workers", "2", "--storage", storage, "--study-name", "kill1",
            "--pruner", "none", "--validation-episodes", "0", "--test-episodes", "0",
            "--no-progress",
            "--set", "plots=false", *NO_RESCORING]
    proc = subprocess.Popen([sys.executable, "-m", "tuning.tune", *argv], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        victim = wait_for_running(storage, "kill1", proc)
        child = victim.user_attrs["worker"]["pid"]
        assert child != proc.pid
        os.kill(child, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr
    # the worker raced several trials at once: every one it held is failed and re-queued
    found = re.search(rf"\(pid {child}\) ended with signal 9; re-queued trial\(s\) \[([0-9, ]+)\]",
                      stderr)
    assert found, stderr
    requeued = [int(n) for n in found.group(1).split(",")]
    assert victim.number in requeued
    study = load(storage, "kill1")
    assert_exact_budget(study, 6)
    assert [t.number for t in study.get_trials() if t.state == TrialState.FAIL] == requeued


@pytest.mark.slow
def test_timeout_leaves_queued_trials_for_a_rerun(tmp_path: Path, capsys) -> None:
    argv = ["--out", str(tmp_path / "out"), "--families", "open", "--episodes", "1",
            "--trials", "6", "--validation-episodes", "0", "--test-episodes", "0", "--no-progress",
            "--set", "plots=false", "--workers", "1", *NO_RESCORING]
    assert main([*argv, "--timeout", "0.5"]) == 0
    assert "still queued" in capsys.readouterr().out
    study = load(f"sqlite:///{tmp_path}/out/study.db")
    assert 1 <= len(finished(study)) < 6
    assert main(argv) == 0
    assert_exact_budget(load(f"sqlite:///{tmp_path}/out/study.db"), 6)


@pytest.mark.slow
def test_torn_journal_line_is_repaired_on_resume(tmp_path: Path, capsys) -> None:
    storage = f"journal:{tmp_path}/study.journal"
    argv = tune(tmp_path, "--trials", "2", "--storage", storage, "--validation-episodes", "0",
                *NO_RESCORING)
    assert main(argv) == 0
    torn = b'{"op_code":5,"worker_id":"crashed","trial_id":1,"state":'
    with open(tmp_path / "study.journal", "ab") as f:
        f.write(torn)
    capsys.readouterr()
    i = argv.index("--trials")
    assert main([*argv[:i + 1], "3", *argv[i + 2:]]) == 0
    err = capsys.readouterr().err
    assert f"removed {len(torn)} bytes of a record torn by a crash" in err
    assert_exact_budget(load(storage), 3)


def test_objective_error_fails_the_trial_with_one_warning(tmp_path: Path, capsys) -> None:
    """A trial whose episodes raise ends FAIL; the run reports it and exits 1 (no trial)."""
    from tuning.workers import run_worker

    study = optuna.create_study(storage=make_storage(f"journal:{tmp_path}/e.journal"))
    top_up(study, 2)

    def broken(trial):
        trial.suggest_float("x", 0.0, 1.0)
        raise RuntimeError("physics exploded")

    stats = run_worker(study, broken)
    assert (stats.complete, stats.failed) == (0, 2)
    err = capsys.readouterr().err.splitlines()
    assert err == ["follow-tune: warning: trial 0 failed: RuntimeError: physics exploded",
                   "follow-tune: warning: trial 1 failed: RuntimeError: physics exploded"]
    assert np.all([t.state == TrialState.FAIL for t in study.trials])
