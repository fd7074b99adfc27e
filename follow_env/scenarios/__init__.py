"""Scenarios: what the world builds for an episode (issue #3, SPEC §2.1).

* :mod:`~follow_env.scenarios.spec` -- the frozen dataclasses (:class:`Scenario`,
  :class:`PersonSpec`, :class:`Pedestrian`, circle / box / wall obstacles);
* :mod:`~follow_env.scenarios.io` -- YAML files in the format of issue #3, errors naming the
  entry and the field;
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
    load_scenario,
    save_scenario,
    scenario_from_dict,
    scenario_from_yaml,
    scenario_to_dict,
    scenario_to_yaml,
)
from follow_env.scenarios.spec import (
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
    "FAMILIES",
    "MIN_WALL_THICKNESS",
    "MIX",
    "OBSTACLE_TYPES",
    "SCHEMA_VERSION",
    "SPLITS",
    "BoxObstacle",
    "CircleObstacle",
    "FeasibilityReport",
    "GenerationError",
    "Layout",
    "Obstacle",
    "Pedestrian",
    "PersonSpec",
    "PersonTrajectory",
    "Scenario",
    "WallObstacle",
    "check_feasible",
    "generate",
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
