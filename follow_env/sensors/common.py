"""Pieces shared by the sensors: the device interface, the random draws, frame changes, ring
mounts and the range noise model (batched over N robots, docs/batching.md).

The random draws of a tick (:func:`draw_noise`) are one ``standard_normal`` and one
``random`` call of each robot's own generator, the reference. The optional extension
``follow_env.sensors.noise_native`` (``follow_env/sensors/noise_native.c``) makes the same
fills for every robot in one call, with numpy's own fill functions on each generator's
``bitgen_t``, so the numbers and the generators' states are bit-identical; at import it is
checked against the methods, and :data:`NOISE_NATIVE` says whether it is used
(``FOLLOW_ENV_NATIVE``: :mod:`follow_env.native`; :func:`use_native_draws` switches inside a
block).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from follow_env.config import require
from follow_env.controller.robot import OutlineConfig
from follow_env.native import Switch, load_extension
from follow_env.sensors.snapshot import SnapshotBatch

_NOISE_ABI = 1
"""Version of the ``draw`` call; the extension must report the same (``ABI``)."""


def _problem(extension) -> str | None:
    """Why the compiled draws cannot be used (a stale build, or other numbers than this
    numpy's Generator draws: built against another numpy?), or None."""
    abi = getattr(extension, "ABI", None)
    if abi != _NOISE_ABI:
        return (f"follow_env.sensors.noise_native is stale (ABI {abi}, need {_NOISE_ABI}); "
                "rebuild it with pip install -e .")
    compiled = [np.random.default_rng(seed) for seed in (11, 12)]
    methods = [np.random.default_rng(seed) for seed in (11, 12)]
    got = np.empty((2, 7)), np.empty((2, 5))
    want = np.empty((2, 7)), np.empty((2, 5))
    extension.draw(compiled, None, *got)
    for i, rng in enumerate(methods):
        rng.standard_normal(out=want[0][i])
        rng.random(out=want[1][i])
    if not (np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])):
        return ("follow_env.sensors.noise_native draws other numbers than this numpy's "
                "Generator (built against another numpy?); rebuild it with pip install -e .")
    return None


_NOISE_EXTENSION = load_extension("follow_env.sensors.noise_native", _problem,
                                  "drawing through the Generator methods")
NOISE_NATIVE: bool = _NOISE_EXTENSION is not None
"""True when the compiled draws ``follow_env.sensors.noise_native`` loaded (and are used by
default)."""

_NOISE = Switch(_NOISE_EXTENSION, "follow_env.sensors.noise_native")  # .active: what draws
use_native_draws = _NOISE.use
"""``with use_native_draws(False):`` the Generator methods inside the block (``True``: the
compiled draws; RuntimeError when they are not loaded)."""


def check_range_limits(range_min: float, range_max: float) -> None:
    """Raise ConfigError unless ``range_max > range_min > 0`` (finite) [m]."""
    require(math.isfinite(range_min) and range_min > 0.0, "range_min",
            f"must be > 0 [m], got {range_min}")
    require(math.isfinite(range_max) and range_max > range_min, "range_max",
            f"must be finite and > range_min ({range_min}) [m], got {range_max}")


def check_noise(noise_std: float, dropout: float) -> None:
    """Raise ConfigError unless ``noise_std >= 0`` and ``0 <= dropout < 1``."""
    require(math.isfinite(noise_std) and noise_std >= 0.0, "noise_std",
            f"must be >= 0 [m], got {noise_std}")
    require(0.0 <= dropout < 1.0, "dropout", f"must be in [0, 1), got {dropout}")


