"""Validated dataclass configs built from plain mappings (YAML, ``gym.make`` kwargs).

Every config in follow-env is a frozen dataclass. :func:`from_mapping` builds one from a
mapping, rejecting unknown keys and wrong types with a :class:`ConfigError` that names the
field by its dotted path (``"motion.pid_x.kp"``). Range checks live in each dataclass's
``__post_init__`` and raise through :func:`require`, so the message names the field too.

Config *files* are read by :func:`read_yaml`, the one YAML reader of follow-env: every way a
file can be unusable (missing, a directory, not UTF-8 text, a YAML syntax error, a duplicate
key, no permission) is one :class:`ConfigError` line naming the file.

Only the standard library and PyYAML (imported by :func:`read_yaml` when a file is read) are
used, so the controller stays runnable on a robot. This is the package's ground floor: it
imports nothing of ``follow_env``, and the controller, the world, the sensors, the env and the
tuners all build their configs on it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import re
import types
import typing
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A config value is unknown, of the wrong type or out of range; the message names it."""


class ConfigFileNotFoundError(ConfigError, FileNotFoundError):
    """A config or scenario file does not exist: a :class:`ConfigError` (one line, exit code 2
    in the CLIs) that ``except FileNotFoundError`` also catches."""


def with_prefix(path: str, message: str) -> str:
    """``message`` ("field: what is wrong") with ``path`` put in front of its field.

    ``with_prefix("controller", "avoidance.form: ...")`` is ``"controller.avoidance.form:
    ..."``; a message already starting with ``path`` (followed by ``.``, ``[`` or ``:``) is
    returned as it is.
    """
    if not path:
        return message
    if message.startswith((f"{path}.", f"{path}[", f"{path}:")):
        return message
    if message.startswith("["):
        return f"{path}{message}"
    return f"{path}.{message}"


@contextlib.contextmanager
def field_prefix(path: str) -> Iterator[None]:
    """Put ``path`` in front of the field of any :class:`ConfigError` raised inside.

    For code that builds a nested config from a sub-mapping without knowing where that
    mapping sits::

        with field_prefix("controller"):
            config = ControllerConfig.from_dict(kwargs["controller"])

    turns ``"avoidance: unknown key 'fomr'; ..."`` into
    ``"controller.avoidance: unknown key 'fomr'; ..."``.
    """
    try:
        yield
    except ConfigFileNotFoundError:
        raise
    except ConfigError as err:
        raise ConfigError(with_prefix(path, str(err))) from None


def number_text_hint(value: Any) -> str:
    """Why a number-looking string is text, or ``""``.

    PyYAML reads YAML 1.1: a float needs a dot, and an exponent needs its sign, so
    ``1.0e+300``, ``3.0e-4`` and ``.inf`` are numbers but ``1.0e300``, ``1e300``, ``1e-3`` and
    ``inf`` are strings. The hint names the spelling PyYAML reads as the same number.
    """
    if not isinstance(value, str):
        return ""
    text = value.strip()
    try:
        number = float(text.replace("_", ""))
    except ValueError:
        return ""
    if not math.isfinite(number):
        spelled = ".nan" if math.isnan(number) else ("-.inf" if number < 0 else ".inf")
        return f" (PyYAML reads this as text; it spells this number {spelled})"
    m = re.fullmatch(r"([-+]?)(\d*)(?:\.(\d*))?[eE]([-+]?)(\d+)", text)
    if m is None:  # no exponent: a quoted number is text on purpose
        return ""
    sign, whole, frac, exp_sign, exp = m.groups()
    spelled = f"{sign}{whole or '0'}.{frac or '0'}e{exp_sign or '+'}{exp}"
    return (f" (PyYAML reads a number with an exponent only with a dot and a signed "
            f"exponent, so this is text: write {spelled})")


def require(condition: bool, field: str, message: str) -> None:
    """Raise :class:`ConfigError` ``"{field}: {message}"`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(f"{field}: {message}")


def require_positive(obj: Any, names: typing.Iterable[str], *, allow_zero: bool = False,
                     unit: str = "") -> None:
    """Raise :class:`ConfigError` naming the first field of ``obj`` among ``names`` that is
    not finite and ``> 0`` (``>= 0`` with ``allow_zero``); ``unit`` (e.g. ``" [m]"``) follows
    the bound in the message."""
    bound = ">= 0" if allow_zero else "> 0"
    for name in names:
        value = getattr(obj, name)
        ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
        require(ok, name, f"must be {bound}{unit}, got {value}")


def require_fraction_or_none(value: float | None, field: str) -> None:
    """Raise :class:`ConfigError` unless ``value`` is ``None`` or in [0, 1] (a difficulty)."""
    if value is not None:
        require(0.0 <= value <= 1.0, field, f"must be in [0, 1] or null, got {value}")


def choice(value: str, field: str, allowed: typing.Iterable[str]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise naming field and choices."""
    allowed = sorted(allowed)
    if value not in allowed:
        raise ConfigError(f"{field}: unknown value {value!r}; choose from {allowed}")
    return value


