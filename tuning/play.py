"""``follow-play``: you walk the person, the robot follows with the controller you choose.

The env runs in ``render_mode="human"`` (a pygame window, real time at the env's
``render_fps``). The scenario's obstacles and pedestrians are kept; the person's scripted walk
is replaced by :class:`HandTrajectory`, steered every control step by the keyboard or the mouse:

=====================  ==============================================================
input                   effect
=====================  ==============================================================
arrows / W A S D        walk (world frame: up = +y) at ``--speed``; Shift walks faster
left mouse button held  walk toward the cursor
Space                   pause / resume
R                       restart the episode
Esc / Q / closing       quit
=====================  ==============================================================

Like gymnasium's ``play`` utility, but the agent is the controller and the human moves the
world. Without a display (no ``DISPLAY``/``WAYLAND_DISPLAY`` on Linux, or pygame cannot open
a window) it prints why and exits with code 0; ``SDL_VIDEODRIVER=dummy`` runs it headless.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from follow_env.baselines import DEFAULT_ENV_ID, make_controller
from follow_env.config import ConfigError
from tuning.cli import EXIT_CONFIG, EXIT_FAILED, EXIT_OK

PROG = "follow-play"
HEADLESS_DRIVERS = ("dummy", "offscreen")


class HandTrajectory:
    """The person's walk under manual control (the world's ``Trajectory`` protocol).

    ``state(t)`` extrapolates the last commanded velocity from the last anchor point, so the
    world moves the person smoothly within a control period; :meth:`steer` sets a new anchor
    (the current point) and velocity. Times are the person's trajectory times [s].

    Args:
        start: (2,) start point [m], world frame.
        t0: trajectory time of ``start`` [s].
    """

    live = True
    """Steered as the episode runs: the world reads it one control period ahead only."""

    def __init__(self, start: Sequence[float], t0: float = 0.0) -> None:
        self.anchor = np.asarray(start, dtype=float).reshape(2).copy()
        self.t_anchor = float(t0)
        self.velocity = np.zeros(2)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and velocity [m/s] at trajectory time ``t`` [s]."""
        return self.anchor + self.velocity * max(t - self.t_anchor, 0.0), self.velocity.copy()

    def steer(self, t: float, velocity: Sequence[float]) -> None:
        """From trajectory time ``t`` on, walk with ``velocity`` (2,) [m/s]."""
        self.anchor, _ = self.state(t)
        self.t_anchor = float(t)
        self.velocity = np.asarray(velocity, dtype=float).reshape(2).copy()


def key_velocity(up: bool, down: bool, left: bool, right: bool, speed: float) -> np.ndarray:
    """World-frame walking velocity [m/s] of the pressed direction keys (diagonals normalised)."""
    v = np.array([float(right) - float(left), float(up) - float(down)])
    norm = math.hypot(v[0], v[1])
    return v * (speed / norm) if norm > 0.0 else v


def toward(point: np.ndarray, target: np.ndarray, speed: float, dt: float) -> np.ndarray:
    """Velocity [m/s] from ``point`` toward ``target`` (world, m), arriving without overshoot."""
    delta = np.asarray(target, dtype=float) - np.asarray(point, dtype=float)
    distance = math.hypot(delta[0], delta[1])
    if distance < 1e-6:
        return np.zeros(2)
    return delta / distance * min(speed, distance / dt)


def blocked(static: Any, point: np.ndarray, radius: float) -> bool:
    """True if a person of ``radius`` [m] at ``point`` would overlap a static obstacle."""
    from follow_env.geometry import distance_to_geometry

    d, _ = distance_to_geometry(np.asarray(point, dtype=float).reshape(1, 2), static)
    return bool(d[0] < radius)


def pixel_to_world(px: float, py: float, centre: np.ndarray, render: Any) -> np.ndarray:
    """Window pixel -> world point [m] (inverse of the renderer's mapping)."""
    s = render.pixels_per_metre
    return np.array([centre[0] + (px - render.width / 2) / s,
                     centre[1] + (render.height / 2 - py) / s])


def display_problem() -> str | None:
    """Why no window can be opened, or ``None`` if one can."""
    driver = os.environ.get("SDL_VIDEODRIVER", "")
    if driver not in HEADLESS_DRIVERS and sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display (DISPLAY and WAYLAND_DISPLAY are unset)"
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")  # no sound: keeps ALSA quiet
    try:
        import pygame
    except ImportError:
        return 'pygame is not installed (pip install "follow-env[render]")'
    try:
        pygame.display.init()
    except pygame.error as err:
        return f"pygame cannot open a display: {err}"
    return None


def build_parser() -> argparse.ArgumentParser:
    """The ``follow-play`` argument parser."""
    p = argparse.ArgumentParser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Walk the person with the keyboard (arrows/WASD, Shift faster) or the mouse "
                    "(hold the left button) while the robot follows with a controller. Space "
                    "pauses, R restarts, Esc or Q quits.")
    a = p.add_argument
    a("--controller", default="default",
      help="Controller: follow-only, default, apf[:eta=V,...], curves:PATH or ppo:PATH "
           "(default: default).")
    a("--scenario", default="pillars",
      help="Scenario family or scenario YAML file whose obstacles to play in (default: pillars).")
    a("--seed", type=int, default=0, help="Scenario seed and env seed (default: 0).")
    a("--difficulty", type=float, default=0.6, help="Family difficulty in [0, 1] (default: 0.6).")
    a("--duration", type=float, default=600.0,
      help="Episode length before it restarts [s] (default: 600).")
    a("--speed", type=float, default=1.0, help="Walking speed [m/s] (default: 1.0).")
    a("--env-id", default=DEFAULT_ENV_ID, help=f"Gymnasium id (default: {DEFAULT_ENV_ID}).")
    a("--stop-on-collision", action="store_true",
      help="Restart at the first collision, as in evaluation (default: keep playing).")
    a("--max-steps", type=int, default=0,
      help="Quit after this many control steps; 0 = never (default: 0).")
    return p


