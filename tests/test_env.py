"""The Gymnasium env: checkers, determinism, bad actions, rollouts, rendering."""

from __future__ import annotations

import copy
import dataclasses
import json
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import follow_env
from follow_env.config import ConfigError
from follow_env.controller import GainCurves
from follow_env.evaluation import ConstantPolicy, EpisodeSpec, run_episode, run_episodes
from follow_env.scenarios import FAMILIES

DEFAULT_ID = "FollowEnv/PersonFollow-v0"


def make(env_id: str = DEFAULT_ID, **kwargs):
    return gym.make(env_id, **kwargs)


@pytest.mark.parametrize("env_id", sorted(follow_env.ENV_IDS))
def test_gymnasium_env_checker(env_id):
    env = make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        gym_check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", sorted(follow_env.ENV_IDS))
def test_sb3_env_checker(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env.unwrapped, warn=True)
    env.close()


def test_action_space_is_the_active_curves():
    """Differential base: k_x (constant, 1 param) and k_rz (power, 2 params) -> n = 3."""
    env = make()
    u = env.unwrapped
    assert u.active_curves == ("k_x", "k_rz")
    assert env.action_space.shape == (3,)
    assert u.template.param_names(u.active_curves) == ["k_x.value", "k_rz.a", "k_rz.b"]
    omni = make("FollowEnv/OmniFixedHead-v0").unwrapped
    assert omni.active_curves == ("k_x", "k_y")
    one_d = make("FollowEnv/DiffFixedHead-v0", controller={"avoidance": {"mode": "1d"}})
    assert one_d.unwrapped.active_curves == ("k_rz",)


def test_action_changes_the_curves_in_the_controller():
    env = make()
    env.reset(seed=0)
    env.step(np.array([-1.0, 1.0, 1.0], dtype=np.float32))
    curves = env.unwrapped.curves  # the curves in use this step
    assert curves.k_x.value == pytest.approx(-2.0)  # bounds of k_x: [-2, 2]
    assert curves.k_rz.a == pytest.approx(2.0)  # bounds of k_rz.a: [0, 2]


def rollout(env, actions, seed):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        out.append((obs, r, te, tr, json.dumps(_plain(info), sort_keys=True)))
        if te or tr:
            break
    return out


def _plain(info):
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in info.items()
            if k != "reward_terms"} | {"terms": info.get("reward_terms")}


def _same(a, b):
    assert len(a) == len(b)
    np.testing.assert_array_equal(a[0], b[0])
    for x, y in zip(a[1:], b[1:]):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]


def test_same_seed_same_actions_is_bit_identical():
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, size=(150, 3)).astype(np.float32)
    _same(rollout(make(), actions, 7), rollout(make(), actions, 7))


def test_determinism_across_processes():
    """A fresh interpreter reproduces the same rollout (no hidden global state)."""
    code = (
        "import gymnasium as gym, numpy as np, follow_env, hashlib\n"
        "env = gym.make('FollowEnv/PersonFollow-v0')\n"
        "obs, _ = env.reset(seed=3)\n"
        "h = hashlib.sha256(obs.tobytes())\n"
        "for i in range(100):\n"
        "    obs, r, te, tr, info = env.step(np.full(3, 0.1, dtype=np.float32))\n"
        "    h.update(obs.tobytes()); h.update(np.float64(r).tobytes())\n"
        "    if te or tr: break\n"
        "print(h.hexdigest())\n"
    )
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True).stdout for _ in range(2)]
    assert runs[0] == runs[1] and len(runs[0]) > 10


def test_different_seeds_give_different_scenarios():
    env = make()
    names = set()
    for seed in range(6):
        env.reset(seed=seed)
        s = env.unwrapped.scenario
        names.add((s.family, s.seed, s.difficulty))
    assert len(names) >= 5


def test_pickle_and_deepcopy_continue_identically():
    env = make().unwrapped
    env.reset(seed=2)
    a = np.zeros(3, dtype=np.float32)
    for _ in range(10):
        env.step(a)
    clone = copy.deepcopy(env)
    restored = pickle.loads(pickle.dumps(env))
    for _ in range(20):
        o1 = env.step(a)[0]
        o2 = clone.step(a)[0]
        o3 = restored.step(a)[0]
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(o1, o3)


