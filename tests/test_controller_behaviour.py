"""What the controller's own additions to the patent do, against hand-computed numbers.

docs/design.md §6.1 lists the choices the patent leaves open; four of them act inside
``PatentController`` and are checked here tick by tick with the default gains of §5.2 and the
default curves of ``configs/curves/default.yaml`` (``d0 = 0.8 m``, ``k_x = -0.1``, ``k_y``
piecewise linear through (0.3, 2.0) and (0.6, 0.5), ``k_rz = 0.3 ((d0 - d) / d0)^2.5``, the
taper equal to 1 for ``d <= d0 - 0.2 m``):

* ``avoidance.person_gate``: the followed person's own range points are not an obstacle;
* ``motion.heading_gate``: a differential base turns toward its set-point before driving;
* the Rz set-point of a differential base is saturated at ``+-pi``, never wrapped;
* the position loops while following is stopped (``stop()`` / ``start()``).

The readings come from an ideal camera and lidar (``conftest.controller_readings``); the
robot stands at the origin, so its position loops see the set-points themselves (§3.2).
``test_controller_batch.py`` has the coarser checks of the same rules (signs, flags); this
file pins the numbers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import controller_readings

from follow_env.controller import GainCurves, PatentController, default_curves
from follow_env.controller.config import ControllerConfig
from follow_env.controller.presets import preset

DT = 0.05
"""Control period of every preset [s] (20 Hz)."""

NO_ACCEL_LIMIT = {"a_max": [1000.0, 1000.0, 1000.0]}
"""A twist limiter that lets the position loops' output through in one tick (a_max dt = 50)."""

DOF2 = {"omni_fixed_head": "f_y", "diff_yaw_head": "f_rz"}
"""The second avoidance DOF of each base (docs/design.md §4.3)."""


