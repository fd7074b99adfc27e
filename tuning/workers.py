"""Running trials: the worker loop, its heartbeat, N worker processes and the progress bar.

The budget is exact across any number of workers and machines. Before workers start, the
coordinating process creates the study and queues one WAITING trial per missing *slot* (slot
``k`` for ``k < trials``; user attribute ``"slot"``, see :func:`top_up`). A worker only ever runs
queued slots (:func:`claim`), never creates a trial of its own, and stops when the queue is
empty, so ``trials`` slots give exactly ``trials`` finished trials. A trial of a killed worker
fails and is re-queued with its slot and parameters by Optuna's retry callback
(:mod:`tuning.storage`), so it is re-run, not lost and not counted twice. (Optuna's
``MaxTrialsCallback`` only stops a worker after its own trial ends, so N workers can overshoot
by up to N - 1 trials; hence the slots.)

``--workers N`` starts N processes (``spawn``: a fresh interpreter each, no database connection
or simulator state shared by ``fork``); each opens the storage and loads the study by name.
``Study.optimize``'s ``n_jobs`` threads would not help: the simulator is CPU-bound Python.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import optuna
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial, TrialState

from tuning.objective import BATCH_ATTR
from tuning.racing import STOPPED_ATTR, pareto_front, played_every_rung
from tuning.storage import (
    fail_stale_trials,
    heartbeat_interval,
    record_worker,
    recover_dead_trials,
    recover_trials,
    retry_callback,
    warn,
)

LIVE_STATES = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING, TrialState.WAITING)
"""States of a trial that holds its slot (a FAIL gives the slot back)."""
DONE_STATES = (TrialState.COMPLETE, TrialState.PRUNED)


# ------------------------------------------------------------------------ slots
def top_up(study: optuna.Study, trials: int,
           warm_start: dict[str, float] | None = None) -> int:
    """Queue one WAITING trial for every slot ``k < trials`` that no live trial holds.

    Args:
        study: the study (created already).
        trials: the study's total budget of finished trials.
        warm_start: parameters of slot 0 when it is queued (the hand-set curves), or None.

    Returns:
        How many slots were queued.
    """
    held = {t.user_attrs.get(BATCH_ATTR) for t in study.get_trials(deepcopy=False)
            if t.state in LIVE_STATES}
    queued = 0
    for k in range(trials):
        if k in held:
            continue
        params = dict(warm_start) if (k == 0 and warm_start) else {}
        study.enqueue_trial(params, user_attrs={BATCH_ATTR: k})
        queued += 1
    return queued


def claim(study: optuna.Study) -> optuna.trial.Trial | None:
    """Take the first WAITING trial (atomically: WAITING -> RUNNING), or None if none is left.

    ``Study.ask`` would create a fresh trial when the queue is empty (overshooting the budget),
    so this pops the queue the way ``Study.ask`` does internally and nothing more.
    """
    storage: BaseStorage = study._storage
    for frozen in study.get_trials(deepcopy=False, states=(TrialState.WAITING,)):
        try:
            if storage.set_trial_state_values(frozen._trial_id, state=TrialState.RUNNING):
                return optuna.trial.Trial(study, frozen._trial_id)
        except optuna.exceptions.UpdateFinishedTrialError:
            continue
    return None


def duplicate_of(study: optuna.Study, trial: optuna.trial.Trial) -> int | None:
    """Number of another live trial holding ``trial``'s slot and taking precedence, if any.

    Two coordinators that top up the same study at the same instant can queue one slot
    twice; the copy with the larger number then yields.
    """
    slot = trial.user_attrs.get(BATCH_ATTR)
    if slot is None:
        return None
    for other in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED,
                                                           TrialState.RUNNING)):
        if other.number != trial.number and other.user_attrs.get(BATCH_ATTR) == slot and (
                other.state != TrialState.RUNNING or other.number < trial.number):
            return other.number
    return None


# -------------------------------------------------------------------- heartbeat
class Heartbeat:
    """Record a trial's heartbeat every ``interval`` seconds in a thread (RDB storages)."""

    def __init__(self, storage: BaseStorage, trial_id: int) -> None:
        self.storage = storage
        self.trial_id = trial_id
        self.interval = heartbeat_interval(storage)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _beat(self) -> None:
        while True:
            self.storage.record_heartbeat(self.trial_id)  # type: ignore[attr-defined]
            if self._stop.wait(self.interval):
                return

    def __enter__(self) -> Heartbeat:
        if self.interval:
            self._thread = threading.Thread(target=self._beat, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join()


# ------------------------------------------------------------------- the loop
@dataclass
class WorkerStats:
    """What one worker did (counts of trials by final state)."""

    complete: int = 0
    pruned: int = 0
    failed: int = 0
    duplicates: int = 0
    errors: list[str] = field(default_factory=list)

    @property
    def finished(self) -> int:
        return self.complete + self.pruned


def run_worker(study: optuna.Study, objective: Callable[[optuna.trial.Trial], Any],
               deadline: float | None = None, max_retry: int | None = 3,
               on_trial: Callable[[FrozenTrial], None] | None = None,
               should_stop: Callable[[], bool] | None = None,
               run_id: str | None = None, concurrent: int = 1) -> WorkerStats:
    """Run queued trials of ``study`` until the queue is empty or ``deadline`` (epoch [s]).

    A trial whose objective raises ends FAIL with a one-line warning; an interrupt
    (Ctrl-C) fails the running trials, re-queues them and re-raises. Every trial records this
    process and ``run_id`` (the ``follow-tune`` invocation, see
    :func:`tuning.storage.record_worker`). With ``concurrent > 1`` (a
    :class:`~tuning.racing.RacingObjective`) that many trials race at once, their episodes
    sharing one batch (:class:`RaceBatch`); each trial's rows are those it gets alone.
    """
    stats = WorkerStats()
    heartbeat = heartbeat_interval(study._storage) is not None

    def next_trial() -> optuna.trial.Trial | None:
        while True:
            if deadline is not None and time.time() >= deadline:
                return None
            if should_stop is not None and should_stop():
                return None
            if heartbeat:
                fail_stale_trials(study)
            trial = claim(study)
            if trial is None:
                return None
            other = duplicate_of(study, trial)
            if other is None:
                record_worker(trial, run_id)
                return trial
            trial.set_user_attr("duplicate_of", other)
            study.tell(trial, state=TrialState.FAIL)
            stats.duplicates += 1

    if concurrent > 1:
        RaceBatch(study, objective, concurrent, next_trial, max_retry, stats, on_trial).run()
        return stats
    while (trial := next_trial()) is not None:
        frozen = _run_one(study, trial, objective, max_retry, stats)
        if on_trial is not None:
            on_trial(frozen)
    return stats


def _run_one(study: optuna.Study, trial: optuna.trial.Trial,
             objective: Callable[[optuna.trial.Trial], Any], max_retry: int | None,
             stats: WorkerStats) -> FrozenTrial:
    values: Any = None
    state: TrialState | None = None
    with Heartbeat(study._storage, trial._trial_id):
        try:
            values = objective(trial)
        except optuna.TrialPruned:
            state = TrialState.PRUNED
        except KeyboardInterrupt:
            frozen = study.tell(trial, state=TrialState.FAIL)
            retry_callback(max_retry)(study, frozen)
            raise
        except Exception as err:
            state = TrialState.FAIL
            _failed(trial, err, stats)
    return _tell(study, trial, values, state, stats)


def _failed(trial: optuna.trial.Trial, err: BaseException, stats: WorkerStats) -> None:
    message = f"trial {trial.number} failed: {type(err).__name__}: {err}"
    stats.errors.append(message)
    warn(message)


def _tell(study: optuna.Study, trial: optuna.trial.Trial, values: Any,
          state: TrialState | None, stats: WorkerStats) -> FrozenTrial:
    frozen = study.tell(trial, values=values, state=state)
    if frozen.state == TrialState.COMPLETE:
        stats.complete += 1
    elif frozen.state == TrialState.PRUNED:
        stats.pruned += 1
    else:
        stats.failed += 1
    return frozen


@dataclass
class _Flight:
    """One trial of a :class:`RaceBatch`: its race, its heartbeat, the rows of its request."""

    trial: optuna.trial.Trial
    race: Any
    heartbeat: Heartbeat
    rows: list[dict[str, Any] | None] = field(default_factory=list)
    missing: int = 0


class RaceBatch:
    """Several trials raced at once by one worker, their episodes in one vector env.

    ``concurrent`` trials are in flight, and up to twice as many while the batch has room
    for a rung 0 that nothing queued would fill (the others wait for their rungs' slowest
    episodes). Each trial's race
    (:meth:`tuning.racing.RacingObjective.race`) asks for a rung's episodes; they join one
    queue of an :class:`~follow_env.evaluation.EpisodeRunner` on a vector env of the
    template's curves, each episode with its trial's curves and form as reset options (the
    env's ``curves`` / ``form`` options: the episode plays exactly what it plays on an env
    built with them, so a trial's rows do not depend on what shares the batch). When a
    rung's last episode ends, the race decides (report, prune) and asks for the next rung or
    ends; an ended trial is told to the study and a new one is claimed, its rung-0 episodes
    joining the queue while the others play. The Python cost of a control tick is shared by
    the episodes of all the trials in flight, not paid for one trial's rung 0 alone.

    Args:
        study: the study.
        objective: the racing objective.
        concurrent: trials in flight.
        next_trial: claims the next queued trial (None: no more to start).
        max_retry: passed to the retry callback on an interrupt.
        stats: counts of the worker.
        on_trial: called with each finished trial.
    """

    def __init__(self, study: optuna.Study, objective: Any, concurrent: int,
                 next_trial: Callable[[], optuna.trial.Trial | None], max_retry: int | None,
                 stats: WorkerStats, on_trial: Callable[[FrozenTrial], None] | None) -> None:
        self.study = study
        self.objective = objective
        self.concurrent = concurrent
        self.next_trial = next_trial
        self.max_retry = max_retry
        self.stats = stats
        self.on_trial = on_trial
        self.flights: dict[int, _Flight] = {}
        self.waiting: list[tuple[Any, Callable[[dict[str, Any]], None], dict[str, Any]]] = []
        self.runner: Any = None

    def run(self) -> None:
        """Race until no trial is left to start and none is in flight."""
        from follow_env.evaluation import ConstantPolicy, EpisodeRunner
        from tuning.objective import MAX_BATCH, make_envs

        objective = self.objective
        space = objective.space
        policy = ConstantPolicy(space.action(space.template))
        while True:
            self._fill()
            if not self.flights:
                return
            size = max(1, min(MAX_BATCH, len(self.waiting)))
            envs = make_envs(objective.env_id, objective.env_kwargs, space.template,
                             space.active, size)
            try:
                self.runner = EpisodeRunner(envs, policy, objective.seed)
                for spec, on_done, options in self.waiting:
                    self.runner.submit(spec, on_done, options)
                self.waiting = []
                self.runner.run()
            except KeyboardInterrupt:
                for flight in list(self.flights.values()):
                    flight.heartbeat.__exit__(None, None, None)
                    frozen = self.study.tell(flight.trial, state=TrialState.FAIL)
                    retry_callback(self.max_retry)(self.study, frozen)
                raise
            except Exception as err:  # the batch broke: its trials fail, the worker goes on
                for flight in list(self.flights.values()):
                    self._finish(flight, None, TrialState.FAIL, err)
                self.waiting = []
            finally:
                self.runner = None
                envs.close()

    def _fill(self) -> None:
        """Claim trials while fewer than ``concurrent`` are in flight, and beyond (up to
        twice as many) while the batch has room for a rung 0 that nothing queued would
        fill (the trials in flight wait for their rungs' last episodes)."""
        rung0 = len(self.objective.rungs[0])
        while len(self.flights) < self.concurrent or (
                len(self.flights) < 2 * self.concurrent and self.runner is not None
                and self.runner.spare >= rung0):
            trial = self.next_trial()
            if trial is None:
                return
            heartbeat = Heartbeat(self.study._storage, trial._trial_id).__enter__()
            flight = self.flights[trial.number] = _Flight(trial, self.objective.race(trial),
                                                          heartbeat)
            self._advance(flight, None)

    def _advance(self, flight: _Flight, rows: list[dict[str, Any]] | None) -> None:
        """Send the race its rows (None: start it); queue what it asks for next, or end it."""
        try:
            request = next(flight.race) if rows is None else flight.race.send(rows)
        except StopIteration as stop:
            self._finish(flight, stop.value, None)
            return
        except optuna.TrialPruned:
            self._finish(flight, None, TrialState.PRUNED)
            return
        except Exception as err:
            self._finish(flight, None, TrialState.FAIL, err)
            return
        proposal, specs = request
        flight.rows, flight.missing = [None] * len(specs), len(specs)
        options = {"curves": proposal.curves, "form": proposal.form}
        for j, spec in enumerate(specs):
            on_done = functools.partial(self._collect, flight, j)
            if self.runner is None:
                self.waiting.append((spec, on_done, options))
            else:
                self.runner.submit(spec, on_done, options)

    def _collect(self, flight: _Flight, j: int, row: dict[str, Any]) -> None:
        flight.rows[j] = row
        flight.missing -= 1
        if flight.missing == 0:
            self._advance(flight, list(flight.rows))  # type: ignore[arg-type]
        self._fill()

    def _finish(self, flight: _Flight, values: Any, state: TrialState | None,
                err: BaseException | None = None) -> None:
        """Tell the study how the trial ended; the callers' :meth:`_fill` claims the next."""
        flight.heartbeat.__exit__(None, None, None)
        del self.flights[flight.trial.number]
        if err is not None:
            _failed(flight.trial, err, self.stats)
        frozen = _tell(self.study, flight.trial, values, state, self.stats)
        if self.on_trial is not None:
            self.on_trial(frozen)


# ------------------------------------------------------------------ processes
def parent_watch() -> Callable[[], bool]:
    """A ``should_stop`` that turns true when the process that started us is gone."""
    parent = os.getppid()
    return lambda: os.getppid() != parent


def run_processes(target: Callable[..., Any], args: Sequence[tuple], study: optuna.Study,
                  on_poll: Callable[[], None] | None = None, max_retry: int | None = 3,
                  poll: float = 1.0) -> list[int]:
    """Start one ``spawn`` process per entry of ``args`` and wait for all of them.

    While they run, ``on_poll`` is called every ``poll`` seconds (the progress bar). A process
    that dies abnormally is reported; its running trial is failed and re-queued at once, so
    the surviving workers run it.

    Returns:
        The exit codes (negative: killed by that signal).
    """
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=target, args=a, name=f"follow-tune-worker-{i}")
             for i, a in enumerate(args)]
    for p in procs:
        p.start()
    reported: set[int] = set()
    try:
        while True:
            alive = [p for p in procs if p.is_alive()]
            _report_dead(procs, reported, study, max_retry)
            if on_poll is not None:
                on_poll()
            if not alive:
                break
            alive[0].join(poll)
    except KeyboardInterrupt:
        for p in procs:
            p.join(30)
        raise
    for p in procs:
        p.join()
    _report_dead(procs, reported, study, max_retry)
    return [int(p.exitcode if p.exitcode is not None else 1) for p in procs]


