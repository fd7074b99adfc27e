"""PatentController composition and its configuration (docs/design.md §5), one robot and batches
(``docs/batching.md``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import controller_readings

from follow_env.controller import ConfigError, GainCurves, PatentController, default_curves
from follow_env.controller.config import ControllerConfig
from follow_env.controller.presets import PRESETS, preset
from follow_env.controller.readings import Readings

REPO = Path(__file__).resolve().parents[1]


def observe(cfg: ControllerConfig, person_xy, t: float = 0.0, lidar_point=None,
            head=(0.0, 0.0)) -> Readings:
    """An observation with the person at ``person_xy`` (robot frame) and one lidar return
    (``conftest.controller_readings`` with at most one point)."""
    points = () if lidar_point is None else [lidar_point]
    return controller_readings(cfg, person_xy, t, lidar_points=points, head=head)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_config_files_equal_the_presets(name):
    """configs/controller/<name>.yaml is the full preset (users edit copies of it)."""
    assert ControllerConfig.from_yaml(REPO / "configs/controller" / f"{name}.yaml") == preset(name)


def test_dofs_per_configuration():
    """[0074]-[0075] 2-D: omni (X, Y), differential (X, Rz); [0083] 1-D: Y or Rz."""
    assert preset("omni_fixed_head").dofs == "xy"
    assert preset("diff_yaw_head").dofs == "xrz"
    assert preset("omni_fixed_head", {"avoidance": {"mode": "1d"}}).dofs == "y"
    assert preset("diff_fixed_head", {"avoidance": {"mode": "1d"}}).dofs == "rz"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"follow": {"Ds": 0.0}}, r"follow\.Ds"),
        ({"follow": {"Ds": -1.0}}, r"follow\.Ds"),
        ({"robot": {"base": {"kind": "tracked"}}}, r"robot\.base\.kind.*'differential'"),
        ({"robot": {"head": {"dof": 3}}}, r"robot\.head\.dof"),
        ({"motion": {"v_max": [1.0, -1.0, 1.0]}}, r"motion\.v_max\[1\]"),
        ({"avoidance": {"form": "khatib"}}, r"avoidance\.form.*'directional'"),
        ({"avoidance": {"sensors": ["sonar"]}}, r"avoidance\.sensors\[0\].*'lidar'"),
        ({"motion": {"pid_x": {"kp": "fast"}}}, r"motion\.pid_x\.kp: expected a number"),
        ({"wheels": 4}, r"unknown key 'wheels'"),
        ({"control_rate": 0.0}, r"control_rate"),
    ],
)
def test_bad_config_names_the_field(override, message):
    with pytest.raises(ConfigError, match=message):
        preset("diff_yaw_head", override)


def test_unknown_preset_lists_the_choices():
    with pytest.raises(ConfigError, match=r"preset.*'diff_yaw_head'"):
        preset("tank")


def test_step_exposes_every_intermediate():
    """[0089] p12 = p1 + p2, with d and theta of the nearest obstacle, all in the Command."""
    cfg = preset("diff_yaw_head")
    ctrl = PatentController(cfg, default_curves())
    # person 3 m ahead, obstacle point 0.55 m ahead -> d = 0.55 - 0.25 = 0.3, theta = pi
    cmd = ctrl.step(observe(cfg, (3.0, 0.0), lidar_point=(0.55, 0.0)))
    assert cmd.d == pytest.approx(0.3)
    assert abs(cmd.theta) == pytest.approx(math.pi)
    assert cmd.avoiding
    np.testing.assert_allclose(cmd.p12, cmd.p1 + cmd.p2)
    # p1 (diff): (sqrt(X^2 + Y^2) - Ds, atan2(Y, X)) = (3 - 1, 0) [0063]
    np.testing.assert_allclose(cmd.p1, [2.0, 0.0], atol=1e-9)
    # f_x = k_x(0.3) (d0 - |d cos θ|) = -0.1 * 1 (taper 1 at 0.3) * (0.8 - 0.3) = -0.05
    assert cmd.p2[0] == pytest.approx(-0.05)
    assert cmd.wheel_speeds.shape == (2,)


def test_inside_Ds_the_robot_does_not_follow():
    """[0063] below the safety distance the robot does not follow."""
    cfg = preset("omni_fixed_head")
    ctrl = PatentController(cfg, GainCurves.zeros())
    cmd = ctrl.step(observe(cfg, (0.8, 0.0)))
    assert not cmd.following
    np.testing.assert_allclose(cmd.p1, [0.0, 0.0])
    np.testing.assert_allclose(cmd.body_velocity[:2], [0.0, 0.0], atol=1e-12)


def test_one_d_mode_leaves_x_untouched():
    """[0083]: 1-D avoidance adjusts only Rz (differential), not X."""
    cfg = preset("diff_fixed_head", {"avoidance": {"mode": "1d"}})
    ctrl = PatentController(cfg, default_curves())
    # obstacle on the right at 0.55 m -> d = 0.3, r points left, theta = +pi/2
    cmd = ctrl.step(observe(cfg, (3.0, 0.0), lidar_point=(0.0, -0.55)))
    assert cmd.p2[0] == 0.0
    # f_rz = k_rz(0.3) / d = 0.3 * (0.5 / 0.8) ** 2.5 / 0.3 = 0.30882 (power a=0.3, b=2.5)
    assert cmd.p2[1] == pytest.approx(0.3 * (0.5 / 0.8) ** 2.5 / 0.3)


def test_follow_only_has_zero_offset():
    cfg = preset("diff_yaw_head", {"avoidance": {"enabled": False}})
    cmd = PatentController(cfg).step(observe(cfg, (3.0, 0.0), lidar_point=(0.4, 0.0)))
    assert not cmd.p2.any()


def test_head_turns_toward_the_person():
    """[0108]: the yaw head keeps facing the person; a fixed head stays at 0."""
    cfg = preset("diff_yaw_head")
    cmd = PatentController(cfg).step(observe(cfg, (2.0, 2.0)))
    assert cmd.head_targets[0] > 0.0  # person on the left -> yaw left
    fixed = preset("diff_fixed_head")
    assert PatentController(fixed).step(observe(fixed, (2.0, 2.0))).head_targets[0] == 0.0


def test_pitch_head_tracks_the_person_height():
    """[0113]: pitch follows the person's height (torso above the camera -> look up)."""
    cfg = preset("diff_yaw_pitch_head")
    ctrl = PatentController(cfg)
    obs = observe(cfg, (2.0, 0.0))
    # torso at z = 1.0 m as built by observe(); head pivot at 1.1 m -> look down (negative)
    assert ctrl.step(obs).head_targets[1] < 0.0


