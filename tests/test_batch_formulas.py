"""Batched modules 1002-1004 and the gain curves (docs/batching.md): hand-computed values for
N robots, and row i of a batch equal (==, bit for bit) to robot i computed alone."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import any_curve
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.controller.curves import (
    Constant,
    Curve,
    CurveBatch,
    GainCurves,
    Monotone,
    Power,
    default_curves,
)
from follow_env.controller.obstacle import (
    NO_OBSTACLE,
    ObstacleReading,
    detect,
    detect_points,
    exclude_person,
    lidar_points,
    nearest_obstacle,
    ring_points,
    sector_minima,
    sensor_points,
)
from follow_env.controller.potential import (
    DOF_CURVES,
    DOFS,
    FORMS,
    f_rz,
    f_x,
    f_y,
    potential_field,
    potential_field_sum,
    side_sign,
)
from follow_env.controller.readings import LidarScan, RangeRing, Readings
from follow_env.controller.robot import OutlineConfig
from follow_env.controller.synthesis import synthesize

CIRCLE = OutlineConfig(shape="circle", radius=0.25)
RECT = OutlineConfig(shape="rectangle", length=0.6, width=0.4)  # half extents (0.3, 0.2)
NAN = math.nan


def _same(a: object, b: object) -> bool:
    """Equal bit for bit up to the sign of zero, ``nan`` equal to ``nan``."""
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)


def _same_reading(batch: ObstacleReading, i: int, single: ObstacleReading) -> bool:
    return (_same(batch.d[i], single.d) and _same(batch.theta[i], single.theta)
            and _same(batch.r[i], single.r) and _same(batch.point[i], single.point))


def _observation(n: int | None = None, **sensors: object) -> Readings:
    if n is None:
        return Readings(t=0.0, camera=None, wheel_speeds=np.zeros(2), imu_yaw=0.0, **sensors)
    return Readings(t=np.zeros(n), camera=None, wheel_speeds=np.zeros((n, 2)),
                       imu_yaw=np.zeros(n), **sensors)


# ------------------------------------------------------------------ CurveBatch by hand
def test_params_from_vectors_by_hand():
    """default_curves: k_x value in [-2, 2], k_rz a in [0, 2], b in [0.5, 4]; the full row is
    (k_x.value, k_y.values[0..2], k_rz.a, k_rz.b) and k_y keeps the template's (4, 2, 0.5).

    row 0, x = (0, -1, 1): k_x = -2 + 1 * 0.5 * 4 = 0; a = 0; b = 0.5 + 2 * 0.5 * 3.5 = 4.
    row 1, x = (2, 0, -3) clipped to (1, 0, -1): k_x = 2; a = 0 + 1 * 0.5 * 2 = 1; b = 0.5.
    """
    t = default_curves()
    assert t.param_names() == ["k_x.value", "k_y.values[0]", "k_y.values[1]",
                               "k_y.values[2]", "k_rz.a", "k_rz.b"]
    params = t.params_from_vectors(np.array([[0.0, -1.0, 1.0], [2.0, 0.0, -3.0]]),
                                   ["k_x", "k_rz"])
    np.testing.assert_array_equal(params, [[0.0, 4.0, 2.0, 0.5, 0.0, 4.0],
                                           [2.0, 4.0, 2.0, 0.5, 1.0, 0.5]])
    assert t.param_slice("k_y") == slice(1, 4)
    assert t.param_slice("k_rz") == slice(4, 6)


def test_params_from_vectors_errors_name_the_row():
    t = default_curves()
    x = np.zeros((5, 3))
    x[3, 1] = math.nan
    with pytest.raises(ValueError, match=r"actions\[3\]: must be finite, got \[0\.0, nan, 0\.0\]"):
        t.params_from_vectors(x, ["k_x", "k_rz"])
    with pytest.raises(ValueError, match=r"actions: expected shape \(N, 3\)"):
        t.params_from_vectors(np.zeros(3), ["k_x", "k_rz"])
    with pytest.raises(ValueError, match=r"actions: expected shape \(N, 6\)"):
        t.params_from_vectors(np.zeros((2, 5)))


def test_curve_batch_of_row_and_properties():
    t = default_curves()
    batch = CurveBatch.of(t, 3)
    assert batch.n == 3 and batch.params.shape == (3, 6)
    assert (batch.d0, batch.d_min, batch.vanish_at_d0, batch.vanish_width) == (0.8, 0.05, True, 0.2)
    assert batch.row(2) == t
    with pytest.raises(ValueError):
        batch.params[0, 0] = 1.0  # a batch is a value
    with pytest.raises(ValueError, match="n: must be >= 1"):
        CurveBatch.of(t, 0)


def test_curve_batch_k_by_hand():
    """Rows of test_params_from_vectors_by_hand; taper 1 for d <= 0.6, 0.5 at d = 0.7.

    k_rz at d = 0.4: row 0 a = 0 -> 0; row 1 (a, b) = (1, 0.5): (0.4 / 0.8) ** 0.5 = 0.7071068.
    k_x at d = (0.3, 0.7): row 0 0; row 1 2 * taper(0.7) = 2 * 0.5 = 1.
    k_y (shared 4, 2, 0.5 at 0.1, 0.3, 0.6) at d = (0.2, 0.45): 3.0 and 1.25.
    Beyond d0 = 0.8: 0.
    """
    t = default_curves()
    batch = CurveBatch(t, t.params_from_vectors(np.array([[0.0, -1.0, 1.0], [2.0, 0.0, -3.0]]),
                                                ["k_x", "k_rz"]))
    np.testing.assert_allclose(batch.k("k_rz", np.array([0.4, 0.4])), [0.0, math.sqrt(0.5)])
    np.testing.assert_allclose(batch.k("k_x", np.array([0.3, 0.7])), [0.0, 1.0])
    np.testing.assert_allclose(batch.k("k_y", np.array([0.2, 0.45])), [3.0, 1.25])
    np.testing.assert_array_equal(batch.k("k_y", np.array([0.9, 0.81])), [0.0, 0.0])
    assert batch.k("k_x", 0.3).shape == (2,)  # a scalar d is shared by the robots
    assert batch.row(1).k_rz == Power(1.0, 0.5, bounds={"a": (0.0, 2.0), "b": (0.5, 4.0)})


def test_curve_batch_rejects_bad_params_naming_the_row():
    t = default_curves()
    good = np.tile(t.params(), (3, 1))
    bad = good.copy()
    bad[1, 0] = 9.0
    with pytest.raises(ValueError, match=r"params\[1\]: k_x\.value = 9\.0 is outside its bounds"):
        CurveBatch(t, bad)
    bad = good.copy()
    bad[2, 5] = math.inf
    with pytest.raises(ValueError, match=r"params\[2\]: must be finite"):
        CurveBatch(t, bad)
    with pytest.raises(ValueError, match=r"params: expected shape \(N, 6\)"):
        CurveBatch(t, good[:, :5])


def test_monotone_batch_maps_ratios_to_values():
    """Monotone params (v0, ratios): (4, 0.5, 0.25) -> values (4, 2, 0.5); at d = 0.2 halfway
    between knots 0.1 and 0.3: (4 + 2) / 2 = 3."""
    t = GainCurves(Constant(0.0), Monotone((0.1, 0.3, 0.6), (4.0, 2.0, 0.5)), Constant(0.0),
                   vanish_at_d0=False)
    batch = CurveBatch(t, [[0.0, 4.0, 0.5, 0.25, 0.0], [0.0, 4.0, 1.0, 0.0, 0.0]])
    np.testing.assert_allclose(batch.k("k_y", np.array([0.2, 0.45])), [3.0, 2.0])
    assert batch.row(1).k_y.values == (4.0, 4.0, 0.0)


# ------------------------------------------------------------ potential field by hand
def test_potential_field_batch_by_hand():
    """Two robots, constant curves without taper, d0 = 0.8 ([0077], [0078]):

    robot 0 (k_x, k_y) = (-1, 2), d = 0.3, theta = pi: f_x = -1 * (0.8 - 0.3) = -0.5, f_y = 0.
    robot 1 (k_x, k_y) = (1, -2), d = 0.4, theta = pi/2: f_x = 1 * 0.8, f_y = -2 * 0.4 = -0.8.
    robot 2 sees nothing (d = inf): zeros.
    """
    t = GainCurves(Constant(-1.0), Constant(2.0), Constant(0.5), vanish_at_d0=False)
    batch = CurveBatch(t, [[-1.0, 2.0, 0.5], [1.0, -2.0, 0.5], [1.0, 1.0, 1.0]])
    p2 = potential_field(np.array([0.3, 0.4, math.inf]), np.array([math.pi, math.pi / 2, NAN]),
                         batch, dofs="xy")
    np.testing.assert_allclose(p2, [[-0.5, 0.0], [0.8, -0.8], [0.0, 0.0]], atol=1e-12)
    # the same curves for all: a GainCurves
    shared = potential_field(np.array([0.3, 0.4]), np.array([math.pi, math.pi / 2]), t)
    np.testing.assert_allclose(shared, [[-0.5, 0.0], [-0.8, 0.8]], atol=1e-12)
    assert potential_field(np.array([0.3]), np.array([0.0]), t, dofs="rz").shape == (1, 1)


def test_potential_field_per_robot_d0_and_side():
    """1-D [0083]-[0086], robots dead ahead (theta = pi): preferred side +1 / -1 per robot;
    k_rz = 0.5, d = 0.4: +-0.5 / 0.4 = +-1.25. A per-robot d0 of 0.3 turns robot 1 off."""
    t = GainCurves(Constant(-1.0), Constant(2.0), Constant(0.5), vanish_at_d0=False)
    d = np.array([0.4, 0.4])
    theta = np.array([math.pi, math.pi])
    np.testing.assert_allclose(
        potential_field(d, theta, t, dofs="rz", preferred_side=np.array([1.0, -1.0])),
        [[1.25], [-1.25]])
    np.testing.assert_allclose(potential_field(d, theta, t, d0=np.array([0.8, 0.3]), dofs="rz"),
                               [[1.25], [0.0]])
    np.testing.assert_array_equal(side_sign(np.array([math.pi, 0.5, -0.5]), -1.0),
                                  [-1.0, 1.0, -1.0])


def test_potential_field_sum_batched_clusters():
    """Two clusters per robot, padded with d = inf: robot 0 has obstacles left and right that
    cancel in Y (f_x = 2 * -0.8), robot 1 only the right one: (-0.8, 0.8)."""
    t = GainCurves(Constant(-1.0), Constant(2.0), Constant(0.5), vanish_at_d0=False)
    total = potential_field_sum([(np.array([0.4, 0.4]), np.array([math.pi / 2, math.pi / 2])),
                                 (np.array([0.4, math.inf]), np.array([-math.pi / 2, NAN]))], t)
    np.testing.assert_allclose(total, [[-1.6, 0.0], [-0.8, 0.8]], atol=1e-12)


def test_synthesize_batched():
    """[0089] p12 = p1 + p2 per robot; the DOFs (last axis) must agree."""
    np.testing.assert_allclose(synthesize([[1.0, 0.2], [0.0, 0.0]], [[-0.5, 0.3], [1.0, 2.0]]),
                               [[0.5, 0.5], [1.0, 2.0]])
    with pytest.raises(ValueError, match="same DOFs"):
        synthesize(np.zeros((3, 2)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="same DOFs"):
        synthesize(np.zeros((3, 2)), np.zeros((4, 2)))


# -------------------------------------------------------------- obstacles by hand
def test_nearest_obstacle_batch_by_hand():
    """Robot 0: (1, 0) and (0, -1) both at d = 1 - 0.25 = 0.75: the first wins, theta = pi.
    Robot 1: only nan rows: d = inf, theta, r, point nan."""
    points = np.array([[[1.0, 0.0], [NAN, NAN], [0.0, -1.0]],
                       [[NAN, NAN], [NAN, NAN], [NAN, NAN]]])
    reading = nearest_obstacle(points, CIRCLE)
    np.testing.assert_allclose(reading.d, [0.75, math.inf])
    assert reading.theta[0] == math.pi and math.isnan(reading.theta[1])
    np.testing.assert_allclose(reading.r, [[-0.75, 0.0], [NAN, NAN]], atol=1e-12)
    np.testing.assert_array_equal(reading.point, [[1.0, 0.0], [NAN, NAN]])
    assert reading.row(1) is NO_OBSTACLE
    assert reading.row(0).d == 0.75 and isinstance(reading.row(0).d, float)
    empty = nearest_obstacle(np.empty((2, 0, 2)), CIRCLE)
    np.testing.assert_array_equal(empty.d, [math.inf, math.inf])


def test_exclude_person_sets_gated_rows_to_nan():
    """Robot 0: person at (1.1, 0), gate 0.15: (1, 0) and (1.2, 0) are 0.1 away -> nan, (0, 1)
    kept. Robot 1: no person (nan row): nothing gated. A point exactly at the gate radius is
    gated (distance <= gate)."""
    points = np.array([[[1.0, 0.0], [1.2, 0.0], [0.0, 1.0]],
                       [[1.0, 0.0], [1.2, 0.0], [0.0, 1.0]]])
    out = exclude_person(points, np.array([[1.1, 0.0], [NAN, NAN]]), 0.15)
    np.testing.assert_array_equal(out[0], [[NAN, NAN], [NAN, NAN], [0.0, 1.0]])
    np.testing.assert_array_equal(out[1], points[1])
    edge = exclude_person(np.array([[0.5, 0.0], [0.6, 0.0]]), np.zeros(2), 0.5)
    np.testing.assert_array_equal(edge, [[NAN, NAN], [0.6, 0.0]])
    assert exclude_person(points, None, 0.15) is points
    assert exclude_person(points, np.zeros((2, 2)), 0.0) is points
    per_robot = exclude_person(points, np.array([[1.1, 0.0], [1.1, 0.0]]), np.array([0.15, 0.0]))
    np.testing.assert_array_equal(per_robot[1], points[1])


def test_detect_points_batch_by_hand():
    """Lidar at the centre, beams 0 and pi/2, circle R = 0.25.

    Robot 0 ranges (1, nan): point (1, 0), d = 0.75, theta = pi.
    Robot 1 ranges (nan, 0.5): point (0, 0.5), d = 0.25, theta = -pi/2 (obstacle on the left).
    Robot 2 ranges (1, nan), person at (1, 0) with gate 0.1: gated, nothing seen.
    """
    scan = LidarScan(angles=np.array([0.0, math.pi / 2]),
                     ranges=np.array([[1.0, NAN], [NAN, 0.5], [1.0, NAN]]))
    obs = _observation(3, lidar=scan)
    person = np.array([[NAN, NAN], [NAN, NAN], [1.0, 0.0]])
    reading, points, points_d = detect_points(obs, CIRCLE, ("lidar",), person, 0.1)
    np.testing.assert_allclose(reading.d, [0.75, 0.25, math.inf])
    np.testing.assert_allclose(reading.theta[:2], [math.pi, -math.pi / 2])
    assert math.isnan(reading.theta[2])
    assert points.shape == (3, 2, 2)
    np.testing.assert_allclose(points_d, [[0.75, NAN], [NAN, 0.25], [NAN, NAN]])
    assert np.isnan(points[2]).all()
    same = detect(obs, CIRCLE, ("lidar",), person, 0.1)
    np.testing.assert_array_equal(same.d, reading.d)
    # no sensor fitted: (N, 0, 2) points and nothing seen
    none, points, points_d = detect_points(_observation(3), CIRCLE)
    assert points.shape == (3, 0, 2) and points_d.shape == (3, 0)
    np.testing.assert_array_equal(none.d, [math.inf] * 3)


def test_sector_minima_batch_by_hand():
    """The points of test_sector_minima_by_hand for robot 0 (sectors 0.75, 0.25, 0.75, 5),
    nan rows only for robot 1 (all range_max); distances given or computed agree."""
    row = [[1.0, 0.0], [-1.0, 0.0], [0.0, -2.0], [0.0, -0.5], [10.0, 0.0]]
    points = np.array([row, [[NAN, NAN]] * 5])
    minima = sector_minima(points, CIRCLE, 4, 5.0)
    np.testing.assert_allclose(minima, [[0.75, 0.25, 0.75, 5.0], [5.0] * 4])
    d = np.where(np.isnan(points[..., 0]), NAN, np.hypot(points[..., 0], points[..., 1]) - 0.25)
    np.testing.assert_array_equal(sector_minima(points, CIRCLE, 4, 5.0, points_d=d), minima)


def test_sensor_points_pool_along_the_beam_axis():
    """Lidar (2 beams) then IR (1 sensor): (N, 3, 2) for N = 2, sensor order kept."""
    scan = LidarScan(angles=np.array([0.0, math.pi]), ranges=np.array([[1.0, 2.0], [NAN, 1.0]]))
    ir = RangeRing(positions=np.array([[0.0, -0.25]]), directions=np.array([-math.pi / 2]),
                   ranges=np.array([[0.5], [NAN]]))
    points = sensor_points(_observation(2, lidar=scan, ir=ir), CIRCLE)
    np.testing.assert_allclose(points, [[[1.0, 0.0], [-2.0, 0.0], [0.0, -0.75]],
                                        [[NAN, NAN], [-1.0, 0.0], [NAN, NAN]]], atol=1e-12)


# ------------------------------------------------- properties: a batch row == alone
_n = st.sampled_from([1, 7])
_angle = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False)
_distance = st.one_of(st.floats(-0.1, 1.0), st.sampled_from([0.0, 0.05, 0.1, 0.3, 0.6, 0.8]),
                      st.just(math.inf), st.just(math.nan))


@st.composite
def gain_curves(draw: st.DrawFn) -> GainCurves:
    def one() -> Curve:
        return any_curve(draw, (0.1, 0.3, 0.6))

    return GainCurves(one(), one(), one(), d0=0.8, d_min=0.05,
                      vanish_at_d0=draw(st.booleans()), vanish_width=0.2)


@st.composite
def curve_batches(draw: st.DrawFn, n: int) -> tuple[GainCurves, np.ndarray, CurveBatch]:
    template = draw(gain_curves())
    x = np.array(draw(st.lists(st.lists(st.floats(-1.2, 1.2), min_size=template.n_params(),
                                        max_size=template.n_params()),
                               min_size=n, max_size=n)))
    return template, x, CurveBatch(template, template.params_from_vectors(x))


@settings(max_examples=150, deadline=None)
@given(st.data(), _n, st.sampled_from(DOFS), st.sampled_from(FORMS))
def test_property_potential_field_batch_rows_equal_single(data, n, dofs, form):
    """potential_field of (N,) inputs, with shared curves or a CurveBatch, row i == robot i."""
    template, _, batch = data.draw(curve_batches(n))
    d = np.array(data.draw(st.lists(_distance, min_size=n, max_size=n)))
    theta = np.array(data.draw(st.lists(_angle, min_size=n, max_size=n)))
    side = np.array(data.draw(st.lists(st.sampled_from([1.0, -1.0]), min_size=n, max_size=n)))
    shared = potential_field(d, theta, template, dofs=dofs, form=form, preferred_side=side)
    own = potential_field(d, theta, batch, dofs=dofs, form=form, preferred_side=side)
    assert shared.shape == own.shape == (n, len(DOF_CURVES[dofs]))
    for i in range(n):
        alone = potential_field(float(d[i]), float(theta[i]), template, dofs=dofs, form=form,
                                preferred_side=float(side[i]))
        assert _same(shared[i], alone), (i, shared[i], alone)
        row = potential_field(float(d[i]), float(theta[i]), batch.row(i), dofs=dofs, form=form,
                              preferred_side=float(side[i]))
        assert _same(own[i], row), (i, own[i], row)


@settings(max_examples=150, deadline=None)
@given(st.data(), _n)
def test_property_curve_batch_rows_equal_their_curves(data, n):
    """CurveBatch.k row i == row(i).k == template.from_vector(x[i]).k; row(i) is the very
    from_vector copy; CurveBatch.of(c).k == c.k for every row."""
    template, x, batch = data.draw(curve_batches(n))
    d = np.array(data.draw(st.lists(_distance, min_size=n, max_size=n)))
    for i in range(n):
        assert batch.row(i).to_dict() == template.from_vector(x[i]).to_dict()
    for name in ("k_x", "k_y", "k_rz"):
        k = batch.k(name, d)
        assert k.shape == (n,)
        for i in range(n):
            assert _same(k[i], batch.row(i).k(name, float(d[i]))), (name, i)
    c = batch.row(0)
    same = CurveBatch.of(c, n)
    for name in ("k_x", "k_y", "k_rz"):
        np.testing.assert_allclose(same.k(name, d), c.k(name, d), rtol=1e-12, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(_n, st.lists(_distance, min_size=7, max_size=7), st.lists(_angle, min_size=7, max_size=7),
       st.lists(st.floats(-5, 5), min_size=7, max_size=7), st.sampled_from(FORMS))
def test_property_field_formulas_elementwise(n, ds, thetas, ks, form):
    """f_x, f_y, f_rz and side_sign on (N,) arrays == on each element."""
    d, theta, k = (np.array(v[:n]) for v in (ds, thetas, ks))
    d = np.where(np.isfinite(d) & (d >= 0.05), d, 0.5)  # the domain potential_field uses
    for got, one in ((f_x(d, theta, k, 0.8, form), lambda i: f_x(d[i], theta[i], k[i], 0.8, form)),
                     (f_y(d, theta, k), lambda i: f_y(d[i], theta[i], k[i])),
                     (f_rz(d, theta, k), lambda i: f_rz(d[i], theta[i], k[i])),
                     (side_sign(theta, -1.0), lambda i: side_sign(theta[i], -1.0))):
        for i in range(n):
            assert _same(got[i], one(i))


_coord = st.floats(-3.0, 3.0, allow_nan=False, allow_subnormal=False)
_point = st.one_of(st.tuples(_coord, _coord), st.just((NAN, NAN)))
_outline = st.sampled_from([CIRCLE, RECT, OutlineConfig("rectangle", length=0.3, width=0.9)])


@settings(max_examples=150, deadline=None)
@given(st.data(), _n, st.integers(0, 12), _outline)
def test_property_obstacle_batch_rows_equal_single(data, n, m, outline):
    """nearest_obstacle, exclude_person and sector_minima on (N, m, 2) == each (m, 2) alone
    (nan rows ignored, contact and ties included: grid points repeat distances)."""
    grid = st.tuples(st.sampled_from([-0.5, -0.3, 0.0, 0.2, 0.3, 1.0]),
                     st.sampled_from([-0.2, 0.0, 0.1, 0.2, 1.0]))
    rows = data.draw(st.lists(st.lists(st.one_of(_point, grid), min_size=m, max_size=m),
                              min_size=n, max_size=n))
    points = np.array(rows, dtype=float).reshape(n, m, 2)
    person = np.array(data.draw(st.lists(_point, min_size=n, max_size=n)), dtype=float)
    gated = exclude_person(points, person, 0.4)
    reading = nearest_obstacle(gated, outline)
    minima = sector_minima(gated, outline, 8, 2.0)
    for i in range(n):
        alone = exclude_person(points[i], person[i], 0.4)
        assert _same(gated[i], alone)
        single = nearest_obstacle(alone, outline)
        assert _same_reading(reading, i, single), (i, reading, single)
        if not single.d < math.inf:
            assert single is NO_OBSTACLE
        assert _same(minima[i], sector_minima(alone, outline, 8, 2.0))


@settings(max_examples=60, deadline=None)
@given(st.data(), _n, _outline)
def test_property_detect_batch_rows_equal_single(data, n, outline):
    """detect / detect_points of a batched observation (lidar, IR and an ultrasonic cone) ==
    each robot's own observation alone."""
    n_beams = 12
    rng_ranges = st.one_of(st.floats(0.0, 3.0), st.just(NAN), st.just(math.inf))
    lidar_r = np.array(data.draw(st.lists(st.lists(rng_ranges, min_size=n_beams,
                                                   max_size=n_beams), min_size=n, max_size=n)))
    ring_r = np.array(data.draw(st.lists(st.lists(rng_ranges, min_size=4, max_size=4),
                                         min_size=n, max_size=n)))
    angles = np.linspace(-math.pi, math.pi, n_beams, endpoint=False)
    mounts = np.array([[0.3, 0.0], [0.0, 0.2], [-0.3, 0.0], [0.1, -0.2]])
    axes = np.array([0.0, 1.5, 3.1, -1.6])

    def sensors(lr: np.ndarray, rr: np.ndarray) -> dict:
        return dict(lidar=LidarScan(angles=angles, ranges=lr, origin=np.array([0.1, 0.0])),
                    ir=RangeRing(positions=mounts, directions=axes, ranges=rr),
                    ultrasonic=RangeRing(positions=mounts, directions=axes, ranges=rr[..., ::-1],
                                         half_angle=0.26, kind="ultrasonic"))

    person = np.array(data.draw(st.lists(_point, min_size=n, max_size=n)), dtype=float)
    batch = _observation(n, **sensors(lidar_r, ring_r))
    reading, points, points_d = detect_points(batch, outline, person=person, person_gate=0.3)
    assert points.shape == (n, n_beams + 8, 2) and points_d.shape == (n, n_beams + 8)
    for i in range(n):
        obs = _observation(**sensors(lidar_r[i], ring_r[i]))
        single, p, pd = detect_points(obs, outline, person=person[i], person_gate=0.3)
        assert _same_reading(reading, i, single), (i, reading, single)
        assert _same(points[i], p) and _same(points_d[i], pd)
        assert _same(lidar_points(batch.lidar)[i], lidar_points(obs.lidar))
        assert _same(ring_points(batch.ultrasonic, outline)[i], ring_points(obs.ultrasonic,
                                                                              outline))
        assert _same_reading(detect(batch, outline, person=person, person_gate=0.3), i,
                             detect(obs, outline, person=person[i], person_gate=0.3))
