"""Simulated wheel encoders and IMU yaw, the inputs of odometry (patent [0097]-[0098]).

* Encoders: each wheel speed is measured with a relative Gaussian error,
  ``w_meas = w (1 + encoder_rel_std * N(0, 1))``.
* IMU yaw: the heading in the odometry frame (the robot's heading at the first reading after
  :meth:`OdometrySensors.reset` is 0), kept per robot for N robots. Like an integrated gyro
  it is continuous (not wrapped into ``(-pi, pi]``) and drifts: a gyro bias ``b`` [rad/s],
  drawn at reset with standard deviation ``imu_bias_std`` and then random-walking with
  ``imu_bias_walk_std`` [rad/s/sqrt(s)], is integrated into the heading error, and white
  noise ``imu_noise_std`` [rad] is added::

      yaw_imu(t) = yaw(t) - yaw(t0) + integral_t0^t b dt + imu_noise_std * N(0, 1)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.config import require
from follow_env.sensors.common import Device
from follow_env.sensors.snapshot import SnapshotBatch


@dataclass(frozen=True)
class OdometrySensorConfig:
    """Encoder and IMU error model.

    Attributes:
        encoder_rel_std: relative standard deviation of each wheel speed reading (>= 0).
        imu_noise_std: white noise on the IMU heading [rad] (>= 0).
        imu_bias_std: standard deviation of the gyro bias drawn at reset [rad/s] (>= 0).
        imu_bias_walk_std: random walk of the gyro bias [rad/s/sqrt(s)] (>= 0).
    """

    encoder_rel_std: float = 0.01
    imu_noise_std: float = 0.002
    imu_bias_std: float = 0.0005
    imu_bias_walk_std: float = 0.0001

    def __post_init__(self) -> None:
        for name in ("encoder_rel_std", "imu_noise_std", "imu_bias_std", "imu_bias_walk_std"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, name, f"must be >= 0, got {value}")


class OdometrySensors(Device):
    """Encoders and IMU of N robots; keeps each IMU's reference heading and bias state.

    Attributes:
        n: number of robots N.
        yaw0: (N,) reference heading of each IMU [rad]; ``nan`` until its first reading.
        t_last: (N,) time of each robot's last reading [s].
        bias: (N,) current gyro bias [rad/s].
        drift: (N,) heading error integrated from the bias so far [rad].
    """

    name = "odometry"

    def __init__(self, config: OdometrySensorConfig, n: int = 1) -> None:
        require(n >= 1, "n", f"must be >= 1 robots, got {n}")
        self.config = config
        self.n = n
        self.yaw0 = np.full(n, np.nan)
        self.t_last = np.zeros(n)
        self.bias = np.zeros(n)
        self.drift = np.zeros(n)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the reference heading and the bias of the robots in ``mask`` ((N,) bool;
        ``None`` = all); their next reading starts a new run, the others carry on."""
        rows = slice(None) if mask is None else np.asarray(mask, dtype=bool).reshape(self.n)
        self.yaw0[rows] = np.nan
        self.t_last[rows] = 0.0
        self.bias[rows] = 0.0
        self.drift[rows] = 0.0

    def n_draws(self, snapshot: SnapshotBatch) -> tuple[int, int]:
        """One sample per wheel, then IMU noise, bias walk and initial bias; no uniforms."""
        return snapshot.wheel_speeds.shape[1] + 3, 0

    def measure(self, snapshot: SnapshotBatch, normals: np.ndarray, uniforms: np.ndarray,
                mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Measure the wheel speeds and the IMU heading of every robot.

        Args:
            snapshot: the true state of the N worlds.
            normals: (N, n_wheels + 3) standard normal samples; uniforms: (N, 0), unused.
            mask: (N,) bool, the robots that read this tick (``None`` = all): the others'
                IMU state is left as it is (their rows mean nothing).

        Returns:
            ``(wheel_speeds, imu_yaw)``: (N, n_wheels) measured wheel speeds [rad/s] and the
            (N,) IMU headings in each robot's odometry frame [rad].
        """
        require(snapshot.n == self.n, "snapshot",
                f"has {snapshot.n} worlds, the odometry sensors {self.n} robots")
        cfg = self.config
        wheels = snapshot.wheel_speeds
        n = wheels.shape[1]
        t, yaw = snapshot.t, snapshot.pose[:, 2]
        first = np.isnan(self.yaw0)
        if mask is not None:
            first &= mask
        if first.any():
            self.yaw0[first] = yaw[first]
            self.t_last[first] = t[first]
            self.bias[first] = cfg.imu_bias_std * normals[first, n + 2]
        dt = np.maximum(t - self.t_last, 0.0)
        if mask is None:
            self.drift += self.bias * dt
            self.bias += cfg.imu_bias_walk_std * np.sqrt(dt) * normals[:, n + 1]
            self.t_last[:] = t
        else:
            self.drift[mask] += self.bias[mask] * dt[mask]
            self.bias[mask] += cfg.imu_bias_walk_std * np.sqrt(dt[mask]) * normals[mask, n + 1]
            self.t_last[mask] = t[mask]
        imu_yaw = yaw - self.yaw0 + self.drift + cfg.imu_noise_std * normals[:, n]
        return wheels * (1.0 + cfg.encoder_rel_std * normals[:, :n]), imu_yaw
