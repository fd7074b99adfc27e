"""Per-call time of the geometry queries: numpy reference vs the compiled kernels.

Both are measured in the same process on one pillars-like scene (8 pillars, 4 boxes, 2 walls,
2 pedestrians) and printed with their ratio; the machines are shared and noisy, so only the
ratios mean much. Targets: lidar ray cast (36 rays) >= 10x, ``segment_blocked`` and the
circle outline clearance >= 20x.

The batched kernels (docs/batching.md) are then timed for N worlds (64 by default, the scene
shifted a little per world): one compiled call for all N, N compiled single-world calls,
and the numpy reference (world by world), per world.

``--suite`` also times ``SensorSuite.read`` (building the tick's ``SnapshotBatch`` included)
per robot for N = 1, 8 and 64 robots in the same scene, as CPU time of this thread (the
machines are shared: wall time includes waiting for a core).

``--obstacle`` also times module 1002's obstacle reading per robot for N = 1 and 64 robots
with a 36-beam lidar (a fifth of the beams without return, the person gated), the compiled
``follow_env.controller.obstacle_native`` against its numpy reference, as CPU time of this
thread: ``detect_points`` and ``sector_minima`` (8 sectors) with the distances
``detect_points`` handed on, as the env calls them.

Usage::

    python benchmarks/geometry_kernels.py              # ~10 s
    python benchmarks/geometry_kernels.py --seconds 0.2
    python benchmarks/geometry_kernels.py --suite
    python benchmarks/geometry_kernels.py --obstacle
"""

from __future__ import annotations

import argparse
import math
import time
import timeit
from collections.abc import Callable

import numpy as np

from follow_env import geometry
from follow_env.controller import obstacle
from follow_env.controller.readings import LidarScan, Readings
from follow_env.controller.robot import OutlineConfig, RobotConfig
from follow_env.geometry import StaticGeometry
from follow_env.sensors import SensorSuite, SensorSuiteConfig, SnapshotBatch


def pillars_scene() -> tuple[StaticGeometry, np.ndarray]:
    """A pillars-like room: static obstacles and two pedestrians (dynamic circles)."""
    circles = [(2.0, 1.0, 0.3), (4.0, -1.5, 0.25), (5.5, 2.0, 0.35), (7.0, 0.0, 0.3),
               (-2.0, 2.5, 0.3), (-3.5, -1.0, 0.4), (1.0, -3.0, 0.25), (-1.0, 4.0, 0.3)]
    boxes = [(3.0, 3.5, 1.0, 0.6, 0.3), (-4.0, 3.0, 0.8, 0.8, 0.0),
             (6.0, -3.0, 1.2, 0.5, -0.7), (-2.5, -3.5, 0.6, 1.4, 1.1)]
    walls = [(-6.0, -5.0, 9.0, -5.0, 0.2), (-6.0, 5.5, 9.0, 5.5, 0.2)]
    dynamic = np.array([[1.5, -0.8, 0.25], [3.2, 1.6, 0.25]])
    return StaticGeometry.from_obstacles(circles, boxes, walls), dynamic


def per_call(fn: Callable[[], object], seconds: float) -> float:
    """Best-of-5 mean time of one call [s], each repeat running ~``seconds / 5``."""
    fn()
    start, n = time.perf_counter(), 0
    while time.perf_counter() - start < 0.02:
        fn()
        n += 1
    batch = max(1, int(n * seconds / 5 / 0.02))
    best = math.inf
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(batch):
            fn()
        best = min(best, (time.perf_counter() - start) / batch)
    return best


def cases(static: StaticGeometry, dynamic: np.ndarray) -> dict[str, Callable[[], object]]:
    """The queries of one env step, as the sensors and the oracle make them."""
    rng = np.random.default_rng(0)
    angles = np.linspace(-math.pi, math.pi, 36, endpoint=False)
    origin = np.array([0.3, 0.2])
    yaw = 0.4
    beam_origins = origin + 0.25 * np.column_stack((np.cos(angles[::4]), np.sin(angles[::4])))
    beam_dirs = yaw + angles[::4]
    camera, person = np.array([0.35, 0.2]), np.array([3.2, 1.6])
    circle = OutlineConfig(shape="circle", radius=0.25)
    rect = OutlineConfig(shape="rectangle", length=0.6, width=0.4)
    pose = np.array([0.3, 0.2, yaw])
    points = rng.uniform(-5.0, 8.0, (16, 2))
    return {
        "lidar ray_cast (36 rays, shared origin)":
            lambda: geometry.ray_cast(origin, yaw + angles, 8.0, static, dynamic),
        "beam ray_cast (9 rays, own origins)":
            lambda: geometry.ray_cast(beam_origins, beam_dirs, 2.0, static, dynamic),
        "segment_blocked (camera line of sight)":
            lambda: geometry.segment_blocked(camera, person, static, dynamic[:1]),
        "outline_clearance (circle robot)":
            lambda: geometry.outline_clearance(circle, pose, static, dynamic),
        "outline_clearance (rectangle robot)":
            lambda: geometry.outline_clearance(rect, pose, static, dynamic),
        "distance_to_geometry (16 points)":
            lambda: geometry.distance_to_geometry(points, static, dynamic),
    }


