"""Module 1004, "walking-path synthesis": superpose the follow and avoidance set-points.

Patent [0087]-[0091]: ``p12 = p1 + p2`` DOF by DOF. The follow set-point stays active whether
avoidance is on or not [0101]; near an obstacle the offset grows and the robot walks around
it, past it the offset decays to zero and the robot is back on the newest follow path [0091].
Works on arrays with a leading batch axis (``(N, n_dof)``, one robot per row;
``docs/batching.md``) as on one robot's ``(n_dof,)``.
"""

from __future__ import annotations

import numpy as np


def synthesize(p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """``p12 = p1 + p2`` (patent [0089]).

    Args:
        p1: follow set-point, shape (..., n_dof): (X, Y) [m] or (X [m], Rz [rad]) per robot.
        p2: avoidance offset in the same DOFs, shape (..., n_dof); the leading axes broadcast
            against those of ``p1``.

    Returns:
        ``p12``, the broadcast shape (..., n_dof).

    Raises:
        ValueError: the DOFs (last axes) differ, or the leading axes do not broadcast.
    """
    p1 = np.asarray(p1, dtype=float)
    p2 = np.asarray(p2, dtype=float)
    if p1.shape[-1:] != p2.shape[-1:]:
        raise ValueError(f"p1 and p2 must have the same DOFs, got shapes {p1.shape} and {p2.shape}")
    try:
        return p1 + p2
    except ValueError:
        raise ValueError(f"p1 and p2 must have the same DOFs and broadcastable batch axes, "
                         f"got shapes {p1.shape} and {p2.shape}") from None
