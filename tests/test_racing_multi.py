"""Multi-objective racing (``tuning.racing.MultiObjectiveRacing``) and its re-scored front.

NSGA-II on the racing rungs: every trial plays the common episodes, each of (collision
rate, tracking error, RMS jerk) is its paired, family-balanced difference to the template,
and a trial goes on at a rung only if the template does not dominate it and it is among the
best ``1 / eta`` by non-dominated rank and crowding; a stopped trial completes with its
values at that rung, so it fills NSGA-II's generation, and the parents are chosen by the
rung reached first. Fast tests pin the rule on hand-built points, the objectives on episode
rows whose metrics are known and NSGA-II's generations on a race with fake play; the
``slow`` ones run tiny real studies (the front re-scored on the fresh batch, a resume after
SIGKILL, two workers on a journal file).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import optuna
import pytest
from conftest import requeued_of_dead_workers, sigkill_mid_trial
from optuna.trial import TrialState

from follow_env.controller.curves import default_curves
from follow_env.evaluation import env_seed
from tuning import racing
from tuning.objective import MULTI_OBJECTIVES, ScoreConfig
from tuning.racing import (
    MultiObjectiveRacing,
    crowding_distances,
    dominates,
    nondominated_ranks,
    nsga2_order,
    paired_objectives,
    promoted,
    rung_specs,
)
from tuning.search_space import Proposal, preset_space
from tuning.storage import make_storage
from tuning.tune import config_from_mapping, main
from tuning.workers import run_worker

REPO = Path(__file__).resolve().parents[1]
optuna.logging.set_verbosity(optuna.logging.WARNING)
ACTIVE = ("k_x", "k_rz")
WEIGHTS = ScoreConfig()
ENV = "FollowEnv/PersonFollow-v0"


# ------------------------------------------------------------ the rule, by hand
def test_dominance_ranks_and_crowding_by_hand() -> None:
    assert dominates((0, 0, 0), (0, 1, 0)) and not dominates((0, 1, 0), (0, 0, 0))
    assert not dominates((0, 0, 0), (0, 0, 0))        # equal: neither dominates
    assert not dominates((0, -1, 1), (0, 0, 0))       # a trade-off
    points = [(0, 0, 0), (0, -1, 1), (1, 1, 1), (0, 1, 0), (2, 2, 2)]
    # (0,0,0) and (0,-1,1) are not dominated; (0,1,0) only by (0,0,0); (1,1,1) by
    # (0,1,0) too; (2,2,2) by all of them
    assert nondominated_ranks(points).tolist() == [0, 0, 2, 1, 3]
    # four points on one front: the ends of each objective are infinitely far, the inner
    # ones get the gap between their neighbours over the range, summed over objectives
    front = [(0.0, 0.0), (1.0, -1.0), (3.0, -2.0), (4.0, -4.0)]
    d = crowding_distances(front)
    assert np.isinf(d[0]) and np.isinf(d[3])
    assert d[1] == pytest.approx((3 - 0) / 4 + (0 - -2) / 4)
    assert d[2] == pytest.approx((4 - 1) / 4 + (-1 - -4) / 4)
    # tied values share their neighbours: the order of the points does not matter
    tied = [(0.0, 1.0), (1.0, 0.5), (1.0, 0.5), (2.0, 0.0)]
    assert crowding_distances(tied).tolist() == crowding_distances(tied[::-1])[::-1].tolist()
    # (rank, -crowding): the ends of the rank-0 front first; a lone point has no spread
    assert nsga2_order(points) == [(0, -math.inf), (0, -math.inf), (2, -0.0), (1, -0.0),
                                   (3, -0.0)]


def test_promotion_rule_on_hand_built_trials() -> None:
    """Points of five trials at one rung (collision, tracking, jerk differences to the
    template, which is at 0): T1 (0.5, -0.4, 0.8) and T3 (0, -0.1, -0.4) are non-dominated,
    T3 dominates the template, T2 (0, 0.5, 2) is dominated by the template, T4 (0.5, -0.4,
    2.8) by T1 only."""
    t1, t2, t3, t4 = (0.5, -0.4, 0.8), (0.0, 0.5, 2.0), (0.0, -0.1, -0.4), (0.5, -0.4, 2.8)
    # dominated by the template: stops, whatever the rank (keep everything)
    assert promoted(t2, [], keep=1.0) == (False, 2)
    # ... unless racing.min_difference is null: by rank only
    assert promoted(t2, [], keep=1.0, stop_dominated=False) == (True, 2)
    # n = 5 (T1, T2, T3, T4 and the template), keep 1/2: ceil(2.5) = 3 go on. Ranks: T1, T3
    # 0; the template and T4 1 (both ends of that front: crowding inf, a tie); T2 2
    assert promoted(t3, [t1, t2, t4], keep=0.5) == (True, 5)
    assert promoted(t4, [t1, t2, t3], keep=0.5) == (True, 5)  # ties with the template: on
    assert promoted(t2, [t1, t3, t4], keep=0.5, stop_dominated=False) == (False, 5)
    # without T2: n = 4, 2 go on: T1 and T3 (rank 0), T4 (rank 1) stops
    assert promoted(t4, [t1, t3], keep=0.5) == (False, 4)
    assert promoted(t1, [t3, t4], keep=0.5) == (True, 4)
    # the template's own trial does not compete with the template point a second time
    assert promoted((0.0, 0.0, 0.0), [t3], keep=0.5, template=False) == (False, 2)
    assert promoted((0.0, 0.0, 0.0), [t1], keep=0.5, template=False) == (True, 2)
    # within a front the crowding distance decides: of five trade-off points plus the
    # template (n = 6, keep 1/3: 2 go on) the two ends go on, the crowded middle stops
    line = [(0.0, -0.1 * i, 0.1 * i - 0.05) for i in range(1, 6)]
    assert nondominated_ranks([*line, (0.0, 0.0, 0.0)]).tolist() == [0] * 6
    goes = [promoted(p, [q for q in line if q != p], keep=1 / 3)[0] for p in line]
    assert goes == [False, False, False, False, True]  # the template holds the other end
    # a trial with an undefined objective stops
    assert not promoted((math.nan, 0.0, 0.0), [], keep=1.0)[0]


def test_paired_objectives_are_family_balanced_by_hand() -> None:
    """pillars: three episodes, open: one; the tracking differences +0.1, -0.2, +0.4 (mean
    +0.1) and -0.3: the family-balanced value is (0.1 - 0.3) / 2 = -0.1, the pooled mean 0."""
    families = ["pillars", "pillars", "pillars", "open"]
    template = {"collision_rate": [0, 1, 0, 0], "tracking_error_m": [0.5] * 4,
                "rms_jerk": [10.0, 10.0, math.nan, 10.0]}
    trial = {"collision_rate": [1, 1, 0, 0], "tracking_error_m": [0.6, 0.3, 0.9, 0.2],
             "rms_jerk": [11.0, 12.0, 9.0, 10.0]}
    values, by = paired_objectives(trial, template, families, WEIGHTS)
    assert by["tracking_error_m"] == pytest.approx({"pillars": 0.1, "open": -0.3})
    assert values[1] == pytest.approx(-0.1)
    assert values[0] == pytest.approx((1 / 3 + 0) / 2)
    # the episode whose template jerk is missing is left out of that objective only
    assert by["rms_jerk"] == pytest.approx({"pillars": 1.5, "open": 0.0})
    assert values[2] == pytest.approx(0.75)
    # cvar: the worst (largest) families of a minimised objective
    worst = ScoreConfig(aggregate="cvar", cvar_alpha=0.5)
    assert paired_objectives(trial, template, families, worst)[0] == pytest.approx(
        (1 / 3, 0.1, 1.5))
    # the template against itself: 0 on every objective
    assert paired_objectives(template, template, families, WEIGHTS)[0] == (0.0, 0.0, 0.0)


# --------------------------------------------------------- a race with fake play
class FakePlay:
    """Episode rows whose metrics depend on the trial's ``k_x`` (x) and ``k_rz.a`` (a):
    tracking ``|x - 0.5|`` [m], jerk ``10 + 4 |x| + 10 |a - 0.3|`` [m/s^3], a collision in
    every ``pillars`` episode when ``x > 0.25``; counts the calls and the episodes."""

    def __init__(self) -> None:
        self.calls: list[tuple[tuple[float, float], list]] = []

    def __call__(self, env_id, env_kwargs, proposal, space, specs, seed):
        x, a = float(proposal.curves.k_x.value), float(proposal.curves.k_rz.a)
        self.calls.append(((x, a), [[s.family, s.seed, env_seed(s, seed)] for s in specs]))
        hit = x > 0.25
        return [{"family": s.family, "seed": s.seed, "success": 0.0 if hit else 1.0,
                 "collisions": float(hit and s.family == "pillars"),
                 "tracking_error_m": abs(x - 0.5),
                 "rms_jerk": 10.0 + 4.0 * abs(x) + 10.0 * abs(a - 0.3),
                 "min_clearance_m": 0.2, "seen_fraction": 1.0, "path_efficiency": 1.0,
                 "rms_accel": 0.5, "setpoint_jump": 0.1, "oscillation_per_m": 0.0,
                 "return": 0.0} for s in specs]


def _mo_race(monkeypatch, trials: list[tuple[float, float]], sampler=None
             ) -> tuple[optuna.Study, FakePlay]:
    fake = FakePlay()
    monkeypatch.setattr(racing, "play_proposal", fake)
    template = default_curves()  # k_x = -0.1, k_rz.a = 0.3
    space = preset_space(template, ACTIVE, "small")
    reference = Proposal(template, "patent")
    rungs = rung_specs("train", ["pillars", "open"], (1, 2, 4), None)
    study = optuna.create_study(directions=["minimize"] * 3, sampler=sampler)
    specs = [s for r in rungs for s in r]
    assert racing.ensure_template(study, ENV, {}, reference, space, specs, 0, WEIGHTS)
    warm = space.template_params()
    for x, a in trials:
        study.enqueue_trial(warm | {"k_x.value": x, "k_rz.a": a})
    objective = MultiObjectiveRacing(ENV, {}, reference, space, rungs, 0, WEIGHTS,
                                     racing.load_template(study), keep=0.5)
    run_worker(study, objective)
    return study, fake


def test_mo_race_common_episodes_paired_values_and_stops(monkeypatch) -> None:
    """T0 the template, T1 .. T4 as in the hand-built rule test (the same points)."""
    study, fake = _mo_race(monkeypatch, [(-0.1, 0.3), (0.3, 0.3), (-0.6, 0.3), (0.0, 0.3),
                                         (0.3, 0.5)])
    t = study.trials
    cache = study.user_attrs[racing.TEMPLATE_ATTR]
    # the template played once, on every racing episode; its own trial read the cache
    assert fake.calls[0][0] == pytest.approx((-0.1, 0.3)) and len(fake.calls[0][1]) == 8
    assert not [c for c in fake.calls[1:] if c[0] == pytest.approx((-0.1, 0.3))]
    assert cache["metrics"]["tracking_error_m"] == pytest.approx([0.6] * 8)
    # hand-checked objectives (every episode of a family alike, so every rung alike):
    # T1: collision pillars +1, open 0 -> 0.5; tracking 0.2 - 0.6; jerk 11.2 - 10.4
    assert t[0].values == [0.0, 0.0, 0.0] and t[0].user_attrs["is_template"]
    assert t[1].state == TrialState.COMPLETE
    assert t[1].values == pytest.approx([0.5, -0.4, 0.8])
    assert t[3].state == TrialState.COMPLETE
    assert t[3].values == pytest.approx([0.0, -0.1, -0.4])  # dominates the template
    # T2 (tracking 1.1 m, jerk 12.4): the template dominates it, stopped at rung 0; it
    # completes with its values there, the rung marked
    assert t[2].state == TrialState.COMPLETE
    assert t[2].user_attrs[racing.STOPPED_ATTR] == 2
    assert [r["episodes"] for r in t[2].user_attrs["race"]] == [2]
    stop = t[2].user_attrs["race"][0]
    assert stop["values"] == pytest.approx([0.0, 0.5, 2.0]) == t[2].values
    assert stop["goes_on"] is False and stop["dominated_by_template"] is True
    assert "dominated by the template" in t[2].user_attrs["race_stop"]
    # T4 (dominated by T1 only): a tie at rung 0 (3 of 5 go on), stopped at rung 1 (2 of 4)
    assert t[4].state == TrialState.COMPLETE and t[4].user_attrs[racing.STOPPED_ATTR] == 4
    assert t[4].values == pytest.approx(t[4].user_attrs["race"][-1]["values"])
    assert [(r["episodes"], r["goes_on"], r["competitors"]) for r in t[4].user_attrs["race"]
            ] == [(2, True, 5), (4, False, 4)]
    assert t[4].user_attrs["race"][1]["dominated_by_template"] is False
    assert [racing.played_every_rung(trial) for trial in t] == [True, True, False, True,
                                                                 False]
    # every trial played the same episodes and env seeds, rung by rung, as batches
    for trial in t:
        keys = trial.user_attrs[racing.EPISODES_ATTR]
        assert keys == cache["episodes"][:len(keys)]
        rows = trial.user_attrs["race"]
        assert [r["episodes"] for r in rows] == [2, 4, 8][:len(rows)]
        assert racing.reached(trial) == [r["episodes"] for r in rows]
    played = [keys for k, keys in fake.calls if k == pytest.approx((0.3, 0.3))]
    assert [len(p) for p in played] == [2, 2, 4]
    assert [e for p in played for e in p] == cache["episodes"]
    # the per-family means of each objective are kept per rung
    assert t[1].user_attrs["race"][-1]["families"]["collision_rate"] == {"pillars": 1.0,
                                                                          "open": 0.0}
    # the front of the race: T1 and T3 (the template trial is the reference, not a member)
    from tuning.report import race_front

    assert [tr.number for tr in race_front(study.trials)] == [3, 1]


def _trial(number: int, values, stopped_at: int | None = None,
           rungs: tuple[int, ...] = (2, 4, 8)) -> optuna.trial.FrozenTrial:
    """A complete raced trial with ``values`` at its last rung: ``stopped_at`` (episodes)
    or, if None, every rung of ``rungs``."""
    last = rungs[-1] if stopped_at is None else stopped_at
    race = [{"episodes": n, "values": list(values)} for n in rungs if n <= last]
    attrs = {"race": race} | ({} if stopped_at is None else {racing.STOPPED_ATTR: stopped_at})
    t = optuna.trial.create_trial(values=list(values), user_attrs=attrs)
    t.number = number
    return t


def test_front_holds_only_trials_that_played_every_rung() -> None:
    """A stopped trial is complete with better-looking values than every finished one (a
    lucky rung 0): it is never a front member, so never re-scored or shipped."""
    from tuning.report import candidates, race_front

    lucky = _trial(0, (-0.5, -0.5, -5.0), stopped_at=2)
    mid = _trial(1, (-0.1, -0.1, -1.0), stopped_at=4)
    a, b = _trial(2, (-0.05, 0.1, -0.2)), _trial(3, (0.0, -0.2, 0.3))
    dominated, worse = _trial(4, (0.0, 0.1, 0.3)), _trial(5, (0.1, 0.2, 0.1))  # by a; template
    trials = [lucky, mid, a, b, dominated, worse]
    assert [racing.played_every_rung(t) for t in trials] == [False, False, True, True, True,
                                                             True]
    assert [t.number for t in race_front(trials)] == [2, 3]

    class Study:
        def get_trials(self, deepcopy: bool = True) -> list:
            return trials

    assert [t.number for t in candidates(Study(), True, 3, racing=True)] == [2, 3]
    # the progress bar counts the same front, and the stopped trials as pruned
    from tuning.workers import best_so_far

    assert best_so_far(trials, multi_objective=True) == "2 on Pareto front"
    assert best_so_far([lucky, mid], multi_objective=True) == "-"


def test_race_elitism_orders_by_rung_reached_then_nsga2() -> None:
    """Parents: the trials that reached the last rung first (by rank, then crowding among
    themselves), then those stopped at the rung below, ...; a stopped trial's values never
    compete with those of a longer rung."""
    full = [_trial(0, (0.0, 0.0, 0.0)), _trial(1, (0.1, 0.1, 0.1)),   # 1: dominated by 0
            _trial(2, (-0.1, 0.2, 0.0))]
    at4 = [_trial(3, (-0.5, -0.5, -5.0), stopped_at=4), _trial(4, (0.3, 0.3, 3.0),
                                                               stopped_at=4)]
    at2 = [_trial(5, (-1.0, -1.0, -9.0), stopped_at=2)]
    pool = [*at2, *at4, *full]
    elite = racing.RaceElitism(4)
    assert [t.number for t in elite(None, pool)] == [0, 2, 1, 3]
    assert [t.number for t in racing.RaceElitism(2)(None, pool)] == [0, 2]
    assert [t.number for t in racing.RaceElitism(10)(None, pool)] == [0, 2, 1, 3, 4, 5]
    assert [t.number for t in elite(None, [*pool, full[0]])] == [0, 2, 1, 3]  # no twice


def test_nsga2_forms_generations_from_raced_trials(monkeypatch) -> None:
    """With population 2, every finished trial -- stopped or not -- fills its generation:
    trial n (one worker) is of generation n // 2; the parents of every generation are the
    trials that reached the highest rung first (RaceElitism, as follow-tune builds it), and
    stopped trials become parents too."""
    from tuning.tune import sampler_of
    from tuning.workers import top_up

    cfg = config_from_mapping({"multi_objective": True, "families": ["pillars", "open"],
                               "episodes": 4, "sampler_options": {"population_size": 2}})
    sampler = sampler_of(cfg, 3)
    assert isinstance(sampler, racing.RaceNSGAIISampler)
    assert isinstance(sampler._elite_population_selection_strategy, racing.RaceElitism)
    study, _ = _mo_race(monkeypatch, [], sampler=sampler)
    top_up(study, 14)
    space = preset_space(default_curves(), ACTIVE, "small")
    objective = MultiObjectiveRacing(ENV, {}, Proposal(default_curves(), "patent"), space,
                                     rung_specs("train", ["pillars", "open"], (1, 2, 4), None),
                                     0, WEIGHTS, racing.load_template(study), keep=0.5)
    run_worker(study, objective)
    trials = study.trials
    assert len(trials) == 14 and all(t.state == TrialState.COMPLETE for t in trials)
    stopped = [t for t in trials if not racing.played_every_rung(t)]
    assert stopped and all(t.values == pytest.approx(t.user_attrs["race"][-1]["values"])
                           and t.user_attrs[racing.STOPPED_ATTR] == racing.reached(t)[-1] < 8
                           for t in stopped)
    key = sampler._get_generation_key()
    assert [t.system_attrs[key] for t in trials] == [n // 2 for n in range(14)]
    # the parents NSGA-II cached for generations 1 .. 6 (study system attributes)
    prefix = sampler._get_parent_cache_key_prefix()
    attrs = study._storage.get_study_system_attrs(study._study_id)
    by_id = {t._trial_id: t for t in trials}
    parents = {int(k[len(prefix):]): [by_id[i] for i in ids]
               for k, ids in attrs.items() if k.startswith(prefix)}
    assert sorted(parents) == list(range(1, 7))
    for g, chosen in parents.items():
        assert len(chosen) == 2
        pool = [t for t in trials if t.system_attrs[key] == g - 1] + parents.get(g - 1, [])
        left = [t for t in pool if t.number not in {c.number for c in chosen}]
        # nobody left out went further in the race than a parent
        assert max((racing.reached(t)[-1] for t in left), default=0) <= min(
            racing.reached(t)[-1] for t in chosen)
    assert {t.number for g in parents for t in parents[g]} & {t.number for t in stopped}
    # generations 1 on are children: most of their parameters are a parent's value
    # (uniform crossover, mutation about one parameter in three); a random draw never is
    inherited = [any(v == q.params[name] for q in parents[t.system_attrs[key]])
                 for t in trials[2:] for name, v in t.params.items()]
    assert np.mean(inherited) > 0.5


def _conditional(trial: optuna.trial.Trial) -> tuple[float, float]:
    """A curve of family ``power`` (a, b) or ``constant`` (value) and two parameters every
    trial has, as the medium space."""
    d0, w = trial.suggest_float("d0", 0.6, 1.2), trial.suggest_float("w", 0.05, 0.4)
    family = trial.suggest_categorical("k.family", ["power", "constant"])
    if family == "power":
        a, b = trial.suggest_float("k.a", 0.0, 1.0), trial.suggest_float("k.b", 1.0, 4.0)
        return a + 0.1 * b + w, (1.0 - a) + 0.1 * b + abs(d0 - 0.8)
    v = trial.suggest_float("k.value", 0.0, 1.0)
    return v + 0.5 + w, 1.5 - v + abs(d0 - 0.8)


@pytest.mark.parametrize("cls", [optuna.samplers.NSGAIISampler, racing.RaceNSGAIISampler])
def test_children_inherit_a_curve_family_parameters(cls) -> None:
    """Optuna's NSGA-II crosses over only the parameters every complete trial has, so a
    family's own parameters are drawn at random in every generation; RaceNSGAIISampler
    copies them from a parent, a curve's (a, b) from one parent."""
    sampler = cls(population_size=6, seed=5)
    study = optuna.create_study(directions=["minimize"] * 2, sampler=sampler)
    study.optimize(_conditional, n_trials=60)
    key = sampler._get_generation_key()
    prefix = sampler._get_parent_cache_key_prefix()
    attrs = study._storage.get_study_system_attrs(study._study_id)
    by_id = {t._trial_id: t for t in study.trials}
    parents = {int(k[len(prefix):]): [by_id[i] for i in ids]
               for k, ids in attrs.items() if k.startswith(prefix)}
    copied, together = [], []
    for t in study.trials:
        mine = parents.get(t.system_attrs[key], [])
        names = [n for n in t.params if n.startswith("k.") and n != "k.family"]
        if not mine or not names:
            continue
        donors = [{q.number for q in mine if q.params.get(n) == t.params[n]} for n in names]
        copied += [bool(d) for d in donors]
        if len(names) == 2 and all(donors):
            together.append(bool(donors[0] & donors[1]))
    assert len(parents) >= 5 and len(copied) > 40
    if cls is optuna.samplers.NSGAIISampler:
        assert not any(copied)  # a random float never repeats a parent's
    else:
        assert np.mean(copied) > 0.6 and together and all(together)


