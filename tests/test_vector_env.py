"""The native vector env: sub-env i of a batch is the single env, bit for bit.

The reference is Gymnasium's own ``SyncVectorEnv`` over single ``PersonFollowEnv``s
(``vectorization_mode="sync"``): with the same seeds and actions every observation, reward,
termination, truncation and ``info`` entry (masks included) must be identical, through
autoresets, for every id.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import follow_env
from follow_env.controller.curves import Power, default_curves
from follow_env.envs.vector import PersonFollowVectorEnv
from follow_env.evaluation import (
    ConstantPolicy,
    EpisodeRunner,
    EpisodeSpec,
    env_seed,
    episode_specs,
    run_episode,
    run_episodes,
)
from follow_env.scenarios import generate

IDS = sorted(follow_env.ENV_IDS)


def make_native(env_id: str, n: int, **kwargs):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def make_sync(env_id: str, n: int, autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP,
              **kwargs):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": autoreset_mode}, **kwargs)


def assert_info_equal(a: dict, b: dict, where: str) -> None:
    assert set(a) == set(b), f"{where}: keys {sorted(set(a) ^ set(b))}"
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, dict):
            assert_info_equal(x, y, f"{where}.{key}")
        elif key in ("final_obs",):
            for u, v in zip(x, y):
                assert (u is None and v is None) or np.array_equal(u, v), f"{where}.{key}"
        else:
            x, y = np.asarray(x), np.asarray(y)
            if x.dtype == object or y.dtype == object:
                assert list(x) == list(y), f"{where}.{key}"
            else:
                assert np.array_equal(x, y, equal_nan=True), f"{where}.{key}: {x} != {y}"


def play_both(env_id: str, n: int, steps: int, seed: int, autoreset: AutoresetMode,
              after_end: int | None = None, **kwargs) -> int:
    """Step the native and the sync vector env side by side on the same random actions and
    require identical results every step; returns the number of episode ends seen.

    ``steps`` is the budget; with ``after_end`` the run stops that many steps after the
    first episode end instead (the autoreset and the steps after it are what is compared)."""
    native = make_native(env_id, n, autoreset_mode=autoreset, **kwargs)
    sync = make_sync(env_id, n, autoreset_mode=autoreset, **kwargs)
    try:
        a_obs, a_info = native.reset(seed=seed)
        b_obs, b_info = sync.reset(seed=seed)
        assert np.array_equal(a_obs, b_obs)
        assert_info_equal(a_info, b_info, "reset")
        rng = np.random.default_rng(seed)
        ends = 0
        stop = steps
        for t in range(steps):
            if t >= stop:
                break
            action = rng.uniform(-1.0, 1.0, native.action_space.shape).astype(np.float32)
            a = native.step(action)
            b = sync.step(action)
            for k, name in enumerate(("obs", "reward", "terminated", "truncated")):
                assert np.array_equal(a[k], b[k]), f"step {t}: {name} differs"
            assert_info_equal(a[4], b[4], f"step {t}")
            if ends == 0 and after_end is not None and np.any(a[2] | a[3]):
                stop = t + 1 + after_end
            ends += int(np.sum(a[2] | a[3]))
        return ends
    finally:
        native.close()
        sync.close()


@pytest.mark.parametrize("env_id", IDS)
def test_native_equals_sync_every_id(env_id: str) -> None:
    """7 sub-envs on the scenario mix, through an autoreset and 20 steps after it."""
    ends = play_both(env_id, 7, 400, seed=3, autoreset=AutoresetMode.NEXT_STEP, after_end=20,
                     scenario="mix", difficulty=0.8)
    assert ends > 0  # the run went through at least one autoreset


@pytest.mark.parametrize("family", sorted(follow_env.scenarios.FAMILIES))
def test_native_equals_sync_every_family(family: str) -> None:
    """3 sub-envs of one family (its own obstacles, walkers and person path) for 150 steps;
    the batch sizes 1, 7 and 64 are covered by the tests around this one."""
    play_both("FollowEnv/PersonFollow-v0", 3, 150, seed=11, autoreset=AutoresetMode.NEXT_STEP,
              scenario=family)


def test_native_equals_sync_same_step_autoreset() -> None:
    # scripted walkers walk into the robots, so episodes end and autoreset is exercised
    ends = play_both("FollowEnv/PersonFollow-v0", 7, 400, seed=5,
                     autoreset=AutoresetMode.SAME_STEP, after_end=20, scenario="crossing",
                     difficulty=1.0, world={"pedestrians": {"model": "scripted"}})
    assert ends > 0


@pytest.mark.slow
@pytest.mark.parametrize(("n", "steps"), [(1, 120), (64, 60)])
def test_native_equals_sync_batch_sizes(n: int, steps: int) -> None:
    """The smallest batch and a large one (64 sub-envs, every family several times over)."""
    play_both("FollowEnv/DiffYawPitchHead-v0", n, steps, seed=17,
              autoreset=AutoresetMode.NEXT_STEP, scenario="mix")


def test_row_i_of_a_batch_is_the_single_env() -> None:
    """Sub-env 4 of a batch of 7 replays the single env seeded ``seed + 4``."""
    envs = make_native("FollowEnv/OmniFixedHead-v0", 7, scenario="clutter")
    env = gym.make("FollowEnv/OmniFixedHead-v0", scenario="clutter")
    obs, _ = envs.reset(seed=40)
    single, _ = env.reset(seed=44)
    assert np.array_equal(obs[4], single)
    rng = np.random.default_rng(0)
    for _ in range(120):
        action = rng.uniform(-1, 1, envs.action_space.shape).astype(np.float32)
        obs, reward, term, trunc, info = envs.step(action)
        single, r, t1, t2, i1 = env.step(action[4])
        assert np.array_equal(obs[4], single) and reward[4] == r
        assert (term[4], trunc[4]) == (t1, t2)
        assert info["d"][4] == i1["d"] and np.array_equal(info["p12"][4], i1["p12"])
        if t1 or t2:
            assert info["episode_metrics"]["success"][4] == i1["episode_metrics"]["success"]
            break


def test_disabled_autoreset_freezes_and_reset_mask_restarts() -> None:
    """Open scenarios cut to 2, 3 and 4 s end at steps 40, 60 and 80: the first two sit
    frozen while the third runs on."""
    envs = make_native("FollowEnv/PersonFollow-v0", 3, autoreset_mode="Disabled",
                       scenario="open", terminate_on_collision=True)
    short = [{"scenario": dataclasses.replace(generate("open", k, 0.5), duration=2.0 + k)}
             for k in range(3)]
    envs.reset(seed=0, options={"episodes": short})
    action = np.tile(envs.unwrapped.template.to_vector(envs.unwrapped.active_curves), (3, 1))
    ended = np.zeros(3, dtype=bool)
    frozen_steps = 0
    for _ in range(200):
        obs, reward, term, trunc, info = envs.step(action)
        assert not np.any(reward[ended]), "a frozen sub-env earns nothing"
        assert not np.any((term | trunc) & ended), "a frozen sub-env does not end again"
        frozen_steps += int(ended.any())
        ended |= term | trunc
        if ended.all():
            break
    assert ended.all() and frozen_steps >= 20
    frozen = obs.copy()
    obs2, *_ = envs.step(action)
    assert np.array_equal(obs2, frozen)
    mask = np.array([False, True, False])
    obs3, info = envs.reset(seed=[None, 9, None], options={"reset_mask": mask})
    assert list(info["_scenario"]) == [False, True, False]
    assert np.array_equal(obs3[0], frozen[0]) and not np.array_equal(obs3[1], frozen[1])


def test_step_info_arrays_are_the_callers_own() -> None:
    """The info of a step where every sub-env stepped hands out the step's own arrays: no two
    steps share one, and writing into them changes nothing the env plays next."""
    played = []
    for scribble in (False, True):
        envs = make_native("FollowEnv/PersonFollow-v0", 3)
        envs.reset(seed=4)
        action = np.full(envs.action_space.shape, 0.3, dtype=np.float32)
        rows = []
        for _ in range(3):
            obs, reward, _, _, info = envs.step(action)
            assert info["_d"].all()  # every sub-env stepped
            rows.append((obs.copy(), reward.copy(), {k: np.copy(info[k]) for k in
                                                     ("d", "p12", "clearance", "robot_pose")}))
            if scribble:
                for key in ("d", "p1", "p2", "p12", "cost", "clearance", "robot_pose",
                            "person_position", "collisions"):
                    info[key][...] = -7
                for name, term in info["reward_terms"].items():
                    if not name.startswith("_"):
                        term[...] = -7
        played.append(rows)
    for (obs_a, reward_a, info_a), (obs_b, reward_b, info_b) in zip(*played):
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(reward_a, reward_b)
        for key in info_a:
            np.testing.assert_array_equal(info_a[key], info_b[key])


def test_bad_actions_name_the_row() -> None:
    envs = make_native("FollowEnv/PersonFollow-v0", 4)
    envs.reset(seed=0)
    action = np.zeros(envs.action_space.shape, dtype=np.float32)
    action[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"actions\[2\]"):
        envs.step(action)
    with pytest.raises(ValueError, match=r"shape"):
        envs.step(np.zeros((3, 5)))
    complex_action = np.zeros(envs.action_space.shape, dtype=complex)
    complex_action[1, 0] = 1j
    with pytest.raises(ValueError, match=r"actions\[1\].*complex"):
        envs.step(complex_action)


def test_bad_constructor_and_reset_arguments() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        PersonFollowVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        PersonFollowVectorEnv(num_envs=2, autoreset_mode="sometimes")
    envs = PersonFollowVectorEnv(num_envs=2)
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="unknown key"):
        envs.reset(options={"famly": "open"})
    with pytest.raises(ValueError, match="episodes"):
        envs.reset(options={"episodes": [{}]})
    with pytest.raises(RuntimeError, match="reset"):
        PersonFollowVectorEnv(num_envs=2).step(np.zeros((2, 3)))


def test_per_env_options_and_spaces() -> None:
    envs = make_native("FollowEnv/PersonFollow-v0", 2)
    assert envs.single_observation_space == gym.make("FollowEnv/PersonFollow-v0").observation_space
    assert envs.observation_space.shape == (2, *envs.single_observation_space.shape)
    obs, info = envs.reset(seed=1, options={"episodes": [
        {"family": "u_trap", "scenario_seed": 2}, {"family": "doorway"}]})
    assert list(info["family"]) == ["u_trap", "doorway"]
    assert obs.dtype == np.float32 and envs.observation_space.contains(obs)


def test_pickling_mid_episode_continues_identically() -> None:
    envs = make_native("FollowEnv/DiffYawHead-v0", 3, scenario="pillars")
    envs.reset(seed=2)
    rng = np.random.default_rng(1)
    for _ in range(30):
        envs.step(rng.uniform(-1, 1, envs.action_space.shape).astype(np.float32))
    copy = pickle.loads(pickle.dumps(envs))
    for _ in range(30):
        action = rng.uniform(-1, 1, envs.action_space.shape).astype(np.float32)
        a, b = envs.step(action), copy.step(action)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_sync_and_async_vector_modes_still_work() -> None:
    for mode in ("sync", "async"):
        envs = gym.make_vec("FollowEnv/PersonFollow-v0", num_envs=2, vectorization_mode=mode,
                            scenario="open", info="minimal")
        envs.reset(seed=0)
        envs.step(envs.action_space.sample())
        assert envs.call("config_dict")[0]["scenario"] == "open"
        envs.close()


def test_run_episodes_equals_run_episode_per_spec() -> None:
    """The batched evaluator refills slots from a queue; every row is the single env's."""
    specs = episode_specs("validation", ["pillars", "crossing"], 2)  # 4 specs, 3 slots
    envs = make_native("FollowEnv/PersonFollow-v0", 3, autoreset_mode="Disabled")
    policy = ConstantPolicy(envs.unwrapped.template.to_vector(envs.unwrapped.active_curves))
    rows = run_episodes(envs, policy, specs, seed=5)
    env = gym.make("FollowEnv/PersonFollow-v0")
    for spec, row in zip(specs, rows):
        alone = run_episode(env, policy, spec, seed=env_seed(spec, 5))
        assert row == alone


