"""Scenarios: what the world builds for an episode.

* :mod:`~follow_env.scenarios.spec` -- the frozen dataclasses (:class:`Scenario`,
  :class:`PersonSpec`, :class:`Pedestrian`, circle / box / wall obstacles);
* :mod:`~follow_env.scenarios.io` -- YAML scenario files, errors naming the entry and the
  field, infeasible files refused unless allowed;
* :mod:`~follow_env.scenarios.trajectory` -- :class:`PersonTrajectory`, the walk with its
  speed profile (pauses, slowing at turns, speed changes);
* :mod:`~follow_env.scenarios.feasibility` -- :func:`check_feasible`;
* :mod:`~follow_env.scenarios.families` -- the eight seeded generators and :func:`generate`;
* :mod:`~follow_env.scenarios.splits` -- disjoint train / validation / test seeds and
  :func:`sample`.

Pure numpy and PyYAML: no pymunk, no gymnasium.
"""

from follow_env.scenarios.families import FAMILIES, GenerationError, Layout, generate
from follow_env.scenarios.feasibility import FeasibilityReport, check_feasible
from follow_env.scenarios.io import (
    ALLOW_INFEASIBLE_ENV,
    InfeasibleScenarioError,
    allowing_infeasible,
    infeasible_allowed,
    load_scenario,
    save_scenario,
    scenario_from_dict,
    scenario_from_yaml,
    scenario_to_dict,
    scenario_to_yaml,
)
from follow_env.scenarios.spec import (
    MAX_DURATION,
    MIN_WALL_THICKNESS,
    OBSTACLE_TYPES,
    SCHEMA_VERSION,
    BoxObstacle,
    CircleObstacle,
    Obstacle,
    Pedestrian,
    PersonSpec,
    Scenario,
    WallObstacle,
)
from follow_env.scenarios.splits import MIX, SPLITS, sample, seeds_for, split_of, split_seed
from follow_env.scenarios.trajectory import PersonTrajectory

__all__ = [
    "ALLOW_INFEASIBLE_ENV",
    "FAMILIES",
    "MAX_DURATION",
    "MIN_WALL_THICKNESS",
    "MIX",
    "OBSTACLE_TYPES",
    "SCHEMA_VERSION",
    "SPLITS",
    "BoxObstacle",
    "CircleObstacle",
    "FeasibilityReport",
    "GenerationError",
    "InfeasibleScenarioError",
    "Layout",
    "Obstacle",
    "Pedestrian",
    "PersonSpec",
    "PersonTrajectory",
    "Scenario",
    "WallObstacle",
    "allowing_infeasible",
    "check_feasible",
    "generate",
    "infeasible_allowed",
    "load_scenario",
    "sample",
    "save_scenario",
    "scenario_from_dict",
    "scenario_from_yaml",
    "scenario_to_dict",
    "scenario_to_yaml",
    "seeds_for",
    "split_of",
    "split_seed",
]
