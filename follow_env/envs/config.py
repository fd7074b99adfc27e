"""Configuration of :class:`~follow_env.envs.person_follow.PersonFollowEnv`.

Every key can be given to ``gym.make(id, **kwargs)``; mappings are deep-merged into the
registered defaults inside the env (``gym.make`` itself would replace a dict kwarg whole).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from follow_env.config import choice, require, require_fraction_or_none
from follow_env.controller.curves import CURVE_NAMES
from follow_env.controller.presets import PRESETS
from follow_env.envs.reference import DRIVERS, ReferenceConfig

SPLITS = ("train", "validation", "test")


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the named reward terms (each term is also logged in ``info["reward_terms"]``).

    Per control step::

        tracking   = -tracking   * min(| |p| - Ds |, 2)    |p|: true robot-person distance [m]
        lost       = -lost       * (camera missed the person)
        clearance  = -clearance  * max(0, 1 - d_oracle / clearance_margin)
        accel      = -accel      * min(|a_body| / a_max, 4)   (body acceleration, normalised)
        jerk       = -jerk       * min(|j_body| / jerk_ref, 4)
                     j_body = (a_body(t) - a_body(t - dt)) / dt, the vector change [m/s^3]
        action_change = -action_change * mean_k (u_k(t) - u_k(t - dt))^2
                     u: the applied action (after ``action_filter``), normalised [-1, 1]
        collision  = -collision  * (new contact events this step)
        alive      = +alive                                   (per step while the episode runs)
        success    = +success    on the last step of a successful episode
                     (``episode_metrics["success"]``), 0 otherwise

    ``jerk``, ``action_change`` and ``success`` are 0 by default (the env's reward is then
    the one the project's first PPO runs used); ``configs/train/ppo_scale.yaml`` turns them on
    so that the reward pays what the metrics measure (docs/design.md §7).

    ``alive`` is positive by default: every other term is a penalty, and without a reward for
    staying in the episode a learner is paid to end it early by crashing (measured with PPO).
    """

    tracking: float = 1.0
    lost: float = 0.5
    clearance: float = 1.0
    clearance_margin: float = 0.25
    accel: float = 0.05
    collision: float = 20.0
    alive: float = 1.0
    jerk: float = 0.0
    jerk_ref: float = 20.0
    action_change: float = 0.0
    success: float = 0.0

    RENAMED_KEYS: ClassVar[dict[str, str]] = {"smoothness": "accel"}
    """Old key -> new key: ``smoothness`` weighed the body acceleration, hence ``accel``."""

    def __post_init__(self) -> None:
        for name in ("tracking", "lost", "clearance", "accel", "jerk", "action_change",
                     "collision", "alive", "success"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, name, f"must be >= 0, got {value}")
        require(self.clearance_margin > 0.0, "clearance_margin",
                f"must be > 0 [m], got {self.clearance_margin}")
        require(math.isfinite(self.jerk_ref) and self.jerk_ref > 0.0, "jerk_ref",
                f"must be > 0 [m/s^3], got {self.jerk_ref}")


@dataclass(frozen=True)
class RenderConfig:
    """Image size and scale of ``render()``."""

    width: int = 640
    height: int = 480
    pixels_per_metre: float = 50.0
    follow_robot: bool = True

    def __post_init__(self) -> None:
        require(16 <= self.width <= 4096, "width", f"must be in [16, 4096], got {self.width}")
        require(16 <= self.height <= 4096, "height", f"must be in [16, 4096], got {self.height}")
        require(self.pixels_per_metre > 0, "pixels_per_metre", "must be > 0")


INFO_LEVELS = ("full", "minimal")
"""Values of ``EnvConfig.info``."""


@dataclass(frozen=True)
class EnvConfig:
    """Everything the env needs: the controller, curves, scenarios, world, sensors, reward.

    Attributes:
        preset: patent configuration (see ``follow_env.controller.presets``).
        controller: overrides deep-merged into the preset's controller config.
        curves: curve file path, or a curve-file mapping; ``None`` = the hand-set defaults.
            It is the action's template: families, knots and bounds.
        active_curves: curves the action drives; ``None`` = those of the configuration's DOFs
            (k_x, k_y omni; k_x, k_rz differential; one curve in 1-D mode).
        scenario: a family name, ``"mix"`` (sample the families) or a scenario YAML path.
        split: which seeds scenarios come from: ``train``, ``validation`` or ``test``.
        difficulty: family difficulty in [0, 1]; ``None`` = drawn uniformly each episode.
        world: WorldConfig overrides (``follow_env.world``).
        sensors: SensorSuiteConfig overrides (``follow_env.sensors``).
        reward: reward weights.
        lost_timeout: the episode terminates when the person is not detected this long [s].
        terminate_on_collision: end the episode at the first contact.
        n_sectors: per-sector minimum ranges in the observation.
        info: what ``info`` holds every step: ``"full"`` (every key listed in the env's
            docstring) or ``"minimal"`` (``d``, ``theta``, ``p1``, ``p2``, ``p12``, ``cost``
            only; the episode-end keys and ``sim_fault`` as always). Vectorised training
            sends every info between processes: minimal is cheaper there.
        render: image settings.
        driver: what drives the wheels: ``patent`` (the controller; the action is its
            curves) or ``reference`` (the privileged follower of
            :mod:`follow_env.envs.reference`, the family's ceiling; the action is ignored).
        reference: the reference driver's gains.
        action_filter: low-pass of the action, in [0, 1): the curves applied at a step are
            ``u(t) = action_filter * u(t - dt) + (1 - action_filter) * action`` (``u`` starts
            at the template's action each episode), so a scheduling policy cannot make them
            chatter; 0 (default) applies every action as given. The observation's "previous
            action" is ``u``, so the filter's state is observed.
    """

    preset: str = "diff_yaw_head"
    controller: dict[str, Any] = field(default_factory=dict)
    curves: Any = None
    active_curves: tuple[str, ...] | None = None
    scenario: str = "mix"
    split: Literal["train", "validation", "test"] = "train"
    difficulty: float | None = None
    world: dict[str, Any] = field(default_factory=dict)
    sensors: dict[str, Any] = field(default_factory=dict)
    reward: RewardConfig = field(default_factory=RewardConfig)
    lost_timeout: float = 5.0
    terminate_on_collision: bool = True
    n_sectors: int = 8
    info: Literal["full", "minimal"] = "full"
    render: RenderConfig = field(default_factory=RenderConfig)
    driver: str = "patent"
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    action_filter: float = 0.0

    def __post_init__(self) -> None:
        choice(self.preset, "preset", PRESETS)
        choice(self.driver, "driver", DRIVERS)
        choice(self.split, "split", SPLITS)
        choice(self.info, "info", INFO_LEVELS)
        if self.active_curves is not None:
            require(len(self.active_curves) > 0, "active_curves",
                    f"name at least one of {list(CURVE_NAMES)}")
            for i, name in enumerate(self.active_curves):
                choice(name, f"active_curves[{i}]", CURVE_NAMES)
        require_fraction_or_none(self.difficulty, "difficulty")
        require(self.lost_timeout > 0.0, "lost_timeout",
                f"must be > 0 [s], got {self.lost_timeout}")
        require(1 <= self.n_sectors <= 72, "n_sectors", f"must be in [1, 72], got {self.n_sectors}")
        require(isinstance(self.action_filter, (int, float))
                and 0.0 <= self.action_filter < 1.0, "action_filter",
                f"must be in [0, 1), got {self.action_filter!r}")
