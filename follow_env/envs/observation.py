"""The env's observation: a flat, normalised vector built from what the robot itself senses.

Nothing here uses ground truth: the policy sees what the controller sees (camera detection or
its held estimate, obstacle readings, odometry twist, head angles), so a policy trained in
simulation can run on the robot. It is built from the controller's ``Perception`` of the
readings (``PatentController.perceive``): ``d`` and ``theta`` are the very reading module 1002
hands the potential field on the coming tick (the followed person excluded around the
controller's person estimate), computed once for both. Layout (``n = 11 + n_sectors + n_action``):

=====  ==========================  ==========================================  ======  ======
index  meaning                      normalisation                               min     max
=====  ==========================  ==========================================  ======  ======
0      person X (robot frame)       X / person_range, clipped                   -1      1
1      person Y (robot frame)       Y / person_range, clipped                   -1      1
2      person known                 1 fresh detection, 0.5 held estimate, 0     0       1
3      obstacle distance ``d``      min(d, obstacle_range) / obstacle_range     0       1
4      ``cos theta``                0 when no obstacle                          -1      1
5      ``sin theta``                0 when no obstacle                          -1      1
6-8    body twist vx, vy, wz        / v_max per axis, clipped                   -1      1
9      head yaw                     / pi                                        -1      1
10     head pitch                   / (pi / 2)                                  -1      1
11..   sector minima (every lidar   min range per sector / obstacle_range       0       1
       return, the person included)
       (sector k covers bearings [-pi + k 2pi/n, -pi + (k+1) 2pi/n))
last   previous action              as given (already in [-1, 1])               -1      1
=====  ==========================  ==========================================  ======  ======
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

PERSON_RANGE = 8.0  # [m] normalisation of the person position
OBSTACLE_RANGE = 3.0  # [m] normalisation of d and the sector minima
N_FIXED = 11


def observation_space(n_sectors: int, n_action: int) -> spaces.Box:
    """The Box of the layout above, float32."""
    n = N_FIXED + n_sectors + n_action
    low = -np.ones(n, dtype=np.float32)
    high = np.ones(n, dtype=np.float32)
    low[2] = 0.0
    low[3] = 0.0
    low[N_FIXED:N_FIXED + n_sectors] = 0.0
    return spaces.Box(low, high, dtype=np.float32)


def build_observation(
    person: np.ndarray,
    fresh: np.ndarray,
    d: np.ndarray,
    theta: np.ndarray,
    twist: np.ndarray,
    v_max: np.ndarray,
    head_angles: np.ndarray,
    sectors: np.ndarray,
    previous_action: np.ndarray,
) -> np.ndarray:
    """Assemble the observation vectors of N robots (see the module docstring), float32, finite.

    Args:
        person: (N, 2) person position in the robot frame [m]; a ``nan`` row = unknown.
        fresh: (N,) the camera detected the person this step.
        d: (N,) nearest obstacle distance [m] (``inf`` = none).
        theta: (N,) angle of ``r`` [rad] (``nan`` = none).
        twist: (N, 3) body twist estimate (vx, vy, wz).
        v_max: (3,) speed limits used to normalise the twist.
        head_angles: (N, 2) head yaw and pitch [rad].
        sectors: (N, n_sectors) minimum range per sector [m].
        previous_action: (N, n_action) the last actions.

    Returns:
        (N, 11 + n_sectors + n_action) float32.
    """
    n_sectors = sectors.shape[1]
    out = np.empty((d.shape[0], N_FIXED + n_sectors + previous_action.shape[1]))
    known = np.isfinite(person).all(axis=1)
    out[:, 0:2] = np.where(known[:, None], person / PERSON_RANGE, 0.0)
    out[:, 2] = np.where(known, np.where(fresh, 1.0, 0.5), 0.0)
    obstacle = np.isfinite(d) & np.isfinite(theta)
    out[:, 3] = np.where(obstacle, np.clip(d, 0.0, OBSTACLE_RANGE) / OBSTACLE_RANGE, 1.0)
    angle = np.where(obstacle, theta, 0.0)
    out[:, 4] = np.where(obstacle, np.cos(angle), 0.0)
    out[:, 5] = np.where(obstacle, np.sin(angle), 0.0)
    out[:, 6:9] = twist / v_max
    out[:, 9] = head_angles[:, 0] / math.pi
    out[:, 10] = head_angles[:, 1] / (0.5 * math.pi)
    end = N_FIXED + n_sectors
    # sector minima are >= 0 and finite; cap at the normalisation range
    out[:, N_FIXED:end] = np.minimum(sectors, OBSTACLE_RANGE) / OBSTACLE_RANGE
    out[:, end:] = previous_action
    # never a NaN or inf out: a NaN input (e.g. a missing twist) reads as 0, +-inf as +-1
    np.copyto(out, 0.0, where=np.isnan(out))
    np.clip(out, -1.0, 1.0, out=out)
    return out.astype(np.float32)
