"""Optuna storages for follow-tune: one URL string -> a storage that survives killed workers.

Three kinds, chosen by the URL (``make_storage``):

=============================  ===============================  ================================
storage                         use                              dead-worker recovery
=============================  ===============================  ================================
``sqlite:///path/study.db``     one process (or a few, local)    heartbeat + retry callback
``postgresql://user@host/db``   several machines                 heartbeat + retry callback
``journal:path`` or a plain     several processes, one machine   host + pid + start time of each
path (``study.journal``)                                         trial, checked at start-up
=============================  ===============================  ================================

On database (RDB) storages every running trial records a heartbeat; a trial whose heartbeat is
older than the grace period is failed by the next worker that starts a trial, and Optuna's
:class:`~optuna.storages.RetryHeartbeatStaleTrialCallback` re-queues it with the same
parameters (its ``failed_trial`` system attribute names the original).

Optuna's journal file has no heartbeat, so every trial records who runs it
(:func:`record_worker`: host name, pid, the process's start time) in its user attributes;
:func:`recover_dead_trials` fails the RUNNING trials of this host whose process is gone (or
whose pid now belongs to a younger process) and re-queues them through the same retry
callback. It runs at start-up for every storage kind, so a local worker killed on a database
storage is also recovered at once instead of after the grace period. A trial run on another
host is left to that host's next start (journal files are meant for one machine).
:func:`recover_orphans` fails the RUNNING trials that stay without any worker record for a
second (a worker killed between claiming a trial and recording itself; a worker racing
several trials claims often); :func:`recover_trials` runs both, at start-up and when a
worker of the run dies.

A crash in the middle of an append can leave the journal's last line without its newline; the
next append would then glue a valid record to the torn one and make the file unreadable.
:func:`repair_journal` truncates such a torn last line (with a warning) before the storage is
opened, and also recovers a line that is already glued (torn prefix + valid record).
"""

from __future__ import annotations

import json
import os
import socket
import time
import warnings
from collections.abc import Callable, Iterable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import optuna
from optuna.storages import BaseStorage, RDBStorage, RetryHeartbeatStaleTrialCallback
from optuna.storages.journal import JournalFileBackend, JournalFileSymlinkLock, JournalStorage
from optuna.trial import FrozenTrial, TrialState

from follow_env.config import ConfigError
from tuning.cli import make_folder

JOURNAL_PREFIX = "journal:"
RDB_SCHEMES = ("sqlite", "postgresql", "postgres", "mysql")
WORKER_ATTR = "worker"
"""User attribute holding ``{"host", "pid", "pid_start", "started", "run"}`` of a trial's
process (``run``: the id of the ``follow-tune`` invocation that ran it, see
:func:`record_worker`)."""
_RECORD_START = b'{"op_code":'


