"""Pictures of evaluation runs: trajectories, gain curves, success bars, episode videos.

Drawing stays here, apart from the simulation (matplotlib and Pillow are imported inside the
functions). Everything read from the env is SI (world frame, metres); pixels exist only in the
images.

* :class:`TrajectoryRecorder` is an ``on_step`` callback of
  :func:`follow_env.evaluation.run_episode` that keeps a :class:`Trajectory` (robot and person
  paths, collision points, how the episode ended).
* :func:`plot_trajectories` draws one scenario: obstacles, the ``d0`` zone (where the robot
  centre is within ``robot radius + d0`` of an obstacle, i.e. where avoidance is on), the
  pedestrians' routes, the person's walk, each controller's robot path, its collision points
  and where it stopped.
* :func:`plot_curves` compares ``k_x(d), k_y(d), k_rz(d)`` of several curve sets.
* :func:`plot_success` draws the success rate per family and controller with its 95 % interval.
* :class:`FrameRecorder` grabs ``rgb_array`` frames; :func:`write_video` writes a GIF (Pillow)
  or an MP4 (imageio with an ffmpeg or PyAV backend).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from follow_env.config import ConfigError

COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
           "#17becf", "#7f7f7f", "#bcbd22")
VIDEO_FORMATS = ("gif", "mp4")


# ------------------------------------------------------------------ recording
@dataclass
class Trajectory:
    """One episode as drawn by :func:`plot_trajectories` (world frame).

    Attributes:
        label: the controller's name.
        robot_xy: (n, 2) robot centre after each control step [m].
        person_xy: (n, 2) person centre [m].
        collisions_xy: (k, 2) robot centre at each new contact [m].
        d0: avoidance threshold of the controller [m].
        robot_radius: circumradius of the robot outline [m].
        outcome: ``"success"``, ``"collision"``, ``"lost"`` (person unseen too long) or
            ``"fault"`` (physics fault).
    """

    label: str
    robot_xy: np.ndarray
    person_xy: np.ndarray
    collisions_xy: np.ndarray
    d0: float
    robot_radius: float
    outcome: str = "lost"


@dataclass
class TrajectoryRecorder:
    """``on_step(env, info)`` callback that records a :class:`Trajectory`.

    Call :meth:`finish` with the episode's metrics row to get the trajectory.
    """

    robot: list[tuple[float, float]] = field(default_factory=list)
    person: list[tuple[float, float]] = field(default_factory=list)
    collisions: list[tuple[float, float]] = field(default_factory=list)
    d0: float = math.nan
    robot_radius: float = math.nan
    _contacts: int = 0

    def __call__(self, env: Any, info: Mapping[str, Any]) -> None:
        inner = env.unwrapped
        pose, person = info["robot_pose"], info["person_position"]  # the full info's poses
        xy = (float(pose[0]), float(pose[1]))
        self.robot.append(xy)
        self.person.append((float(person[0]), float(person[1])))
        contacts = int(info.get("collisions", 0))
        if contacts > self._contacts:
            self.collisions.append(xy)
        self._contacts = contacts
        self.d0 = float(inner.curves.d0)
        self.robot_radius = float(inner.controller_config.robot.outline.circumradius)

    def finish(self, label: str, row: Mapping[str, Any]) -> Trajectory:
        """The recorded :class:`Trajectory` of the episode whose metrics are ``row``."""
        return Trajectory(label=label, robot_xy=np.asarray(self.robot, dtype=float).reshape(-1, 2),
                          person_xy=np.asarray(self.person, dtype=float).reshape(-1, 2),
                          collisions_xy=np.asarray(self.collisions, dtype=float).reshape(-1, 2),
                          d0=self.d0, robot_radius=self.robot_radius, outcome=outcome(row))


def outcome(row: Mapping[str, Any]) -> str:
    """How an episode ended, from its metrics row."""
    if row.get("success"):
        return "success"
    if row.get("sim_fault"):
        return "fault"
    if row.get("collisions", 0) > 0:
        return "collision"
    return "lost"  # the only other way to fail: the person unseen too long


@dataclass
class FrameRecorder:
    """``on_step`` callback that keeps every ``every``-th ``rgb_array`` frame.

    Args:
        every: keep one frame per this many control steps.
        scale: image scale factor in (0, 1] (smaller GIFs).
    """

    every: int = 3
    scale: float = 0.5
    frames: list[np.ndarray] = field(default_factory=list)
    _step: int = 0

    def __call__(self, env: Any, info: Mapping[str, Any]) -> None:
        if self._step % self.every == 0:
            frame = env.render()
            if frame is not None:
                self.frames.append(_resize(np.asarray(frame), self.scale))
        self._step += 1


def _resize(frame: np.ndarray, scale: float) -> np.ndarray:
    if scale >= 1.0:
        return frame
    from PIL import Image

    h, w = frame.shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    return np.asarray(Image.fromarray(frame).resize(size, Image.BILINEAR))


def video_format(path: str | Path) -> str:
    """``"gif"`` or ``"mp4"`` from the file suffix (``ConfigError`` otherwise)."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in VIDEO_FORMATS:
        raise ConfigError(f"video: unknown format {suffix!r} of {path}; choose from "
                          f"{list(VIDEO_FORMATS)}")
    return suffix


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float) -> Path:
    """Write ``frames`` ((H, W, 3) uint8 each) as a GIF (Pillow) or MP4 (imageio).

    Raises:
        ConfigError: no frames, an unknown suffix, or MP4 without an imageio video backend.
    """
    path = Path(path)
    if not frames:
        raise ConfigError(f"video: no frames to write to {path}")
    kind = video_format(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "gif":
        from PIL import Image

        images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:],
                       duration=max(20, round(1000.0 / fps)), loop=0)
        return path
    try:
        import imageio.v3 as iio

        iio.imwrite(path, np.stack(frames), fps=fps)
    except (ImportError, OSError, ValueError) as err:
        raise ConfigError(f"video: cannot write MP4 ({type(err).__name__}); install "
                          "imageio[ffmpeg] or imageio[pyav], or use a .gif") from None
    return path