def test_from_yaml_with_curve_file():
    ctrl = PatentController.from_yaml(REPO / "configs/controller/omni_fixed_head.yaml",
                                      REPO / "configs/curves/default.yaml")
    assert ctrl.dofs == "xy"
    assert ctrl.curves == default_curves()


# --------------------------------------------------------------- perceive + act
def _commands_equal(a, b) -> None:
    for name in ("wheel_speeds", "body_velocity", "head_targets", "p1", "p2", "p12", "pose"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("d", "theta", "avoiding", "person_visible", "following"):
        x, y = getattr(a, name), getattr(b, name)
        assert x == y or (x != x and y != y), name


def _ticks(cfg, n: int = 12):
    """A short run: the person ahead at 3 m, an obstacle inside d0, one camera miss."""
    out = []
    for k in range(n):
        person = None if k == 5 else (3.0, 0.2 * math.sin(k))
        out.append(observe(cfg, person, t=0.05 * k, lidar_point=(0.55, -0.2 + 0.02 * k)))
    return out


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_perceive_then_act_is_step(name):
    cfg = preset(name)
    stepped, split = PatentController(cfg), PatentController(cfg)
    for obs in _ticks(cfg):
        expected = stepped.step(obs)
        perception = split.perceive(obs)
        got = split.act(perception)
        _commands_equal(got, expected)
        assert split.last_command is got
        assert split.last_obstacle is perception.obstacle


def test_perception_fields():
    from follow_env.controller import Perception
    cfg = preset("diff_yaw_head")
    ctrl = PatentController(cfg)
    obs = observe(cfg, (3.0, 0.5), t=0.0, lidar_point=(0.6, 0.0))
    p = ctrl.perceive(obs)
    assert isinstance(p, Perception) and ctrl.last_perception is p
    assert p.t == 0.0 and p.dt == cfg.dt and p.observation is obs
    assert p.points.shape == (1, 2) and p.points_d[0] == pytest.approx(0.35)
    assert p.pose.shape == (3,) and p.twist.shape == (3,)
    np.testing.assert_allclose(p.person_fix, [3.0, 0.5], atol=1e-9)  # camera -> robot frame
    np.testing.assert_allclose(p.person, [3.0, 0.5], atol=1e-9)  # first fix: no smoothing
    assert p.person_visible and p.person_z == pytest.approx(1.0)
    assert p.obstacle.d == pytest.approx(0.35) and p.obstacle == ctrl.last_obstacle
    assert (p.head_yaw, p.head_pitch) == (0.0, 0.0)
    # a camera miss: no fix this tick, the estimate is held
    q = ctrl.perceive(observe(cfg, None, t=0.05))
    assert np.isnan(q.person_fix).all() and q.person_visible and q.dt == pytest.approx(0.05)
    assert np.isfinite(q.person).all()
    with pytest.raises(AttributeError):
        q.t = 1.0  # frozen


def test_act_uses_the_curves_set_after_perceive():
    """The env's order: perceive, set_curves(new action), act -> the new curves' field."""
    cfg = preset("diff_yaw_head")
    template = default_curves()
    new = template.from_vector([0.9, 0.8, -0.5], ("k_x", "k_rz"))
    obs = observe(cfg, (3.0, 0.0), lidar_point=(0.5, -0.3))
    ctrl = PatentController(cfg, template)
    perception = ctrl.perceive(obs)
    ctrl.set_curves(new)
    got = ctrl.act(perception)
    _commands_equal(got, PatentController(cfg, new).step(obs))
    old = PatentController(cfg, template).step(obs)
    assert got.avoiding and not np.array_equal(got.p2, old.p2)


def test_act_without_perception_is_a_clear_error():
    cfg = preset("omni_fixed_head")
    ctrl = PatentController(cfg)
    with pytest.raises(RuntimeError, match=r"perceive\(obs\) first"):
        ctrl.act()
    ctrl.step(observe(cfg, (2.0, 0.0)))
    ctrl.act()  # on the last perception
    ctrl.reset()
    with pytest.raises(RuntimeError, match="no perception"):
        ctrl.act()


def test_act_defaults_to_the_last_perception():
    cfg = preset("omni_fixed_head")
    a, b = PatentController(cfg), PatentController(cfg)
    for obs in _ticks(cfg, 6):
        a.perceive(obs)
        _commands_equal(a.act(), b.step(obs))


def test_avoidance_offset_stays_overridable():
    """A subclass's avoidance law (follow_env.baselines puts Khatib's) gets the perception's
    readings, the detection and the person estimate, and its p2 is synthesised; any
    array-like is accepted as before."""
    seen = []

    class Fixed(PatentController):
        def avoidance_offset(self, obs, reading, person):
            seen.append((obs, reading, person))
            return [0.25, -0.5]

    cfg = preset("omni_fixed_head")
    ctrl = Fixed(cfg)
    obs = observe(cfg, (3.0, 0.0), lidar_point=(0.6, 0.1))
    cmd = ctrl.step(obs)
    (got_obs, reading, person), = seen
    assert got_obs is obs and reading is ctrl.last_obstacle
    np.testing.assert_allclose(person, ctrl.last_perception.person)
    np.testing.assert_allclose(cmd.p12, cmd.p1 + np.array([0.25, -0.5]))

    class Wrong(PatentController):
        def avoidance_offset(self, obs, reading, person):
            return np.zeros(3)

    with pytest.raises(ValueError, match="same DOFs"):
        Wrong(cfg).step(obs)