def warn(message: str) -> None:
    """One warning line on stderr (``follow-tune: warning: ...``)."""
    import sys

    print(f"follow-tune: warning: {message}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------- URLs
def storage_kind(url: str) -> str:
    """``"rdb"`` or ``"journal"`` for a storage URL; raises ConfigError for anything else."""
    if url.startswith(JOURNAL_PREFIX):
        return "journal"
    scheme = urlsplit(url).scheme.split("+")[0].lower()
    if "://" not in url and len(scheme) <= 1:  # a plain path (or a Windows drive letter)
        return "journal"
    if scheme in RDB_SCHEMES:
        return "rdb"
    raise ConfigError(
        f"storage: unknown storage {url!r}; use sqlite:///PATH.db, "
        "postgresql://USER[:PASSWORD]@HOST[:PORT]/DB, journal:PATH or a plain journal file path")


def journal_path(url: str) -> Path:
    """The file of a journal storage URL (``journal:PATH``, ``journal:///ABS`` or ``PATH``)."""
    path = url[len(JOURNAL_PREFIX):] if url.startswith(JOURNAL_PREFIX) else url
    if path.startswith("//"):  # journal:///abs/path or journal://rel/path
        path = path[2:]
    if not path:
        raise ConfigError("storage: journal storage needs a file path, e.g. journal:runs/x.journal")
    return Path(path)


def redact(url: str) -> str:
    """``url`` with any password replaced by ``***`` (for logs and summary files)."""
    if storage_kind(url) != "rdb":
        return url
    parts = urlsplit(url)
    if parts.password is None:
        return url
    netloc = parts.netloc.replace(f":{parts.password}@", ":***@", 1)
    return urlunsplit(parts._replace(netloc=netloc))


def default_storage_url(out: Path, workers: int) -> str:
    """The storage in ``out`` when none is given.

    An existing ``study.db`` or ``study.journal`` (only one of them) is resumed whatever the
    number of workers; otherwise SQLite for one worker and the journal file for several (the
    storage Optuna recommends for several processes on one machine).
    """
    db, journal = out / "study.db", out / "study.journal"
    sqlite_url, journal_url = f"sqlite:///{db}", f"{JOURNAL_PREFIX}{journal}"
    if db.exists() != journal.exists():
        return sqlite_url if db.exists() else journal_url
    return journal_url if workers > 1 else sqlite_url


# ------------------------------------------------------------------ factories
def make_storage(url: str, *, heartbeat_interval: int = 10, grace_period: int | None = None,
                 max_retry: int | None = 3, repair: bool = True) -> BaseStorage:
    """Open (creating if needed) the storage named by ``url``.

    Args:
        url: see the module docstring.
        heartbeat_interval: seconds between heartbeats of a running trial (RDB storages).
        grace_period: a trial without a heartbeat for this long is stale [s];
            ``None`` = ``2 * heartbeat_interval``.
        max_retry: how many times a failed (stale or dead-worker) trial is re-queued;
            ``None`` = without limit.
        repair: repair a torn last line of a journal file first (the coordinating process does
            this before it starts workers; the workers then open the file with ``False``).

    Raises:
        ConfigError: unknown kind, or the storage cannot be reached or created; the message
            names the URL (password hidden) and the cause in one line.
    """
    kind = storage_kind(url)
    if kind == "journal":
        return _journal_storage(journal_path(url), repair)
    return _rdb_storage(url, heartbeat_interval, grace_period, max_retry)


def retry_callback(max_retry: int | None) -> RetryHeartbeatStaleTrialCallback:
    """Optuna's callback that re-queues a failed trial with its parameters (quietly)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return RetryHeartbeatStaleTrialCallback(max_retry=max_retry)


def _rdb_storage(url: str, heartbeat_interval: int, grace_period: int | None,
                 max_retry: int | None) -> RDBStorage:
    scheme = urlsplit(url).scheme.split("+")[0].lower()
    engine_kwargs: dict[str, Any] = {}
    if scheme == "sqlite":
        db = url.split(":///", 1)[1] if ":///" in url else ""
        if db and db != ":memory:":
            if Path(db).is_dir():
                raise ConfigError(f"storage: {url!r}: {db} is a folder, not a database file")
            make_folder(Path(db).parent, f"storage: cannot create the folder of {url!r}")
        engine_kwargs["connect_args"] = {"timeout": 60}  # [s] wait on a locked database
    elif scheme in ("postgresql", "postgres"):
        engine_kwargs["connect_args"] = {"connect_timeout": 10}  # [s]
        engine_kwargs["pool_pre_ping"] = True
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return RDBStorage(
                url,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=heartbeat_interval,
                grace_period=grace_period,
                heartbeat_stale_trial_callback=retry_callback(max_retry),
            )
    except ImportError as err:
        raise ConfigError(f"storage: {redact(url)} needs a database driver that is not "
                          f"installed ({err}); for PostgreSQL: pip install psycopg2-binary"
                          ) from None
    except Exception as err:  # SQLAlchemy OperationalError, ArgumentError, ...
        raise ConfigError(f"storage: cannot open {redact(url)}: {_first_line(err)}") from None


def _first_line(err: BaseException) -> str:
    text = str(getattr(err, "orig", None) or err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _journal_storage(path: Path, repair: bool) -> JournalStorage:
    if path.is_dir():
        raise ConfigError(f"storage: journal file {str(path)!r} is a folder, not a file")
    make_folder(path.parent, f"storage: cannot open journal file {str(path)!r}")
    try:
        if repair and path.exists():
            removed = repair_journal(path)
            if removed:
                warn(f"journal {path}: removed {removed} bytes of a record torn by a crash")
        return JournalStorage(JournalFileBackend(str(path)))
    except OSError as err:
        raise ConfigError(f"storage: cannot open journal file {str(path)!r}: "
                          f"{err.strerror or err}") from None
    except (ValueError, json.JSONDecodeError) as err:
        raise ConfigError(f"storage: journal file {str(path)!r} is not readable: "
                          f"{_first_line(err)}") from None


# ----------------------------------------------------------------- journal repair
def repair_journal(path: str | Path) -> int:
    """Repair a journal file damaged by a crash mid-append; return the bytes removed.

    Two kinds of damage are handled, under the journal's own lock so no worker appends
    meanwhile:

    * a last line without its newline (the crash itself): truncated away;
    * a line made of a torn record glued to a later valid one (the state after an append to
      an unrepaired file): the torn prefix is cut so the valid record survives.

    A line that is neither is reported (``ValueError`` naming the line), not guessed at.
    """
    path = Path(path)
    lock = JournalFileSymlinkLock(str(path))
    lock.acquire()
    try:
        data = path.read_bytes()
        fixed = _repaired(data, path)
        if fixed == data:
            return 0
        tmp = path.with_name(path.name + ".repair")
        tmp.write_bytes(fixed)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        tmp.replace(path)
        return len(data) - len(fixed)
    finally:
        lock.release()


def _repaired(data: bytes, path: Path) -> bytes:
    if not data:
        return data
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline, else the torn last record
    out = []
    for number, line in enumerate(lines, start=1):
        if not line.strip() or _is_record(line):
            out.append(line)
            continue
        start = line.rfind(_RECORD_START)
        if start > 0 and _is_record(line[start:]):
            out.append(line[start:])
            continue
        raise ValueError(f"line {number} of {path} is not a journal record; move the file "
                         "aside or cut that line to resume")
    if tail and _is_record(tail):
        out.append(tail)  # complete record, only the newline is missing
    return b"".join(line + b"\n" for line in out)


def _is_record(line: bytes) -> bool:
    try:
        return isinstance(json.loads(line), dict)
    except ValueError:
        return False


# ---------------------------------------------------------------- dead workers
def process_start(pid: int) -> int | None:
    """Start time of process ``pid`` in clock ticks since boot (Linux ``/proc``), else None."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rfind(")") + 2:].split()
    if fields[0] in ("Z", "X"):  # zombie or dead: gone as far as trials are concerned
        return None
    return int(fields[19])


