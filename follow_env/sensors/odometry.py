"""Simulated wheel encoders and IMU yaw, the inputs of odometry (patent [0097]-[0098]).

* Encoders: each wheel speed is measured with a relative Gaussian error,
  ``w_meas = w (1 + encoder_rel_std * N(0, 1))``.
* IMU yaw: the heading in the odometry frame (the robot's heading at the first reading after
  :meth:`OdometrySensors.reset` is 0). Like an integrated gyro it is continuous (not wrapped
  into ``(-pi, pi]``) and drifts: a gyro bias ``b`` [rad/s], drawn at reset with standard
  deviation ``imu_bias_std`` and then random-walking with ``imu_bias_walk_std`` [rad/s/sqrt(s)],
  is integrated into the heading error, and white noise ``imu_noise_std`` [rad] is added::

      yaw_imu(t) = yaw(t) - yaw(t0) + integral_t0^t b dt + imu_noise_std * N(0, 1)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.controller.schema import require
from follow_env.sensors.snapshot import WorldSnapshot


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


class OdometrySensors:
    """Encoders and IMU; keeps the IMU's reference heading and bias state between readings.

    Attributes:
        bias: current gyro bias [rad/s].
        drift: heading error integrated from the bias so far [rad].
    """

    name = "odometry"

    def __init__(self, config: OdometrySensorConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the reference heading and the bias; the next reading starts a new run."""
        self._yaw0: float | None = None
        self._t_last = 0.0
        self.bias = 0.0
        self.drift = 0.0

    def read(self, snapshot: WorldSnapshot, rng: np.random.Generator
             ) -> tuple[np.ndarray, float]:
        """Measure the wheel speeds and the IMU heading.

        Args:
            snapshot: the true world state.
            rng: random generator (``n_wheels + 3`` draws every reading).

        Returns:
            ``(wheel_speeds, imu_yaw)``: (n_wheels,) measured wheel speeds [rad/s] and the
            IMU heading in the odometry frame [rad].
        """
        cfg = self.config
        wheels = np.asarray(snapshot.wheel_speeds, dtype=float)
        n = wheels.shape[0]
        z = rng.standard_normal(n + 3)
        t, yaw = float(snapshot.t), float(snapshot.pose[2])
        if self._yaw0 is None:
            self._yaw0, self._t_last = yaw, t
            self.bias = cfg.imu_bias_std * float(z[n + 2])
        dt = max(t - self._t_last, 0.0)
        self.drift += self.bias * dt
        self.bias += cfg.imu_bias_walk_std * math.sqrt(dt) * float(z[n + 1])
        self._t_last = t
        imu_yaw = yaw - self._yaw0 + self.drift + cfg.imu_noise_std * float(z[n])
        return wheels * (1.0 + cfg.encoder_rel_std * z[:n]), imu_yaw
