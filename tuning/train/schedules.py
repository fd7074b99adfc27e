"""Schedules of the algorithm's coefficients over a run (learning rate, clip range, entropy).

In a config, a coefficient is a number (constant) or a mapping::

    ppo:
      learning_rate: {schedule: linear, start: 3.0e-4, end: 0.0}
      clip_range: {schedule: linear, start: 0.2, end: 0.05}
      ent_coef: {schedule: linear, start: 0.01, end: 0.0, end_fraction: 0.5}

``linear`` goes from ``start`` to ``end`` over the first ``end_fraction`` (default 1) of the run's
``total_timesteps`` and stays at ``end`` after; ``constant`` is ``{schedule: constant, value: v}``.

SB3 takes a schedule for ``learning_rate`` (PPO, SAC) and ``clip_range`` (PPO): a callable of the
progress remaining (1 at the start, 0 at the end), here SB3's own ``LinearSchedule`` /
``ConstantSchedule``, which pickle with the model, so a resumed run goes on with the same
schedule. PPO's ``ent_coef`` must be a number; a scheduled one starts at its first value and
:class:`CoefficientSchedule` sets it before every rollout. The progress is the run's
(``num_timesteps / total_timesteps``), so a resumed run continues the schedule where it was.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import ConstantSchedule, LinearSchedule

from follow_env.config import ConfigError

SCHEDULES = ("linear", "constant")
"""The ``schedule:`` kinds."""
SCHEDULED = {"ppo": ("learning_rate", "clip_range", "ent_coef"), "sac": ("learning_rate",)}
"""The options of each algorithm that may be a schedule mapping."""
NATIVE = ("learning_rate", "clip_range")
"""Options SB3 itself takes as a callable of the progress remaining."""


def _number(spec: Mapping[str, Any], name: str, key: str) -> float:
    value = spec.get(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{key}.{name}: expected a finite number, got {value!r}")
    return float(value)


def parse_schedule(spec: Any, key: str) -> LinearSchedule | ConstantSchedule | float:
    """The schedule a config value stands for (a number stays a number).

    Args:
        spec: a number, or a mapping with ``schedule`` and its fields (module docstring).
        key: the config key, for messages (``ppo.learning_rate``).

    Raises:
        ConfigError: an unknown kind or field, or a value that is not a finite number.
    """
    if not isinstance(spec, Mapping):
        return spec
    kind = spec.get("schedule")
    if kind not in SCHEDULES:
        raise ConfigError(f"{key}.schedule: unknown value {kind!r}; choose from "
                          f"{list(SCHEDULES)}")
    fields = {"linear": ("schedule", "start", "end", "end_fraction"),
              "constant": ("schedule", "value")}[kind]
    unknown = sorted(set(spec) - set(fields))
    if unknown:
        raise ConfigError(f"{key}.{unknown[0]}: unknown key of a {kind} schedule; allowed "
                          f"{list(fields[1:])}")
    if kind == "constant":
        return ConstantSchedule(_number(spec, "value", key))
    fraction = _number(spec, "end_fraction", key) if "end_fraction" in spec else 1.0
    if not 0.0 < fraction <= 1.0:
        raise ConfigError(f"{key}.end_fraction: must be in (0, 1], got {fraction}")
    return LinearSchedule(_number(spec, "start", key), _number(spec, "end", key), fraction)


def resolve_schedules(algo: str, options: dict[str, Any]) -> tuple[dict[str, Any],
                                                                   dict[str, Any]]:
    """Split an algorithm's options into SB3 keyword arguments and callback schedules.

    Returns:
        ``(kwargs, scheduled)``: ``kwargs`` with every native schedule as SB3's callable and
        every other scheduled option at its value at the start; ``scheduled``: option name ->
        schedule, for the options :class:`CoefficientSchedule` sets during the run.

    Raises:
        ConfigError: a schedule mapping on an option that cannot be scheduled, or a bad one.
    """
    kwargs, scheduled = dict(options), {}
    for name, value in options.items():
        if not isinstance(value, Mapping) or name == "policy_kwargs":
            continue
        if name not in SCHEDULED.get(algo, ()):
            raise ConfigError(f"{algo}.{name}: a schedule is allowed only for "
                              f"{list(SCHEDULED.get(algo, ()))}")
        schedule = parse_schedule(value, f"{algo}.{name}")
        if name in NATIVE:
            kwargs[name] = schedule
        else:
            kwargs[name] = float(schedule(1.0))
            scheduled[name] = schedule
    return kwargs, scheduled


class CoefficientSchedule(BaseCallback):
    """Sets scheduled model attributes (PPO's ``ent_coef``) before every rollout.

    Args:
        schedules: attribute name -> schedule of the progress remaining.
        total_timesteps: the run's total steps (the progress is ``num_timesteps`` of it).
    """

    def __init__(self, schedules: Mapping[str, Any], total_timesteps: int) -> None:
        super().__init__()
        self.schedules = dict(schedules)
        self.total_timesteps = int(total_timesteps)

    def progress_remaining(self) -> float:
        """1 at the start of the run, 0 at its end."""
        return min(max(1.0 - self.num_timesteps / self.total_timesteps, 0.0), 1.0)

    def _on_rollout_start(self) -> None:
        remaining = self.progress_remaining()
        for name, schedule in self.schedules.items():
            setattr(self.model, name, float(schedule(remaining)))

    def _on_step(self) -> bool:
        return True