# -------------------------------------------------------------------- figures
def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _extent(scenario: Any, trajectories: Sequence[Trajectory], margin: float
            ) -> tuple[float, float, float, float]:
    points = [np.asarray(t.robot_xy) for t in trajectories] + \
             [np.asarray(t.person_xy) for t in trajectories]
    points.append(np.asarray(scenario.person.waypoints, dtype=float).reshape(-1, 2))
    points.append(np.asarray(scenario.robot_pose[:2], dtype=float).reshape(1, 2))
    xy = np.vstack([p for p in points if len(p)])
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    static = scenario.static_geometry()
    corners = [np.asarray(p, dtype=float) for p in static.polygons]
    circles = np.asarray(static.circles, dtype=float).reshape(-1, 3)
    corners += [circles[:, :2] - circles[:, 2:], circles[:, :2] + circles[:, 2:]]
    corners += [np.asarray(p.waypoints, dtype=float) for p in scenario.pedestrians]
    shapes = np.vstack([c.reshape(-1, 2) for c in corners])
    if len(shapes):  # obstacles and walkers near the route, not the far ends of long walls
        shapes = np.clip(shapes, lo - 2.0 * margin, hi + 2.0 * margin)
        lo = np.minimum(lo, shapes.min(axis=0) - 0.2)
        hi = np.maximum(hi, shapes.max(axis=0) + 0.2)
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def d0_zone(static: Any, extent: tuple[float, float, float, float], reach: float,
            resolution: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid ``(X, Y, D)`` of the distance [m] from each grid point to the nearest obstacle,
    for contouring the zone ``D <= reach`` (``reach = robot radius + d0``)."""
    from follow_env.geometry import distance_to_geometry

    x0, x1, y0, y1 = extent
    xs = np.arange(x0, x1 + resolution, resolution)
    ys = np.arange(y0, y1 + resolution, resolution)
    X, Y = np.meshgrid(xs, ys)
    D, _ = distance_to_geometry(np.column_stack((X.ravel(), Y.ravel())), static)
    return X, Y, D.reshape(X.shape)


def _draw_obstacles(ax: Any, static: Any) -> None:
    from matplotlib.patches import Circle, Polygon

    for cx, cy, r in np.asarray(static.circles).reshape(-1, 3):
        ax.add_patch(Circle((cx, cy), r, color="#5a5a64", zorder=2))
    for poly in static.polygons:
        ax.add_patch(Polygon(np.asarray(poly), closed=True, color="#5a5a64", zorder=2))


MARKERS = {"success": "o", "collision": "X", "lost": "s", "fault": "D"}


def plot_trajectories(scenario: Any, trajectories: Sequence[Trajectory], path: str | Path,
                      title: str | None = None) -> Path:
    """One scenario with every controller's robot path (PNG).

    Args:
        scenario: the :class:`~follow_env.scenarios.Scenario` the episodes ran on.
        trajectories: one per controller, all on this scenario.
        path: output image file.
        title: figure title (default: the scenario's name).
    """
    plt = _pyplot()
    static = scenario.static_geometry()
    extent = _extent(scenario, trajectories, margin=1.0)
    width = extent[1] - extent[0]
    height = extent[3] - extent[2]
    axes_w = 7.5  # [in]; the legend takes about 3 in on the right
    fig, ax = plt.subplots(figsize=(axes_w + 3.0,
                                    max(3.0, min(9.0, axes_w * height / width + 1.1))))
    reach = max((t.robot_radius + t.d0 for t in trajectories
                 if math.isfinite(t.robot_radius + t.d0)), default=math.nan)
    if math.isfinite(reach) and static.n_primitives:
        X, Y, D = d0_zone(static, extent, reach)
        ax.contourf(X, Y, D, levels=[0.0, reach], colors=["#ffb000"], alpha=0.18, zorder=1)
        ax.contour(X, Y, D, levels=[reach], colors=["#ffb000"], linewidths=0.8,
                   linestyles="--", zorder=1)
        ax.plot([], [], color="#ffb000", ls="--", lw=0.8,
                label=f"d0 zone (centre within R + d0 = {reach:.2f} m)")
    _draw_obstacles(ax, static)
    for i, ped in enumerate(scenario.pedestrians):
        wp = np.asarray(ped.waypoints, dtype=float)
        ax.plot(wp[:, 0], wp[:, 1], color="#c87832", ls=":", lw=1.5,
                label="pedestrian route" if i == 0 else None, zorder=3)
    walked = next((t.person_xy for t in trajectories if len(t.person_xy)), None)
    if walked is not None:
        ax.plot(walked[:, 0], walked[:, 1], color="#d22a3c", lw=2.5, alpha=0.5,
                label="person", zorder=3)
    wp = np.asarray(scenario.person.waypoints, dtype=float)
    ax.plot(wp[:, 0], wp[:, 1], color="#d22a3c", ls="none", marker=".", ms=6, zorder=3)
    for i, traj in enumerate(trajectories):
        colour = COLOURS[i % len(COLOURS)]
        xy = traj.robot_xy
        if not len(xy):
            continue
        ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.6, zorder=4,
                label=f"{traj.label} ({traj.outcome})")
        ax.plot(xy[-1, 0], xy[-1, 1], color=colour, marker=MARKERS.get(traj.outcome, "v"),
                ms=8, ls="none", zorder=5)
        if len(traj.collisions_xy):
            ax.plot(traj.collisions_xy[:, 0], traj.collisions_xy[:, 1], ls="none", marker="*",
                    ms=14, color=colour, markeredgecolor="black", zorder=6)
    ax.plot(*scenario.robot_pose[:2], marker="^", color="black", ms=8, ls="none",
            label="robot start", zorder=5)
    ax.plot([], [], ls="none", marker="*", ms=12, color="white", markeredgecolor="black",
            label="collision")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or scenario.name)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    return _save(fig, path)


def plot_curves(curves: Mapping[str, Any], path: str | Path,
                active: Sequence[str] = ("k_x", "k_y", "k_rz"),
                colours: Mapping[str, str] | None = None) -> Path:
    """``k(d)`` of several curve sets, one panel per curve (PNG).

    Args:
        curves: label -> :class:`~follow_env.controller.GainCurves`.
        path: output image file.
        active: which of ``k_x, k_y, k_rz`` to draw (those the base uses).
        colours: label -> colour, to match other figures (default: :data:`COLOURS` in order).
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(active), figsize=(4.2 * len(active), 3.4), squeeze=False)
    units = {"k_x": "k_x(d) [-]", "k_y": "k_y(d) [-]", "k_rz": "k_rz(d) [rad m]"}
    d_max = max((c.d0 for c in curves.values()), default=1.0) * 1.1
    d = np.linspace(0.0, d_max, 400)
    for ax, name in zip(axes[0], active):
        for i, (label, c) in enumerate(curves.items()):
            colour = (colours or {}).get(label, COLOURS[i % len(COLOURS)])
            ax.plot(d, c.k(name, d), color=colour, lw=1.8, label=label)
        ax.axhline(0.0, color="black", lw=0.6)
        ax.set_xlabel("d [m]")
        ax.set_ylabel(units.get(name, name))
        ax.set_title(name)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("gain curves k(d) (taper applied; 0 beyond d0)")
    return _save(fig, path)


def plot_success(summaries: Mapping[str, Mapping[str, Mapping[str, float]]],
                 groups: Sequence[str], path: str | Path) -> Path:
    """Success rate per scenario group and controller, with 95 % Wilson intervals (PNG).

    Args:
        summaries: controller label -> group -> :func:`~follow_env.evaluation.summarize` dict.
        groups: the groups to draw, in order (e.g. the families, then ``"overall"``).
        path: output image file.
    """
    plt = _pyplot()
    labels = list(summaries)
    n = len(labels)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.3 * len(groups) * max(n, 2) + 2.0), 3.8))
    width = 0.8 / max(n, 1)
    x = np.arange(len(groups))
    for i, label in enumerate(labels):
        rate = np.array([summaries[label][g].get("success_rate", math.nan) for g in groups])
        low = np.array([summaries[label][g].get("success_rate_ci_low", math.nan) for g in groups])
        high = np.array([summaries[label][g].get("success_rate_ci_high", math.nan)
                         for g in groups])
        err = np.vstack((np.clip(rate - low, 0, None), np.clip(high - rate, 0, None)))
        ax.bar(x + (i - (n - 1) / 2) * width, rate, width, yerr=err, capsize=2,
               color=COLOURS[i % len(COLOURS)], label=label)
    ax.set_xticks(x, groups, rotation=20)
    ax.set_ylim(0.0, 1.05)
    ax.set_ylabel("success rate")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, ncol=min(n, 6), loc="lower center", bbox_to_anchor=(0.5, 1.0),
              frameon=False)
    return _save(fig, path)


def _save(fig: Any, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
