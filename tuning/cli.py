"""Plumbing shared by the command-line tools (``follow-tune``, ``follow-train``, ``follow-eval``,
``follow-play``): exit codes, YAML config files, ``--set KEY=VALUE``, one-line argparse errors,
``--help`` listings of every config key, warning silencing and JSON output.

Every CLI here follows optuna/cli.py: ``main(argv=None) -> int`` returns the exit code, bad
input is one ``PROG: error: ...`` line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import json
import math
import re
import sys
import warnings
from collections.abc import Callable, Container, Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from follow_env.config import ConfigError, merge, parse_yaml, read_yaml


class ExitCode(enum.IntEnum):
    """The exit codes of every command here (``EXIT_*`` below are the same objects)."""

    OK = 0
    """Done."""
    FAILED = 1
    """An unexpected error (or, for ``follow-tune``, no trial completed)."""
    CONFIG = 2
    """Bad input: option, config key or value, file, checkpoint (one error line)."""
    INTERRUPTED = 130
    """Ctrl-C (128 + SIGINT), after the command saved what lets a rerun continue."""


EXIT_OK = ExitCode.OK
EXIT_FAILED = ExitCode.FAILED
EXIT_CONFIG = ExitCode.CONFIG
EXIT_INTERRUPTED = ExitCode.INTERRUPTED


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse whose errors are one line (``PROG: error: ...``) and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_CONFIG)


def load_config_file(path: str | Path, what: str = "--config") -> dict[str, Any]:
    """Read a YAML config file: a mapping of settings (an empty file = all defaults).

    Read by :func:`follow_env.config.read_yaml`, so every unusable file is one line.

    Raises:
        ConfigError: missing file, a directory, not UTF-8 text, invalid YAML (line and column),
            a key given twice, no permission, or not a mapping.
    """
    path = Path(path)
    data = read_yaml(path, what)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of settings, got {type(data).__name__}")
    return data


def make_folder(path: str | Path, what: str) -> Path:
    """Create folder ``path`` (and its parents) or raise one :class:`ConfigError` line.

    Args:
        path: the folder.
        what: the option or key it was given for (``"--out"``, ``"storage"``).

    Raises:
        ConfigError: ``path`` or one of its parents is a regular file, or the folder cannot be
            created (permission denied, read-only file system, ...).
    """
    path = Path(path)
    for parent in (path, *path.parents):
        if parent.exists() or parent.is_symlink():
            if parent.is_dir():
                break
            if parent == path:
                raise ConfigError(f"{what}: {path} is a file, not a folder")
            raise ConfigError(f"{what}: cannot create {path}: its parent {parent} is a file, "
                              "not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"{what}: cannot create {path}: {err.strerror or err}") from None
    return path


EXPONENT_FLOAT = re.compile(r"[-+]?(?:\d[\d_]*(?:\.[\d_]*)?|\.\d[\d_]*)[eE][-+]?\d+")
"""A plain number with an exponent (``3e-4``, ``1E5``, ``-2.5e+3``): a float in YAML 1.2 and
JSON, a string to PyYAML (YAML 1.1 wants a dot and a signed exponent, ``3.0e-4``)."""


def _exponent_floats(value: Any) -> Any:
    if isinstance(value, str):
        return float(value) if EXPONENT_FLOAT.fullmatch(value.strip()) else value
    if isinstance(value, list):
        return [_exponent_floats(v) for v in value]
    if isinstance(value, dict):
        return {k: _exponent_floats(v) for k, v in value.items()}
    return value


def parse_value(raw: str, where: str = "value") -> Any:
    """A command-line value read as YAML, the one rule of ``--set`` in every command.

    ``3e-4`` -> 0.0003 (a float, also inside lists and mappings, see :data:`EXPONENT_FLOAT`),
    ``true`` -> True, ``[1, 2]`` -> [1, 2], ``{a: 1}`` -> {"a": 1}, ``null`` or nothing ->
    None, anything else a string.

    Args:
        raw: the text after ``=``.
        where: what the value was given for (``"--set ppo.learning_rate"``); the error names it.

    Raises:
        ConfigError: not valid YAML (``"{where}: not valid YAML: syntax error at line L,
            column C: ..."``), e.g. ``[1, 2`` or ``{a: 1``.
    """
    if not raw.strip():
        return None
    return _exponent_floats(parse_yaml(raw, where))


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """``data[a][b][c] = value`` for ``key = "a.b.c"`` (creating mappings on the way)."""
    parts = key.split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ConfigError(f"--set {key}: {'.'.join(parts[:i + 1])} is not a mapping")
        node = child
    node[parts[-1]] = value


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` -> (key, value parsed by :func:`parse_value`).

    Raises:
        ConfigError: no ``=`` or no key (``"--set: expected KEY=VALUE, got 'x'"``), or a value
            that is not valid YAML (``"--set KEY: not valid YAML: ..."``).
    """
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set: expected KEY=VALUE, got {text!r}")
    key = key.strip()
    return key, parse_value(raw, f"--set {key}")


def apply_assignments(data: dict[str, Any], texts: Sequence[str]) -> dict[str, Any]:
    """Apply ``--set KEY=VALUE`` texts in order to ``data`` (dotted keys); returns ``data``."""
    for text in texts:
        set_dotted(data, *parse_assignment(text))
    return data


def split_words(values: Sequence[str] | None) -> list[str]:
    """``["a,b", "c"]`` -> ``["a", "b", "c"]``: options that take comma- or space-separated
    names (``--families``, ``--controllers``)."""
    return [w.strip() for v in values or [] for w in str(v).split(",") if w.strip()]


def add_common_options(parser: argparse.ArgumentParser, *, config_help: str,
                       set_help: str) -> None:
    """The options every command has: ``--config``, ``--set``, ``--no-progress``, ``--debug``.

    Args:
        parser: the command's parser.
        config_help: what the command's config file holds.
        set_help: what ``--set`` sets, with an example.
    """
    a = parser.add_argument
    a("--config", metavar="YAML", help=config_help)
    a("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
      help=f"{set_help} (dotted key, value read as YAML: 3e-4 is a number, true a boolean, "
           "[a, b] a list); repeatable (default: none).")
    a("--no-progress", action="store_true", help="Hide the progress bar (default: shown).")
    a("--debug", action="store_true", help="Show tracebacks instead of one-line errors.")


def gather_settings(args: argparse.Namespace, flag_keys: Mapping[str, str],
                    base: Mapping[str, Any] | None = None,
                    between: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """The raw config mapping of a command whose settings are a config dataclass.

    Precedence, last wins: ``base`` (a resumed run's saved config) or the ``--config`` file,
    the flags (``flag_keys``: argparse dest -> dotted config key; None = not given),
    ``between(raw)`` (a command's own merges), ``--set KEY=VALUE``, ``--no-progress``.
    """
    raw: dict[str, Any] = merge(base, {}) if base is not None else (
        load_config_file(args.config) if args.config else {})
    for dest, key in flag_keys.items():
        value = getattr(args, dest)
        if value is not None:
            set_dotted(raw, key, value)
    if between is not None:
        between(raw)
    apply_assignments(raw, args.overrides)
    if args.no_progress:
        raw["progress"] = False
    return raw


NOT_IN_CONFIG_FILES = frozenset({"help", "config", "overrides", "debug"})
"""argparse dests that a config file of options (:func:`options_from_file`) cannot set."""


def _option_value(action: argparse.Action, value: Any, where: str) -> Any:
    """``value`` from a config file, checked and converted as the option's argparse action."""
    if value is None:
        return None
    if action.nargs == 0:  # store_true / store_false
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value if action.const is True else not value
    if action.nargs in ("+", "*"):
        items = value if isinstance(value, list) else [value]
        if not all(isinstance(v, (str, int, float)) and not isinstance(v, bool) for v in items):
            raise ConfigError(f"{where}: expected a list of names, got {value!r}")
        return [str(v) for v in items]
    if action.type is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
    elif action.type is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        value = float(value)
    elif not isinstance(value, str):
        raise ConfigError(f"{where}: expected a string, got {value!r}")
    if action.choices is not None and value not in action.choices:
        raise ConfigError(f"{where}: unknown value {value!r}; choose from "
                          f"{sorted(action.choices)}")
    return value


def options_from_file(parser: argparse.ArgumentParser, path: str | Path,
                      extra: Container[str] = ()) -> tuple[dict[str, Any], dict[str, Any]]:
    """``--config FILE`` of a command whose settings are its options (``follow-eval``).

    The file is a mapping of option names (``episodes: 5``, ``video-format: mp4`` or
    ``video_format: mp4``) plus the keys in ``extra``; values are checked like the options
    (integers, numbers, choices, true/false for switches, a list or one string for
    options that take several names).

    Returns:
        ``(defaults, extras)``: argparse dest -> value (to pass to ``parser.set_defaults``, so
        the command line still wins), and the ``extra`` entries.

    Raises:
        ConfigError: the file is unreadable, not a mapping, has an unknown key (the message
            lists the allowed ones) or a value of the wrong kind (it names the key).
    """
    data = load_config_file(path)
    actions = {a.dest: a for a in parser._actions if a.dest not in NOT_IN_CONFIG_FILES}
    defaults: dict[str, Any] = {}
    extras: dict[str, Any] = {}
    for key, value in data.items():
        name = str(key).replace("-", "_")
        if name in extra:
            extras[name] = value
        elif name in actions:
            defaults[name] = _option_value(actions[name], value, f"--config {path}: {key}")
        else:
            allowed = sorted(set(actions) | set(extra))  # type: ignore[arg-type]
            raise ConfigError(f"--config {path}: unknown key {key!r}; allowed: {allowed}")
    return defaults, extras


def config_keys(obj: Any, prefix: str = "",
                expand: Container[str] = ()) -> list[tuple[str, Any]]:
    """``(dotted key, value)`` of every leaf of a config dataclass (for ``--help``).

    Args:
        obj: a (nested) config dataclass instance.
        prefix: dotted prefix of ``obj``'s keys.
        expand: names of dict fields whose entries are listed one by one.
    """
    out = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out += config_keys(value, f"{prefix}{f.name}.", expand)
        elif isinstance(value, dict) and value and f.name in expand:
            out += [(f"{prefix}{f.name}.{k}", v) for k, v in value.items()]
        else:
            out.append((f"{prefix}{f.name}", value))
    return out


def show(value: Any) -> str:
    """A config value as ``--help`` shows it (``none``, ``true``, ``a,b``)."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (tuple, list)) and all(isinstance(v, str) for v in value):
        return ",".join(value) if value else "[]"
    if isinstance(value, (tuple, list)):
        return ",".join(str(v) for v in value)
    return str(value)



def parse_command_line(parser: argparse.ArgumentParser, argv: Sequence[str] | None
                       ) -> tuple[argparse.Namespace | int, list[str]]:
    """A CLI's arguments: ``(args, argv)``, or ``(exit code, argv)`` when argparse stopped
    (``--help``: 0, bad options: 2). ``argv`` defaults to ``sys.argv[1:]``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return parser.parse_args(argv), argv
    except SystemExit as stop:
        return int(stop.code or 0), argv


def run_guarded(prog: str, debug: bool, body: Callable[[], int], *,
                bad_input: tuple[type[BaseException], ...] = (ConfigError,),
                interrupted: tuple[int, str | None] = (EXIT_FAILED, "interrupted")) -> int:
    """Run a CLI's ``body`` and turn failures into one stderr line and an exit code.

    Args:
        prog: the command name that starts every message.
        debug: re-raise instead (``--debug``), for a traceback.
        body: the command's work; returns its exit code.
        bad_input: exceptions that mean bad input -> ``PROG: error: ...``, exit code 2.
        interrupted: (exit code, message or None) on Ctrl-C.

    Returns:
        ``body()``'s code, 2 for bad input, the interrupt code, or 1 for anything else.
    """
    try:
        return body()
    except bad_input as err:
        if debug:
            raise
        print(f"{prog}: error: {err}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        code, message = interrupted
        if message:
            print(f"{prog}: {message}", file=sys.stderr)
        return code
    except Exception as err:
        if debug:
            raise
        print(f"{prog}: error: {type(err).__name__}: {err}", file=sys.stderr)
        return EXIT_FAILED


# ------------------------------------------------------------------ quiet mode
def quiet_warnings(*categories: type[Warning], modules: Sequence[str] = ()) -> None:
    """Silence the library warnings a command's user cannot act on.

    Always gymnasium's ``UserWarning`` s (env checker notes on our own spaces); also the
    ``UserWarning`` s of ``modules`` and every warning of ``categories``. Worker processes call
    it too: filters are per process.
    """
    for module in ("gymnasium", *modules):
        warnings.filterwarnings("ignore", category=UserWarning, module=module)
    for category in categories:
        warnings.filterwarnings("ignore", category=category)


# ------------------------------------------------------------------------ JSON
def jsonable(value: Any) -> Any:
    """A JSON-safe copy: NaN and +-inf -> None (JSON has neither), numpy scalars and arrays ->
    Python numbers and lists, tuples -> lists, mapping keys -> strings, datetimes -> ISO text."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, datetime):
        return value.isoformat(timespec="seconds")
    return value


def write_json(path: str | Path, data: Any) -> Path:
    """``data`` as indented JSON (:func:`jsonable` first), written atomically (a temporary
    file renamed over ``path``); creates the parent folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(jsonable(data), indent=2) + "\n")
    tmp.replace(path)
    return path
