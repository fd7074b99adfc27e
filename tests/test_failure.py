"""Failure causes (docs/design.md §7, ``follow_env.failure``): the classifier on hand-built logs,
then every cause produced by the real env on a scene built for it."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from conftest import family_scenario, play_template, random_drive

import follow_env  # noqa: F401  (registers the env ids)
from follow_env.controller import GainCurves, default_curves
from follow_env.controller.robot import HeadConfig, RobotConfig
from follow_env.failure import CAUSES, Contact, StuckRule, classify, failure_events
from follow_env.metrics import EpisodeBatchLog, EpisodeLog, episode_metrics
from follow_env.scenarios.spec import (
    CircleObstacle,
    Pedestrian,
    PersonSpec,
    Scenario,
    WallObstacle,
)
from follow_env.sensors.camera import Sight
from follow_env.world import WorldBatch, WorldConfig, physics
from follow_env.world.config import CollisionType

DT = 0.05


# ----------------------------------------------------------------- hand-built logs
def make_log(n: int, *, seen=True, reason=Sight.SEEN, robot=None, person=None,
             contact_at: int | None = None, kind: Contact = Contact.STATIC,
             toward: bool = False, collisions: int | None = None, terminated: bool = False,
             truncated: bool = True, fault: str | None = None) -> EpisodeLog:
    """``n`` steps; ``seen`` / ``reason`` a scalar or a per-step sequence; the robot at rest
    at the origin and the person 1.5 m ahead unless given as (n, 2) arrays."""
    log = EpisodeLog(dt=DT, Ds=1.2, allowed_gap=5.0, fault=fault)
    seen = np.broadcast_to(np.asarray(seen, dtype=bool), (n,))
    reason = np.broadcast_to(np.asarray(reason, dtype=int), (n,))
    robot = np.zeros((n, 2)) if robot is None else robot
    person = np.tile((1.5, 0.0), (n, 1)) if person is None else person
    for k in range(n):
        hit = k == contact_at
        log.record(robot[k], person[k], (0.0, 0.0), 1.0, bool(seen[k]), (0.0, 0.0), 0.0,
                   contact=kind if hit else Contact.NONE, contact_toward=hit and toward,
                   camera_reason=int(reason[k]))
    log.collisions = (contact_at is not None) if collisions is None else collisions
    log.terminated, log.truncated = terminated, truncated
    return log


def test_causes_are_the_table():
    assert CAUSES == ("none", "hit_static", "hit_pedestrian", "hit_by_pedestrian",
                      "hit_person", "lost_occluded", "lost_out_of_view", "lost_out_of_range",
                      "stuck", "sim_fault")


def test_success_is_none_and_metrics_carry_the_cause():
    log = make_log(40)
    metrics = episode_metrics(log)
    assert metrics["success"] == 1.0 and metrics["failure"] == "none"


@pytest.mark.parametrize(("kind", "toward", "cause"), [
    (Contact.STATIC, True, "hit_static"),
    (Contact.STATIC, False, "hit_static"),
    (Contact.PEDESTRIAN, True, "hit_pedestrian"),
    (Contact.PEDESTRIAN, False, "hit_by_pedestrian"),
    (Contact.PERSON, True, "hit_person"),
    (Contact.PERSON, False, "hit_person"),
])
def test_contact_causes(kind, toward, cause):
    log = make_log(30, contact_at=29, kind=kind, toward=toward, terminated=True)
    assert classify(log) == cause
    assert episode_metrics(log)["failure"] == cause


@pytest.mark.parametrize(("reason", "cause"), [
    (Sight.OCCLUDED, "lost_occluded"),
    (Sight.OUT_OF_VIEW, "lost_out_of_view"),
    (Sight.OUT_OF_RANGE, "lost_out_of_range"),
    (Sight.MISSED, "lost_out_of_view"),  # only detector misses (documented)
])
def test_lost_causes(reason, cause):
    log = make_log(120, seen=False, reason=reason, terminated=True)
    assert classify(log) == cause


def test_lost_cause_is_the_majority_of_the_gap_then_the_crossing_step():
    n = 101  # the gap crosses 5 s at its 101st step
    reason = np.full(n, Sight.OCCLUDED)
    reason[:40] = Sight.OUT_OF_VIEW
    assert classify(make_log(n, seen=False, reason=reason, terminated=True)) == "lost_occluded"
    reason[:60] = Sight.OUT_OF_VIEW
    assert classify(make_log(n, seen=False, reason=reason,
                             terminated=True)) == "lost_out_of_view"
    # a tie (50 / 50 and one detector miss): the reason at the crossing step decides
    reason = np.full(n, Sight.OUT_OF_RANGE)
    reason[:50] = Sight.OCCLUDED
    reason[50] = Sight.MISSED
    assert classify(make_log(n, seen=False, reason=reason,
                             terminated=True)) == "lost_out_of_range"
    # only the run that crossed the limit votes: an earlier short gap does not
    seen = np.ones(200, dtype=bool)
    seen[10:50] = False
    seen[60:170] = False
    reason = np.where(seen, Sight.SEEN, Sight.OCCLUDED)
    reason[10:50] = Sight.OUT_OF_RANGE
    assert classify(make_log(200, seen=seen, reason=reason, terminated=True)) == "lost_occluded"
    events = failure_events(make_log(200, seen=seen, reason=reason))
    assert events.lost == 60 + 100  # run of 101 steps = 5.05 s > 5 s


def walking_away(n: int, robot_speed: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * DT
    robot = np.column_stack((robot_speed * t, np.zeros(n)))
    person = np.column_stack((1.5 + 1.0 * t, np.zeros(n)))
    return robot, person


def test_stuck():
    n = 300
    robot, person = walking_away(n)
    seen = np.arange(n) < 130  # seen until 8 m, then lost out of range
    reason = np.where(seen, Sight.SEEN, Sight.OUT_OF_RANGE)
    log = make_log(n, seen=seen, reason=reason, robot=robot, person=person, terminated=True)
    assert classify(log) == "stuck"
    events = failure_events(log)
    assert events.stuck < events.lost
    # a longer T moves stuck after the lost crossing: then the gap decides
    assert classify(log, rule=StuckRule(stuck_time=12.0)) == "lost_out_of_range"
    # a robot that follows is not stuck
    robot, person = walking_away(n, robot_speed=0.9)
    assert failure_events(make_log(n, robot=robot, person=person)).stuck is None
    # a person never seen is a lost cause, not stuck
    robot, person = walking_away(n)
    log = make_log(n, seen=False, reason=Sight.OUT_OF_RANGE, robot=robot, person=person,
                   terminated=True)
    assert classify(log) == "lost_out_of_range"


def test_first_event_decides():
    # a contact after the gap crossed the limit: the gap decides
    log = make_log(110, seen=False, reason=Sight.OCCLUDED, contact_at=105,
                   kind=Contact.PERSON, terminated=True)
    assert classify(log) == "lost_occluded"
    # a contact first: the contact decides
    log = make_log(110, seen=False, reason=Sight.OCCLUDED, contact_at=50,
                   kind=Contact.PEDESTRIAN, terminated=True)
    assert classify(log) == "hit_by_pedestrian"


def test_sim_fault_wins_and_failures_without_an_event():
    log = make_log(30, contact_at=10, fault="t=0.5 s: robot state is not finite",
                   truncated=False)
    assert classify(log) == "sim_fault"
    assert episode_metrics(log)["failure"] == "sim_fault"
    assert episode_metrics(EpisodeLog(dt=DT, Ds=1.2, allowed_gap=5.0))["failure"] == "sim_fault"
    # cut short: neither terminated nor truncated, no event
    assert classify(make_log(30, truncated=False)) == "sim_fault"
    # terminated with no contact and no gap over the limit
    assert classify(make_log(30, terminated=True)) == "sim_fault"
    # a collision counted without a contact row: a static contact at the last step
    assert classify(make_log(30, collisions=1, terminated=True)) == "hit_static"


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="stuck_time"):
        StuckRule(stuck_time=0.0)
    with pytest.raises(ValueError, match="stuck_away"):
        StuckRule(stuck_away=math.nan)
    with pytest.raises(ValueError, match="stuck_progress"):
        StuckRule(stuck_progress="1")  # type: ignore[arg-type]
    log = make_log(20, terminated=True)
    log.camera_reason = log.camera_reason[:5]
    with pytest.raises(ValueError, match="camera_reason"):
        classify(log)


def test_batch_log_keeps_the_codes():
    log = EpisodeBatchLog(2, DT, 1.2, 5.0, capacity=2)
    zeros2, zeros = np.zeros((2, 2)), np.zeros(2)
    for k in range(5):
        contact = np.array([Contact.PEDESTRIAN if k == 3 else 0, 0])
        log.record(np.ones(2, dtype=bool), zeros2, zeros2 + 1.5, zeros2, zeros + 1.0,
                   np.array([True, False]), zeros2, zeros, contact, np.array([1.0, 0.0]),
                   np.array([Sight.SEEN, Sight.OCCLUDED]))
    first = log.episode(0, 1, True, False)
    assert first.contact.tolist() == [0, 0, 0, 2, 0]
    assert first.contact_toward.dtype == bool
    assert classify(first) == "hit_pedestrian"
    second = log.episode(1, 0, False, False, fault="boom")
    assert second.camera_reason.tolist() == [Sight.OCCLUDED] * 5
    assert episode_metrics(second)["failure"] == "sim_fault"


# --------------------------------------------------------------------- the world
def test_contacts_are_attributed_alike_on_both_physics_paths():
    """Random drives through the scenario families: the same contact list (kind, time,
    toward) on the compiled and the Python loop, mirrored into the batch's arrays."""
    indices = list(range(6))
    robot = RobotConfig(head=HeadConfig(dof=2))
    out = []
    for native in ([True, False] if physics.NATIVE else [False]):
        with physics.use_native(native):
            batch = WorldBatch(robot, WorldConfig(), len(indices))
            for i, j in enumerate(indices):
                batch.reset(i, family_scenario(j))
            own = [random_drive(j, 120) for j in indices]
            for k in range(120):
                batch.step(np.stack([w[k] for w, _ in own]), np.stack([h[k] for _, h in own]),
                           DT)
            contacts = [list(w.contacts) for w in batch.worlds]
            out.append((contacts, batch.first_contact, batch.last_contact))
            counts = batch.collisions + batch.person_collisions
            assert [len(c) for c in contacts] == counts.tolist()
            for i, c in enumerate(contacts):
                if c:
                    assert batch.first_contact[i].tolist() == [float(c[0][0]), c[0][1],
                                                                float(c[0][2])]
                    assert batch.last_contact[i, 0] == c[-1][0]
                else:
                    assert batch.first_contact[i, 0] == 0
    assert sum(len(c) for c in out[0][0]) > 0  # the drives do hit things
    kinds = {kind for c in out[0][0] for kind, _, _ in c}
    assert kinds <= {CollisionType.OBSTACLE, CollisionType.PEDESTRIAN, CollisionType.PERSON}
    if len(out) == 2:
        assert out[0][0] == out[1][0]
        np.testing.assert_array_equal(out[0][1], out[1][1])
        np.testing.assert_array_equal(out[0][2], out[1][2])


