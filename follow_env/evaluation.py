"""Running controllers over scenario batches: one rollout path for the tuner, trainer and evaluator.

A *policy* is anything with SB3's ``predict(obs, state=None, episode_start=None,
deterministic=True) -> (action, state)``; a fixed set of curves is :class:`ConstantPolicy`
(the env's action held for the whole episode), a PPO model is itself such a policy. An
:class:`EpisodeSpec` names one scenario exactly (family, seed, difficulty), so every
controller is scored on identical scenarios.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np

from follow_env.metrics import METRIC_NAMES


class Policy(Protocol):
    """SB3's ``PolicyPredictor`` shape."""

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


class ConstantPolicy:
    """Always the same action: the fixed-curve controller (what the Optuna tuner searches).

    Args:
        action: (n,) normalised curve vector in [-1, 1].
    """

    def __init__(self, action: Sequence[float] | np.ndarray) -> None:
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if np.ndim(observation) == 2:  # a VecEnv batch
            return np.tile(self.action, (len(observation), 1)), state
        return self.action.copy(), state


@dataclass(frozen=True)
class EpisodeSpec:
    """One exactly reproducible episode: scenario family, scenario seed, difficulty."""

    family: str
    seed: int
    difficulty: float

    def options(self) -> dict[str, Any]:
        """``reset(options=...)`` that replays this scenario."""
        return {"family": self.family, "scenario_seed": self.seed, "difficulty": self.difficulty}


def episode_specs(split: str, families: Iterable[str], n_per_family: int, start: int = 0,
                  difficulty: float | None = None) -> list[EpisodeSpec]:
    """``n_per_family`` scenarios of each family from ``split``'s seeds (disjoint splits).

    With ``difficulty=None`` each scenario's difficulty is drawn from ``U(0.2, 1.0)`` by a
    generator seeded with its scenario seed, so it is the same for every controller.
    """
    from follow_env.scenarios import seeds_for

    specs = []
    for family in families:
        for seed in seeds_for(split, family, n_per_family, start):
            level = difficulty
            if level is None:
                level = float(np.random.default_rng(seed).uniform(0.2, 1.0))
            specs.append(EpisodeSpec(family, int(seed), float(level)))
    return specs


def run_episode(env: Any, policy: Policy, spec: EpisodeSpec, seed: int = 0,
                on_step: Callable[[Any, dict], None] | None = None) -> dict[str, Any]:
    """Roll ``policy`` out for one episode of ``spec``; return its metrics and return.

    Args:
        env: a PersonFollowEnv (optionally wrapped).
        policy: SB3-style predictor.
        spec: the scenario to play.
        seed: the env seed (sensor noise); the scenario itself comes from ``spec``.
        on_step: called with ``(env, info)`` after every step (for trajectory plots).
    """
    obs, _ = env.reset(seed=seed, options=spec.options())
    state, start, total, steps = None, True, 0.0, 0
    while True:
        action, state = policy.predict(obs, state=state, episode_start=np.array([start]),
                                       deterministic=True)
        start = False
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        steps += 1
        if on_step is not None:
            on_step(env, info)
        if terminated or truncated:
            break
    metrics = dict(info.get("episode_metrics", {}))
    metrics.update(asdict(spec))
    metrics["return"] = total
    metrics["steps"] = steps
    metrics["sim_fault"] = info.get("sim_fault")
    return metrics


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Mean of every metric over episodes, plus ``success_rate``, ``collision_rate`` and
    the standard error of each mean (``<metric>_se``)."""
    out: dict[str, float] = {"episodes": float(len(rows))}
    if not rows:
        return out
    names = [m for m in METRIC_NAMES if m in rows[0]] + ["return"]
    for name in names:
        values = np.asarray([r[name] for r in rows], dtype=float)
        values = values[np.isfinite(values)]
        mean = float(values.mean()) if len(values) else math.nan
        se = float(values.std(ddof=1) / math.sqrt(len(values))) if len(values) > 1 else 0.0
        out[name] = mean
        out[f"{name}_se"] = se
    out["success_rate"] = out["success"]
    out["success_rate_se"] = out["success_se"]
    collided = np.asarray([r["collisions"] > 0 for r in rows], dtype=float)
    out["collision_rate"] = float(collided.mean())
    out["collision_rate_se"] = (float(collided.std(ddof=1) / math.sqrt(len(rows)))
                                if len(rows) > 1 else 0.0)
    return out