def _report_dead(procs: Iterable[Any], reported: set[int], study: optuna.Study,
                 max_retry: int | None) -> None:
    for i, p in enumerate(procs):
        if p.exitcode in (None, 0) or i in reported:
            continue
        reported.add(i)
        how = f"signal {-p.exitcode}" if p.exitcode < 0 else f"exit code {p.exitcode}"
        recovered = recover_trials(study, max_retry)
        again = f"; re-queued trial(s) {recovered}" if recovered else ""
        warn(f"worker {i} (pid {p.pid}) ended with {how}{again}")


def wait_for_others(study: optuna.Study, run_queued: Callable[[], Any],
                    deadline: float | None = None, max_retry: int | None = 3,
                    poll: float = 1.0, on_poll: Callable[[], None] | None = None,
                    announce: Callable[[list[int]], None] | None = None) -> list[int]:
    """Wait until no trial of ``study`` is RUNNING: the trials other processes sharing the
    study still run, so that the results are written from the finished study.

    While waiting, trials of dead workers are failed and re-queued (as at start-up), and any
    re-queued trial is run here by ``run_queued``.

    Args:
        study: the study.
        run_queued: runs the WAITING trials in this process (the worker loop).
        deadline: stop waiting at this time (epoch [s]; the run's ``timeout``).
        max_retry: passed to the retry callback.
        poll: seconds between two looks at the study.
        on_poll: called at every look (the progress bar).
        announce: called once with the running trials' numbers when waiting starts.

    Returns:
        The numbers of the trials still running when waiting stopped (deadline or Ctrl-C);
        empty when the study is finished.
    """
    running: list[int] = []
    announced = False
    try:
        while True:
            recover_dead_trials(study, max_retry)
            if heartbeat_interval(study._storage) is not None:
                fail_stale_trials(study)
            late = deadline is not None and time.time() >= deadline
            if not late and study.get_trials(deepcopy=False, states=(TrialState.WAITING,)):
                run_queued()
                continue
            running = [t.number for t in
                       study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))]
            if not running or late:
                return running
            if not announced and announce is not None:
                announce(running)
            announced = True
            if on_poll is not None:
                on_poll()
            time.sleep(poll)
    except KeyboardInterrupt:
        return running


