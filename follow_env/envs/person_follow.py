"""The Gymnasium environment whose action is the patent controller's gain curves."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from follow_env.controller import GainCurves, default_curves
from follow_env.controller.controller import PatentController
from follow_env.controller.obstacle import lidar_points, sector_minima
from follow_env.controller.potential import DOF_CURVES
from follow_env.controller.presets import preset
from follow_env.controller.schema import ConfigError, from_mapping, merge, to_mapping
from follow_env.envs.config import EnvConfig
from follow_env.envs.observation import build_observation, observation_space
from follow_env.envs.reward import reward_terms
from follow_env.metrics import EpisodeLog, episode_metrics
from follow_env.scenarios import FAMILIES, Scenario, generate, load_scenario, sample
from follow_env.sensors import SensorSuite, SensorSuiteConfig, oracle
from follow_env.world import World, WorldConfig


class PersonFollowEnv(gym.Env):
    """
    ## Description

    A service robot follows a walking person seen by its head camera and avoids obstacles
    with the potential field of patent CN 113485362 A (SPEC §1). The full patent controller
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
    safety-gymnasium), ``reward_terms`` and ``collisions``; with ``info="minimal"`` only
    ``d``, ``theta``, ``p1``, ``p2``, ``p12`` and ``cost`` (cheaper to send between processes).
    At the end ``info["episode_metrics"]`` holds every SPEC §2.2 metric and
    ``info["is_success"]`` the success flag.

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
    ``{"scenario": Scenario}`` or ``{"family": str, "scenario_seed": int, "difficulty": float}``
    to replay an exact scenario (the evaluator does this).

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
        raw = merge(config or {}, kwargs)
        self.config: EnvConfig = from_mapping(EnvConfig, raw)
        cfg = self.config
        self.controller_config = preset(cfg.preset, cfg.controller)
        self.template = self._load_curves(cfg.curves)
        dofs = self.controller_config.dofs
        self.active_curves = tuple(cfg.active_curves or DOF_CURVES[dofs])
        self.world_config = from_mapping(WorldConfig, cfg.world, "world")
        self.sensor_config = from_mapping(SensorSuiteConfig, cfg.sensors, "sensors")
        self._custom_scenario = self._resolve_scenario(cfg.scenario)

        n_action = self.template.n_params(self.active_curves)
        self.action_space = spaces.Box(-1.0, 1.0, (n_action,), dtype=np.float32)
        self.observation_space = observation_space(cfg.n_sectors, n_action)
        self.controller = PatentController(self.controller_config, self.template)
        self.sensors = SensorSuite(self.sensor_config)
        self._v_max = np.asarray(self.controller_config.motion.v_max, dtype=float)
        self._dt = self.controller_config.dt
        self._full_info = cfg.info == "full"
        self.world: World | None = None
        self.scenario: Scenario | None = None
        self._renderer = None

    # ----------------------------------------------------------------- set-up
    @staticmethod
    def _load_curves(curves: Any) -> GainCurves:
        if curves is None:
            return default_curves()
        if isinstance(curves, GainCurves):
            return curves
        if isinstance(curves, dict):
            return GainCurves.from_dict(curves)
        if isinstance(curves, (str, Path)):
            return GainCurves.from_yaml(curves)
        raise ConfigError(f"curves: expected a curve-file path or mapping, got {curves!r}")

    @staticmethod
    def _resolve_scenario(name: str) -> Scenario | None:
        if name == "mix" or name in FAMILIES:
            return None
        if name.endswith((".yaml", ".yml")):
            return load_scenario(name)
        raise ConfigError(
            f"scenario: unknown value {name!r}; choose from {['mix', *sorted(FAMILIES)]} "
            "or a scenario .yaml file")

    def _pick_scenario(self, options: dict[str, Any]) -> Scenario:
        if "scenario" in options:
            scenario = options["scenario"]
            if not isinstance(scenario, Scenario):
                raise ValueError("options['scenario'] must be a follow_env.scenarios.Scenario")
            return scenario
        if "scenario_seed" in options:
            family = options.get("family", self.config.scenario)
            if family not in FAMILIES:
                raise ValueError(
                    f"options['family']: {family!r} is not a scenario family; with "
                    f"'scenario_seed' name one of {sorted(FAMILIES)}")
            difficulty = options.get("difficulty", self.config.difficulty)
            if difficulty is None:
                difficulty = 0.5
            return generate(family, int(options["scenario_seed"]), float(difficulty))
        if self._custom_scenario is not None:
            return self._custom_scenario
        return sample(self.config.split, self.config.scenario, self.np_random,
                      self.config.difficulty)

    # ----------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = options or {}
        if "scenario_seed" in options or "scenario" in options:
            scenario = self._pick_scenario(options)  # bad options fail before any state changes
            super().reset(seed=seed)
        else:
            super().reset(seed=seed)
            scenario = self._pick_scenario(options)
        self.scenario = scenario
        robot = self.controller_config.robot
        self.world = World(self.scenario, robot, self.world_config)
        self.controller.set_curves(self.template)
        self.controller.reset()
        self._previous_action = self.template.to_vector(self.active_curves).astype(np.float32)
        self._curves = self.template
        self.sensors.reset()  # IMU reference and bias belong to one episode
        self._reading = self.sensors.read(self.world.snapshot(), self.np_random)
        self._perception = self.controller.perceive(self._reading)
        self._collisions_seen = 0
        self._lost_time = 0.0
        self._velocity = (0.0, 0.0)
        self._log = EpisodeLog(dt=self._dt, Ds=self.controller_config.follow.Ds,
                               allowed_gap=self.config.lost_timeout,
                               rz_dof=not self.controller_config.robot.base.omnidirectional)
        self._last_command = None
        self._last_terms: dict[str, float] = {}
        obs = self._observe()
        info = {"scenario": self.scenario.name, "family": self.scenario.family}
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _check_action(self, action: Any) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            a = a.reshape(-1) if a.size == self.action_space.shape[0] else a
            if a.shape != self.action_space.shape:
                raise ValueError(f"action has shape {np.shape(action)}; "
                                 f"expected {self.action_space.shape}")
        if not math.isfinite(float(a.sum())) and not np.isfinite(a).all():
            raise ValueError(f"action must be finite (no NaN or inf), got {a.tolist()}")
        return np.minimum(np.maximum(a, -1.0), 1.0)  # = np.clip, at half its call overhead

    def step(self, action: Any):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        if not (a == self._previous_action).all():
            self._curves = self.template.from_vector(a, self.active_curves)
            self.controller.set_curves(self._curves)
        self._previous_action = a.astype(np.float32)

        # The controller perceived this tick's readings when the last observation was made;
        # it acts on them with the curves of this action.
        command = self.controller.act(self._perception)
        self._last_command = command
        world = self.world
        world.step(command.wheel_speeds, command.head_targets, self._dt)
        snapshot = world.snapshot()
        self._reading = self.sensors.read(snapshot, self.np_random)
        self._perception = self.controller.perceive(self._reading)

        fault = world.fault
        seen = self._reading.camera is not None
        self._lost_time = 0.0 if seen else self._lost_time + self._dt
        clearance, _ = oracle(snapshot)
        person_xy = snapshot.person_position
        robot_xy = snapshot.pose[:2]
        distance = float(math.hypot(person_xy[0] - robot_xy[0], person_xy[1] - robot_xy[1]))
        velocity = (float(snapshot.twist_world[0]), float(snapshot.twist_world[1]))
        accel = math.hypot(velocity[0] - self._velocity[0],
                           velocity[1] - self._velocity[1]) / self._dt
        self._velocity = velocity
        collisions = world.collisions + world.person_collisions
        new_collisions = collisions - self._collisions_seen
        self._collisions_seen = collisions

        terms = reward_terms(self.config.reward, distance, self.controller_config.follow.Ds, seen,
                             clearance, accel, float(self.controller_config.motion.a_max[0]),
                             new_collisions)
        reward = float(sum(terms.values()))
        self._last_terms = terms
        self._log.collisions = collisions
        self._log.record(robot_xy, person_xy, velocity, clearance, seen, command.p12,
                         command.p2[1])

        terminated = bool((self.config.terminate_on_collision and new_collisions > 0)
                          or self._lost_time > self.config.lost_timeout)
        truncated = bool(world.t >= self.scenario.duration - 1e-9 or fault is not None)
        # after a physics fault the last good observation is repeated (never a NaN)
        obs = self._observe() if fault is None else self._last_obs.copy()
        if not np.isfinite(reward):
            reward, truncated, fault = 0.0, True, fault or "non-finite reward"

        info: dict[str, Any] = {
            "d": command.d,
            "theta": command.theta if math.isfinite(command.theta) else 0.0,
            "p1": command.p1.copy(),
            "p2": command.p2.copy(),
            "p12": command.p12.copy(),
            "cost": float(new_collisions > 0 or clearance <= 0.0),
        }
        if self._full_info:
            info.update(avoiding=command.avoiding, person_seen=seen, clearance=clearance,
                        distance_to_person=distance, reward_terms=terms, collisions=collisions)
        if fault is not None:
            info["sim_fault"] = fault
        if terminated or truncated:
            self._log.terminated = terminated
            self._log.truncated = truncated and fault is None
            metrics = episode_metrics(self._log)
            info["episode_metrics"] = metrics
            info["is_success"] = bool(metrics["success"])
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------ observation
    def _observe(self) -> np.ndarray:
        """The observation of the controller's latest perception (see ``observation.py``)."""
        perception = self._perception
        reading = self._reading
        fresh = perception.person_fix is not None
        person = perception.person_fix if fresh else perception.person
        obstacle = perception.obstacle
        if reading.lidar is not None:
            points = lidar_points(reading.lidar)
            range_max = reading.lidar.range_max
        else:
            points = np.zeros((0, 2))
            range_max = 3.0
        sectors = sector_minima(points, self.controller_config.robot.outline,
                                self.config.n_sectors, range_max)
        obs = build_observation(person, fresh, obstacle.d, obstacle.theta, perception.twist,
                                self._v_max, reading.head_angles, sectors,
                                self._previous_action)
        self._last_obs = obs
        return obs

    # ------------------------------------------------------------------ extras
    @property
    def curves(self) -> GainCurves:
        """The curves in use this step."""
        return self._curves

    def config_dict(self) -> dict[str, Any]:
        """The resolved env config as plain data (for run folders)."""
        return to_mapping(self.config)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to make()")
            return None
        from follow_env.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.config.render, self.render_mode, self.metadata)
        return self._renderer.draw(self)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __deepcopy__(self, memo):
        cls = self.__class__
        new = cls.__new__(cls)
        memo[id(self)] = new
        for key, value in self.__dict__.items():
            setattr(new, key, None if key == "_renderer" else copy.deepcopy(value, memo))
        return new

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