def robot_to_world(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Carry robot-frame points into the world frame, for each of N robots.

    Elementwise products (no matrix product), so a robot's result does not depend on the
    batch it is in.

    Args:
        poses: (N, 3) robot poses ``(x, y, yaw)`` [m, m, rad], world frame.
        points: (n, 2) points in the robot frame [m] (shared by the robots).

    Returns:
        (N, n, 2) world-frame points [m]: ``out[i, j]`` is point ``j`` of robot ``i``.
    """
    c = np.cos(poses[:, 2])[:, None]
    s = np.sin(poses[:, 2])[:, None]
    out = np.empty((poses.shape[0], points.shape[0], 2))
    out[:, :, 0] = poses[:, 0:1] + (c * points[:, 0] - s * points[:, 1])
    out[:, :, 1] = poses[:, 1:2] + (s * points[:, 0] + c * points[:, 1])
    return out


def draw_noise(rngs: Sequence[np.random.Generator], n_normal: int, n_uniform: int,
               mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every random number of one tick: per robot one ``standard_normal`` and one ``random``.

    Robot ``i`` draws from ``rngs[i]`` only and always the same amounts, so its readings (and
    its generator's state afterwards) never depend on the world or on the batch it is in.

    Args:
        rngs: one generator per robot.
        n_normal, n_uniform: draws per robot.
        mask: (N,) bool, the robots that draw (``None`` = all); the others' generators are
            not touched and their rows are zeros.

    Returns:
        ``(normals, uniforms)``: (N, n_normal) standard normal and (N, n_uniform) uniform
        ``[0, 1)`` samples, row ``i`` from ``rngs[i]``.
    """
    n = len(rngs)
    if mask is None:
        normals = np.empty((n, n_normal))
        uniforms = np.empty((n, n_uniform))
        rows = None
    else:
        normals = np.zeros((n, n_normal))
        uniforms = np.zeros((n, n_uniform))
        rows = np.flatnonzero(mask).tolist()
    drawn = 0
    kernel = _NOISE.active
    if kernel is not None:  # stops early at a generator another thread holds
        drawn = kernel.draw(rngs, rows, normals, uniforms)
    for i in (range(n) if rows is None else rows)[drawn:]:
        rngs[i].standard_normal(out=normals[i])
        rngs[i].random(out=uniforms[i])
    return normals, uniforms


def measure_ranges(true_ranges: np.ndarray, range_min: float, range_max: float,
                   noise_std: float, dropout: float, normals: np.ndarray,
                   uniforms: np.ndarray) -> np.ndarray:
    """Turn exact ranges into sensor readings: Gaussian noise, limits, dropout.

    A true range outside ``[range_min, range_max]`` (``inf`` = nothing hit) gives no return;
    a noisy reading is clipped into the limits; each beam drops out with probability
    ``dropout`` (its uniform sample is below it). The random numbers are given, one of each
    per beam, whatever the ranges are.

    Args:
        true_ranges: (N, n) exact ranges [m] (``inf`` = no hit).
        range_min, range_max: sensor limits [m].
        noise_std: standard deviation of the additive range noise [m].
        dropout: probability that a beam returns nothing.
        normals: (N, n) standard normal samples (the noise).
        uniforms: (N, n) uniform ``[0, 1)`` samples (the dropout).

    Returns:
        (N, n) measured ranges [m]; ``nan`` = no return.
    """
    valid = uniforms >= dropout
    valid &= true_ranges >= range_min
    valid &= true_ranges <= range_max
    measured = true_ranges + noise_std * normals
    np.maximum(measured, range_min, out=measured)
    np.minimum(measured, range_max, out=measured)
    np.putmask(measured, ~valid, np.nan)
    return measured


class Device:
    """What every simulated device offers: a fixed number of draws and a batched reading.

    A device reads N robots at once from a :class:`SnapshotBatch`. :meth:`measure` takes the
    random numbers; :meth:`read` draws them (robot ``i`` from ``rngs[i]``) and measures. The
    sensor suite instead draws for all its devices together and hands each its columns.
    """

    name = "device"

    def n_draws(self, snapshot: SnapshotBatch) -> tuple[int, int]:
        """``(normals, uniforms)`` each robot draws per reading (fixed by the config and the
        robot, never by the world state)."""
        raise NotImplementedError

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the state of the robots in ``mask`` ((N,) bool; ``None`` = all)."""

    def measure(self, snapshot: SnapshotBatch, normals: np.ndarray, uniforms: np.ndarray,
                mask: np.ndarray | None = None) -> Any:
        """The batched reading from the given (N, normals) and (N, uniforms) samples.

        ``mask`` ((N,) bool, ``None`` = all): the robots that read this tick; a device with
        state (the IMU) leaves the others' state alone. Their rows are computed anyway and
        mean nothing.
        """
        raise NotImplementedError

    def read(self, snapshot: SnapshotBatch, rngs: Sequence[np.random.Generator],
             mask: np.ndarray | None = None) -> Any:
        """Draw this device's random numbers (robot ``i`` from ``rngs[i]``, only the robots of
        ``mask``) and measure."""
        check_rngs(snapshot, rngs)
        mask = check_mask(mask, snapshot.n)
        return self.measure(snapshot, *draw_noise(rngs, *self.n_draws(snapshot), mask), mask)


def check_mask(mask: np.ndarray | None, n: int) -> np.ndarray | None:
    """``mask`` as an (N,) bool array, or ``None`` when it selects every robot."""
    if mask is None:
        return None
    mask = np.asarray(mask, dtype=bool).reshape(n)
    return None if mask.all() else mask


def check_rngs(snapshot: SnapshotBatch, rngs: Sequence[np.random.Generator]) -> None:
    """Raise TypeError / ValueError unless there is one generator per world of ``snapshot``."""
    if not isinstance(snapshot, SnapshotBatch):
        raise TypeError(f"snapshot: expected a SnapshotBatch (SnapshotBatch.stack([s]) for one "
                        f"WorldSnapshot), got {type(snapshot).__name__}")
    if isinstance(rngs, np.random.Generator) or len(rngs) != snapshot.n:
        raise ValueError(f"rngs: expected a sequence of {snapshot.n} generators (one per "
                         "robot)")


def ring_mounts(outline: OutlineConfig, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions and directions of ``n`` sensors spread around the robot outline.

    Sensor ``k`` sits where the ray from the robot centre at bearing ``2 pi k / n`` (0 =
    straight ahead, counter-clockwise) leaves the outline, and points outward along that same
    bearing (radially; on a rectangle this is not the face normal except at the face centres).

    Args:
        outline: the robot footprint.
        n: number of sensors.

    Returns:
        ``(positions, directions)``: (n, 2) robot-frame mount points [m] and (n,) beam
        directions [rad], both read-only.
    """
    bearings = 2.0 * math.pi * np.arange(n) / n
    bearings = np.where(bearings > math.pi, bearings - 2.0 * math.pi, bearings)
    c, s = np.cos(bearings), np.sin(bearings)
    if outline.shape == "circle":
        scale = np.full(n, outline.radius)
    else:
        hx, hy = 0.5 * outline.length, 0.5 * outline.width
        with np.errstate(divide="ignore"):
            scale = np.minimum(hx / np.abs(c), hy / np.abs(s))
    positions = np.column_stack((scale * c, scale * s))
    positions.setflags(write=False)
    bearings.setflags(write=False)
    return positions, bearings
