"""Khatib's classic artificial potential field: the baseline the patent's field is measured against.

O. Khatib, "Real-time obstacle avoidance for manipulators and mobile robots", IJRR 5(1), 1986.
The goal attracts, every obstacle closer than the influence distance ``rho0`` repels::

    U_att(x) = 1/2 k_att |x - x_goal|^2                 F_att = k_att (x_goal - x)
    U_rep(x) = 1/2 eta (1/rho - 1/rho0)^2  (rho <= rho0)
    F_rep    = -grad U_rep = eta (1/rho - 1/rho0) / rho^2 * grad(rho)

Here the inputs are those of the patent controller (docs/design.md §2): ``rho = d`` is the shortest
outline-to-outline distance [m] from module 1002 and ``grad(rho)`` is the unit vector of ``r``
(pointing **from the obstacle to the robot**), ``(cos theta, sin theta)`` in the robot frame.
The attractive term is the follow set-point ``p1`` of module 1001 driven by the position loops
(their proportional gain plays ``k_att``), so the repulsive force enters as the set-point offset
``p2`` [m] and ``p12 = p1 + p2`` is the total field's set-point. Mapping into the base DOFs:

========  =============================================================================
dofs      ``p2`` (2,) in the controller's layout
========  =============================================================================
``xy``    ``(F_x, F_y)``: an omnidirectional base moves along the total force
``xrz``   ``(F_x, dRz)``: a differential base cannot move sideways; it turns toward the
          total force acting on the goal, ``dRz = atan2(g + F) - atan2(g)``, and ``F_x`` slows
          (or backs) it
``y``     ``(0, F_y)``: 1-D, X untouched
``rz``    ``(0, dRz)``: 1-D, X untouched
========  =============================================================================

``g`` is the goal point in the robot frame: the person estimate when there is one (the follow
set-point lies on the line of sight, so it has the same bearing), else the point ``Ds`` straight
ahead. An obstacle dead ahead of the goal gives ``dRz = 0``: the classic local minimum of the
potential field, kept on purpose (the ``u_trap`` scenario family measures it).

Not the patent's field: no ``k(d)`` curves; the strength is ``eta``, the reach ``rho0``.
Pure numpy and the standard library (it runs on the robot like the rest of the controller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow_env.config import require

APF_DOFS = ("xy", "xrz", "y", "rz")


@dataclass(frozen=True)
class KhatibConfig:
    """Gains of the Khatib repulsive field.

    The defaults are the best of a sweep on the train split (``follow-eval --split train
    --episodes 4..6``, all eight families; ``eta`` in {0.005, 0.02, 0.03, 0.05, 0.08, 0.1, 0.2},
    ``rho0`` in {0.8, 1.0}, ``max_offset`` in {1.5, 3}), so the baseline is tuned as fairly as
    a hand-set baseline can be; ``rho0`` equals the default curves' ``d0``.

    Attributes:
        eta: repulsive gain ``eta`` [m^4] (``F`` [m] = ``eta (1/d - 1/rho0) / d^2``).
        rho0: influence distance ``rho0`` [m]; no repulsion for ``d >= rho0``.
        d_min: distances below this are clamped to it [m] (``F`` grows like ``1/d^3``).
        max_offset: the force vector is scaled down to at most this length [m].
    """

    eta: float = 0.05
    rho0: float = 0.8
    d_min: float = 0.05
    max_offset: float = 1.5

    def __post_init__(self) -> None:
        require(math.isfinite(self.eta) and self.eta >= 0.0, "eta",
                f"must be >= 0 [m^4], got {self.eta}")
        require(math.isfinite(self.rho0) and self.rho0 > 0.0, "rho0",
                f"must be > 0 [m], got {self.rho0}")
        require(0.0 < self.d_min < self.rho0, "d_min",
                f"must be in (0, rho0 = {self.rho0}) [m], got {self.d_min}")
        require(math.isfinite(self.max_offset) and self.max_offset > 0.0, "max_offset",
                f"must be > 0 [m], got {self.max_offset}")


def repulsive_potential(d: np.ndarray | float, eta: float, rho0: float) -> np.ndarray | float:
    """``U_rep = 1/2 eta (1/d - 1/rho0)^2`` for ``0 < d < rho0``, else 0 [m^2] (any shape)."""
    d = np.asarray(d, dtype=float)
    on = (d > 0.0) & (d < rho0)
    safe = np.where(on, d, rho0)
    return np.where(on, 0.5 * eta * (1.0 / safe - 1.0 / rho0) ** 2, 0.0)[()]


def repulsive_magnitude(d: np.ndarray | float, eta: float, rho0: float) -> np.ndarray | float:
    """``|F_rep| = eta (1/d - 1/rho0) / d^2`` for ``0 < d < rho0``, else 0 [m] (any shape)."""
    d = np.asarray(d, dtype=float)
    on = (d > 0.0) & (d < rho0)
    safe = np.where(on, d, rho0)
    return np.where(on, eta * (1.0 / safe - 1.0 / rho0) / (safe * safe), 0.0)[()]


def repulsive_force(d: np.ndarray | float, theta: np.ndarray | float,
                    config: KhatibConfig) -> np.ndarray:
    """``F_rep`` (..., 2) in the robot frame [m]: along ``r`` (away from the obstacle), its
    length clamped to ``max_offset``.

    Args:
        d: (...) shortest outline distance to the obstacle [m]; ``inf``/``nan`` = none.
        theta: (...) angle of ``r`` (obstacle -> robot) to the robot X axis [rad].
        config: the gains.
    """
    d = np.asarray(d, dtype=float)
    theta = np.asarray(theta, dtype=float)
    on = (d < config.rho0) & np.isfinite(theta)  # also catches nan / inf d
    magnitude = repulsive_magnitude(np.maximum(np.where(on, d, config.rho0), config.d_min),
                                    config.eta, config.rho0)
    magnitude = np.where(on, np.minimum(magnitude, config.max_offset), 0.0)
    safe = np.where(on, theta, 0.0)
    return np.stack((magnitude * np.cos(safe), magnitude * np.sin(safe)), axis=-1)


def heading_offset(goal: np.ndarray, force: np.ndarray) -> np.ndarray | float:
    """``atan2(g + F) - atan2(g)`` wrapped to ``(-pi, pi]`` [rad]: turn toward the total field.

    Args:
        goal: (..., 2) goal points in the robot frame [m].
        force: (..., 2) repulsive forces [m].
    """
    goal = np.asarray(goal, dtype=float)
    force = np.asarray(force, dtype=float)
    total = np.arctan2(goal[..., 1] + force[..., 1], goal[..., 0] + force[..., 0])
    delta = total - np.arctan2(goal[..., 1], goal[..., 0])
    return np.arctan2(np.sin(delta), np.cos(delta))[()]


def khatib_offset(d: np.ndarray | float, theta: np.ndarray | float, person: np.ndarray | None,
                  config: KhatibConfig, dofs: str, Ds: float) -> np.ndarray:
    """The set-point offsets ``p2`` of the Khatib field in the base DOFs (see the module
    table), for one robot or a batch.

    Args:
        d: (N,) (or scalar) shortest outline distance to the nearest obstacle [m] (module
            1002).
        theta: (N,) angle of ``r`` to the robot X axis [rad].
        person: (N, 2) person estimates (X, Y) in the robot frame [m], a ``nan`` row (or
            ``None`` for all) = no person.
        config: the gains.
        dofs: ``"xy"``, ``"xrz"``, ``"y"`` or ``"rz"`` (``ControllerConfig.dofs``).
        Ds: the follow safety distance [m]; without a person the goal is ``(Ds, 0)``.

    Returns:
        (N, 2) (or (2,)) ``p2``: m for X/Y, rad for Rz; zeros where no obstacle is inside
        ``rho0``.
    """
    if dofs not in APF_DOFS:
        raise ValueError(f"dofs: unknown value {dofs!r}; choose from {list(APF_DOFS)}")
    force = repulsive_force(d, theta, config)
    if dofs == "xy":
        return force
    out = np.zeros_like(force)
    if dofs == "y":
        out[..., 1] = force[..., 1]
        return out
    goal = np.full(force.shape, np.nan) if person is None else np.asarray(person, dtype=float)
    known = np.isfinite(goal).all(axis=-1, keepdims=True)
    goal = np.where(known, goal, np.array([Ds, 0.0]))
    pushed = (force != 0.0).any(axis=-1)
    d_rz = np.where(pushed, heading_offset(goal, force), 0.0)
    if dofs == "xrz":
        out[..., 0] = force[..., 0]
    out[..., 1] = d_rz
    return out
