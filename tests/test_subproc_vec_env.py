"""Blocks of native sub-envs in worker processes (tuning/vec_env.py SubprocFollowVecEnv):
the same transitions as one FollowVecEnv, SB3's VecEnv API, follow-train's ``processes``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecMonitor

from follow_env.config import ConfigError
from tuning import train
from tuning.train.config import TrainConfig
from tuning.vec_env import FollowVecEnv, SubprocFollowVecEnv, blocks

ID = "FollowEnv/PersonFollow-v0"


def test_blocks_are_contiguous_and_balanced():
    assert blocks(5, 2) == [(0, 3), (3, 5)]
    assert blocks(64, 2) == [(0, 32), (32, 64)]
    assert blocks(3, 3) == [(0, 1), (1, 2), (2, 3)]
    with pytest.raises(ValueError, match=r"n_workers: must be in \[1, num_envs = 2\], got 3"):
        SubprocFollowVecEnv(ID, 2, 3)


def test_workers_play_the_transitions_of_one_process():
    """5 sub-envs (blocks of 3 and 2) over episode ends (SB3 autoreset): observations,
    rewards, dones and the end-of-episode infos equal one FollowVecEnv's."""
    kwargs = {"scenario": "pillars", "difficulty": 0.8}
    one = FollowVecEnv(ID, 5, kwargs)
    two = SubprocFollowVecEnv(ID, 5, 2, kwargs)
    try:
        assert two.observation_space == one.observation_space
        assert two.action_space == one.action_space
        one.seed(11)
        two.seed(11)
        np.testing.assert_array_equal(one.reset(), two.reset())
        rng = np.random.default_rng(4)
        ends = 0
        for _ in range(260):
            actions = rng.uniform(-1, 1, (5, 3)).astype(np.float32)
            one.step_async(actions)
            two.step_async(actions)
            a, b = one.step_wait(), two.step_wait()
            for x, y in zip(a[:3], b[:3]):
                np.testing.assert_array_equal(x, y)
            for info_a, info_b in zip(a[3], b[3]):
                assert set(info_a) == set(info_b)
                if "terminal_observation" in info_a:
                    ends += 1
                    np.testing.assert_array_equal(info_a["terminal_observation"],
                                                  info_b["terminal_observation"])
                    assert info_a["episode_metrics"] == info_b["episode_metrics"]
        assert ends >= 2  # the check crossed episode ends
        assert two.get_attr("render_mode") == [None] * 5
        assert two.env_is_wrapped(VecMonitor) == [False] * 5
        assert len(two.env_method("config_dict", indices=[0, 4])) == 2
    finally:
        one.close()
        two.close()
    two.close()  # closing twice is harmless


@pytest.mark.parametrize(("changes", "match"), [
    ({"processes": 0}, r"processes: must be in \[1, n_envs = 2\], got 0"),
    ({"processes": 3}, r"processes: must be in \[1, n_envs = 2\], got 3"),
    ({"processes": 2, "vec_env": "subproc"},
     r"processes: splits the native vector env; vec_env 'subproc' takes 1"),
])
def test_bad_processes_name_the_field(changes, match):
    with pytest.raises(ConfigError, match=match):
        TrainConfig(n_envs=2, **changes)


def test_follow_train_with_two_worker_processes(tmp_path, capsys):
    out = tmp_path / "run"
    code = train.main(["--out", str(out), "--timesteps", "128", "--n-envs", "4",
                       "--set", "processes=2", "--env-kwargs", "{scenario: open}",
                       "--no-progress", "--set", "ppo.n_steps=32", "--set",
                       "ppo.batch_size=64", "--set", "ppo.n_epochs=1", "--eval-freq", "0",
                       "--checkpoint-freq", "0", "--final-episodes", "0", "--set",
                       "tensorboard=false", "--set", "plots=false"])
    assert code == 0, capsys.readouterr().err
    assert (out / "model.zip").is_file()


def test_follow_eval_plays_a_trained_ppo_in_batches(tmp_path, capsys):
    """A follow-train run folder evaluated by follow-eval on batches of the vector env (no
    filmed episode, so every episode is played in a batch) equals its single-env replay up to
    torch's float32 rounding, which depends on the batch the policy sees (~1e-7 relative in
    an action; exact for fixed curves)."""
    from tuning import evaluate as ev

    run = tmp_path / "run"
    assert train.main(["--out", str(run), "--timesteps", "64", "--n-envs", "2",
                       "--env-kwargs", "{scenario: open}", "--no-progress",
                       "--set", "ppo.n_steps=32", "--set", "ppo.batch_size=64",
                       "--set", "ppo.n_epochs=1", "--eval-freq", "0", "--checkpoint-freq",
                       "0", "--final-episodes", "0", "--set", "tensorboard=false",
                       "--set", "plots=false"]) == 0
    batched, single = tmp_path / "batched", tmp_path / "single"
    args = ["--controllers", f"ppo:{run}", "--families", "open", "pillars", "--episodes", "2",
            "--no-progress"]
    assert ev.main([*args, "--out", str(batched), "--plots", "0"]) == 0
    assert ev.main([*args, "--out", str(single), "--plots", "2"]) == 0  # filmed: single env
    capsys.readouterr()
    label = f"ppo:{run.name}"
    a = json.loads((batched / "results.json").read_text())["controllers"][label]["episodes"]
    b = json.loads((single / "results.json").read_text())["controllers"][label]["episodes"]
    assert len(a) == 4
    for x, y in zip(a, b):
        assert {k: x[k] for k in ("family", "seed", "env_seed", "success", "failure", "steps")} \
            == {k: y[k] for k in ("family", "seed", "env_seed", "success", "failure", "steps")}
        for key in ("return", "tracking_error_m", "rms_jerk", "min_clearance_m"):
            if x[key] is None or y[key] is None:  # no obstacle ever in range (open family)
                assert x[key] is None and y[key] is None, key
            else:
                assert x[key] == pytest.approx(y[key], rel=1e-4), key
