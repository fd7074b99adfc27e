"""The two crowd-model candidates on the same scene: behaviour, cost per step, determinism.

Scene: a corridor 2.4 m wide and 16 m long, a robot (a 0.35 m disc) standing at its centre,
``--walkers`` pedestrians (radius 0.25 m, 1.0-1.3 m/s) walking its length from both ends,
aimed within 0.3 m of the robot's centre. Each model runs ``--seconds`` of simulated time at
20 Hz (the world's key rate) and reports:

* ``robot overlaps``: steps in which a pedestrian's disc overlaps the standing robot's;
* ``pair overlaps``: steps in which two pedestrians' discs overlap;
* ``wall overlaps``: steps in which a disc crosses a wall face;
* ``us/step``: CPU time of one simulator step with all walkers, and its ratio to ORCA's;
* ``deterministic``: two runs from the same start give bit-identical positions.

Candidates: ``pyrvo`` (RVO2/ORCA, the model CrowdNav uses; the robot is an agent that does not
move) and ``pysocialforce`` (the social-force model; the robot is a square obstacle, as its API
has no agent that stays put). A candidate that is not installed is reported as such
(``pip install pysocialforce`` pulls in numba).

Usage::

    python benchmarks/crowd_models.py
    python benchmarks/crowd_models.py --walkers 16 --seconds 20
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import tempfile
import time

import numpy as np

DT = 0.05
HALF_WIDTH = 1.2
ROBOT_RADIUS = 0.35
RADIUS = 0.25


def starts(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, 2) start points, (n, 2) goals and (n,) speeds of the walkers."""
    rng = np.random.default_rng(seed)
    side = np.where(np.arange(n) % 2 == 0, -1.0, 1.0)
    start = np.column_stack((side * (7.0 + 1.2 * (np.arange(n) // 2)),
                             rng.uniform(-0.3, 0.3, n)))
    goal = np.column_stack((-side * 7.5, rng.uniform(-0.3, 0.3, n)))
    return start, goal, rng.uniform(1.0, 1.3, n)


def overlaps(track: np.ndarray) -> tuple[int, int, int]:
    """Robot, pair and wall overlap counts of a (steps, n, 2) track."""
    robot = int((np.hypot(track[..., 0], track[..., 1]) < ROBOT_RADIUS + RADIUS - 1e-3)
                .any(axis=1).sum())
    gaps = np.linalg.norm(track[:, :, None] - track[:, None], axis=-1)
    n = track.shape[1]
    gaps[:, np.arange(n), np.arange(n)] = np.inf
    pairs = int((gaps < 2 * RADIUS - 1e-3).any(axis=(1, 2)).sum())
    walls = int((np.abs(track[..., 1]) + RADIUS > HALF_WIDTH + 1e-3).any(axis=1).sum())
    return robot, pairs, walls


def run_orca(n: int, steps: int, seed: int) -> tuple[np.ndarray, float]:
    import pyrvo

    start, goal, speed = starts(n, seed)
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(DT)
    sim.set_agent_defaults(4.0, 10, 2.0, 1.0, RADIUS + 0.05, 2.0, (0.0, 0.0))
    for sign in (-1.0, 1.0):
        y0, y1 = sorted((sign * HALF_WIDTH, sign * (HALF_WIDTH + 0.1)))
        sim.add_obstacle([(-8.0, y0), (8.0, y0), (8.0, y1), (-8.0, y1)])
    sim.process_obstacles()
    robot = sim.add_agent((0.0, 0.0))
    sim.set_agent_radius(robot, ROBOT_RADIUS + 0.05)
    sim.set_agent_max_speed(robot, 0.0)
    agents = [sim.add_agent(tuple(p)) for p in start.tolist()]
    track = np.empty((steps, n, 2))
    spent = 0.0
    for k in range(steps):
        for a, (gx, gy), v in zip(agents, goal.tolist(), speed.tolist()):
            x, y = sim.get_agent_position(a).to_tuple()
            d = math.hypot(gx - x, gy - y)
            s = min(v, d / DT) / d if d > 1e-9 else 0.0
            sim.set_agent_pref_velocity(a, ((gx - x) * s, (gy - y) * s))
        t = time.thread_time()
        sim.do_step()
        spent += time.thread_time() - t
        track[k] = [sim.get_agent_position(a).to_tuple() for a in agents]
    return track, spent / steps


def run_social_force(n: int, steps: int, seed: int) -> tuple[np.ndarray, float]:
    import pysocialforce as psf

    start, goal, speed = starts(n, seed)
    velocity = (goal - start) / np.linalg.norm(goal - start, axis=1, keepdims=True) * speed[:, None]
    state = np.column_stack((start, velocity, goal))
    r = ROBOT_RADIUS
    obstacles = [[-8.0, 8.0, HALF_WIDTH, HALF_WIDTH], [-8.0, 8.0, -HALF_WIDTH, -HALF_WIDTH],
                 [-r, r, -r, -r], [r, r, -r, r], [r, -r, r, r], [-r, -r, r, -r]]
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as config:
        # its defaults step 1 s with 0.35 m agents: the world's 20 Hz and radius instead
        config.write(f"[scene]\nstep_width = {DT}\nagent_radius = {RADIUS}\n")
    sim = psf.Simulator(state, obstacles=obstacles, config_file=config.name)
    os.unlink(config.name)
    track = np.empty((steps, n, 2))
    spent = 0.0
    for k in range(steps):
        t = time.thread_time()
        sim.step(1)
        spent += time.thread_time() - t
        track[k] = sim.peds.pos()
    return track, spent / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--walkers", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=16.0)
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    steps = round(args.seconds / DT)
    logging.disable(logging.INFO)  # numba's compiler logs through the root logger
    rows, reference = [], None
    for name, run in (("pyrvo (ORCA)", run_orca), ("pysocialforce", run_social_force)):
        try:
            run(args.walkers, 2, 0)  # warm-up: numba compiles pysocialforce's forces
            results = [run(args.walkers, steps, seed) for seed in range(args.seeds)]
            again = run(args.walkers, steps, 0)[0]
        except ImportError as err:
            rows.append(f"{name:16s} not installed ({err.name})")
            continue
        counts = np.sum([overlaps(track) for track, _ in results], axis=0)
        cost = float(np.mean([c for _, c in results])) * 1e6
        reference = reference or cost
        same = again.tobytes() == results[0][0].tobytes()
        rows.append(f"{name:16s} {counts[0]:14d} {counts[1]:13d} {counts[2]:13d} "
                    f"{cost:9.1f} {cost / reference:7.2f} {same!s:>13s}")
    print(f"{args.walkers} walkers, {args.seeds} seeds x {steps} steps of {DT} s")
    print(f"{'model':16s} {'robot overlaps':>14s} {'pair overlaps':>13s} {'wall overlaps':>13s} "
          f"{'us/step':>9s} {'/ORCA':>7s} {'deterministic':>13s}")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
