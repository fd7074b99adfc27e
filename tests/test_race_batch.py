"""Racing several trials at once (``tuning.workers.RaceBatch``, ``racing.concurrent``).

The trials in flight share one vector env: every episode carries its trial's curves and form
as reset options. The proofs: a trial's values at every rung are exactly those it gets raced
alone (curves of different families, ``d0`` and forms in one batch), the in-flight trials'
episodes really share one env, a trial whose race raises fails alone, and an interrupt fails
and re-queues every trial in flight.
"""

from __future__ import annotations

import optuna
import pytest
from optuna.trial import TrialState

import follow_env.evaluation as evaluation
import tuning.objective as objective_module
from follow_env.controller.curves import default_curves
from tuning import racing
from tuning.objective import ScoreConfig
from tuning.racing import RacingConfig, RacingObjective, RacingPruner, rung_specs
from tuning.search_space import Proposal, preset_space
from tuning.workers import run_worker

optuna.logging.set_verbosity(optuna.logging.WARNING)
ENV_ID = "FollowEnv/PersonFollow-v0"
WEIGHTS = ScoreConfig()
FAMILIES = ["open", "pillars"]
# Trials of the large space: other families, d0, taper and form than the template's
TRIALS = [
    {"k_x.family": "constant", "k_x.value": -0.1, "k_rz.family": "power", "k_rz.a": 0.3,
     "k_rz.b": 2.5, "d0": 0.8, "vanish_width": 0.2, "form": "directional"},
    {"k_x.family": "power", "k_x.a": -0.5, "k_x.b": 1.5, "k_rz.family": "constant",
     "k_rz.value": 0.2, "d0": 1.1, "vanish_width": 0.3, "form": "patent"},
    {"k_x.family": "constant", "k_x.value": 0.3, "k_rz.family": "piecewise_linear",
     "k_rz.values[0]": 1.5, "k_rz.values[1]": 1.0, "k_rz.values[2]": 0.5,
     "k_rz.values[3]": 0.1, "d0": 0.7, "vanish_width": 0.1, "form": "patent"},
    {"k_x.family": "constant", "k_x.value": -0.4, "k_rz.family": "power", "k_rz.a": 1.2,
     "k_rz.b": 1.0, "d0": 0.9, "vanish_width": 0.25, "form": "directional"},
]


def _space():
    return preset_space(default_curves(), ("k_x", "k_rz"), "large", knots=4)


def _study(trials: list[dict]) -> tuple[optuna.Study, RacingObjective]:
    """A study of ``trials`` (fixed parameters) on rungs of 1 and 2 episodes per family, the
    template cached; the pruner keeps everyone, so every trial plays every rung."""
    space = _space()
    rungs = rung_specs("train", FAMILIES, (1, 2), None)
    study = optuna.create_study(direction="maximize",
                                pruner=RacingPruner([2, 4], keep=1.0, min_difference=None))
    reference = Proposal(default_curves(), "patent")
    racing.ensure_template(study, ENV_ID, {}, reference, space,
                           [s for r in rungs for s in r], 0, WEIGHTS)
    for params in trials:
        study.enqueue_trial(params)
    objective = RacingObjective(ENV_ID, {}, reference, space, rungs, 0, WEIGHTS,
                                racing.load_template(study))
    return study, objective


@pytest.mark.slow
def test_a_trial_raced_with_others_gets_exactly_its_values_alone(monkeypatch) -> None:
    alone, objective = _study(TRIALS)
    run_worker(alone, objective)
    together, objective = _study(TRIALS)
    made: list[int] = []
    original = objective_module.make_envs

    def counting(env_id, env_kwargs, curves, active, num_envs):
        made.append(num_envs)
        return original(env_id, env_kwargs, curves, active, num_envs)

    monkeypatch.setattr(objective_module, "make_envs", counting)
    stats = run_worker(together, objective, concurrent=4)
    assert stats.complete == len(TRIALS) and stats.failed == 0
    # the four trials' rung-0 episodes (2 each) share one env of 8 sub-envs
    assert made == [8]
    for a, b, params in zip(alone.trials, together.trials, TRIALS):
        assert a.params == b.params == params  # the fixed points, nothing re-sampled
        assert a.intermediate_values == b.intermediate_values  # bit for bit, every rung
        assert a.value == b.value
        assert a.user_attrs["train"] == b.user_attrs["train"]
    # and the trials really differ from each other (the options reached the episodes)
    assert len({t.value for t in together.trials}) > 1


@pytest.mark.slow
def test_a_failing_race_fails_its_trial_alone(monkeypatch) -> None:
    study, objective = _study(TRIALS[:3])
    original = objective.results
    calls: list[int] = []

    def results(rows):  # the second rung to end raises
        calls.append(len(rows))
        if len(calls) == 2:
            raise RuntimeError("boom")
        return original(rows)

    monkeypatch.setattr(objective, "results", results)
    stats = run_worker(study, objective, concurrent=3)
    states = [t.state for t in study.trials]
    assert states.count(TrialState.FAIL) == 1 and states.count(TrialState.COMPLETE) == 2
    assert stats.failed == 1 and "RuntimeError: boom" in stats.errors[0]


@pytest.mark.slow
def test_an_interrupt_fails_and_requeues_every_trial_in_flight(monkeypatch) -> None:
    study, objective = _study(TRIALS[:3])

    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluation.EpisodeRunner, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_worker(study, objective, concurrent=2)
    failed = [t for t in study.trials if t.state == TrialState.FAIL]
    waiting = [t for t in study.trials if t.state == TrialState.WAITING]
    assert len(failed) == 2  # the two in flight
    # re-queued with their parameters (Optuna's retry callback), plus the one never started
    assert sorted(t.params["form"] for t in waiting if "form" in t.params) == sorted(
        [t.params["form"] for t in failed])
    assert len(waiting) == 3


def test_concurrent_must_be_a_positive_integer() -> None:
    from follow_env.config import ConfigError

    for bad in (0, -1, 1.5, True):
        with pytest.raises(ConfigError, match=r"racing\.concurrent"):
            RacingConfig(concurrent=bad)
    assert RacingConfig(concurrent=3).concurrent == 3


def test_trials_beyond_concurrent_are_claimed_only_while_the_batch_has_room() -> None:
    """``concurrent`` trials always; up to twice as many while the runner's spare slots
    (idle, and not wanted by the queue) hold a whole rung 0."""
    from types import SimpleNamespace

    from tuning.workers import RaceBatch, WorkerStats, claim

    study = optuna.create_study()
    for _ in range(10):
        study.enqueue_trial({})
    spec = rung_specs("train", FAMILIES, (1,), None)[0]  # rung 0: 2 episodes
    proposal = Proposal(default_curves(), "patent")

    class Waiting:  # every trial asks for its rung 0 and waits
        rungs = [spec]

        def race(self, trial):
            yield proposal, list(spec)

    submitted: list = []
    runner = SimpleNamespace(spare=0, submit=lambda *job: submitted.append(job))
    batch = RaceBatch(study, Waiting(), 2, lambda: claim(study), None, WorkerStats(), None)
    batch.runner = runner
    batch._fill()
    assert len(batch.flights) == 2 and len(submitted) == 4  # concurrent, room or not
    runner.spare = 1  # less than a rung 0: no more
    batch._fill()
    assert len(batch.flights) == 2
    runner.spare = 2  # a rung 0 fits: one more (the fake runner's room stays)
    batch._fill()
    assert len(batch.flights) == 4  # ... up to twice concurrent, never beyond
    assert len(submitted) == 8
