"""The sensor suite: the fitted obstacle sensors, the camera and the odometry sensors.

Obstacle sensors are chosen by name from the :data:`SENSORS` registry (the names are the
``Observation`` fields they fill), so a config lists them, e.g.
``obstacle_sensors: [lidar, ultrasonic]``; an unknown name is a ``ConfigError`` that lists
the choices. :meth:`SensorSuite.read` turns one :class:`WorldSnapshot` into the controller's
:class:`Observation`; every random draw comes from the generator passed in, in a fixed order
(obstacle sensors in config order, then camera, then odometry), so the same seed gives the
same observations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np

from follow_env.controller.readings import Observation
from follow_env.controller.schema import choice, require
from follow_env.sensors.camera import Camera, CameraConfig
from follow_env.sensors.ir import IRConfig, IRRing
from follow_env.sensors.lidar import Lidar, LidarConfig
from follow_env.sensors.odometry import OdometrySensorConfig, OdometrySensors
from follow_env.sensors.snapshot import WorldSnapshot
from follow_env.sensors.ultrasonic import UltrasonicConfig, UltrasonicRing


class ObstacleSensor(Protocol):
    """What every obstacle sensor offers."""

    name: str

    def reset(self) -> None: ...

    def read(self, snapshot: WorldSnapshot, rng: np.random.Generator) -> Any: ...


class SensorEntry(NamedTuple):
    """A registry entry: the device class and its config class."""

    device: type
    config: type


SENSORS: dict[str, SensorEntry] = {
    "lidar": SensorEntry(Lidar, LidarConfig),
    "ir": SensorEntry(IRRing, IRConfig),
    "ultrasonic": SensorEntry(UltrasonicRing, UltrasonicConfig),
}
"""Obstacle sensors by name; the name is also the ``Observation`` field the reading goes to."""


def make_sensor(name: str, config: Any = None) -> ObstacleSensor:
    """Build the obstacle sensor ``name``.

    Args:
        name: a key of :data:`SENSORS`.
        config: its config dataclass; ``None`` for the defaults.

    Raises:
        ConfigError: unknown name (the message lists the choices) or a config of the wrong
            type.
    """
    entry = SENSORS[choice(name, "sensor", SENSORS)]
    config = entry.config() if config is None else config
    require(isinstance(config, entry.config), "sensor",
            f"{name!r} needs a {entry.config.__name__}, got {type(config).__name__}")
    return entry.device(config)


@dataclass(frozen=True)
class SensorSuiteConfig:
    """Which sensors are fitted and their parameters.

    Attributes:
        obstacle_sensors: names from :data:`SENSORS`, each at most once (may be empty).
        lidar, ir, ultrasonic: parameters of each obstacle sensor (used when it is fitted).
        camera: the head camera (always fitted).
        odometry: encoders and IMU (always fitted).
    """

    obstacle_sensors: tuple[str, ...] = ("lidar",)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    ir: IRConfig = field(default_factory=IRConfig)
    ultrasonic: UltrasonicConfig = field(default_factory=UltrasonicConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    odometry: OdometrySensorConfig = field(default_factory=OdometrySensorConfig)

    def __post_init__(self) -> None:
        for i, name in enumerate(self.obstacle_sensors):
            choice(name, f"obstacle_sensors[{i}]", SENSORS)
        require(len(set(self.obstacle_sensors)) == len(self.obstacle_sensors),
                "obstacle_sensors", f"each sensor at most once, got {list(self.obstacle_sensors)}")


class SensorSuite:
    """Every fitted sensor; :meth:`read` makes the controller's :class:`Observation`."""

    def __init__(self, config: SensorSuiteConfig) -> None:
        self.config = config
        self.obstacle_sensors: dict[str, ObstacleSensor] = {
            name: make_sensor(name, getattr(config, name)) for name in config.obstacle_sensors
        }
        self.camera = Camera(config.camera)
        self.odometry = OdometrySensors(config.odometry)

    def reset(self) -> None:
        """Reset every device (the IMU takes a new reference heading and bias)."""
        for sensor in self.obstacle_sensors.values():
            sensor.reset()
        self.camera.reset()
        self.odometry.reset()

    def read(self, snapshot: WorldSnapshot, rng: np.random.Generator) -> Observation:
        """Read every fitted sensor.

        Args:
            snapshot: the true world state.
            rng: the random generator all noise is drawn from.

        Returns:
            The observation; sensors not fitted are ``None``. Head angles are passed through
            exactly (joint encoders).
        """
        readings = {name: sensor.read(snapshot, rng)
                    for name, sensor in self.obstacle_sensors.items()}
        camera = self.camera.read(snapshot, rng)
        wheel_speeds, imu_yaw = self.odometry.read(snapshot, rng)
        return Observation(t=float(snapshot.t), camera=camera, wheel_speeds=wheel_speeds,
                           imu_yaw=imu_yaw,
                           head_angles=np.array(snapshot.head_angles, dtype=float),
                           **readings)
