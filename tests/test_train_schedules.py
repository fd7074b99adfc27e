"""Schedules of the algorithm's coefficients (tuning/train/schedules.py) and the at-scale
preset (configs/train/ppo_scale.yaml)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from conftest import TINY_SCENARIO
from stable_baselines3 import PPO

from follow_env.config import ConfigError
from tuning import train
from tuning.train.config import config_from_mapping
from tuning.train.model import algo_options, coefficient_schedules
from tuning.train.schedules import CoefficientSchedule, parse_schedule, resolve_schedules

ROOT = Path(__file__).resolve().parents[1]


def test_linear_schedule_hand_computed():
    s = parse_schedule({"schedule": "linear", "start": 1.0, "end": 0.2}, "ppo.learning_rate")
    assert s(1.0) == 1.0 and s(0.0) == pytest.approx(0.2)
    assert s(0.75) == pytest.approx(0.8)  # a quarter of the way: 1 - 0.25 * 0.8
    half = parse_schedule({"schedule": "linear", "start": 0.01, "end": 0.0, "end_fraction": 0.5},
                          "ppo.ent_coef")
    assert half(0.75) == pytest.approx(0.005) and half(0.5) == pytest.approx(0.0)
    assert half(0.1) == 0.0  # after end_fraction of the run it stays at the end
    assert parse_schedule({"schedule": "constant", "value": 3.0}, "k")(0.3) == 3.0
    assert parse_schedule(0.25, "k") == 0.25


@pytest.mark.parametrize(("spec", "match"), [
    ({"schedule": "cosine", "start": 1.0, "end": 0.0},
     r"ppo\.learning_rate\.schedule: unknown value 'cosine'; choose from \['linear', "
     r"'constant'\]"),
    ({"schedule": "linear", "start": 1.0}, r"ppo\.learning_rate\.end: expected a finite number"),
    ({"schedule": "linear", "start": "a", "end": 0.0}, r"\.start: expected a finite number"),
    ({"schedule": "linear", "start": 1.0, "end": 0.0, "end_fraction": 0.0},
     r"\.end_fraction: must be in \(0, 1\]"),
    ({"schedule": "linear", "start": 1.0, "end": 0.0, "steps": 3},
     r"ppo\.learning_rate\.steps: unknown key of a linear schedule"),
])
def test_bad_schedules_name_the_field(spec, match):
    with pytest.raises(ConfigError, match=match):
        parse_schedule(spec, "ppo.learning_rate")


def test_resolve_splits_native_and_callback_schedules():
    lr = {"schedule": "linear", "start": 3e-4, "end": 0.0}
    ent = {"schedule": "linear", "start": 0.01, "end": 0.0}
    kwargs, scheduled = resolve_schedules("ppo", {"learning_rate": lr, "ent_coef": ent,
                                                  "n_steps": 64, "policy_kwargs": {"a": 1}})
    assert callable(kwargs["learning_rate"]) and kwargs["learning_rate"](0.0) == 0.0
    assert kwargs["ent_coef"] == 0.01 and set(scheduled) == {"ent_coef"}
    assert kwargs["n_steps"] == 64 and kwargs["policy_kwargs"] == {"a": 1}
    with pytest.raises(ConfigError, match=r"ppo\.gamma: a schedule is allowed only for "
                                          r"\['learning_rate', 'clip_range', 'ent_coef'\]"):
        resolve_schedules("ppo", {"gamma": lr})
    with pytest.raises(ConfigError, match=r"sac\.ent_coef: a schedule is allowed only for"):
        resolve_schedules("sac", {"ent_coef": ent})


def test_ppo_scale_preset_is_a_valid_config():
    data = yaml.safe_load((ROOT / "configs/train/ppo_scale.yaml").read_text())
    cfg = config_from_mapping(data, "ppo_scale.yaml")
    assert cfg.n_envs == 64 and cfg.total_timesteps >= 5_000_000
    options = algo_options(cfg)
    assert callable(options["learning_rate"]) and options["ent_coef"] == 0.005
    assert set(coefficient_schedules(cfg)) == {"ent_coef"}
    assert cfg.env_kwargs["action_filter"] == 0.5
    assert cfg.final_eval.split == "test"


def test_schedules_drive_a_real_ppo_run_and_survive_resume(tmp_path, capsys):
    """lr and entropy fall over a real run; a run extended by --resume stretches them over
    its new total, as SB3 does with its own learning-rate schedule."""
    scenario = tmp_path / "tiny.yaml"
    scenario.write_text(TINY_SCENARIO)
    out = tmp_path / "run"
    args = ["--out", str(out), "--n-envs", "2", "--env-kwargs", f"{{scenario: {scenario}}}",
            "--no-progress", "--set", "ppo.n_steps=32", "--set", "ppo.batch_size=32",
            "--set", "ppo.n_epochs=1", "--eval-freq", "0", "--checkpoint-freq", "64",
            "--final-episodes", "0", "--set", "tensorboard=false", "--set", "plots=false",
            "--set", "ppo.learning_rate={schedule: linear, start: 0.001, end: 0.0}",
            "--set", "ppo.ent_coef={schedule: linear, start: 0.1, end: 0.0}"]
    assert train.main([*args, "--timesteps", "128"]) == 0
    half = PPO.load(out / "model.zip")
    # rollouts of 64 steps: the last one started at 64 of 128 steps: ent 0.1 * (1 - 64/128)
    assert half.ent_coef == pytest.approx(0.05)
    assert half.lr_schedule(1.0) == pytest.approx(0.001)
    assert train.main(["--resume", str(out), "--timesteps", "256", "--no-progress"]) == 0
    capsys.readouterr()
    done = PPO.load(out / "model.zip")
    assert done.num_timesteps == 256
    assert done.ent_coef == pytest.approx(0.1 * (1 - 192 / 256))
    assert done.learning_rate(0.0) == pytest.approx(0.0)


def test_coefficient_schedule_progress_is_the_runs():
    callback = CoefficientSchedule({"ent_coef": lambda p: p}, total_timesteps=100)
    callback.num_timesteps = 25
    assert callback.progress_remaining() == 0.75
    callback.num_timesteps = 250
    assert callback.progress_remaining() == 0.0