def this_worker(run: str | None = None) -> dict[str, Any]:
    """Identity of the calling process, stored with each trial it runs.

    Args:
        run: id of the ``follow-tune`` invocation this process works for (its worker
            processes share it), or None.
    """
    pid = os.getpid()
    return {
        "host": socket.gethostname(),
        "pid": pid,
        "pid_start": process_start(pid),
        "started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "run": run,
    }


def record_worker(trial: optuna.trial.Trial, run: str | None = None) -> None:
    """Store this process's identity (and the id of its ``follow-tune`` invocation, so each
    invocation counts the trials it ran even when several share one study) in ``trial``'s
    user attributes (see module docstring)."""
    trial.set_user_attr(WORKER_ATTR, this_worker(run))


def run_of(trial: FrozenTrial) -> str | None:
    """The id of the ``follow-tune`` invocation that ran ``trial`` (see :func:`record_worker`),
    or None."""
    info = trial.user_attrs.get(WORKER_ATTR)
    return info.get("run") if isinstance(info, dict) else None


def worker_alive(info: dict[str, Any]) -> bool | None:
    """Whether the worker that ran a trial still lives; None if it ran on another host."""
    if info.get("host") != socket.gethostname():
        return None
    pid = int(info.get("pid", -1))
    if pid <= 0:
        return False
    if Path("/proc").is_dir():
        start = process_start(pid)
        return start is not None and (info.get("pid_start") in (None, start))
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def recover_dead_trials(study: optuna.Study, max_retry: int | None = 3,
                        orphan_grace: float = 300.0,
                        callback: Callable[[optuna.Study, FrozenTrial], None] | None = None
                        ) -> list[int]:
    """Fail the RUNNING trials whose worker process died, and re-queue them.

    Args:
        study: the study to check.
        max_retry: passed to the retry callback (how often one trial is re-run).
        orphan_grace: a RUNNING trial that never recorded its worker (killed within
            microseconds of starting) counts as dead once it is this old [s].
        callback: what re-queues a failed trial; default Optuna's retry callback.

    Returns:
        The numbers of the trials that were failed.
    """
    now = datetime.now()
    dead = []
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        info = trial.user_attrs.get(WORKER_ATTR)
        if info is None:
            start = trial.datetime_start or now
            if (now - start).total_seconds() > orphan_grace:
                dead.append(trial.number)
        elif worker_alive(info) is False:
            dead.append(trial.number)
    return _fail_and_requeue(study, dead, callback or retry_callback(max_retry))


