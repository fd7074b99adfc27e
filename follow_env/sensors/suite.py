"""The sensor suite: the fitted obstacle sensors, the camera and the odometry sensors.

Obstacle sensors are chosen by name from the :data:`SENSORS` registry (the names are the
``Readings`` fields they fill), so a config lists them, e.g.
``obstacle_sensors: [lidar, ultrasonic]``; an unknown name is a ``ConfigError`` that lists
the choices. :meth:`SensorSuite.read` turns a :class:`SnapshotBatch` of N worlds into the
controller's batched :class:`Readings` (docs/batching.md); robot ``i`` draws all its noise
from its own generator ``rngs[i]``, a fixed amount per tick in a fixed order (obstacle sensors
in config order, then camera, then odometry), so the same seeds give the same observations
whatever the batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np

from follow_env.config import choice, require
from follow_env.controller.readings import Readings
from follow_env.sensors.camera import Camera, CameraConfig
from follow_env.sensors.common import check_mask, check_rngs, draw_noise
from follow_env.sensors.ir import IRConfig, IRRing
from follow_env.sensors.lidar import Lidar, LidarConfig
from follow_env.sensors.line_laser import LineLaserConfig, LineLaserRing
from follow_env.sensors.odometry import OdometrySensorConfig, OdometrySensors
from follow_env.sensors.snapshot import SnapshotBatch
from follow_env.sensors.ultrasonic import UltrasonicConfig, UltrasonicRing


class ObstacleSensor(Protocol):
    """What every obstacle sensor offers (see :class:`follow_env.sensors.common.Device`)."""

    name: str

    def reset(self, mask: np.ndarray | None = None) -> None: ...

    def n_draws(self, snapshot: SnapshotBatch) -> tuple[int, int]: ...

    def measure(self, snapshot: SnapshotBatch, normals: np.ndarray, uniforms: np.ndarray,
                mask: np.ndarray | None = None) -> Any: ...

    def read(self, snapshot: SnapshotBatch, rngs: Sequence[np.random.Generator],
             mask: np.ndarray | None = None) -> Any: ...


class SensorEntry(NamedTuple):
    """A registry entry: the device class and its config class."""

    device: type
    config: type


SENSORS: dict[str, SensorEntry] = {
    "lidar": SensorEntry(Lidar, LidarConfig),
    "ir": SensorEntry(IRRing, IRConfig),
    "ultrasonic": SensorEntry(UltrasonicRing, UltrasonicConfig),
    "line_laser": SensorEntry(LineLaserRing, LineLaserConfig),
}
"""Obstacle sensors by name; the name is also the ``Readings`` field the reading goes to."""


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
        lidar, ir, ultrasonic, line_laser: parameters of each obstacle sensor (used when it
            is fitted; the line-laser ring of [0065] is not fitted by default).
        camera: the head camera (always fitted).
        odometry: encoders and IMU (always fitted).
    """

    obstacle_sensors: tuple[str, ...] = ("lidar",)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    ir: IRConfig = field(default_factory=IRConfig)
    ultrasonic: UltrasonicConfig = field(default_factory=UltrasonicConfig)
    line_laser: LineLaserConfig = field(default_factory=LineLaserConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    odometry: OdometrySensorConfig = field(default_factory=OdometrySensorConfig)

    def __post_init__(self) -> None:
        for i, name in enumerate(self.obstacle_sensors):
            choice(name, f"obstacle_sensors[{i}]", SENSORS)
        require(len(set(self.obstacle_sensors)) == len(self.obstacle_sensors),
                "obstacle_sensors", f"each sensor at most once, got {list(self.obstacle_sensors)}")


class SensorSuite:
    """Every fitted sensor of N robots; :meth:`read` makes the batched :class:`Readings`.

    Attributes:
        config: which sensors and their parameters (shared by the N robots).
        n: number of robots N.
        obstacle_sensors: the fitted obstacle sensors by name, in config order.
        camera: the head camera.
        odometry: encoders and IMU (per-robot state).
    """

    def __init__(self, config: SensorSuiteConfig, n: int = 1) -> None:
        require(n >= 1, "n", f"must be >= 1 robots, got {n}")
        self.config = config
        self.n = n
        self.obstacle_sensors: dict[str, ObstacleSensor] = {
            name: make_sensor(name, getattr(config, name)) for name in config.obstacle_sensors
        }
        self.camera = Camera(config.camera)
        self.odometry = OdometrySensors(config.odometry, n)
        self._devices: tuple[Any, ...] = (*self.obstacle_sensors.values(), self.camera,
                                          self.odometry)
        self._layout: tuple[int, tuple[tuple[slice, slice], ...], int, int] | None = None

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Reset the devices of the robots in ``mask`` ((N,) bool; ``None`` = all): their IMUs
        take a new reference heading and bias at the next reading."""
        for device in self._devices:
            device.reset(mask)

    def n_draws(self, snapshot: SnapshotBatch) -> tuple[int, int]:
        """``(normals, uniforms)`` each robot draws per :meth:`read`."""
        _, _, n_normal, n_uniform = self._columns(snapshot)
        return n_normal, n_uniform

    def _columns(self, snapshot: SnapshotBatch
                 ) -> tuple[int, tuple[tuple[slice, slice], ...], int, int]:
        """Each device's columns of the per-robot draws (fixed per wheel count)."""
        n_wheels = snapshot.wheel_speeds.shape[1]
        layout = self._layout
        if layout is None or layout[0] != n_wheels:
            columns, a, b = [], 0, 0
            for device in self._devices:
                da, db = device.n_draws(snapshot)
                columns.append((slice(a, a + da), slice(b, b + db)))
                a, b = a + da, b + db
            layout = self._layout = (n_wheels, tuple(columns), a, b)
        return layout

    def read(self, snapshot: SnapshotBatch, rngs: Sequence[np.random.Generator],
             mask: np.ndarray | None = None) -> Readings:
        """Read every fitted sensor of every robot (of ``mask``).

        Robot ``i`` draws all its random numbers for the tick from ``rngs[i]``: one
        ``standard_normal`` and one ``random`` call of fixed sizes (:meth:`n_draws`), split
        between the devices in a fixed order (obstacle sensors in config order, then camera,
        then odometry). So a robot's readings depend only on its own world and generator, not
        on the batch it is in, and the same seeds give the same observations.

        Args:
            snapshot: the true state of the N worlds.
            rngs: one random generator per robot.
            mask: (N,) bool, the robots that read this tick (``None`` = all). The others draw
                nothing (their generators are not touched), their IMU state stays as it is,
                and their rows of the observation mean nothing (computed without noise).

        Returns:
            The batched observation (docs/batching.md, "Readings"): ``t`` (N,),
            ``camera`` (``point`` (N, 3), ``nan`` rows = missed; ``None`` when every robot
            missed), ``wheel_speeds`` (N, n_wheels), ``imu_yaw`` (N,), ``head_angles`` (N, 2)
            passed through exactly (joint encoders), obstacle sensors with ``ranges`` (N, n);
            sensors not fitted are ``None``.
        """
        check_rngs(snapshot, rngs)
        require(snapshot.n == self.n, "snapshot",
                f"has {snapshot.n} worlds, the sensor suite {self.n} robots")
        mask = check_mask(mask, self.n)
        _, columns, n_normal, n_uniform = self._columns(snapshot)
        normals, uniforms = draw_noise(rngs, n_normal, n_uniform, mask)
        out = [device.measure(snapshot, normals[:, a], uniforms[:, b], mask)
               for device, (a, b) in zip(self._devices, columns)]
        readings = dict(zip(self.obstacle_sensors, out))
        wheel_speeds, imu_yaw = out[-1]
        return Readings(t=snapshot.t.copy(), camera=out[-2], wheel_speeds=wheel_speeds,
                        imu_yaw=imu_yaw, head_angles=snapshot.head_angles.copy(), **readings)
