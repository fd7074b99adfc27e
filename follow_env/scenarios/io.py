"""Scenario files: YAML in the scenario format, checked entry by entry, then for feasibility.

World frame, metres, seconds, radians::

    version: 1
    name: hall_with_pillars
    duration: 40.0
    robot: {pose: [0.0, 0.0, 0.0]}            # x, y, yaw
    person: {waypoints: [[1.5, 0.0], [6.0, 0.0], [9.0, 2.0]], speed: 1.0, height: 1.6}
    obstacles:
      - {type: circle, center: [3.0, 0.3], radius: 0.35}
      - {type: box, center: [5.0, -1.0], size: [1.0, 0.6], angle: 0.0}
      - {type: wall, start: [0.0, 2.0], end: [10.0, 2.0], thickness: 0.1}
      - {type: pedestrian, waypoints: [[7.0, -3.0], [7.0, 3.0]], speed: 0.8, radius: 0.25}

Required: ``version``, ``name``, ``duration``, ``person`` (with ``waypoints``). Optional:
``robot`` (default pose ``[0, 0, 0]``), ``obstacles``, ``family``, ``seed``, ``difficulty``,
and the person's and pedestrians' other keys (see :class:`PersonSpec`, :class:`Pedestrian`).
Pedestrians are listed among the obstacles (``type: pedestrian``) and land in
``Scenario.pedestrians``. A bad file raises :class:`ConfigError` naming the entry and the
field -- ``"obstacles[2].radius: must be > 0, got -1"`` -- and unknown keys and unknown
obstacle types name the allowed ones. ``duration`` is at most
:data:`~follow_env.scenarios.spec.MAX_DURATION` (an hour).

The file is read by :func:`follow_env.config.read_yaml`: a missing file, a
directory, a binary file, a YAML syntax error or a key given twice is one line naming the file.

**Feasibility.** :func:`load_scenario` also runs :func:`~follow_env.scenarios.check_feasible`
(default robot footprint :data:`~follow_env.scenarios.feasibility.ROBOT_RADIUS` and
:data:`~follow_env.scenarios.feasibility.MARGIN`) and refuses an infeasible file with its
first problem, e.g. ``"door.yaml: infeasible: the person's path passes 0 m from obstacles[1]
near (5.00, 0.00); needs >= 0.35 m"``: a person walking through a wall scores 0 for every
controller and says nothing about them. To run such a file on purpose (a test of what a
controller does when the person is unreachable) pass ``check=False``, give ``follow-eval``
``--allow-infeasible``, or set the environment variable :data:`ALLOW_INFEASIBLE_ENV` to ``1``
(what ``--allow-infeasible`` does, so its worker processes and the env's own loads of the file
inherit it). :func:`scenario_from_dict` and :func:`scenario_from_yaml` never check: a
programmatic scenario is taken as built.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml

from follow_env.config import (
    ConfigError,
    choice,
    from_mapping,
    parse_yaml,
    read_yaml,
    to_mapping,
)
from follow_env.scenarios.spec import (
    OBSTACLE_TYPES,
    Pedestrian,
    PersonSpec,
    Scenario,
)

__all__ = [
    "ALLOW_INFEASIBLE_ENV",
    "ENTRY_TYPES",
    "InfeasibleScenarioError",
    "allowing_infeasible",
    "infeasible_allowed",
    "load_scenario",
    "save_scenario",
    "scenario_from_dict",
    "scenario_from_yaml",
    "scenario_to_dict",
    "scenario_to_yaml",
]

T = TypeVar("T")

ENTRY_TYPES: dict[str, type] = {**OBSTACLE_TYPES, Pedestrian.kind: Pedestrian}
"""Classes of the ``obstacles:`` entries by their ``type:``."""

TOP_KEYS = ("version", "name", "duration", "robot", "person", "obstacles", "family", "seed",
            "difficulty")

# keys always written, as in the module docstring's example; the others only when not default
_ALWAYS = {
    PersonSpec: ("waypoints", "speed", "height"),
    Pedestrian: ("waypoints", "speed", "radius"),
}


@dataclass(frozen=True)
class _Header:
    """The top-level scalars, typed by ``from_mapping``."""

    version: int
    name: str
    duration: float
    family: str = "custom"
    seed: int | None = None
    difficulty: float | None = None


@dataclass(frozen=True)
class _Robot:
    """The ``robot:`` section."""

    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for i, value in enumerate(self.pose):
            if not math.isfinite(value):
                raise ConfigError(f"pose[{i}]: must be finite, got {value!r}")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _build(cls: type[T], data: Any, path: str, ignore: Iterable[str] = ()) -> T:
    """``from_mapping`` plus the checks it leaves out: required keys, allowed keys named.

    Args:
        cls: the dataclass to build.
        data: its mapping.
        path: where it sits in the file, e.g. ``"obstacles[2]"`` ("" at the top).
        ignore: keys allowed in ``data`` but not passed on (``type``).
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path or 'scenario'}: expected a mapping, got {data!r}")
    ignore = tuple(ignore)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    allowed = sorted([f.name for f in fields] + list(ignore))
    for key in data:
        if key not in allowed:
            raise ConfigError(f"{path or 'scenario'}: unknown key {key!r}; allowed keys are "
                              f"{allowed}")
    for f in fields:
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required and f.name not in data:
            raise ConfigError(f"{_join(path, f.name)}: required")
    return from_mapping(cls, {k: v for k, v in data.items() if k not in ignore}, path)


