"""Tests of ``follow-train`` (the tuning/train/ package) and saved policies (tuning/policies.py).

Train tiny -> save -> reload -> evaluate -> resume from a
checkpoint (counter and normaliser statistics continue), a SIGKILLed run resumes from its last
checkpoint with no half-written one, a damaged checkpoint is one clear error (exit 2), same seed
and config -> identical weights, each bad option -> one error line (exit 2), the rl_zoo3 command.
Training runs use a 4 s custom scenario (80 control steps at 20 Hz) so episodes end inside a
tiny budget, and one env in this process (DummyVecEnv), unless a test says otherwise.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml
from conftest import TINY_SCENARIO

import follow_env  # registers the ids
from follow_env.config import ConfigError
from follow_env.evaluation import episode_specs, run_episode, run_episodes, summarize
from tuning import train
from tuning.policies import (
    CheckpointError,
    latest_checkpoint,
    load_policy,
    read_manifest,
    write_artifacts,
)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def scenario(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY_SCENARIO)
    return path


def tiny_args(out: Path, scenario: Path, *extra: str, timesteps: int = 128) -> list[str]:
    """A run of ``timesteps`` steps: PPO rollouts of 64 steps, one env, no final evaluation."""
    return ["--out", str(out), "--timesteps", str(timesteps), "--n-envs", "1",
            "--env-kwargs", f"{{scenario: {scenario}}}", "--no-progress",
            "--set", "ppo.n_steps=64", "--set", "ppo.batch_size=32", "--set", "ppo.n_epochs=2",
            "--set", "sac.learning_starts=32", "--set", "sac.batch_size=32",
            "--set", "sac.buffer_size=1000",
            "--eval-freq", "0", "--checkpoint-freq", "64", "--final-episodes", "0",
            "--set", "tensorboard=false", "--set", "plots=false", *extra]


def run_main(argv: list[str], capsys) -> tuple[int, str, str]:
    code = train.main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# ----------------------------------------------------------------- config files
def test_ppo_yaml_is_the_built_in_default():
    """configs/train/ppo.yaml writes out TrainConfig() exactly."""
    data = yaml.safe_load((ROOT / "configs/train/ppo.yaml").read_text())
    assert train.config_from_mapping(data) == train.TrainConfig()


def test_sac_yaml_differs_only_by_algorithm_and_folder():
    data = yaml.safe_load((ROOT / "configs/train/sac.yaml").read_text())
    cfg = train.config_from_mapping(data)
    assert cfg.algo == "sac" and cfg.out == "runs/train-sac"
    assert cfg.sac == train.SAC_DEFAULTS
    assert train.TrainConfig(**{**cfg.__dict__, "algo": "ppo", "out": "runs/train"}) \
        == train.TrainConfig()


def test_rl_zoo3_yaml_agrees_with_ppo_yaml():
    """The zoo's hyperparameters for every id are those of follow-train's PPO config."""
    zoo = yaml.safe_load((ROOT / "configs/rl_zoo3/follow_env.yaml").read_text())
    cfg = train.TrainConfig()
    assert set(zoo) == set(follow_env.ENV_IDS)
    for params in zoo.values():
        assert params["n_envs"] == cfg.n_envs
        assert params["env_kwargs"] == cfg.env_kwargs
        assert params["normalize"] == {k: v for k, v in cfg.normalize.__dict__.items()
                                       if k != "enabled"}
        for key, value in cfg.ppo.items():
            if key == "policy_kwargs":
                kw = value
                expected = (f"dict(net_arch={kw['net_arch']}, activation_fn=nn.Tanh, "
                            f"log_std_init={kw['log_std_init']})")
                assert params[key] == expected
            else:
                assert params[key] == pytest.approx(value), key


def test_set_reads_numbers_like_3e_4_and_any_dotted_key():
    args = train.build_parser().parse_args(
        ["--set", "ppo.learning_rate=3e-4", "--set", "eval.families=[open, slalom]",
         "--set", "env_kwargs.difficulty=0.5", "--timesteps", "5000"])
    cfg = train.resolve_config(args)
    assert cfg.ppo["learning_rate"] == 3e-4 and isinstance(cfg.ppo["learning_rate"], float)
    assert cfg.ppo["n_steps"] == 1024  # the rest of the ppo mapping is kept
    assert cfg.eval.families == ("open", "slalom")
    assert cfg.env_kwargs == {"reward": {"alive": 1.0}, "difficulty": 0.5}
    assert cfg.total_timesteps == 5000


def test_help_lists_every_config_key(capsys):
    code, out, _ = run_main(["--help"], capsys)
    assert code == 0
    for key in ("ppo.learning_rate", "sac.buffer_size", "eval.freq", "checkpoint.keep",
                "final_eval.compare_curves", "normalize.enabled", "--resume"):
        assert key in out


# ----------------------------------------------------------------- bad options
@pytest.mark.parametrize(("argv", "message"), [
    (["--algo", "dqn"], "algo: unknown value 'dqn'"),
    (["--env-id", "FollowEnv/Nope-v0"], "env_id: unknown id 'FollowEnv/Nope-v0'"),
    (["--env-id", "CartPole-v1"], "is not a follow-env environment"),
    (["--resume", "/nonexistent/run/checkpoints/step_000000064"], "checkpoint not found"),
    (["--set", "ppo.n_step=64"], "ppo.n_step: unknown PPO option"),
    (["--set", "ppo.seed=1"], "ppo.seed: set by the trainer"),
    (["--set", "eval.split=train"], "eval.split: must differ from the training split"),
    (["--env-kwargs", "{scenario: moon}"], "scenario: unknown value 'moon'"),
    (["--n-envs", "0"], "n_envs: must be in [1, 256]"),
    (["--bogus"], "unrecognized arguments: --bogus"),
])
def test_bad_option_is_one_error_line_and_exit_2(argv, message, tmp_path, capsys):
    code, _, err = run_main(["--out", str(tmp_path / "run"), *argv], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("follow-train: error: ")
    assert message in lines[0]
    assert not (tmp_path / "run" / "model.zip").exists()


def test_a_missing_optional_package_is_one_error_naming_the_key(monkeypatch):
    import importlib.util

    from tuning.train.run import check_optional_packages

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "tensorboard" else real(name, *a))
    with pytest.raises(ConfigError, match=r"^tensorboard: needs the tensorboard package"):
        check_optional_packages(train.TrainConfig())
    check_optional_packages(train.TrainConfig(tensorboard=False))


def test_existing_run_folder_is_not_overwritten(tmp_path, scenario, capsys):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.zip").write_text("x")
    code, _, err = run_main(tiny_args(tmp_path / "run", scenario), capsys)
    assert code == 2 and "already holds a run; continue it with --resume" in err


# ------------------------------------------------------------- atomic writing
def test_write_artifacts_is_all_or_nothing(tmp_path):
    """A writer that dies half-way leaves only the hidden temporary folder behind."""
    target = tmp_path / "checkpoints" / "step_000000064"

    def half_then_crash(path: Path) -> None:
        path.write_bytes(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_artifacts(target, {"model.zip": half_then_crash}, {"algo": "ppo"})
    assert not target.exists()
    assert latest_checkpoint(tmp_path) is None
    assert [p.name.startswith(".tmp-") for p in target.parent.iterdir()] == [True]

    write_artifacts(target, {"model.zip": lambda p: p.write_bytes(b"ok")},
                    {"algo": "ppo", "num_timesteps": 64})
    manifest = read_manifest(target)
    # sha256(b"ok") computed with hashlib by hand:
    assert manifest["files"]["model.zip"] == (
        "2689367b205c16ce32ed4200942b8b8b1e262dfc70d9bc9fbc77c49699a4f1df")
    assert latest_checkpoint(tmp_path) == target


def test_manifest_detects_a_changed_file(tmp_path):
    folder = write_artifacts(tmp_path / "best", {"model.zip": lambda p: p.write_bytes(b"ok")},
                             {"algo": "ppo"})
    (folder / "model.zip").write_bytes(b"ok!")
    with pytest.raises(CheckpointError, match="does not match its SHA-256"):
        read_manifest(folder)


def test_truncate_csv_keeps_rows_up_to_the_checkpoint(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("timesteps,return\n64,1.0\n128,2.0\n192,3.0\n")
    train.truncate_csv(path, 128)
    assert path.read_text().splitlines() == ["timesteps,return", "64,1.0", "128,2.0"]


def test_plot_learning_curve_from_logs(tmp_path):
    with (tmp_path / "training_episodes.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(train.EPISODE_COLUMNS)
        for i in range(30):
            writer.writerow([80 * (i + 1), 0, -5.0 + i, 80, int(i < 10), int(i >= 10)])
    with (tmp_path / "evaluations.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(train.EVAL_COLUMNS)
        writer.writerow([0, 1.0, 0.5, 0.5, 0.5, 0.4, 0.1, 80, 1])
        writer.writerow([2400, 3.0, 0.5, 1.0, 0.0, 0.3, 0.2, 80, 1])
    figure = train.plot_learning_curve(tmp_path, tmp_path / "fig" / "curve.png")
    assert figure is not None and figure.stat().st_size > 10_000


# ------------------------------------------------------------------ end to end
def _obs_count(folder: Path) -> float:
    return float(load_policy(folder).normalizer.obs_rms.count)


def test_train_save_reload_evaluate_resume(tmp_path, scenario, capsys):
    """Tiny PPO run -> files -> load_policy -> follow_env.evaluation -> --resume continues
    the timestep counter and the VecNormalize statistics of the checkpoint."""
    run = tmp_path / "run"
    default_file = str(ROOT / "configs/curves/default.yaml")
    code, out, err = run_main(tiny_args(run, scenario, "--set", "final_eval.episodes=1",
                                        "--set", "final_eval.families=[open]",
                                        "--compare-curves", default_file,
                                        "--set", "plots=true"), capsys)
    assert code == 0, err
    for name in ("model.zip", "vecnormalize.pkl", "meta.json", "config.yaml", "command.txt",
                 "evaluation.json", "evaluation.csv", "training_episodes.csv",
                 "learning_curve.png", "summary.json"):
        assert (run / name).is_file(), name
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert train.config_from_mapping(saved).total_timesteps == 128
    assert "--timesteps 128" in (run / "command.txt").read_text()
    report = json.loads((run / "evaluation.json").read_text())
    assert set(report["results"]) == {"ppo_final", "default_curves", "curves:default.yaml"}
    # the default curve file played as a fixed-curve file is the template baseline, exactly
    assert report["results"]["curves:default.yaml"]["summary"] == \
        report["results"]["default_curves"]["summary"]
    expected = episode_specs("validation", ["open"], 1)[0]
    assert len(report["specs"]) == 1
    assert (report["specs"][0]["family"], report["specs"][0]["seed"]) == ("open", expected.seed)
    assert "default_curves" in out and "ppo_final" in out

    policy = load_policy(run)
    assert policy.algo == "ppo" and policy.num_timesteps == 128
    env = gym.make("FollowEnv/PersonFollow-v0", split="validation")
    rows = [run_episode(env, policy, spec) for spec in episode_specs("validation", ["open"], 1)]
    assert summarize(rows)["episodes"] == 1.0 and np.isfinite(rows[0]["return"])
    with (run / "training_episodes.csv").open() as handle:
        assert len(list(csv.DictReader(handle))) >= 1  # 80-step episodes ended

    checkpoint = run / "checkpoints" / "step_000000064"
    ckpt_count = _obs_count(checkpoint)
    assert read_manifest(checkpoint)["num_timesteps"] == 64
    code, out, err = run_main(["--resume", str(checkpoint), "--timesteps", "256",
                               "--no-progress"], capsys)
    assert code == 0, err
    assert f"resumed from {checkpoint} at 64 steps" in out
    resumed = load_policy(run)
    assert resumed.num_timesteps == 256  # 64 from the checkpoint + 3 rollouts of 64
    # VecNormalize counts one observation per step (plus the reset observation): the resumed
    # statistics are the checkpoint's plus the 192 new steps, not a fresh start.
    assert _obs_count(run) == pytest.approx(ckpt_count + 192, abs=2)
    assert latest_checkpoint(run).name == "step_000000256"
    assert len(list((run / "checkpoints").glob("step_*"))) == 3  # keep: 3
    assert (run / "command.txt").read_text().count("\n") == 2


def test_resume_refuses_to_change_the_model(tmp_path, scenario, capsys):
    run = tmp_path / "run"
    assert run_main(tiny_args(run, scenario, timesteps=64), capsys)[0] == 0
    code, _, err = run_main(["--resume", str(run), "--set", "ppo.n_epochs=5"], capsys)
    assert code == 2 and "ppo: cannot change when resuming" in err


def _damage(path: Path, how: str) -> None:
    if how == "truncate":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif how == "garbage":
        path.write_bytes(b"not a pickle")
    else:
        path.unlink()


@pytest.mark.parametrize(("file", "how", "message"), [
    ("model.zip", "truncate", "model.zip does not match its SHA-256"),
    ("vecnormalize.pkl", "garbage", "vecnormalize.pkl does not match its SHA-256"),
    ("meta.json", "garbage", "damaged manifest"),
    ("meta.json", "remove", "no meta.json manifest"),
])
def test_damaged_checkpoint_is_one_clear_error(tmp_path, scenario, capsys, file, how, message):
    run = tmp_path / "run"
    assert run_main(tiny_args(run, scenario, timesteps=64), capsys)[0] == 0
    checkpoint = run / "checkpoints" / "step_000000064"
    _damage(checkpoint / file, how)
    code, _, err = run_main(["--resume", str(checkpoint)], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("follow-train: error: ")
    assert message in lines[0] and str(checkpoint) in lines[0]


def test_damaged_model_without_manifest_check(tmp_path):
    """A bare .zip (no manifest) that is damaged: load_policy says so in one line."""
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(CheckpointError, match="damaged model"):
        load_policy(bad)
    assert isinstance(CheckpointError("x"), ConfigError)


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return load_policy(run).model.policy.state_dict()


@pytest.mark.slow
def test_same_seed_same_config_same_weights(tmp_path, scenario, capsys):
    """Two runs, same seed and config -> bit-identical weights; another seed -> different."""
    extra = ("--seed", "3", "--set", "deterministic_torch=true")
    for name in ("a", "b"):
        assert run_main(tiny_args(tmp_path / name, scenario, *extra, timesteps=192),
                        capsys)[0] == 0
    other = ("--seed", "4", "--set", "deterministic_torch=true")
    assert run_main(tiny_args(tmp_path / "c", scenario, *other, timesteps=192), capsys)[0] == 0
    a, b, c = (_weights(tmp_path / n) for n in "abc")
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert any(not torch.equal(a[k], c[k]) for k in a)
    torch.use_deterministic_algorithms(False)


def test_initial_policy_plays_the_template_curves_and_validation_is_run_episodes(
        tmp_path, scenario, capsys):
    """init_action: template -> before training, the deterministic action is the default curves
    (PPO's action layer has gain 0.01, so its output is the bias = template vector). With a
    learning rate of 0 and no normaliser the policy never changes, so every periodic validation
    scores exactly what follow_env.evaluation.run_episodes gives the saved model on the same
    scenarios with env seeds seed + spec.seed (one evaluator, one seeding rule)."""
    env = gym.make("FollowEnv/PersonFollow-v0")
    template = train.template_action(env)
    run = tmp_path / "run"
    assert run_main(tiny_args(run, scenario, "--set", "ppo.learning_rate=0.0",
                              "--no-normalize", "--seed", "3", "--eval-freq", "64",
                              "--set", "eval.episodes=1", "--set", "eval.families=[open]",
                              timesteps=64), capsys)[0] == 0
    policy = load_policy(run)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs, deterministic=True)
    np.testing.assert_allclose(action, template, atol=0.05)

    with (run / "evaluations.csv").open() as handle:
        evaluations = list(csv.DictReader(handle))
    assert [int(r["timesteps"]) for r in evaluations] == [0, 64]  # initial policy, then 64
    cfg = train.config_from_mapping(yaml.safe_load((run / "config.yaml").read_text()))
    specs = episode_specs("validation", ["open"], 1, start=cfg.eval.start)
    envs = train.make_eval_envs(cfg, {**cfg.env_kwargs, "split": "validation"}, len(specs))
    rows = run_episodes(envs, policy, specs, seed=3)
    envs.close()
    for row in evaluations:
        assert float(row["mean_return"]) == pytest.approx(rows[0]["return"], abs=1e-9)
        assert float(row["success_rate"]) == rows[0]["success"]
    assert read_manifest(run / "best")["mean_reward"] == pytest.approx(rows[0]["return"])
    with np.load(run / "evaluations.npz") as logged:
        assert logged["timesteps"].tolist() == [0, 64]
        assert logged["results"].shape == (2, 1)


def test_predictor_normalises_like_vecnormalize(tmp_path, scenario, capsys):
    from stable_baselines3.common.vec_env import DummyVecEnv

    assert run_main(tiny_args(tmp_path / "run", scenario, timesteps=64), capsys)[0] == 0
    policy = load_policy(tmp_path / "run")
    stats = policy.normalizer
    stats.set_venv(DummyVecEnv([lambda: gym.make("FollowEnv/PersonFollow-v0")]))
    normed = stats.reset()
    raw = stats.get_original_obs()
    np.testing.assert_allclose(policy.normalize(raw), normed, rtol=1e-6)
    expected, _ = policy.model.predict(normed, deterministic=True)
    np.testing.assert_array_equal(policy.predict(raw)[0], expected)


@pytest.mark.slow
def test_sac_trains_checkpoints_its_replay_buffer_and_resumes(tmp_path, scenario, capsys):
    from stable_baselines3.common.save_util import load_from_pkl

    run = tmp_path / "run"
    assert run_main(tiny_args(run, scenario, "--algo", "sac", timesteps=96), capsys)[0] == 0
    checkpoint = run / "checkpoints" / "step_000000064"
    assert "replay_buffer.pkl" in read_manifest(checkpoint)["files"]
    # SB3 calls the callback before storing the step's transition: 63 stored at step 64
    assert load_from_pkl(checkpoint / "replay_buffer.pkl").size() == 63
    code, _, err = run_main(["--resume", str(checkpoint), "--timesteps", "128"], capsys)
    assert code == 0, err
    policy = load_policy(run)
    assert policy.algo == "sac" and policy.num_timesteps == 128
    # the resumed buffer holds the checkpoint's 63 transitions plus the 64 new ones
    buffer = load_from_pkl(run / "checkpoints" / "step_000000128" / "replay_buffer.pkl")
    assert buffer.size() == 63 + 64


# --------------------------------------------------------------------- SIGKILL
@pytest.mark.slow
def test_sigkill_leaves_no_partial_checkpoint_and_resume_works(tmp_path, scenario, capsys):
    """Kill -9 a training process while it writes checkpoints every 64 steps: every
    checkpoint folder that exists is complete (its manifest verifies), leftovers are only
    hidden temporaries, and --resume continues from the newest checkpoint."""
    run = tmp_path / "run"
    argv = tiny_args(run, scenario, "--set", "checkpoint.keep=0", timesteps=1_000_000)
    proc = subprocess.Popen([sys.executable, "-m", "tuning.train", *argv], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        folder = run / "checkpoints"
        if folder.is_dir() and len(list(folder.glob("step_*"))) >= 3:
            break
        if proc.poll() is not None:
            pytest.fail(proc.stderr.read().decode())
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL

    folders = [p for p in (run / "checkpoints").iterdir()]
    complete = [p for p in folders if p.name.startswith("step_")]
    assert len(complete) >= 3
    for folder in folders:
        if folder.name.startswith("step_"):
            read_manifest(folder)  # raises if any file is partial
            with zipfile.ZipFile(folder / "model.zip") as archive:
                assert archive.testzip() is None
        else:
            assert folder.name.startswith(".tmp-")
    newest = latest_checkpoint(run)
    steps = read_manifest(newest)["num_timesteps"]

    # the resume runs in this process: only the kill needs a process of its own
    code, out, err = run_main(["--resume", str(run), "--timesteps", str(steps + 64),
                               "--no-progress"], capsys)
    assert code == 0, err
    assert f"resumed from {newest} at {steps} steps" in out
    assert load_policy(run).num_timesteps == steps + 64
    assert not [p for p in (run / "checkpoints").iterdir() if p.name.startswith(".tmp-")]


# ---------------------------------------------------------------------- rl_zoo3
@pytest.mark.slow
def test_rl_zoo3_trains_on_follow_env(tmp_path):
    """``python -m rl_zoo3.train --algo ppo --env FollowEnv/PersonFollow-v0 --gym-packages
    follow_env --conf-file configs/rl_zoo3/follow_env.yaml`` for a few thousand steps; the
    zoo's model loads as an evaluator policy."""
    pytest.importorskip("rl_zoo3")
    result = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env",
         "FollowEnv/PersonFollow-v0", "--gym-packages", "follow_env", "--conf-file",
         "configs/rl_zoo3/follow_env.yaml", "-n", "2000", "-f", str(tmp_path), "--seed", "1",
         "--eval-freq", "-1", "--hyperparams", "n_envs:1"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    model = tmp_path / "ppo" / "FollowEnv-PersonFollow-v0_1" / "FollowEnv-PersonFollow-v0.zip"
    assert model.is_file()
    policy = load_policy(model)
    assert policy.algo == "ppo" and policy.normalizer is not None
    assert policy.num_timesteps >= 2000
