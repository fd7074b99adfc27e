"""Plumbing shared by the command-line tools: YAML config files, ``--set KEY=VALUE``, one-line
argparse errors, ``--help`` listings of every config key.

Every CLI here follows optuna/cli.py: ``main(argv=None) -> int`` returns the exit code, bad
input is one ``PROG: error: ...`` line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable, Container, Sequence
from pathlib import Path
from typing import Any

from follow_env.config import ConfigError, parse_yaml, read_yaml

EXIT_CONFIG = 2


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


def parse_value(raw: str) -> Any:
    """A command-line value as YAML, with ``3e-4``-style numbers read as floats."""
    try:
        value = parse_yaml(raw, "value") if raw.strip() else None
    except ConfigError:
        return raw
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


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
    """``"KEY=VALUE"`` -> (key, value parsed by :func:`parse_value`)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set: expected KEY=VALUE, got {text!r}")
    return key.strip(), parse_value(raw)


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


EXIT_FAILED = 1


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
