"""What one picture of an episode shows: a plain value the env hands to the renderer.

The env builds a :class:`RenderFrame` from its public state (``PersonFollowEnv.render_frame``,
``PersonFollowVectorEnv.render_frame(i)``); :meth:`follow_env.render.Renderer.draw` draws it.
Nothing here imports pygame or Pillow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from follow_env.controller.robot import OutlineConfig
from follow_env.sensors.snapshot import WorldSnapshot


@dataclass(frozen=True, eq=False)
class RenderFrame:
    """One control tick of one episode, everything the picture needs (world frame, SI units).

    Attributes:
        snapshot: the true world state (robot pose, person, pedestrians, static obstacles).
        person_waypoints: (k, 2) the person's scripted path [m].
        lidar_angles: (n,) beam directions in the robot frame [rad], or ``None`` (no lidar).
        lidar_ranges: (n,) measured ranges [m], ``nan`` = no return.
        lidar_origin: (2,) the scanner in the robot frame [m].
        camera_hfov: the camera's horizontal field of view [rad].
        camera_range: how far the field-of-view wedge is drawn [m].
        outline: the robot footprint.
        d0: the avoidance threshold of the curves in use [m].
        obstacle_point: (2,) module 1002's nearest obstacle point, robot frame [m] (``nan``
            when nothing is seen).
        obstacle_r: (2,) the segment ``r`` from it to the robot outline [m].
        p1, p2, p12: the set-points of this tick in the base DOFs ((X, Y) [m] or (X [m], Rz
            [rad])), ``None`` before the first command.
        omnidirectional: the base DOFs are (X, Y) (else (X, Rz)).
    """

    snapshot: WorldSnapshot
    person_waypoints: np.ndarray
    lidar_angles: np.ndarray | None
    lidar_ranges: np.ndarray | None
    lidar_origin: np.ndarray
    camera_hfov: float
    camera_range: float
    outline: OutlineConfig
    d0: float
    obstacle_point: np.ndarray
    obstacle_r: np.ndarray
    p1: np.ndarray | None
    p2: np.ndarray | None
    p12: np.ndarray | None
    omnidirectional: bool
