"""Module 1004, "walking-path synthesis": superpose the follow and avoidance set-points.

Patent [0087]-[0091]: ``p12 = p1 + p2`` DOF by DOF. The follow set-point stays active whether
avoidance is on or not [0101]; near an obstacle the offset grows and the robot walks around
it, past it the offset decays to zero and the robot is back on the newest follow path [0091].
"""

from __future__ import annotations

import numpy as np


def synthesize(p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """``p12 = p1 + p2`` (patent [0089]).

    Args:
        p1: follow set-point, shape (n_dof,): (X, Y) [m] or (X [m], Rz [rad]).
        p2: avoidance offset in the same DOFs, shape (n_dof,).

    Returns:
        ``p12``, shape (n_dof,).

    Raises:
        ValueError: the DOFs do not match.
    """
    p1 = np.asarray(p1, dtype=float)
    p2 = np.asarray(p2, dtype=float)
    if p1.shape != p2.shape:
        raise ValueError(f"p1 and p2 must have the same DOFs, got shapes {p1.shape} and {p2.shape}")
    return p1 + p2
