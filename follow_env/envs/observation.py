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
    person: np.ndarray | None,
    fresh: bool,
    d: float,
    theta: float,
    twist: np.ndarray,
    v_max: np.ndarray,
    head_angles: np.ndarray,
    sectors: np.ndarray,
    previous_action: np.ndarray,
) -> np.ndarray:
    """Assemble the observation vector (see the module docstring), float32, finite.

    Args:
        person: (2,) person position in the robot frame [m], or None if unknown.
        fresh: the camera detected the person this step.
        d: nearest obstacle distance [m] (inf = none).
        theta: angle of ``r`` [rad] (nan = none).
        twist: (3,) body twist estimate (vx, vy, wz).
        v_max: (3,) speed limits used to normalise the twist.
        head_angles: (2,) head yaw and pitch [rad].
        sectors: (n_sectors,) minimum range per sector [m].
        previous_action: (n_action,) the last action.
    """
    px = py = known = 0.0
    if person is not None:
        px = _unit(float(person[0]) / PERSON_RANGE)
        py = _unit(float(person[1]) / PERSON_RANGE)
        known = 1.0 if fresh else 0.5
    if math.isfinite(d) and math.isfinite(theta):
        distance, cos_t, sin_t = max(min(d, OBSTACLE_RANGE), 0.0) / OBSTACLE_RANGE, \
            math.cos(theta), math.sin(theta)
    else:
        distance, cos_t, sin_t = 1.0, 0.0, 0.0
    n_sectors = sectors.shape[0]
    out = np.empty(N_FIXED + n_sectors + previous_action.shape[0], dtype=np.float32)
    out[:N_FIXED] = (px, py, known, distance, cos_t, sin_t,
                     _unit(float(twist[0]) / float(v_max[0])),
                     _unit(float(twist[1]) / float(v_max[1])),
                     _unit(float(twist[2]) / float(v_max[2])),
                     _unit(float(head_angles[0]) / math.pi),
                     _unit(float(head_angles[1]) / (0.5 * math.pi)))
    end = N_FIXED + n_sectors
    # sector minima are >= 0 and finite; cap at the normalisation range
    np.divide(np.minimum(sectors, OBSTACLE_RANGE), OBSTACLE_RANGE, out=out[N_FIXED:end],
              casting="same_kind")
    out[end:] = previous_action
    if not np.isfinite(out).all():  # never a NaN or inf out (defensive: inputs are finite)
        np.nan_to_num(out, copy=False, nan=0.0, posinf=1.0, neginf=-1.0)
        np.clip(out, -1.0, 1.0, out=out)
    return out


def _unit(value: float) -> float:
    """``value`` clipped into [-1, 1]; NaN -> 0."""
    if value != value:
        return 0.0
    return -1.0 if value < -1.0 else (1.0 if value > 1.0 else value)