# ----------------------------------------------------------------------- the env
def person(waypoints, speed=1.0) -> PersonSpec:
    return PersonSpec(waypoints=waypoints, speed=speed)


SCRIPTED = {"pedestrians": {"model": "scripted"}}  # they walk their paths, blind to the robot
ZERO = {"curves": GainCurves.zeros(default_curves())}  # follow-only: no avoidance field

SCENES = {
    # zero curves: the robot follows straight into a pillar beside the person's line
    "hit_static": (Scenario(
        name="pillar", duration=20.0, person=person(((3.5, 0.0), (20.0, 0.0))),
        obstacles=(CircleObstacle(center=(2.0, 0.45), radius=0.3),)), ZERO),
    # the person walks fast into the robot
    "hit_person": (Scenario(name="walk_in", duration=20.0,
                            person=person(((3.0, 0.0), (-8.0, 0.0)), 1.5)), ZERO),
    # a pedestrian standing in the robot's path, the person beyond it
    "hit_pedestrian": (Scenario(
        name="standing", duration=20.0, person=person(((3.5, 0.6), (20.0, 0.6))),
        pedestrians=(Pedestrian(waypoints=((2.0, 0.0), (2.0, 0.01)), speed=0.01),)),
        ZERO | {"world": SCRIPTED}),
    # the robot waits at Ds from a standing person; a pedestrian walks into it from the side
    "hit_by_pedestrian": (Scenario(
        name="crossing", duration=20.0, person=person(((1.3, 0.0), (1.3, 0.01)), 0.01),
        pedestrians=(Pedestrian(waypoints=((0.0, 4.0), (0.0, -4.0)), speed=1.0),)),
        ZERO | {"world": SCRIPTED}),
    # a wall between the robot and the person from the start
    "lost_occluded": (Scenario(
        name="wall", duration=20.0, person=person(((3.0, 0.0), (3.0, 0.5)), 0.1),
        obstacles=(WallObstacle(start=(1.5, -2.0), end=(1.5, 2.0), thickness=0.1),)), ZERO),
    # the person behind a robot with a fixed head
    "lost_out_of_view": (Scenario(name="behind", duration=20.0,
                                  person=person(((-2.0, 0.0), (-2.0, 0.5)), 0.1)), ZERO),
    # the person beyond the camera's 8 m, walking away
    "lost_out_of_range": (Scenario(name="far", duration=20.0,
                                   person=person(((9.0, 0.0), (20.0, 0.0)), 0.5)), ZERO),
    # a robot limited to 1 cm/s sees the person walk away
    "stuck": (Scenario(name="slow", duration=30.0, person=person(((2.0, 0.0), (30.0, 0.0)))),
              {"controller": {"motion": {"v_max": [0.01, 0.01, 0.5]}}}),
}


