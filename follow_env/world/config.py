"""Settings of the simulated world: physics rate, speed clamps, contacts, spawn re-sampling.

The world is a top-down pymunk space without gravity: floor friction is modelled
by the force limits of the joints that drive the robot (see :mod:`follow_env.world.robot_body`),
so ``G`` below only turns the base's friction coefficient into a traction force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

from follow_env.config import require
from follow_env.world.crowd import CrowdConfig
from follow_env.world.drive import WheelLoopConfig

__all__ = ["CollisionType", "G", "WorldConfig"]

G = 9.81
"""Gravitational acceleration [m/s^2]; traction force limit = friction * mass * G."""


class CollisionType(IntEnum):
    """pymunk collision types of the shapes in the world."""

    ROBOT = 1
    OBSTACLE = 2
    PERSON = 3
    PEDESTRIAN = 4


@dataclass(frozen=True)
class WorldConfig:
    """Physics and spawn settings of :class:`follow_env.world.World`.

    Attributes:
        physics_rate: physics steps per second [Hz], >= 100. Each step may be
            split further so that no moving body travels more than half its radius per step.
        max_robot_speed: clamp on the robot's linear speed [m/s], > 0.
        max_robot_spin: clamp on the robot's angular speed [rad/s], > 0.
        max_agent_speed: clamp on the speed of the person and the pedestrians [m/s], > 0.
        agent_key_dt: the person and the pedestrians are put on their trajectory points this
            often and move on straight chords in between [s], > 0 (see
            :mod:`follow_env.world.agents`); the default is one 20 Hz control period.
        contact_friction: Coulomb friction between the robot and anything it touches, >= 0.
        contact_elasticity: restitution of robot contacts, in [0, 1].
        collision_slop: allowed overlap of touching shapes before the solver pushes them
            apart [m], >= 0 (pymunk's default 0.1 is meant for pixels).
        solver_iterations: pymunk solver iterations per step, >= 1.
        contact_debounce: a contact that begins within this time of the same pair parting
            is the old contact resumed, not a new collision [s], >= 0.
        spawn_step: how far the robot start moves back along its heading per re-sample try
            [m], > 0.
        spawn_max_shift: give up moving the robot start back after this distance [m], > 0.
        person_spawn_step: how far along its path (in trajectory time) the person start moves
            per re-sample try [s], > 0.
        wheel_loop: the simulated robot's wheel velocity loops (PI loop + first-order motor
            per wheel, :mod:`follow_env.world.drive`).
        pedestrians: how the pedestrians walk (ORCA crowd or scripted paths,
            :mod:`follow_env.world.crowd`).
    """

    physics_rate: float = 100.0
    max_robot_speed: float = 2.5
    max_robot_spin: float = 10.0
    max_agent_speed: float = 3.0
    agent_key_dt: float = 0.05
    contact_friction: float = 0.3
    contact_elasticity: float = 0.0
    collision_slop: float = 0.002
    solver_iterations: int = 10
    contact_debounce: float = 0.1
    spawn_step: float = 0.05
    spawn_max_shift: float = 5.0
    person_spawn_step: float = 0.1
    wheel_loop: WheelLoopConfig = field(default_factory=WheelLoopConfig)
    pedestrians: CrowdConfig = field(default_factory=CrowdConfig)

    def __post_init__(self) -> None:
        require(math.isfinite(self.physics_rate) and self.physics_rate >= 100.0, "physics_rate",
                f"must be >= 100 [Hz], got {self.physics_rate}")
        for name in ("max_robot_speed", "max_robot_spin", "max_agent_speed", "agent_key_dt",
                     "spawn_step",
                     "spawn_max_shift", "person_spawn_step"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0.0, name, f"must be > 0, got {value}")
        require(math.isfinite(self.contact_friction) and self.contact_friction >= 0.0,
                "contact_friction", f"must be >= 0, got {self.contact_friction}")
        require(0.0 <= self.contact_elasticity <= 1.0, "contact_elasticity",
                f"must be in [0, 1], got {self.contact_elasticity}")
        require(math.isfinite(self.collision_slop) and self.collision_slop >= 0.0,
                "collision_slop", f"must be >= 0 [m], got {self.collision_slop}")
        require(math.isfinite(self.contact_debounce) and self.contact_debounce >= 0.0,
                "contact_debounce", f"must be >= 0 [s], got {self.contact_debounce}")
        require(self.solver_iterations >= 1, "solver_iterations",
                f"must be >= 1, got {self.solver_iterations}")

    @property
    def physics_dt(self) -> float:
        """Nominal physics step ``1 / physics_rate`` [s]."""
        return 1.0 / self.physics_rate
