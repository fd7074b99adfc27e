"""N follow episodes in lockstep: the one implementation behind both Gymnasium envs.

:class:`FollowEpisodes` owns N worlds (:class:`~follow_env.world.WorldBatch`), the sensors of N
robots and one :class:`~follow_env.controller.PatentController` in batch mode, and plays the
control tick of docs/batching.md for every slot at once:

1. ``act``: the controller turns the last perception and this tick's curves (the action) into
   wheel and head set-points (modules 1003-1005);
2. the worlds advance one control period;
3. ``sense``: the sensors read the new state and the controller perceives it (modules 1001,
   1002), so the observation shows the very ``d``, ``theta`` the field acts on next tick;
4. reward, termination, the episode log and the metrics of finished episodes, as arrays.

:class:`~follow_env.envs.person_follow.PersonFollowEnv` is this with ``N = 1``;
:class:`~follow_env.envs.vector.PersonFollowVectorEnv` adds Gymnasium's autoreset. A slot's
episode depends only on its scenario, its seed and its actions, never on the other slots
(``tests/test_vector_env.py`` checks it bit for bit).

Seeding: slot ``i`` draws everything random (scenario sampling, sensor noise) from its own
generator, made by ``gymnasium.utils.seeding.np_random(seed)`` exactly as ``Env.reset(seed=)``
makes ``np_random``; the vector env seeds slot ``i`` with ``seed + i``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from follow_env.config import ConfigError, from_mapping
from follow_env.controller import GainCurves, default_curves
from follow_env.controller.controller import PatentController
from follow_env.controller.obstacle import sector_minima
from follow_env.controller.potential import DOF_CURVES, FORMS
from follow_env.controller.presets import preset
from follow_env.envs.config import EnvConfig
from follow_env.envs.observation import build_observation, observation_space
from follow_env.envs.reference import ReferenceDriver
from follow_env.envs.reward import reward_terms, success_bonus
from follow_env.failure import Contact
from follow_env.metrics import METRIC_NAMES, EpisodeBatchLog, episode_metrics
from follow_env.render.frame import RenderFrame
from follow_env.scenarios import FAMILIES, Scenario, generate, load_scenario, sample
from follow_env.sensors import SensorSuite, SensorSuiteConfig, oracle
from follow_env.world import WorldConfig
from follow_env.world.batch import WorldBatch
from follow_env.world.config import CollisionType

_CONTACT_CODES = {CollisionType.OBSTACLE: Contact.STATIC,
                  CollisionType.PEDESTRIAN: Contact.PEDESTRIAN,
                  CollisionType.PERSON: Contact.PERSON}
"""The world's kind of a contact's other shape -> the episode log's contact code."""

_CONTACT_TABLE = np.zeros(max(CollisionType) + 1, dtype=np.int64)
_CONTACT_TABLE[list(_CONTACT_CODES)] = list(_CONTACT_CODES.values())
""":data:`_CONTACT_CODES` as an array indexed by the world's kind (0 = no contact)."""

RESET_OPTIONS = ("scenario", "family", "scenario_seed", "difficulty", "person_trajectory",
                 "curves", "form")
"""Keys ``reset(options=...)`` accepts for one episode.

``curves`` (a :class:`GainCurves` or a curve-file mapping) are the episode's own gain curves,
of any structure, held for the whole episode: the episode plays exactly what an env built
with ``curves=`` those curves plays under the constant action of their vector, and its action
is not read (its observation's action entries keep the template's vector). ``form``
(``"patent"`` / ``"directional"``) is the field's form for the episode (default: the env's
``controller.avoidance.form``). An episode without them runs the env's own."""


def load_curves(curves: Any) -> GainCurves:
    """The action's template: a :class:`GainCurves`, a curve-file mapping or path, or ``None``
    (the hand-set defaults)."""
    if curves is None:
        return default_curves()
    if isinstance(curves, GainCurves):
        return curves
    if isinstance(curves, dict):
        return GainCurves.from_dict(curves)
    if isinstance(curves, (str, Path)):
        return GainCurves.from_yaml(curves)
    raise ConfigError(f"curves: expected a curve-file path or mapping, got {curves!r}")