def test_run_episodes_refuses_more_slots_than_episodes() -> None:
    envs = make_native("FollowEnv/PersonFollow-v0", 4, autoreset_mode="Disabled")
    policy = ConstantPolicy(np.zeros(3))
    with pytest.raises(ValueError, match=r"run_episodes: 2 episode\(s\) for a vector env of 4 "
                                         r"sub-envs; make it with num_envs <= 2"):
        run_episodes(envs, policy, episode_specs("validation", ["open"], 2))


def test_render_rgb_array_of_sub_env_0() -> None:
    envs = make_native("FollowEnv/PersonFollow-v0", 2, render_mode="rgb_array")
    envs.reset(seed=0)
    frame = envs.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8


def _rollout_digest() -> str:
    """SHA-256 of 150 steps of 5 sub-envs (observations and rewards), seed 123."""
    e = make_native("FollowEnv/PersonFollow-v0", 5)
    o, _ = e.reset(seed=123)
    h = hashlib.sha256(o.tobytes())
    r = np.random.default_rng(0)
    for _ in range(150):
        o, rew, *_ = e.step(r.uniform(-1, 1, e.action_space.shape).astype("float32"))
        h.update(o.tobytes())
        h.update(rew.tobytes())
    return h.hexdigest()


def test_determinism_across_processes() -> None:
    """A fresh interpreter (its own hash salt, import order and allocations) produces the
    same roll-out as this process."""
    code = (
        "import gymnasium as gym, numpy as np, hashlib, follow_env\n"
        "e = gym.make_vec('FollowEnv/PersonFollow-v0', num_envs=5, "
        "vectorization_mode='vector_entry_point')\n"
        "o, _ = e.reset(seed=123); h = hashlib.sha256(o.tobytes())\n"
        "r = np.random.default_rng(0)\n"
        "for _ in range(150):\n"
        "    o, rew, *_ = e.step(r.uniform(-1, 1, e.action_space.shape).astype('float32'))\n"
        "    h.update(o.tobytes()); h.update(rew.tobytes())\n"
        "print(h.hexdigest())\n")
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True).stdout
    assert other == _rollout_digest() + "\n"