def scenario_for(name: str, seed: int, difficulty: float, duration: float) -> Any:
    """The scenario to play: a family's seeded scenario or a file, with ``duration`` [s]."""
    from follow_env.scenarios import FAMILIES, generate, load_scenario

    if name.endswith((".yaml", ".yml")):
        if not os.path.isfile(name):
            raise ConfigError(f"--scenario: file not found: {name}")
        scenario = load_scenario(name)
    elif name in FAMILIES:
        scenario = generate(name, seed, difficulty)
    else:
        raise ConfigError(f"--scenario: unknown value {name!r}; choose from {list(FAMILIES)} "
                          "or a scenario .yaml file")
    return dataclasses.replace(scenario, duration=duration)


class Session:
    """One play session: env, policy, the hand-steered person and the input state."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.controller = make_controller(args.controller)
        kwargs = {"terminate_on_collision": bool(args.stop_on_collision)}
        self.env = self.controller.make_env(args.env_id, kwargs, render_mode="human")
        self.policy = self.controller.policy(self.env)
        self.scenario = scenario_for(args.scenario, args.seed, args.difficulty, args.duration)
        self.paused = False
        self.reset()

    def reset(self) -> None:
        """Start (again): reset the env with the person under the user's hand."""
        start = np.asarray(self.scenario.person.waypoints[0], dtype=float)
        self.hand = HandTrajectory(start, 0.0)
        self.obs, _ = self.env.reset(seed=self.args.seed, options={
            "scenario": self.scenario, "person_trajectory": self.hand})
        self.t = 0.0  # the hand trajectory's time: the episode's (no spawn shift by hand)
        self.state = None
        self.start = True

    def velocity(self, pygame: Any) -> np.ndarray:
        """The walking velocity [m/s] from the keys and the mouse."""
        keys = pygame.key.get_pressed()
        speed = self.args.speed * (1.8 if keys[pygame.K_LSHIFT] or keys[pygame.K_RSHIFT] else 1.0)
        v = key_velocity(keys[pygame.K_UP] or keys[pygame.K_w],
                         keys[pygame.K_DOWN] or keys[pygame.K_s],
                         keys[pygame.K_LEFT] or keys[pygame.K_a],
                         keys[pygame.K_RIGHT] or keys[pygame.K_d], speed)
        if pygame.mouse.get_pressed()[0]:
            inner = self.env.unwrapped
            snap = inner.render_frame().snapshot
            centre = snap.pose[:2] if inner.config.render.follow_robot else np.zeros(2)
            target = pixel_to_world(*pygame.mouse.get_pos(), centre, inner.config.render)
            v = toward(snap.person_position, target, speed, inner.controller_config.dt)
        return v

    def tick(self, pygame: Any) -> None:
        """One control step: steer the person, run the controller, render."""
        inner = self.env.unwrapped
        dt = inner.controller_config.dt
        snap = inner.render_frame().snapshot
        v = self.velocity(pygame)
        here, _ = self.hand.state(self.t)
        if blocked(snap.static, here + v * dt, float(snap.person_radius)):
            v = np.zeros(2)
        self.hand.steer(self.t, v)
        action, self.state = self.policy.predict(self.obs, state=self.state,
                                                 episode_start=np.array([self.start]),
                                                 deterministic=True)
        self.start = False
        self.obs, _, terminated, truncated, info = self.env.step(action)
        self.t += dt
        if terminated or truncated:
            m = info.get("episode_metrics", {})
            print(f"episode over after {m.get('episode_length_s', float('nan')):.1f} s: "
                  f"collisions {m.get('collisions', 0):.0f}, tracking error "
                  f"{m.get('tracking_error_m', float('nan')):.2f} m; restarting")
            self.reset()

    def handle_events(self, pygame: Any) -> bool:
        """Process window events; False when the user quits."""
        for event in pygame.event.get():
            if event.type == pygame.QUIT:
                return False
            if event.type == pygame.KEYDOWN:
                if event.key in (pygame.K_ESCAPE, pygame.K_q):
                    return False
                if event.key == pygame.K_SPACE:
                    self.paused = not self.paused
                if event.key == pygame.K_r:
                    self.reset()
        return True

    def close(self) -> None:
        self.env.close()


def play(args: argparse.Namespace) -> int:
    """The interactive loop; returns the exit code."""
    import pygame

    session = Session(args)
    print(f"{PROG}: {session.controller.label} follows you in {session.scenario.name}; "
          "arrows/WASD or hold the left mouse button to walk, Space pause, R restart, Esc quit")
    steps = 0
    try:
        while session.handle_events(pygame):
            if session.paused:
                pygame.time.wait(50)
                continue
            session.tick(pygame)
            steps += 1
            if args.max_steps and steps >= args.max_steps:
                break
    finally:
        session.close()
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """``follow-play`` entry point; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as stop:
        return int(stop.code or 0)
    problem = display_problem()
    if problem is not None:
        print(f"{PROG}: skipped: {problem}; run it on a desktop, or set SDL_VIDEODRIVER=dummy "
              "to run without a window")
        return EXIT_OK
    try:
        return play(args)
    except ConfigError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        return EXIT_OK
    except Exception as err:
        print(f"{PROG}: error: {type(err).__name__}: {err}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    raise SystemExit(main())