def check_reset_options(options: dict[str, Any] | None) -> dict[str, Any]:
    """``options`` of one episode, checked: only :data:`RESET_OPTIONS`, an integer
    ``scenario_seed``, a known ``family``, a ``difficulty`` in [0, 1], a ``Scenario``, valid
    ``curves`` (returned as :class:`GainCurves`) and a known ``form``.

    Raises:
        ValueError: naming the key and the allowed values.
    """
    options = dict(options or {})
    unknown = sorted(set(options) - set(RESET_OPTIONS))
    if unknown:
        raise ValueError(f"options: unknown key(s) {unknown}; allowed: {list(RESET_OPTIONS)}")
    if "person_trajectory" in options and not callable(
            getattr(options["person_trajectory"], "state", None)):
        raise ValueError("options['person_trajectory']: must have state(t) -> (position (2,), "
                         "velocity (2,)) at trajectory time t [s], got "
                         f"{type(options['person_trajectory']).__name__}")
    if "scenario" in options:
        if not isinstance(options["scenario"], Scenario):
            raise ValueError("options['scenario']: must be a follow_env.scenarios.Scenario, "
                             f"got {type(options['scenario']).__name__}")
        extra = sorted(set(options) - {"scenario", "person_trajectory", "curves", "form"})
        if extra:
            raise ValueError(f"options: {extra} cannot be combined with 'scenario' (the "
                             "scenario is complete)")
    if "family" in options and options["family"] not in FAMILIES:
        raise ValueError(f"options['family']: unknown value {options['family']!r}; choose from "
                         f"{sorted(FAMILIES)}")
    if "scenario_seed" in options:
        seed = options["scenario_seed"]
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"options['scenario_seed']: must be an integer >= 0, got {seed!r}")
    if "difficulty" in options:
        value = options["difficulty"]
        if (isinstance(value, bool) or not isinstance(value, (int, float, np.number))
                or not 0.0 <= float(value) <= 1.0):
            raise ValueError(f"options['difficulty']: must be a number in [0, 1], got {value!r}")
    if "curves" in options:
        curves = options["curves"]
        if not isinstance(curves, (GainCurves, dict)):
            raise ValueError("options['curves']: must be GainCurves or a curve-file mapping, "
                             f"got {type(curves).__name__}")
        try:
            options["curves"] = load_curves(curves)
        except ConfigError as err:
            raise ValueError(f"options['curves']: {err}") from None
    if "form" in options and options["form"] not in FORMS:
        raise ValueError(f"options['form']: unknown value {options['form']!r}; choose from "
                         f"{list(FORMS)}")
    return options


@dataclass
class StepResult:
    """One tick of the slots of ``mask`` (every array has N rows; rows outside the mask are
    stale and must not be read).

    Attributes:
        mask: (N,) the slots this tick concerned.
        observation: (N, n_obs) float32.
        reward: (N,) float.
        terminated, truncated: (N,) bool.
        info: per-step quantities, each an (N, ...) array (see :meth:`FollowEpisodes.info_keys`).
        final: slot -> ``(episode_metrics, sim_fault or None)`` of the episodes that ended.
    """

    mask: np.ndarray
    observation: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    info: dict[str, Any]
    final: dict[int, tuple[dict[str, float], str | None]]


