"""PatentController in closed loop with ideal point models, no simulator.

A unicycle (differential base) and an omni point (mecanum base) follow a person who walks past
a circular pillar standing between them; the controller sees the pillar with an analytic
lidar and the person with an ideal camera (the exact inverse of its own frame transform).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from follow_env.controller import GainCurves, default_curves
from follow_env.controller.controller import PatentController
from follow_env.controller.follow_path import robot_to_camera
from follow_env.controller.presets import preset
from follow_env.controller.readings import CameraDetection, LidarScan, Readings

PILLAR = np.array([3.0, 0.4])  # 0.3 m clear of the person's path, on the robot's chord
PILLAR_R = 0.3
N_RAYS = 72
ANGLES = np.linspace(-math.pi, math.pi, N_RAYS, endpoint=False)


def person_at(t: float) -> np.ndarray:
    """The person walks from (1.8, 0) around the pillar's left at 0.8 m/s, then on along x."""
    waypoints = np.array([[1.8, 0.0], [2.6, 1.0], [4.0, 1.0], [8.0, 0.0]])
    s = 0.8 * t
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        seg = float(np.linalg.norm(b - a))
        if s <= seg:
            return a + (b - a) * s / seg
        s -= seg
    return waypoints[-1]


def analytic_lidar(pose: np.ndarray) -> LidarScan:
    """Ray-circle intersection of every beam with the pillar (robot frame beams)."""
    x, y, yaw = pose
    dirs = np.stack([np.cos(ANGLES + yaw), np.sin(ANGLES + yaw)], axis=1)
    oc = np.array([x, y]) - PILLAR
    b = dirs @ oc
    c = oc @ oc - PILLAR_R**2
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    ranges = np.where((disc >= 0) & (t > 0) & (t < 8.0), t, np.nan)
    return LidarScan(angles=ANGLES, ranges=ranges, origin=np.zeros(2), range_max=8.0)


def run(preset_name: str, curves: GainCurves, seconds: float = 14.0):
    cfg = preset(preset_name)
    ctrl = PatentController(cfg, curves)
    dt = cfg.dt
    pose = np.zeros(3)
    head = np.array([0.0, cfg.robot.head.fixed_pitch])
    clearance = []
    radius = cfg.robot.outline.radius
    wheels = np.zeros(cfg.robot.base.n_wheels)  # ideal encoders: last tick's set-points
    for k in range(int(seconds / dt)):
        t = k * dt
        person = person_at(t)
        rel = person - pose[:2]
        c, s = math.cos(-pose[2]), math.sin(-pose[2])
        p_robot = np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1], 1.0])
        cam = CameraDetection(point=robot_to_camera(p_robot, cfg.robot.head, head[0], head[1]),
                              stamp=t)
        obs = Readings(t=t, camera=cam, wheel_speeds=wheels,
                          imu_yaw=float(pose[2]), head_angles=head.copy(),
                          lidar=analytic_lidar(pose))
        cmd = ctrl.step(obs)
        wheels = cmd.wheel_speeds
        vx, vy, wz = ctrl.kinematics.forward(cmd.wheel_speeds)
        # ideal base: integrate the commanded twist (midpoint heading)
        mid = pose[2] + 0.5 * wz * dt
        pose = pose + dt * np.array([vx * math.cos(mid) - vy * math.sin(mid),
                                     vx * math.sin(mid) + vy * math.cos(mid), wz])
        head = cmd.head_targets.copy()
        clearance.append(float(np.linalg.norm(pose[:2] - PILLAR)) - PILLAR_R - radius)
    return pose, np.asarray(clearance)


@pytest.mark.parametrize("preset_name", ["diff_yaw_head", "omni_fixed_head", "diff_fixed_head",
                                         "diff_yaw_pitch_head"])
def test_passes_the_pillar_without_contact(preset_name):
    """[0091]: near the obstacle the offset grows, the robot walks around it and goes on."""
    pose, clearance = run(preset_name, default_curves())
    assert clearance.min() > 0.0, f"touched the pillar: min clearance {clearance.min():.3f} m"
    assert pose[0] > PILLAR[0] + 1.0, f"did not get past the pillar: x = {pose[0]:.2f} m"


@pytest.mark.parametrize("preset_name", ["diff_yaw_head", "omni_fixed_head"])
def test_follow_only_hits_the_pillar(preset_name):
    """Without avoidance (all k = 0) the same run cuts the corner through the pillar."""
    _, clearance = run(preset_name, GainCurves.zeros())
    assert clearance.min() <= 0.0