def _shown(value: Any) -> str:
    """A wrong value in a message; a number read as text says so (:func:`number_text_hint`)."""
    hint = number_text_hint(value)
    return f"the text {value!r}{hint}" if hint else repr(value)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _convert(value: Any, hint: Any, path: str) -> Any:
    """Convert ``value`` to the annotated type ``hint`` or raise a ConfigError for ``path``."""
    origin = get_origin(hint)
    if hint is Any:
        return value
    if origin in (Union, types.UnionType):
        args = get_args(hint)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, path)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[-1] if errors else f"{path}: invalid value {value!r}")
    if origin is Literal:
        allowed = get_args(hint)
        if value not in allowed:
            raise ConfigError(f"{path}: unknown value {value!r}; choose from {list(allowed)}")
        return value
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        return from_mapping(hint, value, path)
    if origin is tuple:
        args = get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin in (dict, Mapping) or hint is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: expected a mapping, got {type(value).__name__}")
        return dict(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true/false, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {_shown(value)}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {_shown(value)}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        return value
    return value


def from_mapping(cls: type[T], data: Mapping[str, Any] | None, path: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; missing keys take the dataclass defaults.

    Args:
        cls: a dataclass type whose fields carry type hints.
        data: the mapping to read; ``None`` means all defaults.
        path: dotted prefix used in error messages.

    A dataclass may declare ``RENAMED_KEYS: ClassVar[dict[str, str]]`` (old key -> new key):
    an old key is then refused with a message naming the new one.

    Raises:
        ConfigError: unknown key (or a renamed one, naming its new name), wrong type, or a
            range check in ``__post_init__`` failed.
    """
    if data is None:
        data = {}
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        where = path or cls.__name__
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__} {data!r}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = path or cls.__name__
        renamed: Mapping[str, str] = getattr(cls, "RENAMED_KEYS", {})
        for key in unknown:
            if key in renamed:
                raise ConfigError(f"{_join(path, key)}: renamed to {renamed[key]!r}; write "
                                  f"{_join(path, renamed[key])} instead")
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r}; allowed keys are {sorted(fields)}"
        )
    kwargs = {key: _convert(value, hints[key], _join(path, key)) for key, value in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as err:
        message = with_prefix(path, str(err))
        if message != str(err):
            raise ConfigError(message) from None
        raise


def merge(base: Mapping[str, Any], override: Mapping[str, Any] | None) -> dict[str, Any]:
    """Deep-merge ``override`` into a copy of ``base`` (mappings merge, other values replace)."""
    out: dict[str, Any] = {
        k: (merge(v, {}) if isinstance(v, Mapping) else v) for k, v in base.items()
    }
    for key, value in (override or {}).items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def to_mapping(obj: Any) -> Any:
    """Turn a (nested) config dataclass into plain dicts/lists, for YAML and JSON."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, Mapping):
        return {k: to_mapping(v) for k, v in obj.items()}
    return obj


# ------------------------------------------------------------------ YAML files
class UniqueKeyLoader(yaml.SafeLoader):
    """A PyYAML ``SafeLoader`` that rejects a mapping key given twice (PyYAML keeps the last
    silently), naming the key and both lines."""

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:  # an unhashable key: PyYAML reports it itself
                    continue
                line = key_node.start_mark.line + 1
                if first is not None:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} at line {line} (first at line "
                        f"{first})", key_node.start_mark)
                seen[key] = line
        return super().construct_mapping(node, deep=deep)


def _yaml_problem(err: Exception) -> str:
    """One line for a PyYAML error: the problem and where it is."""
    problem = getattr(err, "problem", None)
    mark = getattr(err, "problem_mark", None)
    if isinstance(err, yaml.constructor.ConstructorError) and problem and \
            problem.startswith("duplicate key"):
        return problem
    where = f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    text = problem or str(err).splitlines()[0]
    return f"syntax error at {where}: {text}" if where else f"syntax error: {text}"


def read_yaml(path: str | os.PathLike[str], what: str = "file") -> Any:
    """Read one YAML file; the single reader of config, curve and scenario files.

    Args:
        path: the file.
        what: the option or field the file was given for (``"--config"``,
            ``"scenario"``, ``"curves"``); every message starts with it.

    Returns:
        The parsed document (``None`` for an empty file).

    Raises:
        ConfigFileNotFoundError: no such file (``"{what}: file not found: {path}"``); also a
            ``FileNotFoundError``.
        ConfigError: one line naming the file: it is a directory, it cannot be read
            (permission denied), it is not UTF-8 text (the first bad byte and its offset), or
            it is not valid YAML (syntax error with line and column, or a mapping key given
            twice with both lines: PyYAML would keep the last one silently).
    """
    path = Path(path)
    where = f"{what}: {path}"
    if path.is_dir():
        raise ConfigError(f"{where} is a directory, not a YAML file")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigFileNotFoundError(f"{what}: file not found: {path}") from None
    except PermissionError:
        raise ConfigError(f"{where}: permission denied (cannot read the file)") from None
    except NotADirectoryError:
        raise ConfigFileNotFoundError(f"{what}: file not found: {path} (a parent is a file, "
                                      "not a folder)") from None
    except OSError as err:
        raise ConfigError(f"{where}: cannot read: {err.strerror or err}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{where} is not UTF-8 text (byte 0x{data[err.start]:02x} at offset "
                          f"{err.start}); expected a YAML file") from None
    if "\x00" in text:
        raise ConfigError(f"{where} is not text (it contains NUL bytes); expected a YAML file")
    return parse_yaml(text, where)


def parse_yaml(text: str, where: str = "YAML") -> Any:
    """Parse YAML text the way :func:`read_yaml` reads a file (PyYAML's safe loader, duplicate
    mapping keys rejected).

    Raises:
        ConfigError: ``"{where}: not valid YAML: syntax error at line L, column C: ..."`` or
            ``"{where}: not valid YAML: duplicate key 'k' at line L (first at line F)"``.
    """
    try:
        return yaml.load(text, Loader=UniqueKeyLoader)  # a SafeLoader subclass
    except yaml.YAMLError as err:
        raise ConfigError(f"{where}: not valid YAML: {_yaml_problem(err)}") from None