class FollowEpisodes:
    """N episodes of the follow task in lockstep (see the module docstring).

    Args:
        config: the resolved env configuration.
        n: number of slots (sub-envs), >= 1.

    Attributes:
        rngs: one generator per slot (the envs set them on reset).
        scenarios: the scenario each slot plays.
    """

    def __init__(self, config: EnvConfig, n: int) -> None:
        if n < 1:
            raise ValueError(f"num_envs: must be >= 1, got {n}")
        self.config = config
        self.n = n
        self.controller_config = preset(config.preset, config.controller)
        self.template = load_curves(config.curves)
        dofs = self.controller_config.dofs
        self.active_curves = tuple(config.active_curves or DOF_CURVES[dofs])
        self.world_config = from_mapping(WorldConfig, config.world, "world")
        self.sensor_config = from_mapping(SensorSuiteConfig, config.sensors, "sensors")
        self.custom_scenario = self._resolve_scenario(config.scenario)
        self.n_action = self.template.n_params(self.active_curves)
        self.observation_space = observation_space(config.n_sectors, self.n_action)
        self.template_action = self.template.to_vector(self.active_curves).astype(np.float32)
        self.template_params = self.template.params()  # exact, not via the float32 action

        robot = self.controller_config.robot
        self.controller = PatentController(self.controller_config, self.template, n_robots=n)
        self.world = WorldBatch(robot, self.world_config, n)
        self.sensors = SensorSuite(self.sensor_config, n)
        self.dt = self.controller_config.dt
        self.Ds = self.controller_config.follow.Ds
        self.v_max = np.asarray(self.controller_config.motion.v_max, dtype=float)
        self.a_max = float(self.controller_config.motion.a_max[0])
        self.full_info = config.info == "full"
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.scenarios: list[Scenario | None] = [None] * n
        self.durations = np.full(n, math.inf)  # [s] each slot's scenario duration
        self.started = np.zeros(n, dtype=bool)
        self.held = np.zeros(n, dtype=bool)  # slots playing their own curves (options)
        self.params = np.tile(self.template_params, (n, 1))
        self.previous_action = np.tile(self.template_action, (n, 1))
        self.lost_time = np.zeros(n)
        self.velocity = np.zeros((n, 2))
        self.acceleration = np.zeros((n, 2))  # [m/s^2] world frame, of the last step
        self.action_change = np.zeros(n)  # mean square change of the applied action
        self.collisions_seen = np.zeros(n, dtype=np.int64)
        self.observation = np.zeros((n, self.observation_space.shape[0]), dtype=np.float32)
        self.log = EpisodeBatchLog(n, self.dt, self.Ds, config.lost_timeout,
                                   rz_dof=not robot.base.omnidirectional)
        self.command = None
        self.readings = None
        self.perception = None
        self.snapshot = None
        self.reference = (ReferenceDriver(self.controller_config, n, config.reference)
                          if config.driver == "reference" else None)

    # ------------------------------------------------------------------ scenarios
    @staticmethod
    def _resolve_scenario(name: str) -> Scenario | None:
        if name == "mix" or name in FAMILIES:
            return None
        if name.endswith((".yaml", ".yml")):
            return load_scenario(name)
        raise ConfigError(
            f"scenario: unknown value {name!r}; choose from {['mix', *sorted(FAMILIES)]} "
            "or a scenario .yaml file")

    def pick_scenario(self, options: dict[str, Any], rng: np.random.Generator) -> Scenario:
        """The scenario of one new episode from its (checked) ``options`` and its generator.

        ``scenario``: that one. ``family`` and / or ``scenario_seed``: that family (default: the
        env's ``scenario`` if it is a family) with that seed (default: drawn from ``rng`` on the
        env's split). Otherwise the env's custom scenario, or one sampled from the env's split
        and family mix.
        """
        if "scenario" in options:
            return options["scenario"]
        difficulty = options.get("difficulty", self.config.difficulty)
        if "family" in options or "scenario_seed" in options:
            family = options.get("family", self.config.scenario)
            if family not in FAMILIES:
                raise ValueError(
                    f"options['family']: needed with 'scenario_seed' when the env's scenario is "
                    f"{family!r}; choose from {sorted(FAMILIES)}")
            if "scenario_seed" not in options:
                return sample(self.config.split, family, rng, difficulty)
            return generate(family, int(options["scenario_seed"]),
                            0.5 if difficulty is None else float(difficulty))
        if self.custom_scenario is not None:
            return self.custom_scenario
        return sample(self.config.split, self.config.scenario, rng, difficulty)

    # ------------------------------------------------------------------- the tick
    def begin(self, mask: np.ndarray, scenarios: list[Scenario | None],
              options: list[dict[str, Any] | None] | None = None) -> None:
        """Start new episodes in the slots of ``mask`` on ``scenarios[i]`` (their worlds,
        controller rows, sensors and logs start afresh); call :meth:`sense` next.

        ``options[i]``, when given, are slot ``i``'s checked reset options
        (:func:`check_reset_options`): its ``person_trajectory`` replaces the scenario's walk
        of the person (anything with ``state(t) -> (position, velocity)``; ``follow-play``
        steers one by hand; one whose ``live`` attribute is true is read one control period
        ahead only); its ``curves`` and ``form`` are the episode's own (:data:`RESET_OPTIONS`).
        """
        for i in np.flatnonzero(mask):
            scenario = scenarios[i]
            world = self.world.reset(int(i), scenario)
            slot = (options[i] if options is not None else None) or {}
            if slot.get("person_trajectory") is not None:
                world.person.trajectory = slot["person_trajectory"]
            held = slot.get("curves")
            one = np.arange(self.n) == i
            if held is not None or self.held[i]:
                self.controller.set_robot_curves(one, held)
            self.held[i] = held is not None
            self.controller.set_robot_form(one, slot.get("form"))
            self.scenarios[i] = scenario
            self.durations[i] = scenario.duration
            if self.reference is not None:
                self.reference.reset(int(i), tuple(world.robot_start[:2].tolist()),
                                     (world.person.x, world.person.y))
        self.controller.reset(mask)
        self.sensors.reset(mask)
        self.params[mask] = self.template_params
        self.previous_action[mask] = self.template_action
        self.lost_time[mask] = 0.0
        self.velocity[mask] = 0.0
        self.acceleration[mask] = 0.0
        self.action_change[mask] = 0.0
        self.collisions_seen[mask] = 0
        self.log.start(mask)
        self.started |= mask

    def check_actions(self, actions: Any) -> np.ndarray:
        """``actions`` as an (N, n_action) float array clipped to [-1, 1].

        Raises:
            ValueError: wrong shape, or a row with NaN / inf / a complex entry (the row is
                named).
        """
        a = np.asarray(actions)
        if np.iscomplexobj(a):
            rows = np.flatnonzero(np.any(np.imag(a) != 0, axis=-1)) if a.ndim else [0]
            raise ValueError(f"actions[{rows[0] if len(rows) else 0}]: complex values are not "
                             "allowed (the action is real)")
        a = np.asarray(a, dtype=np.float64)
        expected = (self.n, self.n_action)
        if a.shape != expected:
            if a.size == self.n * self.n_action:
                a = a.reshape(expected)
            else:
                raise ValueError(f"actions: shape {np.shape(actions)}; expected {expected}")
        finite = np.isfinite(a).all(axis=1)
        if not finite.all():
            row = int(np.flatnonzero(~finite)[0])
            raise ValueError(f"actions[{row}]: must be finite (no NaN or inf), got "
                             f"{a[row].tolist()}")
        return np.clip(a, -1.0, 1.0)

    def advance(self, actions: np.ndarray, mask: np.ndarray) -> None:
        """Act on the last perception with ``actions`` ((N, n_action), checked) and advance
        the worlds of ``mask`` one control period; call :meth:`sense` next.

        The curves applied are the actions low-passed by ``action_filter``
        (:class:`~follow_env.envs.config.EnvConfig`); with 0, the actions themselves."""
        if self.held.any():  # a slot playing its own curves does not read its action
            actions = np.where(self.held[:, None], self.previous_action, actions)
        f = self.config.action_filter
        if f:
            actions = np.where(mask[:, None],
                               f * self.previous_action + (1.0 - f) * actions, actions)
        if self.config.reward.action_change:  # only a weighted term costs a tick anything
            self.action_change = np.where(
                mask, np.mean((actions - self.previous_action) ** 2, axis=1), 0.0)
        changed = mask & np.any(actions != self.previous_action, axis=1)
        if changed.any():
            self.params[changed] = self.template.params_from_vectors(
                actions[changed], self.active_curves)
        self.controller.set_curve_params(self.params)
        self.previous_action[mask] = actions[mask]
        command = self.controller.act()
        self.command = command
        wheels, heads = command.wheel_speeds, command.head_targets
        if self.reference is not None:  # the privileged follower drives instead
            wheels, heads = self.reference.command(self.snapshot, heads, mask)
        self.world.step(wheels, heads, self.dt, mask)

    def sense(self, mask: np.ndarray, stepped: np.ndarray) -> StepResult:
        """Read the sensors of the slots of ``mask`` and perceive; score the slots of
        ``stepped`` (those that :meth:`advance` moved; the others just began)."""
        snapshot = self.snapshot = self.world.snapshot()
        readings = self.sensors.read(snapshot, self.rngs, mask)
        perception = self.controller.perceive(readings, mask)
        self.readings, self.perception = readings, perception
        cfg = self.config
        n = self.n

        seen = np.isfinite(readings.camera.point).all(axis=1) if readings.camera is not None \
            else np.zeros(n, dtype=bool)
        self.lost_time = np.where(mask, np.where(seen, 0.0, self.lost_time + self.dt),
                                  self.lost_time)
        self.lost_time[mask & ~stepped] = 0.0
        clearance, _ = oracle(snapshot)
        person_xy = snapshot.person_position
        robot_xy = snapshot.pose[:, :2]
        distance = np.hypot(person_xy[:, 0] - robot_xy[:, 0], person_xy[:, 1] - robot_xy[:, 1])
        velocity = snapshot.twist_world[:, :2].copy()
        acceleration = (velocity - self.velocity) / self.dt
        accel = np.hypot(*acceleration.T)
        jerk = (np.where(stepped, np.hypot(*(acceleration - self.acceleration).T) / self.dt, 0.0)
                if cfg.reward.jerk else None)
        self.velocity = np.where(mask[:, None], velocity, self.velocity)
        self.acceleration = np.where(mask[:, None], acceleration, self.acceleration)
        collisions = self.world.collisions + self.world.person_collisions
        new_collisions = np.where(stepped, collisions - self.collisions_seen, 0)
        contact, toward = self._contacts(new_collisions)
        self.collisions_seen = np.where(mask, collisions, self.collisions_seen)

        terms = reward_terms(cfg.reward, distance, self.Ds, seen, clearance, accel, self.a_max,
                             new_collisions, jerk=jerk,
                             action_change=self.action_change)
        reward = np.zeros(n)
        for term in terms.values():  # in order, the same sums whatever N is
            reward = reward + term
        command = self.command
        if command is not None:
            self.log.record(stepped, robot_xy, person_xy, velocity, clearance, seen,
                            command.p12, command.p2[:, 1], contact, toward,
                            self.sensors.camera.reason, robot_yaw=snapshot.pose[:, 2])

        faulted = self.world.faulted
        t = self.world.t
        terminated = stepped & ((cfg.terminate_on_collision & (new_collisions > 0))
                                | (self.lost_time > cfg.lost_timeout))
        truncated = stepped & ((t >= self.durations - 1e-9) | faulted)
        bad_reward = stepped & ~np.isfinite(reward)
        reward = np.where(np.isfinite(reward), reward, 0.0)
        truncated |= bad_reward

        final = {}
        ended = np.flatnonzero(terminated | truncated)
        faults = self.world.fault if ended.size else []
        for i in ended:
            fault = faults[i] or ("non-finite reward" if bad_reward[i] else None)
            log = self.log.episode(int(i), int(collisions[i]), bool(terminated[i]),
                                   bool(truncated[i]) and fault is None, fault)
            final[int(i)] = (episode_metrics(log), fault)
        if cfg.reward.success and final:
            succeeded = np.zeros(n, dtype=bool)
            succeeded[[i for i, (metrics, _) in final.items() if metrics["success"]]] = True
            terms["success"] = success_bonus(cfg.reward, succeeded)
            reward = reward + terms["success"]

        observation = self._observe(perception, readings)
        # after a physics fault the last good observation is repeated (never a NaN)
        keep = faulted & stepped
        observation[keep] = self.observation[keep]
        self.observation = np.where(mask[:, None], observation, self.observation)

        info = self._info(command, seen, clearance, distance, terms, collisions,
                          new_collisions, snapshot)
        return StepResult(mask=mask, observation=self.observation.copy(), reward=reward,
                          terminated=terminated, truncated=truncated, info=info, final=final)

    def _contacts(self, new_collisions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per slot the :class:`~follow_env.failure.Contact` code of the first contact begun
        this tick (0 = none) and whether the robot moved toward that body: the world's first
        contact when the episode had none before, else its latest (docs/design.md §7)."""
        first = self.collisions_seen == 0
        rows = np.where(first[:, None], self.world.first_contact, self.world.last_contact)
        contact = _CONTACT_TABLE[rows[:, 0].astype(np.int64)]
        contact[new_collisions <= 0] = Contact.NONE
        return contact, (rows[:, 2] > 0.5) & (contact != Contact.NONE)

    # ------------------------------------------------------------ observation, info
    def _observe(self, perception: Any, readings: Any) -> np.ndarray:
        """The observations of every slot from the controller's perception."""
        fresh = np.isfinite(perception.person_fix).all(axis=1)
        person = np.where(fresh[:, None], perception.person_fix, perception.person)
        obstacle = perception.obstacle
        range_max = readings.lidar.range_max if readings.lidar is not None else 3.0
        sectors = sector_minima(perception.points, self.controller_config.robot.outline,
                                self.config.n_sectors, range_max, perception.points_d)
        return build_observation(person, fresh, obstacle.d, obstacle.theta, perception.twist,
                                 self.v_max, readings.head_angles, sectors,
                                 self.previous_action)

    def info_keys(self) -> tuple[str, ...]:
        """The per-step ``info`` keys of this configuration (``info="full"`` or minimal)."""
        keys = ("d", "theta", "p1", "p2", "p12", "cost")
        if self.full_info:
            keys += ("avoiding", "person_seen", "clearance", "distance_to_person",
                     "reward_terms", "collisions", "robot_pose", "person_position")
        return keys

    def _info(self, command: Any, seen: np.ndarray, clearance: np.ndarray,
              distance: np.ndarray, terms: dict[str, np.ndarray], collisions: np.ndarray,
              new_collisions: np.ndarray, snapshot: Any) -> dict[str, Any]:
        n = self.n
        if command is None:  # nothing acted yet: the values of a robot at rest
            d, theta = np.full(n, math.inf), np.zeros(n)
            p1 = p2 = p12 = np.zeros((n, 2))
            avoiding = np.zeros(n, dtype=bool)
        else:
            d, theta = command.d, np.where(np.isfinite(command.theta), command.theta, 0.0)
            p1, p2, p12, avoiding = command.p1, command.p2, command.p12, command.avoiding
        info: dict[str, Any] = {
            "d": d.copy(), "theta": theta.copy(), "p1": p1.copy(), "p2": p2.copy(),
            "p12": p12.copy(),
            # 1 on a collision step, as in safety-gymnasium
            "cost": ((new_collisions > 0) | (clearance <= 0.0)).astype(float),
        }
        if self.full_info:
            info.update(avoiding=np.asarray(avoiding, dtype=bool).copy(), person_seen=seen,
                        clearance=clearance, distance_to_person=distance, reward_terms=terms,
                        collisions=collisions.copy(), robot_pose=snapshot.pose.copy(),
                        person_position=snapshot.person_position.copy())
        return info

    # ---------------------------------------------------------------------- render
    def render_frame(self, i: int = 0) -> RenderFrame:
        """What slot ``i`` shows now (see :class:`~follow_env.render.frame.RenderFrame`)."""
        if not self.started[i]:
            raise RuntimeError("render: call reset() first")
        snapshot = self.world.snapshot().world(i)
        lidar = self.readings.lidar if self.readings is not None else None
        command, obstacle = self.command, self.perception.obstacle
        return RenderFrame(
            snapshot=snapshot,
            person_waypoints=np.asarray(self.scenarios[i].person.waypoints, dtype=float),
            lidar_angles=None if lidar is None else np.asarray(lidar.angles),
            lidar_ranges=None if lidar is None else np.asarray(lidar.ranges)[i],
            lidar_origin=np.zeros(2) if lidar is None else np.asarray(lidar.origin),
            camera_hfov=self.sensor_config.camera.hfov,
            camera_range=self.sensor_config.camera.range_max,
            outline=self.controller_config.robot.outline,
            d0=float(np.broadcast_to(self.controller.curve_batch.d0, (self.n,))[i]),
            obstacle_point=np.asarray(obstacle.point)[i],
            obstacle_r=np.asarray(obstacle.r)[i],
            p1=None if command is None else command.p1[i],
            p2=None if command is None else command.p2[i],
            p12=None if command is None else command.p12[i],
            omnidirectional=self.controller_config.robot.base.omnidirectional,
        )

    def metric_names(self) -> tuple[str, ...]:
        """The keys of ``episode_metrics``."""
        return METRIC_NAMES
