"""The reward terms that pay what the metrics measure (jerk, action change, success) and the
action low-pass (``action_filter``): hand-computed values and closed-loop identities."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import follow_env  # noqa: F401  (registers the ids)
from follow_env.config import ConfigError
from follow_env.envs.config import RewardConfig
from follow_env.envs.reward import TERMS, reward_terms, success_bonus

ID = "FollowEnv/PersonFollow-v0"


def _play(env, actions, seed=0, options=None):
    """Step ``env`` with ``actions[t]`` (cycled) to the episode's end; the infos, rewards,
    observations."""
    obs, _ = env.reset(seed=seed, options=options or {"family": "open", "scenario_seed": 1})
    infos, rewards, observations = [], [], [obs]
    t = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(actions[t % len(actions)])
        infos.append(info)
        rewards.append(float(reward))
        observations.append(obs)
        t += 1
        if terminated or truncated:
            return infos, rewards, observations


def test_reward_terms_hand_computed():
    config = RewardConfig(jerk=0.5, jerk_ref=10.0, action_change=2.0, success=7.0)
    one = np.ones(3)
    terms = reward_terms(config, distance_to_person=np.array([1.0, 1.0, 1.0]), Ds=1.0,
                         seen=one.astype(bool), clearance=np.full(3, np.inf),
                         accel=np.zeros(3), a_max=1.0, new_collisions=np.zeros(3),
                         jerk=np.array([0.0, 5.0, 100.0]),
                         action_change=np.array([0.0, 0.25, 4.0]))
    assert tuple(terms) == TERMS
    np.testing.assert_allclose(terms["jerk"], [0.0, -0.25, -2.0])  # 100/10 clipped at 4
    np.testing.assert_allclose(terms["action_change"], [0.0, -0.5, -8.0])
    np.testing.assert_array_equal(terms["success"], 0.0)
    np.testing.assert_array_equal(success_bonus(config, np.array([True, False, True])),
                                  [7.0, 0.0, 7.0])


def test_new_terms_default_to_zero():
    terms = reward_terms(RewardConfig(), np.ones(2), 1.0, np.ones(2, bool), np.full(2, np.inf),
                         np.zeros(2), 1.0, np.zeros(2), jerk=np.array([3.0, 50.0]),
                         action_change=np.array([1.0, 2.0]))
    for name in ("jerk", "action_change", "success"):
        np.testing.assert_array_equal(terms[name], 0.0)


@pytest.mark.parametrize(("key", "value", "match"), [
    ("jerk", -1.0, r"reward\.jerk: must be >= 0"),
    ("jerk_ref", 0.0, r"reward\.jerk_ref: must be > 0"),
    ("action_change", float("nan"), r"reward\.action_change: must be >= 0"),
    ("success", -2.0, r"reward\.success: must be >= 0"),
])
def test_bad_reward_weights_name_the_field(key, value, match):
    with pytest.raises(ConfigError, match=match):
        gym.make(ID, reward={key: value})


@pytest.mark.parametrize(("value", "match"), [
    (-0.1, r"must be in \[0, 1\), got -0.1"), (1.0, r"must be in \[0, 1\), got 1.0"),
    (2.0, r"must be in \[0, 1\)"), ("half", "expected a number, got 'half'")])
def test_bad_action_filter_names_the_field(value, match):
    with pytest.raises(ConfigError, match=r"action_filter: " + match):
        gym.make(ID, action_filter=value)


def test_jerk_term_is_the_metrics_jerk():
    """Steps 3.. of the env's jerk term are the jerk ``episode_metrics`` takes the RMS of
    (second difference of the logged velocity over dt^2)."""
    ref = 1e9  # no clipping; term = -|j| / ref
    env = gym.make(ID, reward={"jerk": 1.0, "jerk_ref": ref})
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (40, 3)).astype(np.float32)
    infos, _, _ = _play(env, actions)
    jerk = np.array([-info["reward_terms"]["jerk"] * ref for info in infos])
    rms = infos[-1]["episode_metrics"]["rms_jerk"]
    assert len(jerk) > 20 and rms > 0
    assert np.sqrt(np.mean(jerk[2:] ** 2)) == pytest.approx(rms, rel=1e-9)


def test_action_change_term_hand_computed():
    env = gym.make(ID, reward={"action_change": 3.0})
    # the episode starts from the template action as the env holds it (float32)
    template = env.unwrapped.template.to_vector(("k_x", "k_rz")).astype(np.float32).astype(float)
    actions = np.array([[0.5, -0.2, 0.1], [0.5, -0.2, 0.1], [-0.5, 0.2, 2.0]],
                       dtype=np.float32)
    infos, _, _ = _play(env, actions)
    applied = np.clip(actions.astype(float), -1, 1)
    expected = [np.mean((applied[0] - template) ** 2), 0.0,
                np.mean((applied[2] - applied[1]) ** 2), np.mean((applied[0] - applied[2]) ** 2)]
    got = [-info["reward_terms"]["action_change"] / 3.0 for info in infos[:4]]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)


def test_success_bonus_is_paid_once_at_a_successful_end():
    plain = gym.make(ID)
    paid = gym.make(ID, reward={"success": 5.0})
    template = plain.unwrapped.template.to_vector(("k_x", "k_rz"))
    infos, rewards, _ = _play(plain, [template])
    infos_paid, rewards_paid, _ = _play(paid, [template])
    assert infos[-1]["episode_metrics"]["success"] == 1.0
    bonus = np.array(rewards_paid) - np.array(rewards)
    np.testing.assert_allclose(bonus[:-1], 0.0, atol=1e-12)
    assert bonus[-1] == pytest.approx(5.0)
    assert infos_paid[-1]["reward_terms"]["success"] == 5.0


def test_success_bonus_not_paid_on_a_crash():
    env = gym.make(ID, reward={"success": 5.0})
    # all gains at their lower bound on a cluttered scene: the robot hits something
    infos, _, _ = _play(env, [-np.ones(3, np.float32)],
                        options={"family": "pillars", "scenario_seed": 3, "difficulty": 1.0})
    assert infos[-1]["episode_metrics"]["success"] == 0.0
    assert all(info["reward_terms"]["success"] == 0.0 for info in infos)


def test_action_filter_low_passes_what_is_applied_and_observed():
    f = 0.75
    env = gym.make(ID, action_filter=f)
    # the episode starts from the template action as the env holds it (float32)
    template = env.unwrapped.template.to_vector(("k_x", "k_rz")).astype(np.float32).astype(float)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (12, 3)).astype(np.float32)
    _, _, observations = _play(env, actions)
    u = template
    for t in range(12):
        u = f * u + (1 - f) * actions[t].astype(float)
        np.testing.assert_allclose(observations[t + 1][-3:], u.astype(np.float32), rtol=1e-6,
                                   atol=1e-6)


def test_action_filter_zero_is_the_unfiltered_env():
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (30, 3)).astype(np.float32)
    a = _play(gym.make(ID), actions)
    b = _play(gym.make(ID, action_filter=0.0), actions)
    assert a[1] == b[1]
    for x, y in zip(a[2], b[2]):
        np.testing.assert_array_equal(x, y)


def test_vector_env_rows_equal_single_envs_with_the_new_terms():
    kwargs = {"reward": {"jerk": 0.2, "action_change": 0.5, "success": 3.0},
              "action_filter": 0.5, "scenario": "open"}
    n = 3
    venv = gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1, 1, (25, n, 3)).astype(np.float32)
    venv.reset(seed=10)
    vector_rewards = [venv.step(a)[1] for a in actions]
    for i in range(n):
        env = gym.make(ID, **kwargs)
        env.reset(seed=10 + i)
        single = [env.step(actions[t, i])[1] for t in range(25)]
        np.testing.assert_array_equal(np.array(single), np.array(vector_rewards)[:, i])