def _entry(data: Any, index: int) -> Any:
    """One ``obstacles:`` entry -> a static obstacle or a Pedestrian."""
    path = f"obstacles[{index}]"
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: expected a mapping with a 'type' key, got {data!r}")
    if "type" not in data:
        raise ConfigError(f"{path}.type: required; choose from {sorted(ENTRY_TYPES)}")
    kind = data["type"]
    if not isinstance(kind, str):
        raise ConfigError(f"{path}.type: expected a string; choose from {sorted(ENTRY_TYPES)}")
    choice(kind, f"{path}.type", ENTRY_TYPES)
    return _build(ENTRY_TYPES[kind], data, path, ignore=("type",))


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Build a :class:`Scenario` from the mapping of a scenario file.

    Raises:
        ConfigError: naming the entry and the field.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"scenario: expected a mapping, got {type(data).__name__}")
    for key in data:
        if key not in TOP_KEYS:
            raise ConfigError(f"{key}: unknown key; allowed keys are {sorted(TOP_KEYS)}")
    header = _build(_Header, {k: data[k] for k in data if k in
                              ("version", "name", "duration", "family", "seed", "difficulty")},
                    "")
    robot = _build(_Robot, data.get("robot") or {}, "robot")
    if "person" not in data:
        raise ConfigError("person: required (a mapping with waypoints, speed, height)")
    person = _build(PersonSpec, data["person"], "person")
    entries = data.get("obstacles") or []
    if not isinstance(entries, list):
        raise ConfigError(f"obstacles: expected a list, got {type(entries).__name__}")
    items = [_entry(entry, i) for i, entry in enumerate(entries)]
    return Scenario(version=header.version, name=header.name, duration=header.duration,
                    robot_pose=robot.pose, person=person,
                    obstacles=tuple(o for o in items if not isinstance(o, Pedestrian)),
                    pedestrians=tuple(o for o in items if isinstance(o, Pedestrian)),
                    family=header.family, seed=header.seed, difficulty=header.difficulty)


class _Flow(list):
    """A list written in YAML flow style (``[x, y]``)."""


class _FlowMap(dict):
    """A mapping written in YAML flow style (``{type: circle, ...}``)."""


class _Dumper(yaml.SafeDumper):
    """SafeDumper that writes points and obstacle entries on one line, as in the example of
    the module docstring."""


_Dumper.add_representer(_Flow, lambda d, v: d.represent_sequence(
    "tag:yaml.org,2002:seq", v, flow_style=True))
_Dumper.add_representer(_FlowMap, lambda d, v: d.represent_mapping(
    "tag:yaml.org,2002:map", v.items(), flow_style=True))


def _flow(value: Any) -> Any:
    """Lists of numbers as flow-style lists (``[x, y]``); a list of points stays a block
    list of flow-style points, one per line."""
    if isinstance(value, (list, tuple)):
        if any(isinstance(v, (list, tuple)) for v in value):
            return [_flow(v) for v in value]
        return _Flow(value)
    return value


