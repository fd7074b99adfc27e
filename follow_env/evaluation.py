"""Running controllers over scenario batches: one rollout path for the tuner, trainer and evaluator.

A *policy* is anything with SB3's ``predict(obs, state=None, episode_start=None,
deterministic=True) -> (action, state)``; a fixed set of curves is :class:`ConstantPolicy`
(the env's action held for the whole episode), a PPO model is itself such a policy. An
:class:`EpisodeSpec` names one scenario exactly (family, seed, difficulty, or a scenario
file), and :func:`env_seed` gives the env seed (sensor noise) of an episode, so every
controller is scored on identical scenarios and identical noise.

:func:`summarize` gives each metric's mean, its standard error (``<metric>_se``) and a 95 %
confidence interval (``<metric>_ci_low``, ``<metric>_ci_high``): Student's t interval for the
means, Wilson's score interval for the rates (success, collision), which stays inside [0, 1]
and is not empty when every episode succeeds or fails.
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from statistics import NormalDist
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
    """One exactly reproducible episode: scenario family, scenario seed, difficulty.

    Attributes:
        family: scenario family (for a scenario file: the file's scenario name).
        seed: scenario seed; for a scenario file, the episode index (it only shifts the env
            seed, the scenario itself is the file's).
        difficulty: family difficulty in [0, 1] (NaN for a scenario file).
        scenario_file: a scenario YAML path, or ``None`` for a generated scenario.
    """

    family: str
    seed: int
    difficulty: float
    scenario_file: str | None = None

    def options(self) -> dict[str, Any]:
        """``reset(options=...)`` that replays this scenario."""
        if self.scenario_file is not None:
            return {"scenario": _load_scenario_file(self.scenario_file)}
        return {"family": self.family, "scenario_seed": self.seed, "difficulty": self.difficulty}

    def scenario(self) -> Any:
        """The :class:`~follow_env.scenarios.Scenario` this spec names: the one
        ``reset(options=self.options())`` plays (``reset(options={"scenario": ...})`` with it
        plays the same episode)."""
        if self.scenario_file is not None:
            return _load_scenario_file(self.scenario_file)
        from follow_env.scenarios import generate

        return generate(self.family, self.seed, self.difficulty)


def _load_scenario_file(path: str) -> Any:
    from follow_env.scenarios import load_scenario

    return load_scenario(path)


def env_seed(spec: EpisodeSpec, seed: int = 0) -> int:
    """Env seed (sensor noise) of an episode, ``seed + spec.seed``: the same for every
    controller scored on ``spec`` (the tuner uses the same rule)."""
    return int(seed) + int(spec.seed)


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


def scenario_file_specs(paths: Iterable[str | Path], n_per_file: int) -> list[EpisodeSpec]:
    """``n_per_file`` episodes of each scenario file (episode ``i`` has ``seed = i``).

    Raises:
        ConfigError: a file is missing or not a valid scenario (the message names it).
    """
    from follow_env.config import ConfigError

    specs = []
    for path in paths:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"scenarios: file not found: {path}")
        scenario = _load_scenario_file(str(path))
        specs += [EpisodeSpec(scenario.name, i, math.nan, str(path)) for i in range(n_per_file)]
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


class EpisodeRunner:
    """Episodes played on the slots of a vector env as they are submitted: a queue that
    keeps the N sub-envs busy.

    The N sub-envs of ``envs`` (a ``PersonFollowVectorEnv`` made with
    ``autoreset_mode="Disabled"``) start on the first N episodes submitted; whenever an
    episode ends, its row goes to the episode's ``on_done`` (which may submit more episodes)
    and its slot takes the next episode of the queue (episodes are of unequal length). An
    episode of ``spec`` is played with env seed :func:`env_seed` ``(spec, seed)``, the spec's
    scenario (reset option ``scenario``, what ``spec.options()`` plays) and its own
    ``options`` (e.g. ``curves`` and ``form``, the episode's own controller); a sub-env plays
    exactly what a single env plays with that seed and those options, so each row equals
    :func:`run_episode`'s, whatever N, whatever else shares the batch and whatever the order.

    A runner builds the scenario of each spec once (:meth:`EpisodeSpec.scenario`, kept for
    the last :attr:`SCENARIOS_KEPT` distinct specs) and starts its episodes with
    ``{"scenario": ...}``: a tuner's racing replays the same common episodes for every trial,
    and a scenario costs a few milliseconds to generate and check for feasibility.

    Args:
        envs: the vector env (Disabled autoreset).
        policy: SB3-style predictor; it gets the (N, n_obs) observations and returns (N, n)
            actions (rows of idle slots, and of episodes with their own ``curves``, are not
            read).
        seed: base of the env seeds.

    Raises:
        ValueError: the env is not in Disabled autoreset mode.
    """

    SCENARIOS_KEPT = 4096
    """Distinct specs whose scenarios a runner keeps (the least recently played go first)."""

    def __init__(self, envs: Any, policy: Policy, seed: int = 0) -> None:
        mode = getattr(envs, "autoreset_mode", None)
        if mode is None or getattr(mode, "value", mode) != "Disabled":
            raise ValueError("EpisodeRunner: the vector env must be made with "
                             "autoreset_mode='Disabled' (slots are refilled from the queue)")
        self.envs = envs
        self.policy = policy
        self.seed = int(seed)
        self.queue: deque[tuple[EpisodeSpec, dict[str, Any], Callable[[dict], None]]] = deque()
        self.episodes = 0  # episodes played to their end
        self.busy = 0  # slots playing an episode
        self.scenarios: OrderedDict[EpisodeSpec, Any] = OrderedDict()  # spec -> its scenario

    def scenario(self, spec: EpisodeSpec) -> Any:
        """The scenario of ``spec``, built the first time it is asked for."""
        scenario = self.scenarios.get(spec)
        if scenario is None:
            scenario = self.scenarios[spec] = spec.scenario()
            while len(self.scenarios) > self.SCENARIOS_KEPT:
                self.scenarios.popitem(last=False)
        else:
            self.scenarios.move_to_end(spec)
        return scenario

    @property
    def spare(self) -> int:
        """Slots that the queue will not fill at the next refill (idle capacity)."""
        return max(0, self.envs.num_envs - self.busy - len(self.queue))

    def submit(self, spec: EpisodeSpec, on_done: Callable[[dict[str, Any]], None],
               options: dict[str, Any] | None = None) -> None:
        """Queue one episode of ``spec`` (with reset ``options`` added to the spec's own);
        ``on_done(row)`` gets its row (:func:`run_episode`'s keys) when it ends."""
        self.queue.append((spec, dict(options or {}), on_done))

    def run(self) -> None:
        """Play until the queue is empty and every slot is idle.

        Raises:
            ValueError: fewer episodes are queued at the start than the env has sub-envs
                (every world of a batch must have begun before its first step).
        """
        envs = self.envs
        n = envs.num_envs
        if len(self.queue) < n:
            raise ValueError(f"run_episodes: {len(self.queue)} episode(s) for a vector env of "
                             f"{n} sub-envs; make it with num_envs <= {len(self.queue)}")
        slots: list[tuple[EpisodeSpec, Callable[[dict], None]] | None] = [None] * n
        returns = np.zeros(n)
        steps = np.zeros(n, dtype=np.int64)
        starts = np.ones(n, dtype=bool)

        def refill(free: np.ndarray) -> np.ndarray | None:
            mask = np.zeros(n, dtype=bool)
            seeds: list[int | None] = [None] * n
            options: list[dict[str, Any] | None] = [None] * n
            for i in np.flatnonzero(free):
                if not self.queue:
                    slots[i] = None
                    continue
                spec, extra, on_done = self.queue.popleft()
                slots[i] = (spec, on_done)
                mask[i] = True
                seeds[i] = env_seed(spec, self.seed)
                options[i] = {"scenario": self.scenario(spec), **extra}
            if not mask.any():
                return None
            self.busy += int(mask.sum())
            obs, _ = envs.reset(seed=seeds, options={"reset_mask": mask, "episodes": options})
            returns[mask] = 0.0
            steps[mask] = 0
            starts[mask] = True
            return obs

        obs = refill(np.ones(n, dtype=bool))
        state = None
        while obs is not None:
            action, state = self.policy.predict(obs, state=state, episode_start=starts.copy(),
                                                deterministic=True)
            starts[:] = False
            obs, reward, terminated, truncated, info = envs.step(action)
            active = np.array([slot is not None for slot in slots])
            returns += np.where(active, reward, 0.0)
            steps += active
            ended = active & (terminated | truncated)
            if not ended.any():
                continue
            metrics = info.get("episode_metrics", {})
            faults = info.get("sim_fault")
            fault_mask = info.get("_sim_fault")
            done = []
            for i in np.flatnonzero(ended):
                spec, on_done = slots[i]
                row = {name: values[i] if values.dtype == object else float(values[i])
                       for name, values in metrics.items() if not name.startswith("_")}
                row.update(asdict(spec))
                row["return"] = float(returns[i])
                row["steps"] = int(steps[i])
                row["sim_fault"] = faults[i] if fault_mask is not None and fault_mask[i] else None
                slots[i] = None
                self.busy -= 1
                done.append((on_done, row))
            for on_done, row in done:  # may queue more episodes before the slots refill
                self.episodes += 1
                on_done(row)
            # every idle slot: the callbacks may have queued episodes for slots idle before
            new_obs = refill(np.array([slot is None for slot in slots]))
            if new_obs is not None:
                obs = new_obs
            elif not any(slot is not None for slot in slots):
                break


def run_episodes(envs: Any, policy: Policy, specs: Sequence[EpisodeSpec], seed: int = 0,
                 on_episode: Callable[[int, dict[str, Any]], None] | None = None
                 ) -> list[dict[str, Any]]:
    """Roll ``policy`` out on every spec, many at a time on a vector env; one row per spec
    (an :class:`EpisodeRunner` of the specs: slots refilled from the queue, spec ``k``
    played with env seed :func:`env_seed` ``(spec, seed)``, each row equal to
    :func:`run_episode`'s for the same spec and seed, whatever N and whatever the order).

    Args:
        envs: the vector env (``autoreset_mode="Disabled"``), of at most ``len(specs)``
            sub-envs.
        policy: SB3-style predictor; it gets the (N, n_obs) observations and returns (N, n)
            actions (rows of idle slots are ignored).
        specs: the episodes to play.
        seed: base of the env seeds.
        on_episode: called with ``(spec index, row)`` as each episode ends.

    Returns:
        The rows of :func:`run_episode`, in ``specs`` order.

    Raises:
        ValueError: the env is not in Disabled autoreset mode, or has more sub-envs than
            there are specs.
    """
    runner = EpisodeRunner(envs, policy, seed)
    rows: list[dict[str, Any] | None] = [None] * len(specs)

    def done(index: int, row: dict[str, Any]) -> None:
        rows[index] = row
        if on_episode is not None:
            on_episode(index, row)

    for index, spec in enumerate(specs):
        runner.submit(spec, functools.partial(done, index))
    runner.run()
    return [row for row in rows if row is not None]


RATES = ("success", "success_rate", "collision_rate")
"""Metrics that are proportions of episodes (Wilson interval)."""


def t_quantile(df: int, level: float = 0.95) -> float:
    """Two-sided Student-t quantile: ``P(|T| < t) = level`` for ``df`` degrees of freedom.

    Exact: the closed-form CDF for integer ``df`` (Abramowitz & Stegun 26.7.3-4) inverted by
    bisection. ``t_quantile(1) = 12.706``, ``t_quantile(10) = 2.228``; large ``df`` -> 1.960.
    """
    if df < 1:
        raise ValueError(f"df: must be >= 1, got {df}")
    lo, hi = 0.0, 1e4
    for _ in range(60):  # 1e4 / 2**60 < 1e-14
        mid = 0.5 * (lo + hi)
        if _t_central(mid, df) < level:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _t_central(t: float, df: int) -> float:
    """``A(t | df) = P(|T| < t)`` for integer ``df`` (A&S 26.7.3 odd, 26.7.4 even)."""
    theta = math.atan(t / math.sqrt(df))
    c2 = math.cos(theta) ** 2
    if df % 2 == 1:
        total, term = 0.0, math.cos(theta)
        for k in range(1, (df - 1) // 2 + 1):  # cos, (2/3) cos^3, (2*4)/(3*5) cos^5, ...
            total += term
            term *= c2 * (2 * k) / (2 * k + 1)
        return 2.0 / math.pi * (theta + math.sin(theta) * total)
    total, term = 0.0, 1.0
    for k in range(1, df // 2 + 1):  # 1, (1/2) cos^2, (1*3)/(2*4) cos^4, ...
        total += term
        term *= c2 * (2 * k - 1) / (2 * k)
    return math.sin(theta) * total


def mean_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float, float, float]:
    """``(mean, standard error, low, high)``: Student's t interval of the mean.

    One value gives ``se = 0`` and the interval ``[mean, mean]``; no values give NaNs.
    """
    n = len(values)
    if n == 0:
        return math.nan, math.nan, math.nan, math.nan
    mean = float(np.mean(values))
    if n == 1:
        return mean, 0.0, mean, mean
    se = float(np.std(values, ddof=1) / math.sqrt(n))
    half = t_quantile(n - 1, level) * se
    return mean, se, mean - half, mean + half


def wilson_interval(successes: float, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion ``successes / n`` (``(nan, nan)`` for n = 0)."""
    if n == 0:
        return math.nan, math.nan
    z = NormalDist().inv_cdf(0.5 + 0.5 * level)
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(max(p * (1.0 - p), 0.0) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Mean of every metric over episodes, plus ``success_rate`` and ``collision_rate``.

    For each metric ``m`` also ``m_se`` (standard error of the mean) and ``m_ci_low``,
    ``m_ci_high`` (95 % interval: Student's t for means, Wilson for the rates). Non-finite
    values (e.g. a path efficiency with no person motion) are left out of that metric.
    """
    out: dict[str, float] = {"episodes": float(len(rows))}
    if not rows:
        return out
    names = [m for m in METRIC_NAMES if m in rows[0]] + ["return"]
    columns = {name: np.asarray([r[name] for r in rows], dtype=float) for name in names}
    columns["success_rate"] = columns["success"]
    columns["collision_rate"] = np.asarray([r["collisions"] > 0 for r in rows], dtype=float)
    for name, values in columns.items():
        values = values[np.isfinite(values)]
        mean, se, low, high = mean_interval(values)
        if name in RATES and len(values):
            low, high = wilson_interval(float(values.sum()), len(values))
        out[name] = mean
        out[f"{name}_se"] = se
        out[f"{name}_ci_low"] = low
        out[f"{name}_ci_high"] = high
    return out