def test_mo_config_races_and_refuses_a_margin() -> None:
    from follow_env.config import ConfigError

    cfg = config_from_mapping({"multi_objective": True})
    assert cfg.racing_active and cfg.rungs == (1, 2, 4, 8) and cfg.pruner_name == "none"
    assert "rungs" in cfg.batch_description()
    assert config_from_mapping({"multi_objective": True,
                                "racing": {"min_difference": None}}).racing_active
    with pytest.raises(ConfigError, match=r"racing\.min_difference: multi-objective racing"):
        config_from_mapping({"multi_objective": True, "racing": {"min_difference": 0.01}})
    assert not config_from_mapping({"multi_objective": True,
                                    "racing": {"enabled": False}}).racing_active


# ----------------------------------------------------------------- end to end
TINY = ["--families", "pillars", "open", "--episodes", "2", "--multi-objective",
        "--space", "small", "--validation-episodes", "0", "--test-episodes", "0",
        "--no-progress", "--workers", "1", "--set", "sampler_options.population_size=2"]


def _load(storage: str, name: str) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=make_storage(storage, repair=False))


def _finished(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return [t for t in study.get_trials() if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]


def _assert_common_episodes(study: optuna.Study) -> None:
    cache = study.user_attrs[racing.TEMPLATE_ATTR]
    assert [e[0] for e in cache["episodes"]] == ["pillars", "open"] * 2  # rungs of 1, 2
    for t in _finished(study):
        keys = t.user_attrs[racing.EPISODES_ATTR]
        assert keys == cache["episodes"][:len(keys)]
        assert racing.reached(t) in ([2], [2, 4])
        assert t.state == TrialState.COMPLETE and t.values  # stopped ones too
        assert racing.played_every_rung(t) == (racing.reached(t) == [2, 4])
        assert t.user_attrs.get(racing.STOPPED_ATTR) == (None if racing.played_every_rung(t)
                                                         else 2)


@pytest.mark.slow
def test_mo_study_rescores_the_front_on_the_fresh_batch(tmp_path: Path, template_plays,
                                                       capsys) -> None:
    calls = template_plays
    out = tmp_path / "out"
    # one trial at a time: the generations below are those of one sequential worker (with
    # trials raced in one batch they fill as with several workers)
    argv = ["--out", str(out), "--trials", "6", *TINY, "--set", "selection.episodes=2",
            "--set", "racing.concurrent=1"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert len(calls) == 1
    study = _load(f"sqlite:///{out}/study.db", "follow-tune")
    _assert_common_episodes(study)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["racing"]["steps"] == [2, 4] and summary["racing"]["reached"][0] == 6
    from tuning.report import race_front

    front = race_front(study.trials)
    assert front  # seed 0, one worker (the template trial is the reference, not a member)
    # only trials that played every rung are members, re-scored and shippable
    assert summary["played_every_rung"] == summary["racing"]["reached"][-1]
    assert all(racing.played_every_rung(study.trials[m["number"]])
               for m in summary["pareto_front"])
    assert racing.played_every_rung(study.trials[summary["best_trial"]["number"]])
    # every sampled trial filled its NSGA-II generation (population 2, one worker; trial 0,
    # the template's warm start, has every parameter fixed: no sampling, no generation)
    assert summary["nsga2"]["complete_per_generation"] == [2, 2, 1]
    assert len(summary["nsga2"]["parents"]) == 2
    assert [m["number"] for m in summary["pareto_front"]] == [t.number for t in front]
    assert {r["trial"] for r in summary["selection"]} == {t.number for t in front}
    for member, record in zip(summary["pareto_front"], summary["selection"]):
        assert member["values"] == pytest.approx(study.trials[member["number"]].values)
        assert member["rescored"]["fresh"] == record["fresh"]
        for name in MULTI_OBJECTIVES:
            d = member["rescored"]["paired"][name]
            assert d["n"] == 4 and d["low"] <= d["mean"] <= d["high"]
            assert member["rescored"]["beats_template"][name] == (d["high"] < 0 and (
                d["p_value"] is None or d["p_value"] < 0.05))
            # 2 episodes per family: the pooled paired mean is the family-balanced value
            assert d["mean"] == pytest.approx(member["rescored"]["fresh"][
                MULTI_OBJECTIVES.index(name)])
        assert member["rescored"]["paired"]["collision_rate"]["p_value"] is not None
    assert "Pareto front: " in text and "fresh training episodes" in text
    assert summary["guard"]["episodes"] == 4
    if not summary["guard"]["ships"]:
        assert "best_curves.yaml holds the template curves" in text
    # a resumed study (a larger budget) keeps racing on the cached episodes
    i = argv.index("--trials")
    assert main([*argv[:i + 1], "7", *argv[i + 2:]]) == 0
    assert len(calls) == 1
    again = _load(f"sqlite:///{out}/study.db", "follow-tune")
    assert again.user_attrs[racing.TEMPLATE_ATTR] == study.user_attrs[racing.TEMPLATE_ATTR]
    assert len(_finished(again)) == 7
    _assert_common_episodes(again)


@pytest.mark.slow
def test_mo_race_resumes_after_sigkill(tmp_path: Path, monkeypatch, capsys) -> None:
    storage = f"journal:{tmp_path}/study.journal"
    argv = ["--out", str(tmp_path / "out"), "--trials", "5", "--storage", storage,
            "--study-name", "mo-fault", *TINY, "--set", "plots=false",
            "--set", "selection.episodes=0"]
    victim, _ = sigkill_mid_trial(argv, storage, "mo-fault", REPO)
    killed = _load(storage, "mo-fault")
    cache = killed.user_attrs[racing.TEMPLATE_ATTR]
    before = {t.number: (t.state, t.values, t.user_attrs["race"]) for t in _finished(killed)}

    def no_replay(*args, **kwargs):
        raise AssertionError("the template was played again on resume")

    monkeypatch.setattr(racing, "compute_template", no_replay)
    capsys.readouterr()
    assert main(argv) == 0
    assert victim.number in requeued_of_dead_workers(capsys.readouterr().err)
    study = _load(storage, "mo-fault")
    assert study.user_attrs[racing.TEMPLATE_ATTR] == cache
    assert study.trials[victim.number].state == TrialState.FAIL
    retry = [t for t in study.trials if t.system_attrs.get("failed_trial") == victim.number]
    assert len(retry) == 1 and retry[0].state in (TrialState.COMPLETE, TrialState.PRUNED)
    # the trials finished before the kill are unchanged; every trial on the cached episodes
    assert {n: (study.trials[n].state, study.trials[n].values, study.trials[n].user_attrs[
        "race"]) for n in before} == before
    assert len(_finished(study)) == 5
    _assert_common_episodes(study)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["racing"]["reached"][0] == 5


@pytest.mark.slow
def test_mo_race_two_workers_on_a_journal_file(tmp_path: Path, capsys) -> None:
    """Two workers share a multi-objective race, each one trial at a time (with several in
    flight the first worker up could claim all six before the other starts)."""
    storage = f"journal:{tmp_path}/study.journal"
    argv = ["--out", str(tmp_path / "out"), "--trials", "6", "--storage", storage,
            "--study-name", "mo-2", *TINY, "--workers", "2", "--set", "plots=false",
            "--set", "selection.episodes=0", "--set", "racing.concurrent=1"]
    assert main(argv) == 0
    assert "2 workers" in capsys.readouterr().out
    study = _load(storage, "mo-2")
    assert len(_finished(study)) == 6
    assert not [t for t in study.trials if t.state == TrialState.FAIL]
    assert len({t.user_attrs["worker"]["pid"] for t in _finished(study)}) == 2
    _assert_common_episodes(study)
    # every decision was taken against the points the other trials had at that rung
    for t in _finished(study):
        for rung in t.user_attrs["race"][:-1]:
            assert 1 <= rung["competitors"] <= 7