def _fields(obj: Any) -> dict[str, Any]:
    """The dataclass's fields as plain YAML values; optional ones only when not default."""
    always = _ALWAYS.get(type(obj))
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if always is not None and f.name not in always and value == f.default:
            continue
        out[f.name] = _flow(to_mapping(value))
    return out


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The file mapping of a scenario (inverse of :func:`scenario_from_dict`)."""
    out: dict[str, Any] = {"version": scenario.version, "name": scenario.name,
                           "duration": scenario.duration,
                           "robot": {"pose": list(scenario.robot_pose)},
                           "person": _fields(scenario.person),
                           "obstacles": [{"type": o.kind, **_fields(o)}
                                         for o in (*scenario.obstacles, *scenario.pedestrians)]}
    for key in ("family", "seed", "difficulty"):
        value = getattr(scenario, key)
        if value is not None and not (key == "family" and value == "custom"):
            out[key] = value
    return out


def scenario_to_yaml(scenario: Scenario) -> str:
    """The scenario as YAML text (floats written exactly, so reading it back is lossless)."""
    data = scenario_to_dict(scenario)
    data["robot"] = _FlowMap(pose=_Flow(data["robot"]["pose"]))
    data["obstacles"] = [_FlowMap(entry) for entry in data["obstacles"]]
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, width=100)


def scenario_from_yaml(text: str) -> Scenario:
    """Parse scenario YAML text (a key given twice is an error; feasibility is not checked)."""
    return scenario_from_dict(parse_yaml(text, "scenario file"))


ALLOW_INFEASIBLE_ENV = "FOLLOW_ENV_ALLOW_INFEASIBLE"
"""Environment variable: ``1`` makes :func:`load_scenario` (with ``check=None``) accept
infeasible files."""


class InfeasibleScenarioError(ConfigError):
    """A scenario file fails :func:`~follow_env.scenarios.check_feasible`; the message names
    the file, the first problem (with the entry) and how to run it anyway."""


def infeasible_allowed() -> bool:
    """Whether :data:`ALLOW_INFEASIBLE_ENV` is set to ``1`` in this process."""
    return os.environ.get(ALLOW_INFEASIBLE_ENV, "") == "1"


@contextlib.contextmanager
def allowing_infeasible(allow: bool = True) -> Iterator[None]:
    """Set :data:`ALLOW_INFEASIBLE_ENV` while inside (processes started inside inherit it);
    the previous value is restored on exit. ``allow=False`` does nothing."""
    if not allow:
        yield
        return
    before = os.environ.get(ALLOW_INFEASIBLE_ENV)
    os.environ[ALLOW_INFEASIBLE_ENV] = "1"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(ALLOW_INFEASIBLE_ENV, None)
        else:
            os.environ[ALLOW_INFEASIBLE_ENV] = before


_FEASIBLE: dict[tuple[str, int, int], tuple[str, ...]] = {}  # file identity -> problems


def _problems(path: Path, scenario: Scenario) -> tuple[str, ...]:
    """check_feasible's problems, cached per file version (the env may load a file often)."""
    from follow_env.scenarios.feasibility import check_feasible

    try:
        stat = path.stat()
        key: tuple[str, int, int] | None = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    except OSError:
        key = None
    if key is not None and key in _FEASIBLE:
        return _FEASIBLE[key]
    problems = check_feasible(scenario).problems
    if key is not None:
        if len(_FEASIBLE) > 256:
            _FEASIBLE.clear()
        _FEASIBLE[key] = problems
    return problems


def load_scenario(path: str | Path, check: bool | None = None) -> Scenario:
    """Read a scenario file and check that it is feasible.

    Args:
        path: the YAML file.
        check: run :func:`~follow_env.scenarios.check_feasible` and refuse an infeasible
            file; ``None`` (default) checks unless :data:`ALLOW_INFEASIBLE_ENV` is ``1``,
            ``False`` takes the file as written (see the module docstring).

    Raises:
        ConfigFileNotFoundError: no such file (a :class:`ConfigError` and a
            ``FileNotFoundError``).
        ConfigError: the file is a directory, not UTF-8, not valid YAML or has a key twice
            (one line naming it, see :func:`~follow_env.config.read_yaml`), or an
            entry is bad: ``"<path>: obstacles[2].radius: must be > 0, got -1"``.
        InfeasibleScenarioError: ``check`` and the scenario is infeasible:
            ``"<path>: infeasible: <first problem> ...; ..."``.
    """
    path = Path(path)
    data = read_yaml(path, "scenario")
    try:
        scenario = scenario_from_dict(data)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
    if check is None:
        check = not infeasible_allowed()
    if check:
        problems = _problems(path, scenario)
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise InfeasibleScenarioError(
                f"{path}: infeasible: {problems[0]}{more}; fix the file, or run it on purpose "
                "with load_scenario(path, check=False) or follow-eval --allow-infeasible")
    return scenario


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    """Write a scenario file (atomically: a temporary file renamed into place)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(scenario_to_yaml(scenario))
    tmp.replace(path)