def play(scene: Scenario, kwargs: dict, options: dict | None = None) -> dict:
    return play_template(gym.make("FollowEnv/DiffFixedHead-v0", **kwargs), scene, options)


@pytest.mark.parametrize("cause", sorted(SCENES))
def test_each_cause_in_the_env(cause):
    scene, kwargs = SCENES[cause]
    info = play(scene, kwargs)
    assert info["episode_metrics"]["failure"] == cause
    assert info["is_success"] is False


class Broken:
    """A person walk that leaves the floor after 0.5 s (a non-finite point)."""

    def state(self, t):
        if t > 0.5:
            return np.array([math.nan, 0.0]), np.zeros(2)
        return np.array([2.0 + t, 0.0]), np.array([1.0, 0.0])


def test_sim_fault_in_the_env():
    scene, kwargs = SCENES["lost_out_of_range"]
    info = play(scene, kwargs, {"person_trajectory": Broken()})
    assert "sim_fault" in info
    assert info["episode_metrics"]["failure"] == "sim_fault"


def test_vector_env_reports_the_causes_of_its_slots():
    """Two slots on different scenes: each slot's cause is the single env's."""
    scenes = [SCENES["hit_static"][0], SCENES["lost_out_of_view"][0]]
    envs = gym.make_vec("FollowEnv/DiffFixedHead-v0", num_envs=2,
                        vectorization_mode="vector_entry_point", **ZERO)
    try:
        envs.reset(seed=0, options={"episodes": [{"scenario": s} for s in scenes]})
        action = np.tile(envs.unwrapped.episodes.template_action, (2, 1))
        causes: dict[int, str] = {}
        for _ in range(300):
            _, _, terminated, truncated, info = envs.step(action)
            for i in np.flatnonzero(terminated | truncated):
                causes.setdefault(int(i), info["episode_metrics"]["failure"][i])
            if len(causes) == 2:
                break
    finally:
        envs.close()
    assert causes == {0: "hit_static", 1: "lost_out_of_view"}


