"""The simulated world (pymunk, top-down): robot base, person, pedestrians, static obstacles.

``World(scenario, robot, config)`` builds one scenario; ``World.step(wheel_setpoints,
head_targets, duration)`` advances one control period; ``World.snapshot()`` gives the true
state to the sensors. ``WorldBatch(robot, config, n)`` holds ``n`` independent worlds (one
pymunk space each) stepped in lockstep with arrays of leading axis ``N`` and runs the same
stepping code (``docs/batching.md``). The robot is driven through its wheels
(:mod:`~follow_env.world.drive`, the simulated drive modules of patent [0096]) with
traction-limited joints (:mod:`~follow_env.world.robot_body`), the person and the pedestrians
walk their trajectories as kinematic bodies (:mod:`~follow_env.world.agents`), the obstacles
are static shapes (:mod:`~follow_env.world.obstacles`). The physics steps of a period run as
a Python loop or, when built, as one compiled call per batch (:mod:`~follow_env.world.physics`,
bit-identical; ``FOLLOW_ENV_NATIVE=0`` forces the Python loop). Nothing here imports gymnasium
or the env.
"""

from follow_env.world.agents import KinematicAgent
from follow_env.world.batch import WorldBatch
from follow_env.world.config import CollisionType, G, WorldConfig
from follow_env.world.drive import FirstOrderMotor, WheelDrive, WheelLoopConfig
from follow_env.world.obstacles import (
    add_static_geometry,
    add_static_obstacles,
    smallest_feature,
)
from follow_env.world.robot_body import (
    RobotBody,
    body_twists,
    forward_matrix,
    outline_moment,
    torque_limit,
    traction_arm,
    traction_force,
)
from follow_env.world.world import Slot, World, step_worlds, substep_count

__all__ = [
    "CollisionType",
    "FirstOrderMotor",
    "G",
    "KinematicAgent",
    "RobotBody",
    "Slot",
    "WheelDrive",
    "WheelLoopConfig",
    "World",
    "WorldBatch",
    "WorldConfig",
    "add_static_geometry",
    "add_static_obstacles",
    "body_twists",
    "forward_matrix",
    "outline_moment",
    "smallest_feature",
    "step_worlds",
    "substep_count",
    "torque_limit",
    "traction_arm",
    "traction_force",
]