def test_episode_runner_refills_every_idle_slot_with_episodes_queued_later() -> None:
    """A slot that fell idle (nothing queued when its episode ended) takes an episode that an
    ``on_done`` queues later, together with the slot that just ended; every row is the single
    env's, with the episode's own reset options (its curves) applied."""
    specs = episode_specs("validation", ["pillars", "crossing"], 2)
    env = gym.make("FollowEnv/PersonFollow-v0")
    policy = ConstantPolicy(env.unwrapped.template.to_vector(env.unwrapped.active_curves))
    lengths = {spec: run_episode(env, policy, spec, seed=env_seed(spec, 0))["steps"]
               for spec in specs[:2]}
    short, long = sorted(specs[:2], key=lengths.get)
    assert lengths[short] < lengths[long]
    envs = make_native("FollowEnv/PersonFollow-v0", 2, autoreset_mode="Disabled")
    masks: list[list[bool]] = []
    reset = envs.reset

    def recording(*, seed=None, options=None):
        masks.append(options["reset_mask"].tolist())
        return reset(seed=seed, options=options)

    envs.reset = recording
    runner = EpisodeRunner(envs, policy, seed=0)
    weak = dataclasses.replace(default_curves(), k_rz=Power(a=0.0, b=1.0))
    rows: dict[EpisodeSpec, dict] = {}

    def done(spec: EpisodeSpec, row: dict) -> None:
        rows[spec] = row
        if spec == long:  # queued after the short episode's slot fell idle
            runner.submit(specs[2], functools.partial(done, specs[2]), {"curves": weak})
            runner.submit(specs[3], functools.partial(done, specs[3]))

    runner.submit(short, functools.partial(done, short))
    runner.submit(long, functools.partial(done, long))
    runner.run()
    assert masks == [[True, True], [True, True]]  # both slots refilled at once
    assert runner.episodes == 4 and set(rows) == set(specs)
    for spec in specs:
        options = {"curves": weak} if spec == specs[2] else {}
        alone_env = gym.make("FollowEnv/PersonFollow-v0", **(
            {"curves": weak.to_dict()} if options else {}))
        alone_policy = ConstantPolicy(alone_env.unwrapped.template.to_vector(
            alone_env.unwrapped.active_curves))
        assert rows[spec] == run_episode(alone_env, alone_policy, spec,
                                         seed=env_seed(spec, 0))
    # the held curves changed that episode (the option did reach it)
    assert rows[specs[2]] != run_episode(env, policy, specs[2], seed=env_seed(specs[2], 0))