def recover_orphans(study: optuna.Study, max_retry: int | None = 3, settle: float = 1.0,
                    callback: Callable[[optuna.Study, FrozenTrial], None] | None = None
                    ) -> list[int]:
    """Fail and re-queue the RUNNING trials that stay without a worker record for ``settle``
    seconds: called when one of this run's worker processes has died, they are the trials it
    claimed and was killed before recording itself (a live worker records itself right after
    claiming, within milliseconds; no clocks are compared).

    Returns:
        The numbers of the trials that were failed.
    """
    def orphans() -> set[int]:
        return {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
                if t.user_attrs.get(WORKER_ATTR) is None}

    first = orphans()
    if not first:
        return []
    time.sleep(settle)
    return _fail_and_requeue(study, sorted(first & orphans()),
                             callback or retry_callback(max_retry))


def recover_trials(study: optuna.Study, max_retry: int | None = 3) -> list[int]:
    """:func:`recover_dead_trials` and :func:`recover_orphans` (a worker racing several trials
    may die between claiming one and recording itself): the numbers of the failed trials,
    ascending."""
    return sorted(recover_dead_trials(study, max_retry) + recover_orphans(study, max_retry))


def _fail_and_requeue(study: optuna.Study, numbers: Iterable[int],
                      callback: Callable[[optuna.Study, FrozenTrial], None]) -> list[int]:
    """Fail the trials ``numbers`` and hand each to ``callback`` (the re-queue); a trial that
    another process finished or failed first is skipped. Returns the failed ones."""
    failed = []
    for number in numbers:
        try:
            frozen = study.tell(number, state=TrialState.FAIL)
        except (optuna.exceptions.UpdateFinishedTrialError, ValueError, RuntimeError):
            continue  # another process finished or failed it first
        callback(study, frozen)
        failed.append(number)
    return failed


def fail_stale_trials(study: optuna.Study) -> None:
    """Optuna's heartbeat check (RDB storages only; quiet about its experimental status)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)


def heartbeat_interval(storage: BaseStorage) -> int | None:
    """The storage's heartbeat interval [s], None when it has no heartbeat."""
    if isinstance(storage, RDBStorage):
        return storage.get_heartbeat_interval()
    return None
