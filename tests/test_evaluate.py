"""follow-eval: the baselines (Khatib APF, curve controllers), statistics, tables, files, plots,
videos and follow-play.

docs/design.md §7 (metrics); the evaluation (follow-only, default curves, Khatib baseline, tuned
curves, PPO on one split with identical seeds). The patent's field (CN 113485362 A [0072]-[0086])
is compared against Khatib's (IJRR 1986); its hand-set curves replace the trial and error of
[0082].
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from follow_env.baselines import (
    APFController,
    CurvesController,
    make_controller,
    make_controllers,
    split_list,
    split_spec,
)
from follow_env.config import ConfigError
from follow_env.controller.apf import (
    KhatibConfig,
    heading_offset,
    khatib_offset,
    repulsive_force,
    repulsive_magnitude,
    repulsive_potential,
)
from follow_env.controller.curves import GainCurves, default_curves
from follow_env.evaluation import (
    EpisodeSpec,
    env_seed,
    mean_interval,
    summarize,
    t_quantile,
    wilson_interval,
)
from tuning import evaluate as ev
from tuning import play, plots

SHORT_SCENARIO = """\
version: 1
name: short_hall
duration: 4.0
robot: {pose: [0.0, 0.0, 0.0]}
person: {waypoints: [[1.8, 0.0], [6.0, 0.0]], speed: 1.0, height: 1.6}
obstacles:
  - {type: circle, center: [3.0, 0.9], radius: 0.3}
  - {type: wall, start: [0.0, -1.2], end: [7.0, -1.2], thickness: 0.1}
