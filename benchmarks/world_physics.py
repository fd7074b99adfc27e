"""Time per world per control period of ``WorldBatch.step``: Python loop vs compiled loop.

Two batches of the same N worlds (the scenario families in turn, seed ``j // 8``, difficulty
0.5, the per-world random wheel set-points of ``tests/test_world_batch.py``) are stepped with
the same inputs, one by the Python reference loop and one by the compiled loop
(``follow_env.world.physics``), in alternating blocks of periods in one process, so both see
the same machine load; the time is CPU time of this thread (the machines are shared: wall
time includes waiting for a core) and only the ratio compiled / reference means much. The
two batches are checked to end in bit-identical states.

Then ``WorldBatch.snapshot()`` (from the batch's arrays) against the same ``SnapshotBatch``
gathered world by world from the bodies and walkers (what each ``World.snapshot`` reads), in
alternating blocks, checked equal; and the construction of the ``SnapshotBatch`` alone from
ready arrays (the part of a snapshot the world does not control).

Usage::

    python benchmarks/world_physics.py                 # N = 1, 8, 64; ~30 s
    python benchmarks/world_physics.py --n 64 --periods 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from follow_env.controller.robot import HeadConfig, RobotConfig
from follow_env.scenarios import FAMILIES, generate
from follow_env.sensors.snapshot import SnapshotBatch
from follow_env.world import WorldBatch, WorldConfig, physics

DT = 0.05  # control period [s] (20 Hz)
ROBOT = RobotConfig(head=HeadConfig(dof=2))
NAMES = sorted(FAMILIES)


def make_batch(n: int) -> WorldBatch:
    """N worlds, the families in turn."""
    batch = WorldBatch(ROBOT, WorldConfig(), n)
    for j in range(n):
        batch.reset(j, generate(NAMES[j % len(NAMES)], j // len(NAMES), 0.5))
    return batch


def make_inputs(n: int, periods: int) -> tuple[np.ndarray, np.ndarray]:
    """(P, N, 2) wheel set-points [rad/s] (mostly forward, robots hit things) and head
    targets [rad]."""
    wheels = np.empty((periods, n, 2))
    heads = np.empty((periods, n, 2))
    for j in range(n):
        rng = np.random.default_rng(1000 + j)
        wheels[:, j] = rng.uniform(-8.0, 25.0, size=(periods, 2))
        heads[:, j] = rng.uniform(-1.5, 1.5, size=(periods, 2))
    return wheels, heads


def measure(n: int, periods: int, block: int) -> tuple[float, float]:
    """(reference, compiled) CPU time per world per period [us] for a batch of ``n``."""
    batches = {False: make_batch(n), True: make_batch(n)}
    wheels, heads = make_inputs(n, periods)
    spent = {False: 0.0, True: 0.0}
    for native in (False, True):  # warm-up period (pymunk's first step checks the bodies)
        with physics.use_native(native):
            batches[native].step(wheels[0], heads[0], DT)
    for start in range(1, periods, block):
        stop = min(periods, start + block)
        for native in (False, True):
            with physics.use_native(native):
                t = time.thread_time()
                for k in range(start, stop):
                    batches[native].step(wheels[k], heads[k], DT)
                spent[native] += time.thread_time() - t
    a, b = batches[False], batches[True]
    same = (np.array_equal(a.pose, b.pose) and np.array_equal(a.collisions, b.collisions)
            and np.array_equal(a.robot_path_length, b.robot_path_length)
            and np.array_equal(a.person_path_length, b.person_path_length))
    if not same:
        raise AssertionError(f"N={n}: compiled and reference loops diverged")
    scale = 1e6 / (n * (periods - 1))
    return spent[False] * scale, spent[True] * scale


def snapshot_from_worlds(batch: WorldBatch) -> SnapshotBatch:
    """The batch's snapshot gathered world by world from the bodies and walkers."""
    worlds = batch.worlds
    persons = [world.person for world in worlds]
    return SnapshotBatch(
        t=np.array([world.t for world in worlds]),
        pose=np.array([world.robot_body.position() for world in worlds]),
        twist_world=np.array([world.robot_body.velocity() for world in worlds]),
        wheel_speeds=batch.drive.wheel_speeds,
        head_angles=batch.head_angles,
        person_position=np.array([(person.x, person.y) for person in persons]),
        person_height=np.array([world.person_height for world in worlds]),
        person_radius=np.array([person.radius for person in persons]),
        statics=tuple(world.static for world in worlds),
        dynamic_circles=tuple(world.pedestrian_circles() for world in worlds),
        robot=batch.robot,
    )


def measure_snapshot(n: int, calls: int = 400, block: int = 50) -> tuple[float, float, float]:
    """(arrays, world by world, SnapshotBatch construction alone) CPU time per snapshot [us]
    for a batch of ``n`` after 20 periods."""
    batch = make_batch(n)
    wheels, heads = make_inputs(n, 20)
    for k in range(20):
        batch.step(wheels[k], heads[k], DT)
    a, b = batch.snapshot(), snapshot_from_worlds(batch)
    for name in ("t", "pose", "twist_world", "person_position", "person_height",
                 "person_radius"):
        if not np.array_equal(getattr(a, name), getattr(b, name)):
            raise AssertionError(f"N={n}: snapshot {name} differs from the worlds'")
    if not all(np.array_equal(x, y) for x, y in zip(a.dynamic_circles, b.dynamic_circles)):
        raise AssertionError(f"N={n}: snapshot pedestrians differ from the worlds'")
    fields = {name: getattr(a, name) for name in (
        "t", "pose", "twist_world", "wheel_speeds", "head_angles", "person_position",
        "person_height", "person_radius", "statics", "dynamic_circles", "robot")}
    ways = (batch.snapshot, lambda: snapshot_from_worlds(batch),
            lambda: SnapshotBatch(**fields))
    spent = [0.0] * len(ways)
    for _ in range(0, calls, block):
        for j, way in enumerate(ways):
            t = time.thread_time()
            for _ in range(block):
                way()
            spent[j] += time.thread_time() - t
    return tuple(1e6 * x / calls for x in spent)  # type: ignore[return-value]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="*", default=[1, 8, 64], help="batch sizes")
    parser.add_argument("--periods", type=int, default=200, help="control periods per batch")
    parser.add_argument("--block", type=int, default=20, help="periods per alternating block")
    args = parser.parse_args(argv)
    if not physics.NATIVE:
        print("follow_env.world.physics_native is not built (or FOLLOW_ENV_NATIVE=0): nothing to "
              "compare")
        return 1
    print("WorldBatch.step, CPU time per world per control period [us]")
    print(f"{'N':>4} {'reference':>10} {'compiled':>10} {'compiled/reference':>19}")
    for n in args.n:
        ref, fast = measure(n, args.periods, args.block)
        print(f"{n:>4} {ref:>10.1f} {fast:>10.1f} {fast / ref:>19.3f}")
    print("\nWorldBatch.snapshot(), CPU time per call [us]")
    print(f"{'N':>4} {'arrays':>8} {'per world':>10} {'arrays/per world':>17} "
          f"{'SnapshotBatch alone':>20}")
    for n in args.n:
        fast, slow, floor = measure_snapshot(n)
        print(f"{n:>4} {fast:>8.1f} {slow:>10.1f} {fast / slow:>17.3f} {floor:>20.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
