"""Time per robot of the controller's module 1005: numpy reference vs the compiled tick.

``PatentController._motion`` (the position loops with their resets, the twist limits, the
kinematic decomposition with the wheel saturation and the head loop) is timed for N robots
of one configuration, with the compiled tick (``follow_env.controller.motion_native``) and
with the numpy path, one after the other in the same process, and printed with their
ratio; the parts of the numpy path are timed too. CPU time of this thread (the machines are
shared: wall time includes waiting for a core), best of the repeats.

Usage::

    python benchmarks/motion_kernel.py                  # N = 1, 8, 64, 256
    python benchmarks/motion_kernel.py --robots 1 64 --config diff_yaw_pitch_head
"""

from __future__ import annotations

import argparse
import time
import timeit
from collections.abc import Callable

import numpy as np

from follow_env.controller import PatentController, controller
from follow_env.controller.config import ControllerConfig
from follow_env.controller.controller import Perception, use_native_motion
from follow_env.controller.motion import limit_twist, saturate_wheels
from follow_env.controller.obstacle import ObstacleReading
from follow_env.controller.presets import PRESETS, preset


def tick_inputs(n: int) -> tuple[np.ndarray, np.ndarray, Perception]:
    """``(p12, following, perception)`` of a tick of ``n`` robots following people ahead
    (one in eight has lost its person), head angles as the strided columns ``perceive``
    gives."""
    rng = np.random.default_rng(0)
    person = np.column_stack((rng.uniform(1.0, 4.0, n), rng.uniform(-1.5, 1.5, n)))
    person[::8] = np.nan
    head = rng.uniform(-0.4, 0.4, (n, 2))
    obstacle = ObstacleReading(d=np.full(n, np.inf), theta=np.full(n, np.nan),
                               r=np.full((n, 2), np.nan), point=np.full((n, 2), np.nan))
    seen = Perception(t=np.zeros(n), dt=np.full(n, 0.05), pose=np.zeros((n, 3)),
                      twist=np.zeros((n, 3)), person_fix=person, person=person,
                      person_visible=np.isfinite(person).all(axis=1),
                      person_z=np.full(n, 1.5), obstacle=obstacle, head_yaw=head[:, 0],
                      head_pitch=head[:, 1], points=np.zeros((n, 0, 2)),
                      points_d=np.zeros((n, 0)), observation=None)
    p12 = rng.uniform(-1.0, 2.0, (n, 2))
    return p12, np.isfinite(person).all(axis=1), seen


def cases(cfg: ControllerConfig, n: int) -> dict[str, Callable[[], object]]:
    """Module 1005 of one tick of ``n`` robots (``"tick"``) and the parts of its numpy path."""
    ctrl = PatentController(cfg, n_robots=n)
    p12, following, seen = tick_inputs(n)
    dt, person = seen.dt, seen.person
    with use_native_motion(False):
        twist = ctrl._position_loops(p12, following, person, dt)
    return {
        "tick": lambda: ctrl._motion(p12, following, seen),
        "loops": lambda: ctrl._position_loops(p12, following, person, dt),
        "head": lambda: ctrl._head_targets(seen),
        "limit": lambda: limit_twist(twist, ctrl._twist, ctrl._v_max, ctrl._a_max, dt),
        "wheels": lambda: saturate_wheels(ctrl.kinematics.inverse(twist),
                                          cfg.robot.base.max_wheel_speed),
    }


def per_robot(fn: Callable[[], object], n: int, repeat: int = 15) -> float:
    """Best CPU time of one call per robot [s]."""
    number = max(20, 4000 // n)
    fn()
    return min(timeit.repeat(fn, number=number, repeat=repeat, timer=time.thread_time)) \
        / number / n


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 8, 64, 256],
                        help="Batch sizes N (default: 1 8 64 256).")
    parser.add_argument("--config", default="default", choices=["default", *PRESETS],
                        help="Controller configuration (default: ControllerConfig()).")
    args = parser.parse_args(argv)
    cfg = ControllerConfig() if args.config == "default" else preset(args.config)
    print(f"module 1005 of PatentController, config {args.config} "
          f"({cfg.robot.base.kind}, head dof {cfg.robot.head.dof}); "
          f"MOTION_NATIVE={controller.MOTION_NATIVE}")
    print("CPU time per robot and tick [us]")
    print(f"{'N':>5s} {'numpy':>9s} {'compiled':>9s} {'ratio':>7s}   numpy parts: "
          f"{'loops':>7s} {'head':>7s} {'limit':>7s} {'wheels':>7s}")
    for n in args.robots:
        timed = cases(cfg, n)
        with use_native_motion(False):
            t_numpy = per_robot(timed["tick"], n)
            parts = " ".join(f"{per_robot(timed[name], n) * 1e6:7.3f}"
                             for name in ("loops", "head", "limit", "wheels"))
        if not controller.MOTION_NATIVE:
            print(f"{n:5d} {t_numpy * 1e6:9.3f} {'-':>9s} {'-':>7s}   {'':13s}{parts}")
            continue
        with use_native_motion(True):
            t_native = per_robot(timed["tick"], n)
        print(f"{n:5d} {t_numpy * 1e6:9.3f} {t_native * 1e6:9.3f} {t_numpy / t_native:6.1f}x"
              f"   {'':13s}{parts}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
