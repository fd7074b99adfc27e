"""Episode metrics: one definition used by the env, the tuner and the evaluator.

An :class:`EpisodeLog` records one row per control step; :func:`episode_metrics` turns it into
the metrics below. Units are SI; world frame unless noted.

==========================  ====================================================================
metric                       definition
==========================  ====================================================================
success                      1 if no collision, the person never lost longer than the allowed
                             gap, and the episode ran to its end (truncated, not terminated)
collisions                   contact begin events of the robot with obstacles or the person
tracking_error_m             mean over steps of ``| |p| - Ds |``, ``|p|`` the true centre distance
                             robot -> person [m]
min_clearance_m              minimum exact (oracle) outline distance to any obstacle [m]
seen_fraction                fraction of steps in which the camera detected the person
longest_lost_s               longest run of steps without a detection [s]
path_efficiency              robot path length / person path length
rms_accel                    RMS of the robot's body acceleration [m/s^2] (smoothness)
rms_jerk                     RMS of its jerk [m/s^3]
setpoint_jump                largest move of the set-point ``p12`` between two control steps, in
                             the world frame [m]: the point ``(x, y) + R(yaw) (X, Y)`` on an omni
                             base, ``(x, y) + X (cos, sin)(yaw + Rz)`` on a differential one, so
                             the robot's own motion is not counted — the patent's "continuous"
                             claim (:func:`world_setpoints`)
setpoint_jump_rz             the same for the world heading ``yaw + Rz`` of a differential base,
                             Rz saturated at +-pi as the position loop uses it [rad] (0 on omni)
oscillation_per_m            sign changes of the lateral avoidance command ``p2[1]`` per metre
                             travelled
failure                      (a string, not in :data:`METRIC_NAMES`) ``"none"`` or why the
                             episode failed: :func:`follow_env.failure.classify`
==========================  ====================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from follow_env.failure import classify

METRIC_NAMES = (
    "success",
    "collisions",
    "tracking_error_m",
    "min_clearance_m",
    "seen_fraction",
    "longest_lost_s",
    "path_efficiency",
    "rms_accel",
    "rms_jerk",
    "setpoint_jump",
    "setpoint_jump_rz",
    "oscillation_per_m",
    "episode_length_s",
)


@dataclass
class EpisodeLog:
    """Per-step record of one episode (one row per control step).

    The columns are appended with :meth:`record` (plain lists) or handed over whole as arrays
    (:meth:`EpisodeBatchLog.episode` does this); :func:`episode_metrics` reads either.

    Attributes:
        dt: control period [s].
        Ds: safety distance [m].
        allowed_gap: longest tolerated detection gap [s].
        rz_dof: the second set-point DOF is Rz [rad] (differential base), not Y [m].
        robot_yaw: per step the robot's true heading in the world frame [rad] (with
            ``robot_xy``, the pose :func:`world_setpoints` moves ``p12`` out of the robot frame
            with).
        contact: per step the :class:`~follow_env.failure.Contact` code of the first contact
            the robot began in that step (0 = none).
        contact_toward: per step, the robot moved toward the body of that contact.
        camera_reason: per step the camera's :class:`~follow_env.sensors.camera.Sight` code.
        fault: ``None``, or why the simulation stopped the episode (physics fault, non-finite
            reward).
    """

    dt: float
    Ds: float
    allowed_gap: float
    rz_dof: bool = False
    robot_xy: Any = field(default_factory=list)
    robot_yaw: Any = field(default_factory=list)
    person_xy: Any = field(default_factory=list)
    velocity_xy: Any = field(default_factory=list)
    clearance: Any = field(default_factory=list)
    seen: Any = field(default_factory=list)
    p12: Any = field(default_factory=list)
    p2_lateral: Any = field(default_factory=list)
    contact: Any = field(default_factory=list)
    contact_toward: Any = field(default_factory=list)
    camera_reason: Any = field(default_factory=list)
    collisions: int = 0
    terminated: bool = False
    truncated: bool = False
    fault: str | None = None

    def record(self, robot_xy, person_xy, velocity_xy, clearance: float, seen: bool, p12,
               p2_lateral: float, contact: int = 0, contact_toward: bool = False,
               camera_reason: int = 0, robot_yaw: float = 0.0) -> None:
        """Append one control step (``contact``, ``contact_toward``, ``camera_reason``,
        ``robot_yaw``: as the attributes; a camera reason of 0 on an unseen step means "not
        known")."""
        self.robot_xy.append((float(robot_xy[0]), float(robot_xy[1])))
        self.robot_yaw.append(float(robot_yaw))
        self.person_xy.append((float(person_xy[0]), float(person_xy[1])))
        self.velocity_xy.append((float(velocity_xy[0]), float(velocity_xy[1])))
        self.clearance.append(float(clearance))
        self.seen.append(bool(seen))
        self.p12.append((float(p12[0]), float(p12[1])))
        self.p2_lateral.append(float(p2_lateral))
        self.contact.append(int(contact))
        self.contact_toward.append(bool(contact_toward))
        self.camera_reason.append(int(camera_reason))

    def __len__(self) -> int:
        return len(self.robot_xy)


def _layout(widths: dict[str, int]) -> tuple[dict[str, int | slice], int]:
    """Columns side by side: each name's index (width 0: one value) or slice (width w), and
    the total width."""
    layout: dict[str, int | slice] = {}
    at = 0
    for name, width in widths.items():
        layout[name] = at if width == 0 else slice(at, at + width)
        at += max(width, 1)
    return layout, at


class EpisodeBatchLog:
    """The per-step records of N episodes played in lockstep, as one preallocated array.

    Row ``i`` is the episode running in slot ``i``; :meth:`start` begins a new one there,
    :meth:`record` appends one control step to every slot in a mask (one numpy write of all
    the step's columns, whatever N), :meth:`episode` hands slot ``i``'s rows to
    :func:`episode_metrics`. The steps are held as ``(N, capacity, width)`` floats, the
    columns side by side (:attr:`LAYOUT`); capacity grows (doubling) when an episode outlasts
    it.

    Args:
        n: number of slots.
        dt, Ds, allowed_gap, rz_dof: as :class:`EpisodeLog`.
        capacity: steps preallocated per slot.
    """

    _WIDTHS = {"robot_xy": 2, "robot_yaw": 0, "person_xy": 2, "velocity_xy": 2,
               "clearance": 0, "seen": 0, "p12": 2, "p2_lateral": 0, "contact": 0,
               "contact_toward": 0, "camera_reason": 0}

    LAYOUT, WIDTH = _layout(_WIDTHS)
    """Each :class:`EpisodeLog` column's place among a step's ``WIDTH`` floats: an index (one
    value per step; ``seen`` and ``contact_toward`` as 0 / 1, the codes as whole numbers) or
    a slice (two values per step)."""

    def __init__(self, n: int, dt: float, Ds: float, allowed_gap: float, rz_dof: bool = False,
                 capacity: int = 256) -> None:
        self.n, self.dt, self.Ds, self.allowed_gap, self.rz_dof = n, dt, Ds, allowed_gap, rz_dof
        self.length = np.zeros(n, dtype=np.intp)
        self._steps = np.zeros((n, capacity, self.WIDTH))
        self._slots = np.arange(n)

    @property
    def capacity(self) -> int:
        """Steps each slot can hold before the array grows."""
        return self._steps.shape[1]

    def start(self, mask: np.ndarray) -> None:
        """Begin a new, empty episode in every slot of ``mask`` ((N,) bool)."""
        self.length[mask] = 0

    def record(self, mask: np.ndarray, robot_xy: np.ndarray, person_xy: np.ndarray,
               velocity_xy: np.ndarray, clearance: np.ndarray, seen: np.ndarray,
               p12: np.ndarray, p2_lateral: np.ndarray, contact: np.ndarray | None = None,
               contact_toward: np.ndarray | None = None,
               camera_reason: np.ndarray | None = None,
               robot_yaw: np.ndarray | None = None) -> None:
        """Append one control step to the slots of ``mask``; arguments are (N, ...) arrays
        (``contact``, ``contact_toward``, ``camera_reason``, ``robot_yaw``: as
        :class:`EpisodeLog`; ``None`` records zeros)."""
        every = bool(mask.all())
        rows = self._slots if every else np.flatnonzero(mask)
        if rows.size == 0:
            return
        at = self.length[rows]
        if int(at.max()) >= self.capacity:
            self._grow()
        zeros = np.zeros(self.n)
        values = {"robot_xy": robot_xy, "robot_yaw": robot_yaw, "person_xy": person_xy,
                  "velocity_xy": velocity_xy, "clearance": clearance, "seen": seen,
                  "p12": p12, "p2_lateral": p2_lateral, "contact": contact,
                  "contact_toward": contact_toward, "camera_reason": camera_reason}
        step = np.column_stack([zeros if values[name] is None else values[name]
                                for name in self._WIDTHS])  # (N, WIDTH), LAYOUT's order
        self._steps[rows, at] = step if every else step[rows]
        self.length[rows] = at + 1

    def _grow(self) -> None:
        self._steps = np.concatenate((self._steps, np.zeros_like(self._steps)), axis=1)

    def episode(self, i: int, collisions: int, terminated: bool,
                truncated: bool, fault: str | None = None) -> EpisodeLog:
        """Slot ``i``'s episode so far as an :class:`EpisodeLog` (views of the array; the
        code columns as integer / bool copies)."""
        steps = self._steps[i, :int(self.length[i])]
        columns = {name: steps[:, place] for name, place in self.LAYOUT.items()}
        columns["seen"] = columns["seen"] > 0.5
        columns["contact_toward"] = columns["contact_toward"] > 0.5
        columns["contact"] = columns["contact"].astype(np.int64)
        columns["camera_reason"] = columns["camera_reason"].astype(np.int64)
        return EpisodeLog(dt=self.dt, Ds=self.Ds, allowed_gap=self.allowed_gap,
                          rz_dof=self.rz_dof, collisions=int(collisions),
                          terminated=bool(terminated), truncated=bool(truncated), fault=fault,
                          **columns)


def _path_length(xy: np.ndarray) -> float:
    if len(xy) < 2:
        return 0.0
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


def _longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of True in a boolean array: the longest distance between
    the ends of a run, read off the places where the flags change."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], np.asarray(flags, dtype=np.int8), [0]))))
    return int((edges[1::2] - edges[::2]).max(initial=0))


def _largest_jump(values: np.ndarray) -> float:
    """Largest absolute change of any column between consecutive rows (0 for < 2 rows)."""
    return float(np.max(np.abs(np.diff(values, axis=0)))) if len(values) > 1 else 0.0


def world_setpoints(robot_xy: np.ndarray, robot_yaw: np.ndarray, p12: np.ndarray,
                    rz_dof: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """The set-point ``p12`` of every step moved from the robot frame into the world frame.

    ``p12`` is expressed in the robot frame of its own step (docs/design.md §2.1, §3.2), so
    differencing it directly counts the robot's own motion: a robot turning in place under a
    constant ``p12`` would score no jump while its goal sweeps round it, and a goal standing
    still in the world would score one as the robot drives up to it. With the pose
    ``(x, y, yaw)`` of each step:

    * omni base, ``p12 = (X, Y)`` [m]: the goal point ``(x, y) + R(yaw) (X, Y)``;
    * differential base, ``p12 = (X, Rz)`` [m, rad]: the goal heading ``yaw + clip(Rz, +-pi)``
      (``yaw`` unwrapped over the episode, so a heading crossing +-pi is no jump, while Rz
      flipping sign at +-pi still is: the turn it commands reverses) and the goal point
      ``(x, y) + X (cos, sin)(goal heading)`` (``X`` is driven along the line of sight ``Rz``,
      [0060], [0063]).

    Args:
        robot_xy: (n, 2) robot positions [m]; robot_yaw: (n,) headings [rad], world frame.
        p12: (n, 2) set-points in the robot frame.
        rz_dof: the second DOF is Rz (differential base).

    Returns:
        ``(points, headings)``: (n, 2) world goal points [m] and (n,) world goal headings
        [rad] (``None`` on an omni base).
    """
    xy = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
    yaw = np.unwrap(np.asarray(robot_yaw, dtype=float).reshape(-1))
    p12 = np.asarray(p12, dtype=float).reshape(-1, 2)
    if rz_dof:
        heading = yaw + np.clip(p12[:, 1], -math.pi, math.pi)
        points = xy + p12[:, :1] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        return points, heading
    c, s = np.cos(yaw), np.sin(yaw)
    points = xy + np.stack([c * p12[:, 0] - s * p12[:, 1], s * p12[:, 0] + c * p12[:, 1]], axis=1)
    return points, None


def _largest_step(points: np.ndarray) -> float:
    """Largest Euclidean distance between consecutive rows (0 for < 2 rows)."""
    return float(np.max(np.hypot(*np.diff(points, axis=0).T))) if len(points) > 1 else 0.0


def sign_changes(values: np.ndarray, eps: float = 1e-6) -> int:
    """Number of sign changes among the entries with ``|v| > eps`` (zeros are skipped)."""
    s = np.sign(values[np.abs(values) > eps])
    return int(np.count_nonzero(s[1:] != s[:-1])) if len(s) > 1 else 0


def episode_metrics(log: EpisodeLog) -> dict[str, float | str]:
    """The metrics of one episode (see the module docstring for definitions): every name of
    :data:`METRIC_NAMES` (floats) and ``failure`` (a string of
    :data:`follow_env.failure.CAUSES`)."""
    n = len(log)
    if n == 0:
        return ({name: math.nan for name in METRIC_NAMES}
                | {"success": 0.0, "collisions": 0.0, "failure": classify(log, False)})
    robot = np.asarray(log.robot_xy)
    person = np.asarray(log.person_xy)
    vel = np.asarray(log.velocity_xy)
    seen = np.asarray(log.seen)
    yaw = np.asarray(log.robot_yaw, dtype=float) if len(log.robot_yaw) else np.zeros(n)
    goal_xy, goal_heading = world_setpoints(robot, yaw, np.asarray(log.p12), log.rz_dof)
    dist = np.hypot(*(person - robot).T)
    lost_steps = _longest_run(~seen)
    longest_lost = lost_steps * log.dt
    robot_len = _path_length(robot)
    person_len = _path_length(person)
    acc = np.diff(vel, axis=0) / log.dt if n > 1 else np.zeros((0, 2))
    jerk = np.diff(acc, axis=0) / log.dt if len(acc) > 1 else np.zeros((0, 2))
    ran_to_end = log.truncated and not log.terminated
    success = log.collisions == 0 and longest_lost <= log.allowed_gap + 1e-9 and ran_to_end
    return {
        "success": float(success),
        "collisions": float(log.collisions),
        "tracking_error_m": float(np.mean(np.abs(dist - log.Ds))),
        "min_clearance_m": float(np.min(log.clearance)),
        "seen_fraction": float(np.mean(seen)),
        "longest_lost_s": float(longest_lost),
        "path_efficiency": robot_len / person_len if person_len > 1e-6 else math.nan,
        "rms_accel": float(np.sqrt(np.mean(np.sum(acc**2, axis=1)))) if len(acc) else 0.0,
        "rms_jerk": float(np.sqrt(np.mean(np.sum(jerk**2, axis=1)))) if len(jerk) else 0.0,
        "setpoint_jump": _largest_step(goal_xy),
        "setpoint_jump_rz": _largest_jump(goal_heading) if goal_heading is not None else 0.0,
        "oscillation_per_m": sign_changes(np.asarray(log.p2_lateral)) / max(robot_len, 1.0),
        "episode_length_s": n * log.dt,
        "failure": classify(log, bool(success)),
    }