# -------------------------------------------------------------------- progress
def best_so_far(trials: Sequence[FrozenTrial], multi_objective: bool) -> str:
    """Short text of the best score so far (or the Pareto-front size: of the trials that
    played every rung, when the multi-objective mode races)."""
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    if multi_objective:
        complete = [t for t in complete if played_every_rung(t)]
    if not complete:
        return "-"
    if multi_objective:
        return f"{len(pareto_front(complete))} on Pareto front"
    return f"{max(t.value for t in complete):.4f}"


class Progress:
    """A tqdm bar over the study's slots: finished trials, states, best score so far."""

    def __init__(self, study: optuna.Study, trials: int, multi_objective: bool,
                 enabled: bool = True) -> None:
        from tqdm import tqdm

        self.study = study
        self.trials = trials
        self.multi_objective = multi_objective
        self.bar = tqdm(total=trials, desc="trials", unit="trial", disable=not enabled,
                        dynamic_ncols=True, leave=True)
        self.update()

    def update(self, *_: Any) -> None:
        trials = self.study.get_trials(deepcopy=False)
        mine = [t for t in trials if isinstance(t.user_attrs.get(BATCH_ATTR), int)
                and t.user_attrs[BATCH_ATTR] < self.trials]
        done = sum(t.state in DONE_STATES for t in mine)
        # a multi-objective raced trial stopped at a rung completes (its values fill the
        # NSGA-II generation) but counts as pruned here
        pruned = sum(t.state == TrialState.PRUNED
                     or (t.state == TrialState.COMPLETE and STOPPED_ATTR in t.user_attrs)
                     for t in mine)
        failed = sum(t.state == TrialState.FAIL for t in mine)
        running = sum(t.state == TrialState.RUNNING for t in mine)
        self.bar.n = min(done, self.trials)
        self.bar.set_postfix_str(f"best {best_so_far(mine, self.multi_objective)} | "
                                 f"pruned {pruned} failed {failed} running {running}",
                                 refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        self.update()
        self.bar.close()
