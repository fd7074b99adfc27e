"""The Gymnasium environment whose action is the patent controller's gain curves."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from follow_env.config import from_mapping, merge, to_mapping
from follow_env.controller import GainCurves
from follow_env.envs.config import EnvConfig
from follow_env.envs.core import FollowEpisodes, StepResult, check_reset_options
from follow_env.render.frame import RenderFrame


class PersonFollowEnv(gym.Env):
    """
    ## Description

    A service robot follows a walking person seen by its head camera and avoids obstacles
    with the potential field of patent CN 113485362 A (docs/batching.md has the data flow of
    one tick). The full patent controller
    (follow path 1001, obstacle detection 1002, potential field 1003, synthesis 1004, PID and
    wheel loops 1005) runs inside the env at the control rate; the agent only chooses the
    strength curves ``k_x(d), k_y(d), k_rz(d)`` that the patent says are found by trial on
    the real robot. A constant action for a whole episode is a fixed set of curves (what the
    Optuna tuner searches); a changing action is gain scheduling (what PPO learns).

    The world is a top-down pymunk simulation: the robot is driven through its wheels (motor
    lag, traction limit), so contacts push back; the person walks a scripted path with pauses
    and speed changes; scenarios come from seeded families with disjoint train / validation /
    test seeds.

    ## Action Space

    ``Box(-1, 1, (n,), float32)``: the normalised parameters of the *active* curves, mapped by
    ``GainCurves.from_vector`` into each parameter's bounds (the template curve file sets
    families, knots and bounds). Active curves: ``k_x, k_y`` (omni base), ``k_x, k_rz``
    (differential), one curve in 1-D mode. With the default curve file and a differential
    base, ``n = 3``: ``[k_x.value, k_rz.a, k_rz.b]``. Out-of-range entries are clipped to
    [-1, 1]; NaN/inf or a wrong shape raise ``ValueError``.

    ## Observation Space

    Flat ``Box`` float32 of size ``11 + n_sectors + n`` (see ``follow_env.envs.observation``):

    | index | observation                        | min | max |
    |-------|------------------------------------|-----|-----|
    | 0, 1  | person (X, Y) in robot frame / 8 m  | -1  | 1   |
    | 2     | person known (1 fresh, 0.5 held)    | 0   | 1   |
    | 3     | obstacle ``d`` / 3 m                | 0   | 1   |
    | 4, 5  | ``cos theta``, ``sin theta``        | -1  | 1   |
    | 6-8   | body twist / v_max                  | -1  | 1   |
    | 9, 10 | head yaw / pi, pitch / (pi/2)       | -1  | 1   |
    | 11..  | sector minimum ranges / 3 m         | 0   | 1   |
    | last n| previous action                     | -1  | 1   |

    ## Rewards

    A sum of named, weighted terms, each in ``info["reward_terms"]`` (weights in
    ``reward=``): tracking error ``-| |p| - Ds |``, person not seen, clearance intrusion,
    body acceleration, collision events, alive bonus (see ``RewardConfig``).

    ## Starting State

    The scenario's robot pose with zero velocity, the person 1.5-2.5 m ahead; a spawn that
    overlaps an obstacle is re-sampled by the world.

    ## Episode End

    * Termination: a collision (robot with obstacle or person, if ``terminate_on_collision``)
      or the person undetected for longer than ``lost_timeout``.
    * Truncation: the scenario's duration is reached, or a physics fault (non-finite state;
      ``info["sim_fault"]`` says what).

    Every step ``info`` holds ``d`` [m] (``inf`` when no obstacle is seen; ``theta`` is then 0),
    ``theta`` [rad], ``p1``, ``p2``, ``p12``, ``avoiding``, ``person_seen``, ``clearance`` (exact
    oracle distance [m]), ``distance_to_person``, ``cost`` (1 on a collision step, as in
    safety-gymnasium), ``reward_terms``, ``collisions``, ``robot_pose`` (3,) and
    ``person_position`` (2,) (world frame); with ``info="minimal"`` only ``d``, ``theta``,
    ``p1``, ``p2``, ``p12`` and ``cost`` (cheaper to send between processes). At the end
    ``info["episode_metrics"]`` holds every metric of ``follow_env.metrics`` and
    ``info["is_success"]`` the success flag. Stepping after the end raises ``RuntimeError``
    until ``reset()``.

    ## Arguments

    ```python
    import gymnasium as gym
    import follow_env  # registers the ids
    env = gym.make("FollowEnv/PersonFollow-v0", scenario="pillars", split="validation",
                   render_mode="rgb_array")
    ```
    Every key of ``EnvConfig`` is a keyword: ``preset``, ``controller``, ``curves``,
    ``active_curves``, ``scenario``, ``split``, ``difficulty``, ``world``, ``sensors``,
    ``reward``, ``lost_timeout``, ``terminate_on_collision``, ``n_sectors``, ``info``,
    ``render``; nested mappings are deep-merged into the defaults. ``reset(options=...)`` accepts
    ``{"scenario": Scenario}``, or any of ``{"family": str, "scenario_seed": int,
    "difficulty": float}``: with a seed the exact scenario (the evaluator replays episodes so),
    with a family alone one drawn from the env's split by the env's generator;
    ``{"person_trajectory": T}`` makes the person walk ``T`` (``T.state(t)`` -> position,
    velocity; ``follow-play`` steers one by hand) instead of the scenario's path. Other keys,
    a non-integer seed or an unknown family are a ``ValueError`` naming the allowed values.

    ``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")`` gives the
    native vector env (``follow_env.envs.vector``): N of these episodes in lockstep in one
    process; this env is the same code with N = 1.

    ## Version History

    * v0: initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, render_mode: str | None = None, config: dict[str, Any] | None = None,
                 **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: unknown value {render_mode!r}; "
                f"choose from {self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        self.config: EnvConfig = from_mapping(EnvConfig, merge(config or {}, kwargs))
        self.episodes = FollowEpisodes(self.config, 1)
        core = self.episodes
        self.controller_config = core.controller_config
        self.template = core.template
        self.active_curves = core.active_curves
        self.world_config = core.world_config
        self.sensor_config = core.sensor_config
        self.action_space = spaces.Box(-1.0, 1.0, (core.n_action,), dtype=np.float32)
        self.observation_space = core.observation_space
        self.scenario = None
        self._done = False
        self._renderer = None

    # ----------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        core = self.episodes
        options = check_reset_options(options)
        if "scenario" in options or "scenario_seed" in options:
            # an exact scenario: bad options fail before any state changes
            scenario = core.pick_scenario(options, self.np_random)
            super().reset(seed=seed)
        else:
            super().reset(seed=seed)
            scenario = core.pick_scenario(options, self.np_random)
        core.rngs[0] = self.np_random
        everyone = np.ones(1, dtype=bool)
        core.begin(everyone, [scenario], [options])
        result = core.sense(everyone, ~everyone)
        self.scenario = scenario
        self._done = False
        info = {"scenario": scenario.name, "family": scenario.family}
        if self.render_mode == "human":
            self.render()
        return result.observation[0], info

    def step(self, action: Any):
        core = self.episodes
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("step() after the episode ended (terminated or truncated); "
                               "call reset() first")
        everyone = np.ones(1, dtype=bool)
        if np.size(action) != core.n_action:
            raise ValueError(f"action has shape {np.shape(action)}; expected "
                             f"{self.action_space.shape}")
        try:
            actions = core.check_actions(np.asarray(action)[None])
        except ValueError as err:  # one robot: say "action", not "actions[0]"
            raise ValueError(str(err).replace("actions[0]", "action").replace(
                "actions:", "action:")) from None
        core.advance(actions, everyone)
        result = core.sense(everyone, everyone)
        terminated, truncated = bool(result.terminated[0]), bool(result.truncated[0])
        self._done = terminated or truncated
        info = row_info(result, 0)
        if self.render_mode == "human":
            self.render()
        return result.observation[0], float(result.reward[0]), terminated, truncated, info

    # ------------------------------------------------------------------ extras
    @property
    def curves(self) -> GainCurves:
        """The curves in use this step."""
        return self.episodes.controller.curves.row(0)

    def config_dict(self) -> dict[str, Any]:
        """The resolved env config as plain data (for run folders)."""
        return to_mapping(self.config)

    def render_frame(self) -> RenderFrame:
        """What the episode shows now: a :class:`~follow_env.render.frame.RenderFrame`."""
        return self.episodes.render_frame(0)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to make()")
            return None
        from follow_env.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.config.render, self.render_mode, self.metadata)
        return self._renderer.draw(self.render_frame())

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


def row_info(result: StepResult, i: int) -> dict[str, Any]:
    """Slot ``i``'s ``info`` of one step as a single env reports it (Python scalars, (2,)
    arrays, the episode-end keys when its episode ended)."""
    info: dict[str, Any] = {}
    for key, value in result.info.items():
        if key == "reward_terms":
            info[key] = {name: float(v[i]) for name, v in value.items()}
        elif value.ndim > 1:
            info[key] = value[i].copy()
        elif value.dtype == bool:
            info[key] = bool(value[i])
        elif np.issubdtype(value.dtype, np.integer):
            info[key] = int(value[i])
        else:
            info[key] = float(value[i])
    if i in result.final:
        metrics, fault = result.final[i]
        if fault is not None:
            info["sim_fault"] = fault
        info["episode_metrics"] = metrics
        info["is_success"] = bool(metrics["success"])
    return info