def test_episode_spec_scenario_is_the_one_its_options_play() -> None:
    env = gym.make("FollowEnv/PersonFollow-v0")
    for spec in episode_specs("validation", ["u_trap", "crowd"], 2):
        env.reset(seed=0, options=spec.options())
        assert env.unwrapped.scenario == spec.scenario()


def test_episode_runner_builds_each_scenario_once(monkeypatch) -> None:
    """Episodes of a spec played again (a race's common episodes) reuse the scenario built
    the first time, and play what the single env plays; the runner keeps at most
    ``SCENARIOS_KEPT`` scenarios, dropping the least recently played."""
    built: list[EpisodeSpec] = []
    original = EpisodeSpec.scenario

    def counting(self: EpisodeSpec):
        built.append(self)
        return original(self)

    monkeypatch.setattr(EpisodeSpec, "scenario", counting)
    a, b = episode_specs("validation", ["pillars"], 2)
    env = gym.make("FollowEnv/PersonFollow-v0")
    policy = ConstantPolicy(env.unwrapped.template.to_vector(env.unwrapped.active_curves))
    envs = make_native("FollowEnv/PersonFollow-v0", 2, autoreset_mode="Disabled")
    runner = EpisodeRunner(envs, policy, seed=3)
    rows: list[tuple[EpisodeSpec, dict]] = []
    for spec in (a, b, a, a):
        runner.submit(spec, lambda row, spec=spec: rows.append((spec, row)))
    runner.run()
    assert built == [a, b]
    assert len(rows) == 4
    for spec, row in rows:
        assert row == run_episode(env, policy, spec, seed=env_seed(spec, 3))

    bounded = EpisodeRunner(envs, policy, seed=3)
    bounded.SCENARIOS_KEPT = 1  # this runner's bound
    built.clear()
    for spec in (a, b, a):
        bounded.submit(spec, lambda row: None)
    bounded.run()
    assert built == [a, b, a]  # b's scenario pushed a's out
    assert list(bounded.scenarios) == [a]
