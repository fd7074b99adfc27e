"""Storages of the tuner: URLs, journal repair, dead workers.

The patent ([0082]) leaves the gain curves to trial and error on the robot; the tuner's studies
must survive killed workers and crashes, which these tests pin down without running the env.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from hypothesis import given
from hypothesis import strategies as st
from optuna.storages.journal import JournalFileBackend, JournalStorage
from optuna.trial import TrialState

from follow_env.config import ConfigError
from tuning.storage import (
    WORKER_ATTR,
    default_storage_url,
    fail_stale_trials,
    heartbeat_interval,
    journal_path,
    make_storage,
    process_start,
    record_worker,
    recover_dead_trials,
    recover_orphans,
    redact,
    repair_journal,
    storage_kind,
    this_worker,
    worker_alive,
)

optuna.logging.set_verbosity(optuna.logging.WARNING)


def closed_port() -> int:
    """A loopback port nobody listens on (bound then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def journal_study(path: Path, n_complete: int = 2) -> optuna.Study:
    study = optuna.create_study(storage=make_storage(f"journal:{path}"), study_name="s")
    for i in range(n_complete):
        trial = study.ask()
        trial.suggest_float("x", 0.0, 1.0)
        study.tell(trial, float(i))
    return study


# ----------------------------------------------------------------------- URLs
@pytest.mark.parametrize("url, kind", [
    ("sqlite:///runs/a.db", "rdb"),
    ("postgresql://u@127.0.0.1:5432/db", "rdb"),
    ("postgresql+psycopg2://u:pw@h/db", "rdb"),
    ("mysql+pymysql://u@h/db", "rdb"),
    ("journal:runs/a.journal", "journal"),
    ("journal:///tmp/a.journal", "journal"),
    ("runs/study.journal", "journal"),
    ("/abs/path/study.log", "journal"),
])
def test_storage_kind(url: str, kind: str) -> None:
    assert storage_kind(url) == kind


def test_unknown_scheme_names_the_supported_forms() -> None:
    with pytest.raises(ConfigError, match=r"storage: unknown storage 'redis://h'; use sqlite"):
        storage_kind("redis://h")


@pytest.mark.parametrize("url, path", [
    ("journal:runs/a.journal", "runs/a.journal"),
    ("journal:///tmp/a.journal", "/tmp/a.journal"),
    ("journal://rel/a.journal", "rel/a.journal"),
    ("runs/b.journal", "runs/b.journal"),
])
def test_journal_path(url: str, path: str) -> None:
    assert journal_path(url) == Path(path)


def test_redact_hides_only_the_password() -> None:
    assert redact("postgresql://tuner:secret@127.0.0.1:5/db") == "postgresql://tuner:***@127.0.0.1:5/db"
    assert redact("postgresql://tuner@127.0.0.1:5/db") == "postgresql://tuner@127.0.0.1:5/db"
    assert redact("journal:x.journal") == "journal:x.journal"


def test_default_storage_is_sqlite_for_one_worker_journal_for_several(tmp_path: Path) -> None:
    assert default_storage_url(tmp_path, 1) == f"sqlite:///{tmp_path}/study.db"
    assert default_storage_url(tmp_path, 2) == f"journal:{tmp_path}/study.journal"
    (tmp_path / "study.db").touch()  # an existing study is resumed with any worker count
    assert default_storage_url(tmp_path, 2) == f"sqlite:///{tmp_path}/study.db"


# -------------------------------------------------------------- factories
def test_sqlite_storage_has_heartbeat_and_creates_its_folder(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path}/deep/er/study.db"
    storage = make_storage(url, heartbeat_interval=7, grace_period=20)
    assert (tmp_path / "deep" / "er" / "study.db").is_file()
    assert heartbeat_interval(storage) == 7
    assert storage.get_heartbeat_stale_trial_callback() is not None


def test_journal_storage_has_no_heartbeat(tmp_path: Path) -> None:
    storage = make_storage(f"journal:{tmp_path}/j/study.journal")
    assert isinstance(storage, JournalStorage)
    assert heartbeat_interval(storage) is None
    assert (tmp_path / "j" / "study.journal").exists()


def test_unreachable_postgres_is_one_clear_config_error() -> None:
    url = f"postgresql+psycopg2://tuner:pw@127.0.0.1:{closed_port()}/nothing"
    t0 = time.monotonic()
    with pytest.raises(ConfigError) as err:
        make_storage(url)
    message = str(err.value)
    assert message.startswith("storage: cannot open postgresql+psycopg2://tuner:***@127.0.0.1:")
    assert "pw" not in message and "\n" not in message
    assert time.monotonic() - t0 < 15.0


def test_uncreatable_journal_folder_is_a_config_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(ConfigError, match=r"storage: cannot open journal file .*: .*file is a "
                                          r"file, not a folder"):
        make_storage(f"journal:{blocker}/study.journal")


# ---------------------------------------------------------- journal repair
def test_torn_last_line_breaks_the_journal_after_the_next_append(tmp_path: Path) -> None:
    """The trap: Optuna skips a torn last line when reading, but the next append is glued to
    it (and lost), and the append after that leaves a file that no longer loads."""
    path = tmp_path / "study.journal"
    journal_study(path)
    with open(path, "ab") as f:
        f.write(b'{"op_code":4,"worker_id":"dead","trial_')
    study = optuna.load_study(study_name="s",
                              storage=JournalStorage(JournalFileBackend(str(path))))
    with pytest.raises(AttributeError):  # Optuna cannot read back its own glued record
        study.enqueue_trial({"x": 0.5})
    study = optuna.load_study(study_name="s",
                              storage=JournalStorage(JournalFileBackend(str(path))))
    assert len(study.trials) == 2  # the enqueued trial is lost
    with pytest.raises(ValueError):  # json.JSONDecodeError is a ValueError
        study.enqueue_trial({"x": 0.5})
    with pytest.raises(ValueError):
        JournalStorage(JournalFileBackend(str(path)))


def test_repair_truncates_a_torn_last_line(tmp_path: Path) -> None:
    path = tmp_path / "study.journal"
    journal_study(path, n_complete=3)
    good = path.read_bytes()
    torn = b'{"op_code":5,"worker_id":"w","trial_id":2,"sta'
    path.write_bytes(good + torn)
    assert repair_journal(path) == len(torn)
    assert path.read_bytes() == good
    study = optuna.load_study(study_name="s", storage=make_storage(f"journal:{path}"))
    assert len(study.trials) == 3
    assert repair_journal(path) == 0  # idempotent


def test_repair_recovers_a_record_glued_to_a_torn_one(tmp_path: Path) -> None:
    path = tmp_path / "study.journal"
    journal_study(path, n_complete=2)
    good = path.read_bytes()
    last = good.rstrip(b"\n").rsplit(b"\n", 1)[1]
    torn = b'{"op_code":4,"worker_id":"dead","trial_'
    # a crash tore a record, then the next append wrote the last record right after it
    path.write_bytes(good[: len(good) - len(last) - 1] + torn + last + b"\n")
    assert repair_journal(path) == len(torn)
    assert path.read_bytes() == good
    study = optuna.load_study(study_name="s", storage=make_storage(f"journal:{path}"))
    assert [t.state for t in study.trials] == [TrialState.COMPLETE, TrialState.COMPLETE]


def test_make_storage_repairs_with_a_warning(tmp_path: Path, capsys) -> None:
    path = tmp_path / "study.journal"
    journal_study(path)
    with open(path, "ab") as f:
        f.write(b'{"op_code":')
    make_storage(f"journal:{path}")
    err = capsys.readouterr().err
    assert err == (f"follow-tune: warning: journal {path}: removed 11 bytes of a record torn "
                   "by a crash\n")


def test_unrecoverable_line_is_reported_not_guessed(tmp_path: Path) -> None:
    path = tmp_path / "study.journal"
    journal_study(path)
    lines = path.read_bytes().split(b"\n")
    lines.insert(1, b"garbage that is no record")
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(ConfigError, match=r"line 2 of .* is not a journal record"):
        make_storage(f"journal:{path}")


@given(st.lists(st.dictionaries(st.sampled_from(["a", "b"]), st.integers(), min_size=1),
                min_size=1, max_size=6),
       st.integers(min_value=1, max_value=40))
def test_repair_keeps_every_complete_record(tmp_path_factory, records, cut) -> None:
    """Property: cutting the last record anywhere, repair leaves exactly the earlier records."""
    path = tmp_path_factory.mktemp("j") / "x.journal"
    lines = [json.dumps({"op_code": 0, **r}, separators=(",", ":")).encode() for r in records]
    body = b"".join(line + b"\n" for line in lines)
    last = lines[-1]
    cut = min(cut, len(last) - 1)
    path.write_bytes(body[: len(body) - len(last) - 1] + last[:cut])
    repair_journal(path)
    assert path.read_bytes() == b"".join(line + b"\n" for line in lines[:-1])


# ------------------------------------------------------------ dead workers
def test_process_identity_of_this_process() -> None:
    me = this_worker()
    assert me["pid"] == os.getpid()
    assert me["host"] == socket.gethostname()
    assert me["pid_start"] == process_start(os.getpid())
    assert worker_alive(me) is True


def test_dead_reused_and_foreign_workers() -> None:
    me = this_worker()
    assert worker_alive(dict(me, pid=dead_pid())) is False
    # same pid, different start time: the pid now belongs to a younger process
    assert worker_alive(dict(me, pid_start=(me["pid_start"] or 0) + 12345)) is False
    assert worker_alive(dict(me, host="another-machine")) is None


def _running_trial(study: optuna.Study, worker: dict | None) -> optuna.trial.Trial:
    trial = study.ask()
    trial.suggest_float("x", 0.0, 1.0)
    trial.set_user_attr("slot", 7)
    if worker is not None:
        trial.set_user_attr(WORKER_ATTR, worker)
    return trial


def test_recover_fails_and_requeues_the_trial_of_a_dead_worker(tmp_path: Path) -> None:
    study = journal_study(tmp_path / "study.journal", n_complete=1)
    dead = _running_trial(study, dict(this_worker(), pid=dead_pid()))
    alive = _running_trial(study, this_worker())
    foreign = _running_trial(study, dict(this_worker(), host="another-machine"))
    assert recover_dead_trials(study) == [dead.number]
    trials = study.get_trials()
    assert trials[dead.number].state == TrialState.FAIL
    assert trials[alive.number].state == TrialState.RUNNING
    assert trials[foreign.number].state == TrialState.RUNNING
    retry = trials[-1]
    assert retry.state == TrialState.WAITING
    assert retry.system_attrs["failed_trial"] == dead.number
    assert retry.params == trials[dead.number].params
    assert retry.user_attrs["slot"] == 7  # the retry keeps the slot (same scenarios)
    assert recover_dead_trials(study) == []  # nothing left to do


def test_orphan_without_worker_info_fails_only_after_the_grace(tmp_path: Path) -> None:
    study = journal_study(tmp_path / "study.journal", n_complete=0)
    orphan = _running_trial(study, None)
    assert recover_dead_trials(study, orphan_grace=300.0) == []
    assert recover_dead_trials(study, orphan_grace=0.0) == [orphan.number]


def test_max_retry_limits_requeueing(tmp_path: Path) -> None:
    study = journal_study(tmp_path / "study.journal", n_complete=0)
    _running_trial(study, dict(this_worker(), pid=dead_pid()))
    recover_dead_trials(study, max_retry=0)
    assert [t.state for t in study.get_trials()] == [TrialState.FAIL]


@pytest.mark.filterwarnings("ignore:Heartbeat of storage:UserWarning")
def test_rdb_heartbeat_fails_a_stale_trial_and_retries_it(tmp_path: Path) -> None:
    """A worker on another machine died: only its heartbeat tells (grace 2 s)."""
    storage = make_storage(f"sqlite:///{tmp_path}/hb.db", heartbeat_interval=1, grace_period=2)
    study = optuna.create_study(storage=storage, study_name="hb")
    trial = _running_trial(study, dict(this_worker(), host="another-machine"))
    storage.record_heartbeat(trial._trial_id)
    fail_stale_trials(study)
    assert study.get_trials()[trial.number].state == TrialState.RUNNING
    time.sleep(3.5)  # > grace 2 s; SQLite's clock has 1 s resolution
    fail_stale_trials(study)
    trials = study.get_trials()
    assert trials[trial.number].state == TrialState.FAIL
    assert trials[-1].state == TrialState.WAITING
    assert trials[-1].system_attrs["failed_trial"] == trial.number


def test_orphans_claimed_but_never_recorded_are_failed_and_requeued(tmp_path: Path) -> None:
    """A RUNNING trial that stays without a worker record (its worker died between claiming
    and recording itself) is failed and re-queued with its parameters; a recorded one, or
    one recorded within the settle time, is left running."""
    import threading

    from tuning.workers import claim

    storage = JournalStorage(JournalFileBackend(str(tmp_path / "j.journal")))
    study = optuna.create_study(storage=storage)
    for x in (1.0, 2.0, 3.0):
        study.enqueue_trial({"x": x})
    orphan, recorded, late = claim(study), claim(study), claim(study)
    for trial in (orphan, recorded, late):
        trial.suggest_float("x", 0.0, 5.0)
    record_worker(recorded, "run")
    threading.Timer(0.05, record_worker, (late, "run")).start()  # records while settling
    assert recover_orphans(study, max_retry=3, settle=0.3) == [orphan.number]
    states = {t.number: t.state for t in study.get_trials()}
    assert states[orphan.number] == TrialState.FAIL
    assert states[recorded.number] == states[late.number] == TrialState.RUNNING
    retry = [t for t in study.get_trials() if t.system_attrs.get("failed_trial") == orphan.number]
    assert len(retry) == 1 and retry[0].state == TrialState.WAITING
    assert retry[0].params == {"x": 1.0}
    assert recover_orphans(study, settle=0.0) == []  # none left: no wait, nothing failed