def batch_cases(static: StaticGeometry, dynamic: np.ndarray, n: int
                ) -> dict[str, tuple[Callable[[], object], Callable[[], object]]]:
    """The same queries for ``n`` worlds: ``(one batched call, n single-world calls)``."""
    rng = np.random.default_rng(1)
    shifts = rng.uniform(-0.3, 0.3, (n, 2))
    shift3 = np.column_stack((shifts, np.zeros(n)))
    statics = [StaticGeometry.from_polygons(static.circles + shift3[i],
                                            [p + shifts[i] for p in static.polygons])
               for i in range(n)]
    batch = geometry.GeometryBatch.of(statics)
    circles = geometry.CircleBatch.of([dynamic + shift3[i] for i in range(n)])
    per_world = [circles.world(i) for i in range(n)]
    angles = np.linspace(-math.pi, math.pi, 36, endpoint=False)
    poses = np.column_stack((0.3 + shifts[:, 0], 0.2 + shifts[:, 1], rng.uniform(-1, 1, n)))
    origins = poses[:, :2].copy()
    directions = poses[:, 2:3] + angles
    beam_origins = (origins[:, None, :] + 0.25 * np.column_stack(
        (np.cos(angles[::4]), np.sin(angles[::4])))[None])
    beam_dirs = poses[:, 2:3] + angles[::4]
    person = np.array([3.2, 1.6]) + shifts
    circle = OutlineConfig(shape="circle", radius=0.25)
    rect = OutlineConfig(shape="rectangle", length=0.6, width=0.4)

    def each(fn: Callable[[int], object]) -> Callable[[], object]:
        return lambda: [fn(i) for i in range(n)]

    return {
        "lidar ray_cast (36 rays, shared origin)": (
            lambda: geometry.ray_cast_batch(origins, directions, 8.0, batch, circles),
            each(lambda i: geometry.ray_cast(origins[i], directions[i], 8.0, statics[i],
                                             per_world[i]))),
        "beam ray_cast (9 rays, own origins)": (
            lambda: geometry.ray_cast_batch(beam_origins, beam_dirs, 2.0, batch, circles),
            each(lambda i: geometry.ray_cast(beam_origins[i], beam_dirs[i], 2.0, statics[i],
                                             per_world[i]))),
        "segment_blocked (camera line of sight)": (
            lambda: geometry.segment_blocked_batch(origins, person, batch, circles),
            each(lambda i: geometry.segment_blocked(origins[i], person[i], statics[i],
                                                    per_world[i]))),
        "outline_clearance (circle robot)": (
            lambda: geometry.outline_clearance_batch(circle, poses, batch, circles),
            each(lambda i: geometry.outline_clearance(circle, poses[i], statics[i],
                                                      per_world[i]))),
        "outline_clearance (rectangle robot)": (
            lambda: geometry.outline_clearance_batch(rect, poses, batch, circles),
            each(lambda i: geometry.outline_clearance(rect, poses[i], statics[i],
                                                      per_world[i]))),
    }