# ------------------------------------------------------------------------ person gate
@pytest.mark.parametrize("name", sorted(DOF2))
def test_person_at_Ds_is_not_an_obstacle(name: str) -> None:
    """The person stands at ``Ds = 1 m`` dead ahead and the lidar sees her front 0.2 m before
    her centre, at (0.8, 0): 0.2 m <= person_gate = 0.5 m, so the point is hers and nothing is
    left to avoid: ``d = inf``, ``p2 = 0``, and at exactly ``Ds`` there is nothing to follow
    either, so the robot stands still."""
    cfg = preset(name)
    cmd = PatentController(cfg).step(controller_readings(cfg, (1.0, 0.0),
                                                         lidar_points=[(0.8, 0.0)]))
    assert cmd.d == math.inf and not cmd.avoiding
    np.testing.assert_array_equal(cmd.p2, [0.0, 0.0])
    np.testing.assert_allclose(cmd.p1, [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(cmd.body_velocity, [0.0, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("name", sorted(DOF2))
def test_without_the_gate_the_robot_avoids_the_person_it_follows(name: str) -> None:
    """The same readings with ``person_gate = 0``: the person's front is an obstacle at
    ``d = 0.8 - 0.25 = 0.55 m``, ``theta = pi`` (dead ahead), inside ``d0``:
    ``f_x = k_x (d0 - |d cos theta|) = -0.1 (0.8 - 0.55) = -0.025 m`` pulls the set-point back;
    ``f_y = k_y d sin(pi)`` and ``f_rz = k_rz sin(pi) / d`` are 0 (no lateral push for a point
    dead ahead, §4.4)."""
    cfg = preset(name, {"avoidance": {"person_gate": 0.0}})
    cmd = PatentController(cfg).step(controller_readings(cfg, (1.0, 0.0),
                                                         lidar_points=[(0.8, 0.0)]))
    assert cmd.d == pytest.approx(0.55) and cmd.theta == pytest.approx(math.pi)
    assert cmd.avoiding
    np.testing.assert_allclose(cmd.p2, [-0.025, 0.0], atol=1e-12)


@pytest.mark.parametrize(("name", "second"), [("omni_fixed_head", 1.75 * 0.35),
                                              ("diff_yaw_head", 0.3 * 0.5625**2.5 / 0.35)])
def test_the_gate_keeps_an_obstacle_beside_the_person(name: str, second: float) -> None:
    """A pillar return at (0, -0.6) on the robot's right is 1.17 m from the person at (1, 0),
    outside the 0.5 m gate, so it stays an obstacle while her own return at (0.8, 0) is
    dropped: ``d = 0.6 - 0.25 = 0.35 m``, ``theta = +pi/2`` (``r`` points left);
    ``f_x = -0.1 (0.8 - 0) = -0.08 m``; omni ``f_y = k_y(0.35) d = (2.0 - 1.5 * 0.05 / 0.3)
    0.35 = 1.75 * 0.35 = 0.6125 m``; differential ``f_rz = k_rz(0.35) / d =
    0.3 (0.45 / 0.8)^2.5 / 0.35 = 0.2034 rad``."""
    cfg = preset(name)
    cmd = PatentController(cfg).step(controller_readings(
        cfg, (1.0, 0.0), lidar_points=[(0.8, 0.0), (0.0, -0.6)]))
    assert cmd.d == pytest.approx(0.35) and cmd.theta == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(cmd.p2, [-0.08, second], rtol=1e-12)


# ----------------------------------------------------------------------- heading gate
def _diff(overrides: dict | None = None, motion: dict | None = None) -> ControllerConfig:
    """``diff_fixed_head`` without the acceleration limit (and with ``motion`` overrides)."""
    return preset("diff_fixed_head", {**(overrides or {}),
                                      "motion": {**NO_ACCEL_LIMIT, **(motion or {})}})


@pytest.mark.parametrize(("gate", "vx"), [(True, 1.2025 * 0.5), (False, 1.2025)])
def test_heading_gate_scales_forward_speed_by_cos_of_the_heading_error(gate: bool,
                                                                       vx: float) -> None:
    """Person 2 m away at a bearing of 60 degrees: ``p1 = (2 - Ds, pi/3) = (1 m, pi/3)``.
    First tick of ``pid_x`` on ``e = 1``: ``P = 1.2``, ``I = ki e dt = 0.05 * 0.05 = 0.0025``,
    no D, ``u = 1.2025 m/s``; the gate scales it by ``cos(pi/3) = 0.5`` to 0.60125 m/s, without
    the gate it goes out as is. The turn is the same either way:
    ``wz = min(2.5 * pi/3, out_limit 2.0) = 2 rad/s``."""
    cfg = _diff(motion={"heading_gate": gate})
    cmd = PatentController(cfg, GainCurves.zeros()).step(
        controller_readings(cfg, (2.0 * math.cos(math.pi / 3), 2.0 * math.sin(math.pi / 3))))
    np.testing.assert_allclose(cmd.p1, [1.0, math.pi / 3], rtol=1e-12)
    np.testing.assert_allclose(cmd.body_velocity, [vx, 0.0, 2.0], rtol=1e-12)


@pytest.mark.parametrize("gate", [True, False])
def test_heading_gate_never_holds_back_a_reverse(gate: bool) -> None:
    """With ``stop_inside_Ds: false`` a person 0.6 m away at 120 degrees (behind-left) gives
    ``p1 = (0.6 - 1, 2 pi / 3) = (-0.4 m, 2.094 rad)``: ``pid_x`` backs off with
    ``1.2 (-0.4) + 0.05 (-0.4) 0.05 = -0.481 m/s``. The gate acts on forward speeds only;
    applied here ``cos(2 pi / 3) < 0`` would have zeroed it."""
    cfg = _diff({"follow": {"stop_inside_Ds": False}}, {"heading_gate": gate})
    bearing = 2.0 * math.pi / 3.0
    cmd = PatentController(cfg, GainCurves.zeros()).step(
        controller_readings(cfg, (0.6 * math.cos(bearing), 0.6 * math.sin(bearing))))
    assert cmd.following
    np.testing.assert_allclose(cmd.p1, [-0.4, bearing], rtol=1e-12)
    np.testing.assert_allclose(cmd.body_velocity, [-0.481, 0.0, 2.0], rtol=1e-12)


# ------------------------------------------------------------ Rz set-point saturation
RZ_UNIT_GAIN = {"pid_rz": {"kp": 1.0, "ki": 0.0, "kd": 0.0, "out_limit": 100.0},
                "v_max": [1.5, 1.0, 100.0]}
"""``wz = e_rz`` exactly: a P-only Rz loop of gain 1 with no output, speed or acceleration
limit in reach."""

F_RZ = 0.625**2.5
"""The default ``f_rz`` of a pillar return 0.55 m to one side: ``d = 0.3 m``,
``|sin theta| = 1``, ``k_rz(0.3) / d = 0.3 (0.5 / 0.8)^2.5 / 0.3 = 0.3088 rad``."""


@pytest.mark.parametrize("side", [1.0, -1.0], ids=["left", "right"])
def test_rz_setpoint_just_past_pi_is_saturated_not_wrapped(side: float) -> None:
    """The person 3 m away behind-left at ``pi - 0.1`` (mirrored: behind-right), a pillar
    return 0.55 m to the other side pushing the same way: ``p12_rz = pi - 0.1 + 0.3088 =
    pi + 0.2088``. The loop turns on ``clip(p12_rz, -pi, pi) = pi``: ``wz = +pi`` (the way both
    the person and the offset ask for); wrapping would have given ``-pi + 0.2088`` and turned
    the base the other way. ``Command.p12`` keeps the unsaturated sum; with a heading error of
    pi the heading gate (``cos pi = -1``) holds the forward speed at 0."""
    cfg = _diff(motion=RZ_UNIT_GAIN)
    bearing = side * (math.pi - 0.1)
    cmd = PatentController(cfg, default_curves()).step(controller_readings(
        cfg, (3.0 * math.cos(bearing), 3.0 * math.sin(bearing)),
        lidar_points=[(0.0, -side * 0.55)]))
    np.testing.assert_allclose(cmd.p2, [-0.08, side * F_RZ], rtol=1e-12)
    assert cmd.p12[1] == pytest.approx(side * (math.pi - 0.1 + F_RZ), rel=1e-12)
    np.testing.assert_allclose(cmd.body_velocity, [0.0, 0.0, side * math.pi], rtol=1e-12)


def test_rz_setpoint_just_inside_pi_passes_unchanged() -> None:
    """The same pillar with the person at ``pi - 0.5``: ``p12_rz = pi - 0.5 + 0.3088 =
    pi - 0.1912`` is inside ``[-pi, pi]`` and reaches the loop as is: ``wz = pi - 0.1912``."""
    cfg = _diff(motion=RZ_UNIT_GAIN)
    bearing = math.pi - 0.5
    cmd = PatentController(cfg, default_curves()).step(controller_readings(
        cfg, (3.0 * math.cos(bearing), 3.0 * math.sin(bearing)), lidar_points=[(0.0, -0.55)]))
    assert cmd.body_velocity[2] == pytest.approx(math.pi - 0.5 + F_RZ, rel=1e-12)


# ------------------------------------------------------------- loops while stopped
PERSON = (1.5, 0.2)
"""The followed person, robot frame [m]: ``p1 = (hypot(1.5, 0.2) - 1, atan2(0.2, 1.5))``."""


def _first_tick_twist() -> np.ndarray:
    """The twist of a loop starting from rest on ``p1`` of :data:`PERSON` (diff base, no
    acceleration limit): ``vx = (1.2 e + 0.05 e 0.05) cos(e_rz)`` (P, one tick of I, no D,
    the heading gate), ``wz = 2.5 e_rz`` (``pid_rz`` has ``ki = 0``; below its 2 rad/s)."""
    e = math.hypot(*PERSON) - 1.0
    e_rz = math.atan2(PERSON[1], PERSON[0])
    return np.array([(1.2 * e + 0.05 * e * DT) * math.cos(e_rz), 0.0, 2.5 * e_rz])


def _follow_then_stop(cfg: ControllerConfig) -> PatentController:
    """Five ticks of following :data:`PERSON`, then ``stop()``."""
    ctrl = PatentController(cfg, GainCurves.zeros())
    for k in range(5):
        assert ctrl.step(controller_readings(cfg, PERSON, t=DT * k)).following
    assert ctrl.pid_x.integral > 0.0
    ctrl.stop()
    return ctrl


def test_first_tick_is_the_loop_from_rest() -> None:
    """The reference for the start test below: a new controller's first command."""
    cfg = _diff()
    cmd = PatentController(cfg, GainCurves.zeros()).step(controller_readings(cfg, PERSON))
    np.testing.assert_allclose(cmd.body_velocity, _first_tick_twist(), rtol=1e-12)


def test_stopped_loops_are_at_rest_and_command_nothing() -> None:
    """After ``stop()`` every tick has ``p1 = 0`` and all three loops cleared (integral,
    derivative filter), so with no obstacle the twist and the wheel set-points are exactly 0,
    tick after tick: nothing creeps the base on while the person is still in view."""
    cfg = _diff()
    ctrl = _follow_then_stop(cfg)
    for k in range(5, 8):
        cmd = ctrl.step(controller_readings(cfg, PERSON, t=DT * k))
        assert not cmd.following and cmd.person_visible
        np.testing.assert_array_equal(cmd.p1, [0.0, 0.0])
        np.testing.assert_array_equal(cmd.body_velocity, [0.0, 0.0, 0.0])
        np.testing.assert_array_equal(cmd.wheel_speeds, [0.0, 0.0])
        for pid in (ctrl.pid_x, ctrl.pid_y, ctrl.pid_rz):
            assert pid.integral == 0.0 and pid.derivative == 0.0


def test_stopping_decelerates_at_a_max() -> None:
    """With the default limiter (``a_max = (1.5, 1.5, 5.0)``) the twist falls to 0 by
    ``a_max dt = (0.075 m/s, 0.075 m/s, 0.25 rad/s)`` per tick after ``stop()``, then stays."""
    cfg = preset("diff_fixed_head")
    ctrl = _follow_then_stop(cfg)
    last = ctrl.last_command.body_velocity.copy()
    assert last[0] > 0.075 and last[2] > 0.25
    step = np.array([1.5, 1.5, 5.0]) * DT
    for k in range(1, 12):
        cmd = ctrl.step(controller_readings(cfg, PERSON, t=DT * (4 + k)))
        np.testing.assert_allclose(cmd.body_velocity, np.maximum(last - k * step, 0.0),
                                   rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(cmd.body_velocity, [0.0, 0.0, 0.0])


def test_after_start_the_loops_begin_from_rest() -> None:
    """The first tick after ``start()`` is the loop from rest of
    :func:`test_first_tick_is_the_loop_from_rest`: no integral left from before the stop and
    no derivative of the jump from the stopped set-point 0 to ``e``."""
    cfg = _diff()
    ctrl = _follow_then_stop(cfg)
    ctrl.step(controller_readings(cfg, PERSON, t=5 * DT))
    ctrl.start()
    cmd = ctrl.step(controller_readings(cfg, PERSON, t=6 * DT))
    assert cmd.following
    np.testing.assert_allclose(cmd.body_velocity, _first_tick_twist(), rtol=1e-12)
