"""Drawing a world snapshot: ``rgb_array`` with Pillow, ``human`` through a pygame window.

Kept apart from the physics: the world never imports this package; the env imports it only
inside ``render()``. Pixels exist only here; everything read from the env is SI.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from follow_env.render.frame import RenderFrame

__all__ = ["COLOURS", "RenderFrame", "Renderer"]

COLOURS = {
    "floor": (245, 245, 240),
    "grid": (228, 228, 222),
    "obstacle": (90, 90, 100),
    "pedestrian": (200, 120, 60),
    "robot": (40, 90, 200),
    "heading": (255, 255, 255),
    "head": (20, 20, 20),
    "fov": (255, 220, 120),
    "lidar": (120, 200, 120),
    "person": (210, 40, 60),
    "path": (230, 150, 160),
    "r": (255, 0, 200),
    "d0": (255, 160, 0),
    "p1": (0, 160, 0),
    "p2": (255, 120, 0),
    "p12": (0, 0, 0),
}


class Renderer:
    """Draws a :class:`~follow_env.render.frame.RenderFrame` (the env's ``render_frame()``).

    Args:
        config: the env's ``RenderConfig`` (size, scale, camera follows the robot).
        mode: ``"rgb_array"`` or ``"human"``.
        metadata: the env's metadata (``render_fps`` for the window).
    """

    def __init__(self, config: Any, mode: str, metadata: dict[str, Any]) -> None:
        self.config = config
        self.mode = mode
        self.fps = metadata.get("render_fps", 20)
        self._window = None
        self._clock = None

    # --------------------------------------------------------------- geometry
    def _to_px(self, xy: np.ndarray, centre: np.ndarray) -> np.ndarray:
        c = self.config
        xy = np.asarray(xy, dtype=float)
        px = (xy[..., 0] - centre[0]) * c.pixels_per_metre + c.width / 2
        py = c.height / 2 - (xy[..., 1] - centre[1]) * c.pixels_per_metre
        return np.stack([px, py], axis=-1)

    def draw(self, frame: RenderFrame) -> np.ndarray | None:
        """Draw ``frame``; returns an (H, W, 3) uint8 image in rgb_array mode."""
        from PIL import Image, ImageDraw

        c = self.config
        snap = frame.snapshot
        pose = np.asarray(snap.pose, dtype=float)
        centre = pose[:2] if c.follow_robot else np.zeros(2)
        img = Image.new("RGB", (c.width, c.height), COLOURS["floor"])
        draw = ImageDraw.Draw(img)
        s = c.pixels_per_metre

        self._grid(draw, centre)
        self._person_path(draw, frame, centre)
        self._obstacles(draw, snap, centre)
        self._lidar(draw, frame, pose, centre)
        self._fov(draw, frame, snap, pose, centre)
        self._robot(draw, frame, snap, pose, centre, s)
        self._setpoints(draw, frame, pose, centre)
        self._person(draw, snap, centre, s)

        image = np.asarray(img, dtype=np.uint8)
        if self.mode == "human":
            self._show(image)
            return None
        return image

    def _grid(self, draw, centre) -> None:
        c = self.config
        half_w = c.width / c.pixels_per_metre / 2
        half_h = c.height / c.pixels_per_metre / 2
        for gx in range(math.floor(centre[0] - half_w), math.ceil(centre[0] + half_w) + 1):
            x = self._to_px(np.array([gx, 0.0]), centre)[0]
            draw.line([(x, 0), (x, c.height)], fill=COLOURS["grid"])
        for gy in range(math.floor(centre[1] - half_h), math.ceil(centre[1] + half_h) + 1):
            y = self._to_px(np.array([0.0, gy]), centre)[1]
            draw.line([(0, y), (c.width, y)], fill=COLOURS["grid"])

    def _circle(self, draw, xy, radius_m, centre, **kw) -> None:
        p = self._to_px(xy, centre)
        r = radius_m * self.config.pixels_per_metre
        draw.ellipse([p[0] - r, p[1] - r, p[0] + r, p[1] + r], **kw)

    def _obstacles(self, draw, snap, centre) -> None:
        static = snap.static
        for cx, cy, r in np.asarray(static.circles).reshape(-1, 3):
            self._circle(draw, (cx, cy), r, centre, fill=COLOURS["obstacle"])
        for poly in static.polygons:
            pts = [tuple(p) for p in self._to_px(np.asarray(poly), centre)]
            draw.polygon(pts, fill=COLOURS["obstacle"])
        for cx, cy, r in np.asarray(snap.dynamic_circles).reshape(-1, 3):
            self._circle(draw, (cx, cy), r, centre, fill=COLOURS["pedestrian"])

    def _person_path(self, draw, frame, centre) -> None:
        waypoints = np.asarray(frame.person_waypoints, dtype=float)
        if len(waypoints) > 1:
            pts = [tuple(p) for p in self._to_px(waypoints, centre)]
            draw.line(pts, fill=COLOURS["path"], width=2)

    def _lidar(self, draw, frame, pose, centre) -> None:
        if frame.lidar_angles is None:
            return
        cos_y, sin_y = math.cos(pose[2]), math.sin(pose[2])
        origin_r = np.asarray(frame.lidar_origin, dtype=float)
        origin = pose[:2] + np.array([cos_y * origin_r[0] - sin_y * origin_r[1],
                                      sin_y * origin_r[0] + cos_y * origin_r[1]])
        o = tuple(self._to_px(origin, centre))
        for angle, rng in zip(frame.lidar_angles, frame.lidar_ranges):
            if not math.isfinite(rng):
                continue
            a = pose[2] + angle
            end = origin + rng * np.array([math.cos(a), math.sin(a)])
            draw.line([o, tuple(self._to_px(end, centre))], fill=COLOURS["lidar"])

    def _fov(self, draw, frame, snap, pose, centre) -> None:
        hfov = frame.camera_hfov
        heading = pose[2] + float(snap.head_angles[0])
        length = min(frame.camera_range, 3.0)
        origin = pose[:2]
        pts = [origin]
        for k in range(9):
            a = heading - hfov / 2 + hfov * k / 8
            pts.append(origin + length * np.array([math.cos(a), math.sin(a)]))
        draw.line([tuple(p) for p in self._to_px(np.asarray([*pts, origin]), centre)],
                  fill=COLOURS["fov"], width=1)

    def _robot(self, draw, frame, snap, pose, centre, s) -> None:
        from follow_env.geometry import robot_outline_polygon

        outline = frame.outline
        d0 = frame.d0
        self._circle(draw, pose[:2], outline.circumradius + d0, centre, outline=COLOURS["d0"])
        poly = robot_outline_polygon(outline, pose)
        draw.polygon([tuple(p) for p in self._to_px(np.asarray(poly), centre)],
                     fill=COLOURS["robot"])
        tip = pose[:2] + outline.circumradius * np.array([math.cos(pose[2]), math.sin(pose[2])])
        draw.line([tuple(self._to_px(pose[:2], centre)), tuple(self._to_px(tip, centre))],
                  fill=COLOURS["heading"], width=3)
        head = pose[2] + float(snap.head_angles[0])
        tip = pose[:2] + 0.6 * outline.circumradius * np.array([math.cos(head), math.sin(head)])
        draw.line([tuple(self._to_px(pose[:2], centre)), tuple(self._to_px(tip, centre))],
                  fill=COLOURS["head"], width=2)
        q = np.asarray(frame.obstacle_point, dtype=float)
        if np.isfinite(q).all():
            cos_y, sin_y = math.cos(pose[2]), math.sin(pose[2])
            start = pose[:2] + np.array([cos_y * q[0] - sin_y * q[1], sin_y * q[0] + cos_y * q[1]])
            r = np.asarray(frame.obstacle_r, dtype=float)
            end = start + np.array([cos_y * r[0] - sin_y * r[1], sin_y * r[0] + cos_y * r[1]])
            draw.line([tuple(self._to_px(start, centre)), tuple(self._to_px(end, centre))],
                      fill=COLOURS["r"], width=2)

    def _setpoint_world(self, frame, pose, p) -> np.ndarray:
        """A set-point in the base DOFs -> a world point (differential: X along Rz)."""
        if frame.omnidirectional:
            x, y = float(p[0]), float(p[1])
        else:
            x, y = float(p[0]) * math.cos(p[1]), float(p[0]) * math.sin(p[1])
        cos_y, sin_y = math.cos(pose[2]), math.sin(pose[2])
        return pose[:2] + np.array([cos_y * x - sin_y * y, sin_y * x + cos_y * y])

    def _setpoints(self, draw, frame, pose, centre) -> None:
        if frame.p1 is None:
            return
        p1 = self._setpoint_world(frame, pose, frame.p1)
        p12 = self._setpoint_world(frame, pose, frame.p12)
        self._circle(draw, p1, 0.06, centre, outline=COLOURS["p1"], width=2)
        self._circle(draw, p12, 0.06, centre, fill=COLOURS["p12"])
        if np.any(frame.p2 != 0.0):
            draw.line([tuple(self._to_px(p1, centre)), tuple(self._to_px(p12, centre))],
                      fill=COLOURS["p2"], width=2)

    def _person(self, draw, snap, centre, s) -> None:
        self._circle(draw, snap.person_position, snap.person_radius, centre,
                     fill=COLOURS["person"])

    # ----------------------------------------------------------------- window
    def _show(self, frame: np.ndarray) -> None:
        try:
            import pygame
        except ImportError as err:  # pragma: no cover - depends on the machine
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                'pygame is not installed; run `pip install "follow-env[render]"`') from err
        if self._window is None:
            pygame.init()
            pygame.display.init()
            self._window = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
            pygame.display.set_caption("follow-env")
            self._clock = pygame.time.Clock()
        surface = pygame.surfarray.make_surface(np.transpose(frame, (1, 0, 2)))
        self._window.blit(surface, (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._window is not None:
            import pygame

            pygame.display.quit()
            pygame.quit()
            self._window = None