def suite_per_robot(static: StaticGeometry, dynamic: np.ndarray, n: int,
                    config: SensorSuiteConfig) -> float:
    """CPU time of one ``SensorSuite.read`` per robot [s], ``n`` robots near the origin."""
    rng = np.random.default_rng(0)
    robot = RobotConfig()
    pose = np.column_stack((0.3 + rng.uniform(-0.3, 0.3, n), 0.2 + rng.uniform(-0.3, 0.3, n),
                            rng.uniform(-1.0, 1.0, n)))
    arrays = dict(t=np.ones(n), pose=pose, twist_world=np.zeros((n, 3)),
                  wheel_speeds=rng.uniform(-3.0, 3.0, (n, 2)), head_angles=np.zeros((n, 2)),
                  person_position=pose[:, :2] + (2.0, 0.3), person_height=np.full(n, 1.1),
                  person_radius=np.full(n, 0.22))
    statics, pedestrians = (static,) * n, (dynamic,) * n
    suite = SensorSuite(config, n)
    rngs = [np.random.default_rng(i) for i in range(n)]

    def tick() -> object:
        return suite.read(SnapshotBatch(**arrays, statics=statics, dynamic_circles=pedestrians,
                                        robot=robot), rngs)

    number = max(1, 400 // n)
    return min(timeit.repeat(tick, number=number, repeat=20, timer=time.thread_time)) \
        / number / n


def obstacle_per_robot(n: int, native: bool) -> tuple[float, float]:
    """CPU time per robot [s] of ``detect_points`` and of ``sector_minima`` for ``n`` robots
    with a 36-beam lidar, through the compiled kernels or the numpy reference."""
    rng = np.random.default_rng(0)
    ranges = rng.uniform(0.1, 8.0, (n, 36))
    ranges[rng.random((n, 36)) < 0.2] = np.nan  # no return
    scan = LidarScan(angles=np.linspace(-math.pi, math.pi, 36, endpoint=False), ranges=ranges,
                     origin=np.array([0.1, 0.0]))
    readings = Readings(t=np.zeros(n), camera=None, wheel_speeds=np.zeros((n, 2)),
                        imu_yaw=np.zeros(n), lidar=scan)
    person = np.column_stack((ranges[:, 0] + 0.1, np.zeros(n)))  # at beam 0's return
    outline = OutlineConfig()
    number = max(1, 2000 // n)
    with obstacle.use_native(native):
        _, points, points_d = obstacle.detect_points(readings, outline, person=person,
                                                     person_gate=0.5)
        times = [min(timeit.repeat(fn, number=number, repeat=15, timer=time.thread_time))
                 / number / n
                 for fn in (lambda: obstacle.detect_points(readings, outline, person=person,
                                                           person_gate=0.5),
                            lambda: obstacle.sector_minima(points, outline, 8, 8.0, points_d))]
    return times[0], times[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.8,
                        help="Wall time per measurement [s] (default: 0.8).")
    parser.add_argument("--worlds", type=int, default=64,
                        help="Worlds N of the batched kernels (default: 64).")
    parser.add_argument("--suite", action="store_true",
                        help="Also time SensorSuite.read per robot for N = 1, 8, 64.")
    parser.add_argument("--obstacle", action="store_true",
                        help="Also time the obstacle reading per robot for N = 1, 64.")
    args = parser.parse_args(argv)
    static, dynamic = pillars_scene()
    print(f"scene: {static.circles.shape[0]} circles, {len(static.polygons)} polygons "
          f"({static.segments.shape[0]} edges), {dynamic.shape[0]} dynamic circles; "
          f"NATIVE={geometry.NATIVE}")
    print(f"{'query':42s} {'numpy [us]':>11s} {'native [us]':>12s} {'ratio':>7s}")
    for name, fn in cases(static, dynamic).items():
        with geometry.use_native(False):
            t_numpy = per_call(fn, args.seconds)
        if geometry.NATIVE:
            with geometry.use_native(True):
                t_native = per_call(fn, args.seconds)
            print(f"{name:42s} {t_numpy * 1e6:11.2f} {t_native * 1e6:12.2f} "
                  f"{t_numpy / t_native:6.1f}x")
        else:
            print(f"{name:42s} {t_numpy * 1e6:11.2f} {'-':>12s} {'-':>7s}")
    n = args.worlds
    print(f"\nbatched, N = {n} worlds, time per world [us] (one call for N vs N single calls "
          "vs numpy world by world)")
    print(f"{'query':42s} {'batch':>8s} {'singles':>8s} {'numpy':>8s} {'singles/batch':>14s} "
          f"{'numpy/batch':>12s}")
    for name, (batched, singles) in batch_cases(static, dynamic, n).items():
        with geometry.use_native(False):
            t_numpy = per_call(batched, args.seconds) / n
        if not geometry.NATIVE:
            print(f"{name:42s} {'-':>8s} {'-':>8s} {t_numpy * 1e6:8.2f}")
            continue
        with geometry.use_native(True):
            t_batch = per_call(batched, args.seconds) / n
            t_single = per_call(singles, args.seconds) / n
        print(f"{name:42s} {t_batch * 1e6:8.2f} {t_single * 1e6:8.2f} {t_numpy * 1e6:8.2f} "
              f"{t_single / t_batch:13.1f}x {t_numpy / t_batch:11.1f}x")
    if args.suite:
        print("\nSensorSuite.read, CPU time per robot [us] (SnapshotBatch built every tick)")
        for label, config in (("lidar, camera, odometry", SensorSuiteConfig()),
                              ("lidar, IR, ultrasonic, camera, odometry",
                               SensorSuiteConfig(obstacle_sensors=("lidar", "ir", "ultrasonic")))):
            times = [suite_per_robot(static, dynamic, n, config) for n in (1, 8, 64)]
            print(f"{label:42s} " + "  ".join(f"N={n}: {t * 1e6:6.1f}"
                                               for n, t in zip((1, 8, 64), times)))
    if args.obstacle:
        print(f"\nobstacle reading, 36-beam lidar, CPU time per robot [us]; "
              f"NATIVE={obstacle.NATIVE}")
        print(f"{'query':42s} {'numpy':>8s} {'native':>8s} {'ratio':>7s}")
        for n in (1, 64):
            reference = obstacle_per_robot(n, False)
            native = obstacle_per_robot(n, True) if obstacle.NATIVE else None
            for k, name in enumerate(("detect_points", "sector_minima (points_d given)")):
                label = f"{name}, N = {n}"
                if native is None:
                    print(f"{label:42s} {reference[k] * 1e6:8.2f} {'-':>8s} {'-':>7s}")
                else:
                    print(f"{label:42s} {reference[k] * 1e6:8.2f} {native[k] * 1e6:8.2f} "
                          f"{reference[k] / native[k]:6.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