def test_bad_actions():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.inf, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"expected \(3,\)"):
        env.step(np.zeros(4))
    obs, *_ = env.step(np.array([5.0, -5.0, 9.0]))  # clipped, documented
    np.testing.assert_allclose(obs[-3:], [1.0, -1.0, 1.0])


def test_bad_kwargs_name_the_field():
    from follow_env.controller import ConfigError

    with pytest.raises(ConfigError, match=r"scenario.*'pillars'"):
        make(scenario="volcano")
    with pytest.raises(ConfigError, match=r"split.*'validation'"):
        make(split="dev")
    with pytest.raises(ConfigError, match=r"unknown key 'speed'"):
        make(speed=3)
    with pytest.raises(ConfigError, match=r"world"):
        make(world={"physics_rate": 10.0})
    with pytest.raises(ConfigError, match=r"info.*'minimal'"):
        make(info="short")


def test_custom_scenario_file_and_family_kwargs():
    env = make(scenario="configs/scenarios/hall_with_pillars.yaml")
    env.reset(seed=0)
    assert env.unwrapped.scenario.name == "hall_with_pillars"
    env = make(scenario="pillars", split="validation")
    env.reset(seed=0)
    assert env.unwrapped.scenario.family == "pillars"
    assert env.unwrapped.scenario.seed % 3 == 1  # validation seeds are 3k + 1


def test_no_nan_observation_and_fault_truncates():
    env = make()
    env.reset(seed=0)
    u = env.unwrapped
    env.step(np.zeros(3, dtype=np.float32))
    u.episodes.world.worlds[0].robot_body.body.velocity = (float("nan"), 0.0)  # a fault
    obs, _, _, truncated, info = env.step(np.zeros(3, dtype=np.float32))
    assert truncated and info["sim_fault"]
    assert np.all(np.isfinite(obs))


def test_reward_terms_are_named_after_what_they_measure():
    env = make(scenario="open")
    env.reset(seed=0)
    info = env.step(env.unwrapped.template.to_vector(("k_x", "k_rz")))[4]
    assert set(info["reward_terms"]) == {"tracking", "lost", "clearance", "accel", "jerk",
                                         "action_change", "collision", "alive", "success"}


def test_old_reward_smoothness_key_names_accel():
    with pytest.raises(ConfigError, match=r"reward\.smoothness: renamed to 'accel'; write "
                                          r"reward\.accel instead"):
        make(reward={"smoothness": 0.1})


def test_info_contents_and_metrics_at_end():
    env = make(scenario="open")
    env.reset(seed=0)
    for _ in range(5000):
        _, r, te, tr, info = env.step(env.unwrapped.template.to_vector(("k_x", "k_rz")))
        for key in ("d", "theta", "p1", "p2", "p12", "cost", "reward_terms"):
            assert key in info
        assert r == pytest.approx(sum(info["reward_terms"].values()))
        if te or tr:
            break
    metrics = info["episode_metrics"]
    for name in ("success", "collisions", "tracking_error_m", "min_clearance_m", "seen_fraction",
                 "path_efficiency", "rms_accel", "rms_jerk", "setpoint_jump",
                 "oscillation_per_m"):
        assert name in metrics
    assert "is_success" in info


def test_minimal_info_keeps_the_spec_keys_and_the_same_episode():
    full, minimal = make(scenario="pillars"), make(scenario="pillars", info="minimal")
    full.reset(seed=4)
    minimal.reset(seed=4)
    action = full.unwrapped.template.to_vector(("k_x", "k_rz"))
    for _ in range(2000):
        a, b = full.step(action), minimal.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]  # obs, reward, flags
        assert set(b[4]) - {"episode_metrics", "is_success", "sim_fault"} == {
            "d", "theta", "p1", "p2", "p12", "cost"}
        assert all(np.array_equal(a[4][key], b[4][key]) for key in b[4]
                   if key != "episode_metrics")
        if a[2] or a[3]:
            assert a[4]["episode_metrics"] == b[4]["episode_metrics"]
            break
    assert "episode_metrics" in b[4]


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_rollout_of_each_family_with_default_curves(family):
    env = make(scenario=family).unwrapped
    policy = ConstantPolicy(env.template.to_vector(env.active_curves))
    row = run_episode(env, policy, EpisodeSpec(family, 3 * 5, 0.5), seed=0)
    assert row["steps"] > 20
    assert np.isfinite(row["tracking_error_m"])
    assert row["sim_fault"] is None


