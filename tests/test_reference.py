"""The reference driver (``driver: reference``): the privileged follower behind each family's
ceiling in ``follow-eval``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import follow_env  # noqa: F401  (registers the ids)
from follow_env.baselines import make_controller
from follow_env.config import ConfigError
from follow_env.envs.config import EnvConfig
from follow_env.envs.reference import _Trail
from follow_env.scenarios import Pedestrian, PersonSpec, Scenario, WallObstacle


def test_trail_progress_and_points_by_hand():
    trail = _Trail((0.0, 0.0), (2.0, 0.0))
    for x in (2.5, 3.0):
        trail.record((x, 0.0), 0.05)
    trail.record((3.0, 1.0), 0.05)  # a corner: the trail turns left at (3, 0)
    assert trail.arcs == [0.0, 2.0, 2.5, 3.0, 4.0]
    assert trail.point(3.5) == (3.0, 0.5)
    assert trail.point(10.0) == (3.0, 1.0)  # clamped to the end
    assert trail.progress(1.0, 0.3) == pytest.approx(1.0)  # nearest point (1, 0)
    assert trail.progress(0.2, 0.0) == pytest.approx(1.0)  # never backward
    assert trail.progress(3.2, 0.4) == pytest.approx(3.4)  # on the last leg


def _play_as(spec: str, scenario: Scenario, **env) -> dict:
    """``episode_metrics`` of controller ``spec`` on ``scenario`` (env seed 0)."""
    ctrl = make_controller(spec)
    one = ctrl.make_env(env_kwargs=env)
    try:
        policy = ctrl.policy(one)
        obs, _ = one.reset(seed=0, options={"scenario": scenario})
        while True:
            action, _ = policy.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = one.step(action)
            if terminated or truncated:
                return info["episode_metrics"]
    finally:
        one.close()


L_WALK = PersonSpec(waypoints=((2.0, 0.0), (7.0, 0.0), (7.0, 5.0)), speed=0.9)
L_WALLS = (WallObstacle(start=(-1.0, 0.7), end=(6.3, 0.7), thickness=0.1),  # inside the bend
           WallObstacle(start=(6.3, 0.7), end=(6.3, 6.0), thickness=0.1),
           WallObstacle(start=(-1.0, -0.7), end=(7.7, -0.7), thickness=0.1),  # outside
           WallObstacle(start=(7.7, -0.7), end=(7.7, 6.0), thickness=0.1))
L_BEND = Scenario(name="l_bend", duration=15.0, person=L_WALK, obstacles=L_WALLS)
"""An L-shaped corridor 1.4 m wide turning left: following the person straight (``p2 = 0``)
cuts the corner into the inner wall."""


def test_the_bend_defeats_a_follower_that_cuts_corners():
    assert _play_as("follow-only", L_BEND)["failure"] == "hit_static"


@pytest.mark.parametrize("preset", ["diff_yaw_head", "omni_fixed_head"])
def test_reference_follows_round_a_walled_bend_without_contact(preset):
    """The reference retraces the person round the bend, on both kinds of base."""
    row = _play_as("reference", L_BEND, preset=preset)
    assert row["failure"] == "none" and row["success"] == 1.0
    assert row["collisions"] == 0.0
    assert row["tracking_error_m"] < 0.8


def test_reference_waits_for_a_pedestrian_crossing_its_lane():
    """A slow scripted pedestrian (it does not step aside) crosses the person's path just
    after the person, between the person and the robot: the follower that drives on hits it,
    the reference stops short of it and goes on when it has passed."""
    crossing = Pedestrian(waypoints=((4.0, -1.0), (4.0, 2.5)), speed=0.3, radius=0.25,
                          delay=2.0)
    scene = Scenario(name="lane", duration=12.0, pedestrians=(crossing,),
                     person=PersonSpec(waypoints=((2.0, 0.0), (10.0, 0.0)), speed=0.8))
    scripted = {"world": {"pedestrians": {"model": "scripted"}}}
    assert _play_as("follow-only", scene, **scripted)["collisions"] > 0
    row = _play_as("reference", scene, **scripted)
    assert row["collisions"] == 0.0
    assert row["failure"] in ("none", "lost_occluded")  # the pedestrian may hide the person


def test_bad_reference_settings_name_the_field():
    with pytest.raises(ConfigError, match=r"^reference\.gian: unknown gain; choose from"):
        make_controller("reference:gian=2")
    with pytest.raises(ConfigError, match=r"^gain: must be > 0"):
        make_controller("reference:gain=-1")
    with pytest.raises(ConfigError, match=r"^driver: unknown value 'ppo'; choose from"):
        EnvConfig(driver="ppo")


def test_the_reference_ignores_the_action():
    """The curves in the action change nothing of the robot's motion when the reference
    drives: the same episode with two different actions gives the same poses."""
    env = gym.make("FollowEnv/PersonFollow-v0", driver="reference", scenario="pillars")
    poses = {}
    for scale in (-1.0, 1.0):
        env.reset(seed=3)
        track = []
        for _ in range(60):
            *_, info = env.step(np.full(env.action_space.shape, scale, dtype=np.float32))
            track.append(info["robot_pose"])
        poses[scale] = np.array(track)
    env.close()
    np.testing.assert_array_equal(poses[-1.0], poses[1.0])