"""


@pytest.fixture
def short_scenario(tmp_path):
    path = tmp_path / "short_hall.yaml"
    path.write_text(SHORT_SCENARIO)
    return str(path)


# ------------------------------------------------------------------ Khatib APF
def test_khatib_repulsive_force_by_hand():
    """Khatib 1986: |F| = eta (1/d - 1/rho0) / d^2 along r (obstacle -> robot)."""
    cfg = KhatibConfig(eta=0.02, rho0=0.8)
    # d = 0.4: 0.02 * (1/0.4 - 1/0.8) / 0.4^2 = 0.02 * 1.25 / 0.16 = 0.15625 m
    assert repulsive_magnitude(0.4, 0.02, 0.8) == pytest.approx(0.15625)
    # obstacle dead ahead: r points backwards (theta = pi) -> F = (-0.15625, 0)
    np.testing.assert_allclose(repulsive_force(0.4, math.pi, cfg), [-0.15625, 0.0], atol=1e-12)
    # U = 1/2 * 0.02 * 1.25^2 = 0.015625
    assert repulsive_potential(0.4, 0.02, 0.8) == pytest.approx(0.015625)
    # outside the influence distance, or no obstacle: nothing
    assert not repulsive_force(0.8, 0.0, cfg).any()
    assert not repulsive_force(math.inf, math.nan, cfg).any()
    assert not repulsive_force(math.nan, 0.3, cfg).any()


def test_khatib_clamps_near_contact():
    """d below d_min is clamped, and |F| to max_offset."""
    cfg = KhatibConfig(eta=0.02, rho0=0.8, d_min=0.05, max_offset=1.5)
    # d -> 0.05: 0.02 * (20 - 1.25) / 0.0025 = 150 m, clamped to 1.5 m
    np.testing.assert_allclose(repulsive_force(0.001, 0.0, cfg), [1.5, 0.0])


def test_khatib_offset_in_each_dof_set():
    """Mapping into the base DOFs (patent [0074]-[0075] layout of p2)."""
    cfg = KhatibConfig(eta=0.02, rho0=0.8)
    person = np.array([2.0, 0.0])
    # obstacle on the right: r points left, theta = +pi/2, F = (0, 0.15625)
    np.testing.assert_allclose(khatib_offset(0.4, math.pi / 2, person, cfg, "xy", 1.0),
                               [0.0, 0.15625], atol=1e-12)
    # differential: turn toward g + F = (2, 0.15625): dRz = atan(0.15625 / 2) = 0.077967 rad
    p2 = khatib_offset(0.4, math.pi / 2, person, cfg, "xrz", 1.0)
    np.testing.assert_allclose(p2, [0.0, math.atan(0.078125)], atol=1e-12)
    assert p2[1] == pytest.approx(0.077967, abs=1e-6)
    # 1-D: X untouched
    np.testing.assert_allclose(khatib_offset(0.4, math.pi / 2, person, cfg, "y", 1.0),
                               [0.0, 0.15625], atol=1e-12)
    np.testing.assert_allclose(khatib_offset(0.4, math.pi / 2, person, cfg, "rz", 1.0),
                               [0.0, math.atan(0.078125)], atol=1e-12)
    # the classic local minimum: obstacle straight between robot and person -> no turn
    np.testing.assert_allclose(khatib_offset(0.4, math.pi, person, cfg, "xrz", 1.0),
                               [-0.15625, 0.0], atol=1e-12)
    # no person: the goal is Ds straight ahead; Ds = 1: dRz = atan(0.15625 / 1)
    assert khatib_offset(0.4, math.pi / 2, None, cfg, "rz", 1.0)[1] == pytest.approx(
        math.atan(0.15625))
    with pytest.raises(ValueError, match="dofs"):
        khatib_offset(0.4, 0.0, person, cfg, "xyz", 1.0)


def test_khatib_config_names_bad_fields():
    with pytest.raises(ConfigError, match="eta"):
        KhatibConfig(eta=-1.0)
    with pytest.raises(ConfigError, match="d_min"):
        KhatibConfig(rho0=0.5, d_min=0.6)


@settings(max_examples=60, deadline=None)
@given(d=st.floats(0.06, 0.79), eta=st.floats(1e-3, 1.0))
def test_khatib_force_is_minus_the_potential_gradient(d, eta):
    """F = -dU/dd (central difference) for d inside (d_min, rho0)."""
    h = 1e-6
    grad = (repulsive_potential(d + h, eta, 0.8) - repulsive_potential(d - h, eta, 0.8)) / (2 * h)
    assert repulsive_magnitude(d, eta, 0.8) == pytest.approx(-grad, rel=1e-4)


@settings(max_examples=60, deadline=None)
@given(gx=st.floats(0.5, 5.0), gy=st.floats(-3.0, 3.0), fx=st.floats(-1.0, 1.0),
       fy=st.floats(-1.0, 1.0))
def test_heading_offset_turns_toward_the_total_field(gx, gy, fx, fy):
    """The new heading is the bearing of g + F, wrapped into (-pi, pi]."""
    goal, force = np.array([gx, gy]), np.array([fx, fy])
    delta = heading_offset(goal, force)
    assert -math.pi <= delta <= math.pi
    total = math.atan2(gy + fy, gx + fx)
    assert math.cos(math.atan2(gy, gx) + delta - total) == pytest.approx(1.0)


# ------------------------------------------------------------------ baselines
def test_controller_list_syntax():
    assert split_list("follow-only,default,apf") == ["follow-only", "default", "apf"]
    # gains stay with their apf; a LABEL=SPEC is a new controller
    assert split_list("apf:eta=0.05,rho0=1,default,t=curves:a.yaml") == [
        "apf:eta=0.05,rho0=1", "default", "t=curves:a.yaml"]
    assert split_spec("tuned=curves:runs/best_curves.yaml") == (
        "tuned", "curves", "runs/best_curves.yaml", {})
    assert split_spec("curves:runs/best_curves.yaml")[0] == "best_curves"
    assert split_spec("apf:eta=0.05,rho0=1") == (
        "apf:eta=0.05,rho0=1", "apf", None, {"eta": "0.05", "rho0": "1"})


def test_bad_controller_specs_name_the_problem(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown kind 'pid'; choose from \['apf'"):
        make_controller("pid")
    with pytest.raises(ConfigError, match="file not found"):
        make_controller(f"curves:{tmp_path / 'missing.yaml'}")
    with pytest.raises(ConfigError, match=r"apf\.gain: unknown gain"):
        make_controller("apf:gain=3")
    with pytest.raises(ConfigError, match=r"apf\.eta: expected a number"):
        make_controller("apf:eta=lots")
    with pytest.raises(ConfigError, match="takes no argument"):
        make_controller("default:x.yaml")
    with pytest.raises(ConfigError, match="used twice"):
        make_controllers("default,default")
    with pytest.raises(ConfigError, match="ppo: model not found"):
        make_controller(f"ppo:{tmp_path / 'no_run'}")


def test_curve_controllers_hold_their_curves_exactly(tmp_path):
    """follow-only = all k(d) = 0; default = the hand-set file; curves:PATH = that file."""
    path = tmp_path / "mine.yaml"
    curves = default_curves().from_params([0.3, 0.5, 2.0], ("k_x", "k_rz"))
    curves.to_yaml(path)
    for text, expected in (("follow-only", GainCurves.zeros(default_curves())),
                           ("default", default_curves()), (f"curves:{path}", curves)):
        ctrl = make_controller(text)
        assert isinstance(ctrl, CurvesController) and ctrl.curves() == expected
        env = ctrl.make_env(env_kwargs={"scenario": "open"})
        policy = ctrl.policy(env)
        env.reset(seed=0)
        action, _ = policy.predict(env.observation_space.sample())
        env.step(action)
        assert env.unwrapped.curves == expected, text
        env.close()


def test_apf_controller_replaces_module_1003():
    ctrl = make_controller("apf:eta=0.05,rho0=1.0")
    assert isinstance(ctrl, APFController) and ctrl.apf == KhatibConfig(eta=0.05, rho0=1.0)
    env = ctrl.make_env(env_kwargs={"scenario": "pillars"})
    inner = env.unwrapped
    avoidance = inner.controller_config.avoidance  # configuration, not a swapped object
    assert avoidance.law == "khatib" and avoidance.khatib == KhatibConfig(eta=0.05, rho0=1.0)
    assert inner.template.d0 == 1.0  # the renderer's d0 circle is rho0
    assert not inner.template.evaluate(np.linspace(0.0, 1.0, 11)).any()  # no patent field
    env.close()


def test_ppo_spec_reads_its_run_config_and_fails_in_one_line(tmp_path, capsys):
    """A follow-train run folder pins the env it was trained on."""
    run = tmp_path / "run"
    (run / "best").mkdir(parents=True)
    (run / "config.yaml").write_text("env_id: FollowEnv/DiffFixedHead-v0\n"
                                     "env_kwargs: {reward: {alive: 1.0}}\n")
    ctrl = make_controller(f"ppo:{run / 'best'}")
    assert ctrl.label == "ppo:run/best"
    assert ctrl.env_id() == "FollowEnv/DiffFixedHead-v0"
    assert ctrl.env_kwargs({"lost_timeout": 3.0}) == {"reward": {"alive": 1.0},
                                                      "lost_timeout": 3.0}
    code = ev.main(["--controllers", f"ppo:{run}", "--families", "open", "--episodes", "1",
                    "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "no model.zip" in err


# ----------------------------------------------------------------- statistics
def test_t_quantiles_and_wilson_interval_by_hand():
    # tables of Student's t (two-sided 95 %): 12.706 (1), 4.303 (2), 2.228 (10), 2.042 (30)
    for df, t in ((1, 12.706), (2, 4.303), (10, 2.228), (30, 2.042)):
        assert t_quantile(df) == pytest.approx(t, abs=1e-3)
    # all 20 succeed: Wilson low = n / (n + z^2) = 20 / (20 + 1.95996^2) = 0.83887
    low, high = wilson_interval(20, 20)
    assert low == pytest.approx(20 / (20 + 1.959964**2)) and high == 1.0
    # 10 of 20: centre 0.5, half-width z/(1+z^2/n) sqrt(0.25/20 + z^2/1600) = 0.2007
    low, high = wilson_interval(10, 20)
    assert (low + high) / 2 == pytest.approx(0.5) and high - 0.5 == pytest.approx(0.2007, 1e-3)
    # mean of (1, 2, 3): se = 1/sqrt(3); half-width = 4.303 / sqrt(3) = 2.484
    mean, se, _, hi = mean_interval(np.array([1.0, 2.0, 3.0]))
    assert (mean, se) == (2.0, pytest.approx(1 / math.sqrt(3)))
    assert hi - mean == pytest.approx(4.3027 / math.sqrt(3), rel=1e-4)


def test_summarize_has_intervals_for_every_metric():
    rows = [{"success": 1.0, "collisions": 0.0, "tracking_error_m": 0.3, "return": 1.0},
            {"success": 0.0, "collisions": 2.0, "tracking_error_m": 0.5, "return": -3.0}]
    s = summarize(rows)
    assert s["success_rate"] == 0.5 and s["collision_rate"] == 0.5
    for name in ("success_rate", "collision_rate", "tracking_error_m", "return"):
        assert s[f"{name}_ci_low"] <= s[name] <= s[f"{name}_ci_high"]
    assert s["success_rate_ci_low"] >= 0.0 and s["success_rate_ci_high"] <= 1.0
    assert env_seed(EpisodeSpec("open", 5, 0.5), 100) == 105


def test_cells_and_markdown_table():
    s = {"success_rate": 0.85, "success_rate_ci_low": 0.64, "success_rate_ci_high": 0.95,
         "tracking_error_m": 0.42, "tracking_error_m_ci_low": 0.37,
         "tracking_error_m_ci_high": 0.47}
    assert ev.cell(s, ev.COLUMNS[0]) == "0.85 (0.64-0.95)"
    assert ev.cell(s, ev.COLUMNS[2]) == "0.42 ±0.05"
    assert ev.cell({}, ev.COLUMNS[2]) == "n/a"
    text = ev.markdown_table(["a", "bb"], [["1", "2"], ["333", "4"]])
    assert text.splitlines() == ["| a   | bb |", "|-----|----|", "| 1   | 2  |", "| 333 | 4  |"]


# ----------------------------------------------------------------- evaluation
def test_evaluation_is_deterministic(short_scenario):
    """Same specs and seeds -> the same rows and the same printed table, run after run."""
    specs = ev.build_specs("test", [], [short_scenario], episodes=2)
    first = ev.evaluate(["default", "apf"], specs, seed=3)
    second = ev.evaluate(["default", "apf"], specs, seed=3)
    assert first.format() == second.format()
    assert first.rows == second.rows
    assert [r["env_seed"] for r in first.rows["apf"]] == [3, 4]


def test_an_episode_does_not_depend_on_the_episodes_before_it(short_scenario):
    """Each episode gets a fresh env: playing spec 1 after spec 0 or alone gives one row."""
    specs = ev.build_specs("test", [], [short_scenario], episodes=2)
    after = ev.evaluate(["default"], specs).rows["default"][1]
    alone = ev.evaluate(["default"], specs[1:]).rows["default"][0]
    assert after == alone


@pytest.mark.slow
def test_worker_processes_give_the_same_table(short_scenario):
    specs = ev.build_specs("test", ["open"], [short_scenario], episodes=1)
    one = ev.evaluate(["follow-only", "default"], specs, workers=1)
    two = ev.evaluate(["follow-only", "default"], specs, workers=2)
    assert one.format() == two.format()


def test_build_specs_rejects_bad_input(tmp_path):
    with pytest.raises(ConfigError, match="unknown family 'maze'"):
        ev.build_specs("test", ["maze"], [], 1)
    with pytest.raises(ConfigError, match="scenarios: file not found"):
        ev.build_specs("test", [], [str(tmp_path / "none.yaml")], 1)
    with pytest.raises(ConfigError, match="--episodes"):
        ev.build_specs("test", ["open"], [], 0)
    specs = ev.build_specs("test", ["open", "u_trap"], [], 2)
    assert [(s.family, s.seed) for s in specs] == [("open", 2), ("open", 5), ("u_trap", 2),
                                                   ("u_trap", 5)]
    assert ev.record_indices(specs, 1) == [0, 2]


def test_cli_writes_table_files_plot_and_gif(tmp_path, short_scenario, capsys):
    out = tmp_path / "eval"
    code = ev.main(["--controllers", "follow-only,default", "--scenarios", short_scenario,
                    "--episodes", "1", "--out", str(out), "--json", str(tmp_path / "r.json"),
                    "--video", "--no-progress"])
    printed = capsys.readouterr().out
    assert code == 0
    assert "### test · short_hall (1 episodes per controller)" in printed
    assert "| follow-only |" in printed and "success rate by scenario" in printed
    assert (out / "table.md").read_text() in printed
    data = json.loads((tmp_path / "r.json").read_text())
    overall = data["controllers"]["default"]["overall"]
    for key in ("success_rate", "collision_rate", "tracking_error_m", "min_clearance_m",
                "seen_fraction", "path_efficiency", "rms_jerk", "setpoint_jump",
                "oscillation_per_m", "tracking_error_m_ci_low", "success_rate_se"):
        assert key in overall
    assert set(data["controllers"]["default"]["per_scenario"]) == {"short_hall"}
    assert (out / "results.csv").read_text().startswith("controller,scenario,episodes,")
    assert len((out / "episodes.csv").read_text().splitlines()) == 3
    with Image.open(out / "plots" / "trajectories_short_hall_0.png") as img:
        img.verify()
    with Image.open(out / "plots" / "curves.png") as img:
        assert img.format == "PNG"
    with Image.open(out / "videos" / "default_short_hall_0.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames > 5


@pytest.mark.parametrize("argv, message", [
    (["--controllers", "pid"], "unknown kind 'pid'"),
    (["--controllers", "curves:/nonexistent/best.yaml"], "file not found"),
    (["--scenarios", "/nonexistent/s.yaml"], "scenarios: file not found"),
    (["--families", "maze"], "unknown family 'maze'"),
    (["--set", "preset=hexapod", "--families", "open"], "preset"),
    (["--split", "holdout"], "invalid choice"),
])
def test_cli_errors_are_one_line_and_non_zero(argv, message, tmp_path, capsys):
    code = ev.main([*argv, "--out", str(tmp_path / "o"), "--no-progress", "--episodes", "1"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err and err.startswith("follow-eval")


# ---------------------------------------------------------------------- plots
def test_gif_and_curve_plot_are_valid_images(tmp_path):
    frames = [np.full((24, 32, 3), 40 * k, dtype=np.uint8) for k in range(5)]
    path = plots.write_video(frames, tmp_path / "clip.gif", fps=10)
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.n_frames == 5 and gif.size == (32, 24)
    with pytest.raises(ConfigError, match="unknown format"):
        plots.write_video(frames, tmp_path / "clip.avi", fps=10)
    with pytest.raises(ConfigError, match="no frames"):
        plots.write_video([], tmp_path / "none.gif", fps=10)
    png = plots.plot_curves({"default": default_curves(),
                             "zero": GainCurves.zeros(default_curves())}, tmp_path / "k.png")
    with Image.open(png) as img:
        img.verify()


def test_outcome_names_the_failure():
    assert plots.outcome({"success": 1.0}) == "success"
    assert plots.outcome({"success": 0.0, "collisions": 1.0}) == "collision"
    assert plots.outcome({"success": 0.0, "collisions": 0.0, "sim_fault": "nan"}) == "fault"
    assert plots.outcome({"success": 0.0, "collisions": 0.0}) == "lost"


# ----------------------------------------------------------------------- play
def test_hand_trajectory_extrapolates_and_steers():
    walk = play.HandTrajectory((1.0, 2.0), t0=10.0)
    np.testing.assert_allclose(walk.state(12.0)[0], [1.0, 2.0])
    walk.steer(12.0, (0.5, 0.0))
    # 0.4 s at 0.5 m/s -> x = 1.2
    np.testing.assert_allclose(walk.state(12.4)[0], [1.2, 2.0])
    walk.steer(12.4, (0.0, -1.0))
    np.testing.assert_allclose(walk.state(12.5)[0], [1.2, 1.9])
    # diagonal keys: speed 1 split as 1/sqrt(2) per axis
    np.testing.assert_allclose(play.key_velocity(True, False, False, True, 1.0),
                               [math.sqrt(0.5), math.sqrt(0.5)])
    # toward a target 0.03 m away with dt 0.05: 0.6 m/s, no overshoot
    np.testing.assert_allclose(play.toward(np.zeros(2), np.array([0.03, 0.0]), 1.0, 0.05),
                               [0.6, 0.0])


def test_play_skips_cleanly_without_a_display(monkeypatch, capsys):
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(play.sys, "platform", "linux")
    assert play.main(["--controller", "default"]) == 0
    assert "skipped: no display" in capsys.readouterr().out


def test_play_moves_the_person_headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    pygame = pytest.importorskip("pygame")
    args = play.build_parser().parse_args(["--controller", "apf", "--scenario", "open"])
    session = play.Session(args)
    monkeypatch.setattr(session, "velocity", lambda _pg: np.array([1.0, 0.0]))
    start = session.env.unwrapped.render_frame().snapshot.person_position.copy()
    for _ in range(10):
        session.tick(pygame)
    moved = session.env.unwrapped.render_frame().snapshot.person_position - start
    session.close()
    # 10 steps of 0.05 s at 1 m/s along +x
    np.testing.assert_allclose(moved, [0.5, 0.0], atol=1e-6)
    assert os.environ["SDL_VIDEODRIVER"] == "dummy"


def test_play_steering_takes_effect_at_once(monkeypatch):
    """The hand trajectory is live: a turn of the keys moves the person the next step (the
    world reads it one period ahead only, not the scripted walk's look-ahead)."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    pygame = pytest.importorskip("pygame")
    session = play.Session(play.build_parser().parse_args(["--scenario", "open"]))
    velocity = {"v": np.array([1.0, 0.0])}
    monkeypatch.setattr(session, "velocity", lambda _pg: velocity["v"])
    for _ in range(4):
        session.tick(pygame)
    velocity["v"] = np.array([0.0, 1.0])
    before = session.env.unwrapped.render_frame().snapshot.person_position.copy()
    for _ in range(4):
        session.tick(pygame)
    moved = session.env.unwrapped.render_frame().snapshot.person_position - before
    session.close()
    np.testing.assert_allclose(moved, [0.0, 0.2], atol=1e-6)