@pytest.mark.slow
def test_follow_only_collides_in_pillars_more_than_default():
    """All k = 0 collides in `pillars`; the default curves pass more often (measured rate).

    16 validation-free train scenarios at difficulties 0.3-0.9; measured when written:
    follow-only 75 % of episodes with a collision, default curves 25 %.
    """
    specs = [EpisodeSpec("pillars", 3 * k, 0.3 + 0.2 * (k % 4)) for k in range(16)]
    rates = {}
    for name, curves in (("follow_only", GainCurves.zeros()), ("default", None)):
        # the 16 episodes as one batch (each row is the single env's: tests/test_vector_env.py)
        envs = gym.make_vec(DEFAULT_ID, num_envs=16, vectorization_mode="vector_entry_point",
                            autoreset_mode="Disabled", scenario="pillars",
                            curves=None if curves is None else curves.to_dict())
        inner = envs.unwrapped
        policy = ConstantPolicy(inner.template.to_vector(inner.active_curves))
        rows = run_episodes(envs, policy, specs, seed=0)
        rates[name] = float(np.mean([r["collisions"] > 0 for r in rows]))
    assert rates["follow_only"] >= 0.5, rates
    assert rates["default"] <= rates["follow_only"] - 0.25, rates


def test_render_rgb_array():
    env = make(render_mode="rgb_array", scenario="pillars")
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(3, dtype=np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[:2] == (480, 640)
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5  # something was drawn


def _resident_kib() -> int:
    """This process's resident memory now [KiB] (Linux ``VmRSS``)."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise AssertionError("no VmRSS in /proc/self/status")


@pytest.mark.slow
def test_soak_flat_memory():
    """6e4 sub-env steps of a native vector env of 32 (autoresets included) and 5e3 steps of
    the single env: after a warm-up of 2e4 sub-env steps (the episode log reaches the longest
    episode's size) resident memory stays within 20 MiB."""
    import gc

    envs = gym.make_vec(DEFAULT_ID, num_envs=32, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    actions = np.zeros(envs.action_space.shape, dtype=np.float32)
    marks = []
    for i in range(60_000 // 32):
        envs.step(actions)
        if i % 625 == 624:
            gc.collect()
            marks.append(_resident_kib())
    env = make()
    env.reset(seed=0)
    a = np.zeros(3, dtype=np.float32)
    for _ in range(5_000):
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset()
    gc.collect()
    marks.append(_resident_kib())
    assert max(marks[1:]) - marks[0] < 20 * 1024, marks


def test_scenario_seed_with_mix_needs_a_family_and_leaves_the_env_usable():
    env = make()  # scenario="mix"
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"options\['family'\].*'pillars'"):
        env.reset(seed=0, options={"scenario_seed": 3})
    env.reset(seed=0, options={"scenario_seed": 3, "family": "pillars"})
    assert env.unwrapped.scenario.family == "pillars"
    env.step(np.zeros(3, dtype=np.float32))


def test_reset_options_family_alone_unknown_keys_and_bad_seeds():
    """A family alone is honoured (seed from the env's generator); unknown keys, non-integer
    seeds and unknown families are refused with the allowed values."""
    env = make()  # scenario="mix"
    _, info = env.reset(seed=0, options={"family": "pillars"})
    assert info["family"] == "pillars"
    _, again = env.reset(seed=0, options={"family": "pillars"})
    assert again["scenario"] == info["scenario"]  # same seed, same draw
    with pytest.raises(ValueError, match=r"unknown key.*'famly'.*allowed"):
        env.reset(seed=0, options={"famly": "pillars"})
    with pytest.raises(ValueError, match=r"scenario_seed.*integer"):
        env.reset(seed=0, options={"family": "pillars", "scenario_seed": 1.5})
    with pytest.raises(ValueError, match=r"family.*unknown value 'pilars'"):
        env.reset(seed=0, options={"family": "pilars"})


def test_stepping_after_the_end_raises_until_reset():
    env = make(scenario="open", terminate_on_collision=True).unwrapped
    env.reset(seed=0, options={"scenario": dataclasses.replace(
        env.episodes.pick_scenario({"family": "open", "scenario_seed": 1},
                                   np.random.default_rng(0)), duration=0.2)})
    done = False
    for _ in range(10):
        *_, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
        if terminated or truncated:
            done = True
            break
    assert done and "episode_metrics" in info
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(3, dtype=np.float32))
    env.reset(seed=1)
    env.step(np.zeros(3, dtype=np.float32))
