"""Simulated sensors: lidar, IR, ultrasonic and line-laser rings, head camera, encoders and
IMU, oracle.

Pure numpy (plus :mod:`follow_env.geometry`): every device reads N robots at once from a
:class:`SnapshotBatch` that the world fills and returns the controller's reading types with a
leading batch axis (:mod:`follow_env.controller.readings`, docs/batching.md). Robot ``i``'s
randomness comes from its own generator ``rngs[i]``. The range sensors see the person as an
obstacle; the oracle does not.
"""

from follow_env.sensors.camera import Camera, CameraConfig
from follow_env.sensors.ir import IRConfig, IRRing
from follow_env.sensors.lidar import Lidar, LidarConfig
from follow_env.sensors.line_laser import LineLaserConfig, LineLaserRing
from follow_env.sensors.odometry import OdometrySensorConfig, OdometrySensors
from follow_env.sensors.oracle import oracle, person_clearance
from follow_env.sensors.snapshot import SnapshotBatch, WorldSnapshot
from follow_env.sensors.suite import (
    SENSORS,
    ObstacleSensor,
    SensorEntry,
    SensorSuite,
    SensorSuiteConfig,
    make_sensor,
)
from follow_env.sensors.ultrasonic import UltrasonicConfig, UltrasonicRing

__all__ = [
    "SENSORS",
    "Camera",
    "CameraConfig",
    "IRConfig",
    "IRRing",
    "Lidar",
    "LidarConfig",
    "LineLaserConfig",
    "LineLaserRing",
    "ObstacleSensor",
    "OdometrySensorConfig",
    "OdometrySensors",
    "SensorEntry",
    "SensorSuite",
    "SensorSuiteConfig",
    "SnapshotBatch",
    "UltrasonicConfig",
    "UltrasonicRing",
    "WorldSnapshot",
    "make_sensor",
    "oracle",
    "person_clearance",
]