# ------------------------------------------------------------- follow-eval, follow-tune
def fake_rows(causes: list[str]) -> list[dict]:
    return [{"success": float(c == "none"), "collisions": float(c.startswith("hit")),
             "tracking_error_m": 0.1, "failure": c, "return": 0.0} for c in causes]


def test_follow_eval_failure_table_json_and_csv(tmp_path):
    import csv
    import json

    from follow_env.evaluation import EpisodeSpec
    from tuning.evaluate import EvalResult, write_csvs

    specs = [EpisodeSpec("open", 0, 0.5), EpisodeSpec("open", 1, 0.5),
             EpisodeSpec("pillars", 0, 0.5), EpisodeSpec("pillars", 1, 0.5)]
    result = EvalResult(controllers={"a": {}, "b": {}}, specs=specs,
                        rows={"a": fake_rows(["none", "stuck", "hit_static", "hit_static"]),
                              "b": fake_rows(["none", "none", "none", "lost_occluded"])})
    text = result.format()
    table = text[text.index("failure causes"):]
    assert text.index("success rate by scenario") < text.index("failure causes")
    assert "| a          | pillars  | 2        | 0 (0.00) | 2 (1.00)" in table
    header = table.splitlines()[2]
    assert [h.strip() for h in header.strip("|").split("|")] == [
        "controller", "scenario", "episodes", "none", "hit_static", "lost_occluded", "stuck"]
    data = json.loads(json.dumps(result.to_json()))
    overall = data["controllers"]["b"]["failures"]["overall"]
    assert overall["none"] == {"count": 3, "share": 0.75}
    assert overall["lost_occluded"]["count"] == 1 and overall["sim_fault"]["count"] == 0
    results_csv, episodes_csv = write_csvs(result, tmp_path)
    rows = list(csv.DictReader(results_csv.read_text().splitlines()))
    a_open = next(r for r in rows if r["controller"] == "a" and r["scenario"] == "open")
    assert a_open["failure_stuck"] == "1" and a_open["failure_stuck_share"] == "0.5"
    episodes = csv.DictReader(episodes_csv.read_text().splitlines())
    assert [r["failure"] for r in episodes][:2] == ["none", "stuck"]


def test_tuner_validation_counts_causes():
    from tuning.report import failure_counts, format_failures

    counts = failure_counts({"default": fake_rows(["none", "hit_person"]),
                             "tuned": fake_rows(["none", "none"])})
    assert counts["default"]["hit_person"] == 1 and counts["tuned"]["none"] == 2
    assert set(counts["tuned"]) == set(CAUSES)
    lines = format_failures(counts).splitlines()
    assert lines[0].split() == ["failure", "cause", "default", "tuned"]
    assert lines[1].split() == ["none", "1", "2"] and lines[2].split() == ["hit_person", "1", "0"]
    with pytest.raises(ValueError, match="failure"):
        failure_counts({"x": fake_rows(["unknown"])})
