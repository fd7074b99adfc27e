"""The compiled obstacle reading (``follow_env.controller.obstacle_native``) against the numpy
reference of ``follow_env.controller.obstacle``, bit for bit.

``obstacle.py`` keeps its numpy functions as the reference; ``lidar_points``,
``detect_points`` and ``sector_minima`` call the C kernels when they are built and take the
arguments. The kernels run the reference's formulas in its order with the C library's
``hypot`` and ``atan2`` (the functions numpy's float64 ``hypot`` and ``arctan2`` call), so every
number must be the same, the sign of a zero included, with ``nan`` in the same places.

Every kernel-vs-numpy test is skipped when the extension is not built (CI builds it).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import types
import warnings
from unittest import mock

import numpy as np
import pytest
from conftest import assert_rejected, assert_same, check_native_switch
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.controller import obstacle
from follow_env.controller.obstacle import (
    NO_OBSTACLE,
    ObstacleReading,
    detect_points,
    lidar_points,
    sector_minima,
)
from follow_env.controller.readings import LidarScan, RangeRing, Readings
from follow_env.controller.robot import OutlineConfig
from follow_env.native import libm_differs

requires_native = pytest.mark.skipif(
    not obstacle.NATIVE,
    reason="follow_env.controller.obstacle_native is not built (pip install -e . needs a C "
           "compiler) or FOLLOW_ENV_NATIVE=0: only the numpy reference is available")

CIRCLE = OutlineConfig(shape="circle", radius=0.25)
RECT = OutlineConfig(shape="rectangle", length=0.6, width=0.4)  # half extents (0.3, 0.2)
OUTLINES = (CIRCLE, RECT)
NAN, INF = math.nan, math.inf


# ---------------------------------------------------------------------------- helpers


def assert_same_reading(got: ObstacleReading, want: ObstacleReading) -> None:
    if want is NO_OBSTACLE:
        assert got is NO_OBSTACLE
        return
    for name in ("d", "theta", "r", "point"):
        a, b = getattr(got, name), getattr(want, name)
        assert type(a) is type(b), name  # float for one robot, arrays for a batch
        assert_same(a, b, name)


def detect_on(points: np.ndarray, person, gate, outline: OutlineConfig, native: bool):
    """``detect_points`` of these pooled points (``sensor_points`` stands in), through the
    kernel or the reference (whose inf - inf and overflows are not worth a warning)."""
    with mock.patch.object(obstacle, "sensor_points", lambda *args: points.copy()), \
            obstacle.use_native(native), np.errstate(invalid="ignore", over="ignore"):
        return detect_points(EMPTY, outline, ("lidar",), person, gate)


def readings(n: int, scan: LidarScan | None = None, ring: RangeRing | None = None) -> Readings:
    return Readings(t=np.zeros(n), camera=None, wheel_speeds=np.zeros((n, 2)),
                    imu_yaw=np.zeros(n), lidar=scan, ir=ring)


EMPTY = readings(1)

# --------------------------------------------------------------------------- strategies

# coordinates: ordinary values, the outlines' edges (points exactly on them), the centre
# (both zeros), no return, far away and tiny
SPECIAL = [0.0, -0.0, 0.25, -0.25, 0.3, -0.3, 0.2, -0.2, 1.0, -1.0, NAN, INF, -INF, 1e-300,
           -5e-324, 1e300]
coordinate = st.one_of(st.floats(-6.0, 6.0, allow_nan=False), st.sampled_from(SPECIAL))


@st.composite
def point_batches(draw, max_n: int = 5, max_m: int = 10) -> np.ndarray:
    """(N, m, 2) points: rows drawn from a small pool (ties), mirror images (ties of both
    outlines), no-return rows and robots that see nothing."""
    n = draw(st.integers(0, max_n))
    m = draw(st.integers(0, max_m))
    pool = draw(st.lists(st.tuples(coordinate, coordinate), min_size=1, max_size=6))
    pool += [(x, -y) for x, y in pool] + [(NAN, NAN)]
    rows = draw(st.lists(st.sampled_from(pool), min_size=n * m, max_size=n * m))
    points = np.array(rows, dtype=float).reshape(n, m, 2)
    for i in range(n):
        if draw(st.integers(0, 4)) == 0:
            points[i] = NAN  # this robot sees nothing
    return points


@st.composite
def persons(draw, points: np.ndarray):
    """None, or one person per robot: at one of its points, anywhere, or nan (no person)."""
    n, m = points.shape[:2]
    if draw(st.booleans()):
        return None
    person = np.empty((n, 2))
    for i in range(n):
        kind = draw(st.integers(0, 3))
        if kind == 0 and m:
            person[i] = points[i, draw(st.integers(0, m - 1))]
        elif kind == 1:
            person[i] = NAN
        else:
            person[i] = (draw(st.floats(-3.0, 3.0)), draw(st.floats(-3.0, 3.0)))
    return person


gate_values = st.sampled_from([0.0, -0.0, 0.3, 0.5, 1.5, -1.0, INF, NAN])


@st.composite
def gates(draw, n: int):
    """A scalar gate or one per robot (0 disables)."""
    if draw(st.booleans()):
        return draw(gate_values)
    return np.array(draw(st.lists(gate_values, min_size=n, max_size=n)), dtype=float)


# ---------------------------------------------------------------------- detect_points


@requires_native
@settings(max_examples=400, deadline=None)
@given(st.data(), point_batches(), st.sampled_from(OUTLINES))
def test_detect_points_matches_numpy(data, points, outline):
    person = data.draw(persons(points))
    gate = data.draw(gates(points.shape[0]))
    # the kernel takes these arguments (it does not hand them back to numpy)
    assert obstacle._detect_native(obstacle._EXTENSION, points.copy(), person, gate,
                                   outline) is not None
    got = detect_on(points, person, gate, outline, native=True)
    want = detect_on(points, person, gate, outline, native=False)
    assert_same_reading(got[0], want[0])
    assert_same(got[1], want[1], "points")
    assert_same(got[2], want[2], "points_d")


@requires_native
@settings(max_examples=200, deadline=None)
@given(st.data(), point_batches(max_n=1), st.sampled_from(OUTLINES))
def test_one_robot_matches_numpy(data, points, outline):
    """(m, 2) points of one robot: float ``d``, ``theta`` and NO_OBSTACLE as the reference."""
    one = points.reshape(-1, 2) if points.shape[0] else np.empty((0, 2))
    person = data.draw(st.one_of(st.none(), st.sampled_from(
        [np.array([NAN, NAN]), np.array([0.25, 0.0]), *(one[:3] if one.size else [])])))
    gate = data.draw(gate_values)
    got = detect_on(one, person, gate, outline, native=True)
    want = detect_on(one, person, gate, outline, native=False)
    assert_same_reading(got[0], want[0])
    assert_same(got[1], want[1], "points")
    assert_same(got[2], want[2], "points_d")


@requires_native
@pytest.mark.parametrize("outline", OUTLINES, ids=["circle", "rectangle"])
def test_arguments_the_kernel_does_not_take_go_to_numpy(outline):
    """A person shared by every robot, a gate of shape (1,): numpy's broadcasting answers; a
    batch of shape (3, 1) goes through the kernel."""
    rng = np.random.default_rng(3)
    points = rng.uniform(-2.0, 2.0, (3, 7, 2))
    for person, gate in ((np.array([0.5, 0.5]), 0.8), (points[:, 0], np.array([0.4]))):
        assert obstacle._detect_native(obstacle._EXTENSION, points.copy(), person, gate,
                                       outline) is None
        got = detect_on(points, person, gate, outline, native=True)
        want = detect_on(points, person, gate, outline, native=False)
        assert_same_reading(got[0], want[0])
        assert_same(got[1], want[1])
    grid = points.reshape(3, 1, 7, 2)  # batch shape (3, 1): the kernel takes any batch shape
    got = detect_on(grid, points[:, :1], 0.5, outline, native=True)
    want = detect_on(grid, points[:, :1], 0.5, outline, native=False)
    assert got[0].d.shape == (3, 1)
    assert_same_reading(got[0], want[0])
    assert_same(got[2], want[2])


@requires_native
def test_detect_by_hand_and_the_nearest_index():
    """Circle R = 0.25. Robot 0: (1, 0) is the person (gate 0.1), (0, -0.5) and its copy tie
    at d = 0.25 (the first wins, row 1), the obstacle on the right: theta = +pi/2,
    r = (0, 0.25). Robot 1: nothing (all nan). Robot 2: the centre, d = 0, theta = pi
    (dead ahead), r = (0, 0); gate 0 keeps (1, 0)."""
    points = np.array([[[1.0, 0.0], [0.0, -0.5], [0.0, -0.5]],
                       [[NAN, NAN], [NAN, NAN], [NAN, NAN]],
                       [[1.0, 0.0], [0.0, 0.0], [NAN, NAN]]])
    person = np.array([[1.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    gate = np.array([0.1, 0.1, 0.0])
    out = points.copy()
    d_out, d, theta = np.empty((3, 3)), np.empty(3), np.empty(3)
    r, point, index = np.empty((3, 2)), np.empty((3, 2)), np.empty(3, dtype=np.int64)
    obstacle._EXTENSION.detect(out, d_out, d, theta, r, point, index, points, person, gate,
                               *obstacle._outline_args(CIRCLE))
    assert index.tolist() == [1, 0, 1]
    np.testing.assert_array_equal(d, [0.25, INF, 0.0])
    np.testing.assert_array_equal(theta[[0, 2]], [math.pi / 2, math.pi])
    assert math.isnan(theta[1])
    np.testing.assert_array_equal(r[[0, 2]], [[0.0, 0.25], [0.0, 0.0]])
    np.testing.assert_array_equal(point[[0, 2]], [[0.0, -0.5], [0.0, 0.0]])
    assert np.isnan(out[0, 0]).all() and not np.isnan(out[2, 0]).any()
    np.testing.assert_array_equal(d_out[0], [NAN, 0.25, 0.25])
    # a point exactly at the gate's radius is gated: 0.75^2 + 1^2 = 1.25^2 exactly
    edge = np.array([[[0.75, 1.0], [0.75, 1.5]]])
    for gate, gated in ((1.25, [True, False]), (np.nextafter(1.25, 0.0), [False, False])):
        got = detect_on(edge, np.zeros((1, 2)), gate, CIRCLE, native=True)
        assert np.isnan(got[1][0, :, 0]).tolist() == gated
    # m = 0: no index, nothing seen
    empty = np.empty((2, 0, 2))
    d_out, d, theta = np.empty((2, 0)), np.empty(2), np.empty(2)
    r, point, index = np.empty((2, 2)), np.empty((2, 2)), np.zeros(2, dtype=np.int64)
    obstacle._EXTENSION.detect(None, d_out, d, theta, r, point, index, empty, None, 0.0,
                               *obstacle._outline_args(RECT))
    assert index.tolist() == [-1, -1] and (d == INF).all()
    assert np.isnan(theta).all() and np.isnan(r).all() and np.isnan(point).all()


@requires_native
def test_rectangle_ties_by_hand():
    """Half extents (0.25, 0.125): (0.125, 0) has the same slack to an X and a Y face, and
    on a corner the point is on both; the X face wins (theta = pi ahead, 0 behind). The
    centre is nearest the +Y face (slack 0.125): theta = -pi/2."""
    outline = OutlineConfig(shape="rectangle", length=0.5, width=0.25)
    points = np.array([[[0.125, 0.0]], [[0.25, 0.125]], [[-0.25, -0.125]], [[0.0, 0.0]]])
    got = detect_on(points, None, 0.0, outline, native=True)
    want = detect_on(points, None, 0.0, outline, native=False)
    assert_same_reading(got[0], want[0])
    np.testing.assert_array_equal(got[0].theta, [math.pi, math.pi, 0.0, -math.pi / 2])
    np.testing.assert_array_equal(got[0].d, [0.0] * 4)
    np.testing.assert_array_equal(got[0].r, np.zeros((4, 2)))


@requires_native
@settings(max_examples=150, deadline=None)
@given(point_batches(), st.sampled_from(OUTLINES))
def test_nearest_index_is_numpys_argmin(points, outline):
    n, m = points.shape[:2]
    d_out, d, theta = np.empty((n, m)), np.empty(n), np.empty(n)
    r, point, index = np.empty((n, 2)), np.empty((n, 2)), np.empty(n, dtype=np.int64)
    obstacle._EXTENSION.detect(None, d_out, d, theta, r, point, index, points, None, 0.0,
                               *obstacle._outline_args(outline))
    want = np.argmin(np.fmin(d_out, INF), axis=-1) if m else np.full(n, -1)
    np.testing.assert_array_equal(index, want)


@requires_native
@settings(max_examples=150, deadline=None)
@given(st.data(), st.sampled_from(OUTLINES), st.integers(1, 4), st.booleans())
def test_pooled_sensors_match_numpy(data, outline, n, with_ring):
    """End to end from the readings: a lidar (through its kernel) and an IR ring (numpy)."""
    beams = data.draw(st.integers(0, 9))
    ranges = st.one_of(st.floats(0.0, 6.0), st.sampled_from([NAN, INF, -1.0, 0.0, 0.25]))
    scan = LidarScan(angles=np.array(data.draw(st.lists(
                         st.one_of(st.floats(-4.0, 4.0), st.sampled_from([math.pi, -math.pi])),
                         min_size=beams, max_size=beams)), dtype=float),
                     ranges=np.array(data.draw(st.lists(ranges, min_size=n * beams,
                                                        max_size=n * beams))).reshape(n, beams),
                     origin=np.array([data.draw(st.floats(-0.2, 0.2)), 0.0]))
    ring = None
    if with_ring:
        ring = RangeRing(positions=np.array([[0.25, 0.0], [0.0, -0.25]]),
                         directions=np.array([0.0, -math.pi / 2]),
                         ranges=np.array(data.draw(st.lists(ranges, min_size=2 * n,
                                                            max_size=2 * n))).reshape(n, 2))
    obs = readings(n, scan, ring)
    person = data.draw(persons(np.zeros((n, 1, 2))))
    gate = data.draw(gates(n))
    with obstacle.use_native(True):
        got = detect_points(obs, outline, person=person, person_gate=gate)
        got_scan = lidar_points(scan)
    with obstacle.use_native(False):
        want = detect_points(obs, outline, person=person, person_gate=gate)
        want_scan = lidar_points(scan)
    assert_same(got_scan, want_scan, "lidar_points")
    assert_same_reading(got[0], want[0])
    assert_same(got[1], want[1], "points")
    assert_same(got[2], want[2], "points_d")


# ------------------------------------------------------------------------ lidar_points


@requires_native
@settings(max_examples=200, deadline=None)
@given(st.data(), st.integers(0, 3), st.integers(0, 12), st.booleans())
def test_lidar_points_match_numpy(data, n, beams, batched):
    angle = st.one_of(st.floats(-10.0, 10.0), st.sampled_from([0.0, -0.0, math.pi, -math.pi,
                                                                NAN, INF]))
    rng_value = st.one_of(st.floats(-1.0, 1e3), st.sampled_from([NAN, INF, -INF, 0.0, -0.0,
                                                                  5e-324]))
    shape = (n, beams) if batched else (beams,)
    size = int(np.prod(shape))
    scan = LidarScan(angles=np.array(data.draw(st.lists(angle, min_size=beams,
                                                        max_size=beams)), dtype=float),
                     ranges=np.array(data.draw(st.lists(rng_value, min_size=size,
                                                        max_size=size)),
                                     dtype=float).reshape(shape),
                     origin=np.array([data.draw(coordinate), data.draw(coordinate)]))
    with obstacle.use_native(True), np.errstate(invalid="ignore"):  # cos(inf)
        assert obstacle._lidar_points_native(obstacle._EXTENSION, scan) is not None
        got = lidar_points(scan)
    with obstacle.use_native(False), np.errstate(invalid="ignore"):
        want = lidar_points(scan)
    assert_same(got, want)


@requires_native
def test_lidar_scans_the_kernel_does_not_take_go_to_numpy():
    """Ranges of another dtype are converted; a 0-d range or an origin of shape (1, 2) are
    numpy's to broadcast."""
    for scan in (LidarScan(angles=np.array([0.0, 1.0]), ranges=np.array([1.0, 2.0], np.float32)),
                 LidarScan(angles=np.array([0.0, 1.0]), ranges=np.array(2.0)),
                 LidarScan(angles=np.array([0.0, 1.0]), ranges=np.array([1.0, 2.0]),
                           origin=np.zeros((1, 2)))):
        with obstacle.use_native(True):
            got = lidar_points(scan)
        with obstacle.use_native(False):
            want = lidar_points(scan)
        assert_same(got, want)


# ----------------------------------------------------------------------- sector_minima


@st.composite
def sector_points(draw, n_sectors: int) -> np.ndarray:
    """(N, m, 2) points, some exactly on sector boundaries (and a rounding step off them),
    some at bearings of exactly +-pi."""
    points = draw(point_batches())
    n, m = points.shape[:2]
    for i in range(n):
        for j in range(m):
            kind = draw(st.integers(0, 5))
            rho = draw(st.sampled_from([0.1, 0.25, 1.0, 3.7]))
            if kind == 0:  # on (or one step off) a boundary -pi + k 2pi / n
                phi = -math.pi + draw(st.integers(0, n_sectors)) * (2.0 * math.pi / n_sectors)
                phi = draw(st.sampled_from([phi, math.nextafter(phi, INF),
                                            math.nextafter(phi, -INF), phi + 1e-4, phi - 1e-4]))
                points[i, j] = rho * math.cos(phi), rho * math.sin(phi)
            elif kind == 1:  # behind: atan2 gives +pi or -pi
                points[i, j] = -rho, draw(st.sampled_from([0.0, -0.0, 5e-324, -5e-324]))
    return points


@requires_native
@settings(max_examples=400, deadline=None)
@given(st.data(), st.integers(1, 12), st.sampled_from(OUTLINES),
       st.sampled_from([3.0, 0.5, 0.0, -0.0, INF, NAN]), st.sampled_from(["none", "own",
                                                                        "random"]))
def test_sector_minima_match_numpy(data, n_sectors, outline, range_max, distances):
    points = data.draw(sector_points(n_sectors))
    if data.draw(st.booleans()):
        n_sectors = data.draw(st.sampled_from([16, 36, 37, 360]))
    points_d = None
    if distances == "own":  # as detect_points hands them on
        points_d = obstacle._distance(points, outline)
    elif distances == "random":  # any distances: zeros of both signs, nan, inf
        points_d = np.array(data.draw(st.lists(
            st.one_of(st.floats(0.0, 5.0), st.sampled_from([0.0, -0.0, NAN, INF, -INF])),
            min_size=points[..., 0].size, max_size=points[..., 0].size))).reshape(
            points.shape[:-1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy: a nan bearing cast to an index
        with obstacle.use_native(True):
            got = sector_minima(points, outline, n_sectors, range_max, points_d)
        with obstacle.use_native(False):
            want = sector_minima(points, outline, n_sectors, range_max, points_d)
    assert_same(got, want)


def compare_sectors(points: np.ndarray, n_sectors: int) -> None:
    d = obstacle._distance(points, CIRCLE)
    with obstacle.use_native(True):
        got = sector_minima(points, CIRCLE, n_sectors, 50.0, d)
    with obstacle.use_native(False):
        want = sector_minima(points, CIRCLE, n_sectors, 50.0, d)
    assert_same(got, want)


@requires_native
@pytest.mark.parametrize("n_sectors", [1, 2, 3, 5, 7, 8, 12, 36, 360])
def test_sector_minima_of_dense_bearings(n_sectors):
    """Bearings every 5e-5 rad round the circle, and a fan of bearings across each sector
    boundary (a rounding step either side, and out past the cheap bearing's margin): the
    kernel places every point where numpy's atan2 does. One point per robot, so that each
    point's own sector is compared, and all of them in one robot."""
    edges = -math.pi + np.arange(n_sectors + 1) * (2.0 * math.pi / n_sectors)
    fan = (edges[:, None] + np.linspace(-3e-3, 3e-3, 121)).ravel()
    phi = np.concatenate((np.linspace(-math.pi, math.pi, 125_000), edges,
                          np.nextafter(edges, INF), np.nextafter(edges, -INF), fan))
    rho = 0.3 + np.arange(phi.size) % 97 * 0.05
    points = np.stack((rho * np.cos(phi), rho * np.sin(phi)), axis=-1)
    compare_sectors(points[None], n_sectors)
    for start in range(0, points.shape[0], 8192):
        compare_sectors(points[start:start + 8192, None], n_sectors)


@requires_native
def test_sector_minima_by_hand_and_shapes():
    """test_obstacle's hand case through the kernel; one robot's (m, 2), a batch of any shape,
    no points at all."""
    points = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, -2.0], [0.0, -0.5], [10.0, 0.0]])
    with obstacle.use_native(True):
        np.testing.assert_array_equal(sector_minima(points, CIRCLE, 4, 5.0),
                                      [0.75, 0.25, 0.75, 5.0])
        np.testing.assert_array_equal(sector_minima(np.empty((0, 2)), CIRCLE, 3, 5.0),
                                      [5.0] * 3)
        assert sector_minima(np.empty((2, 3, 0, 2)), RECT, 3, 5.0).shape == (2, 3, 3)
        assert sector_minima(np.zeros((0, 4, 2)), RECT, 3, 5.0).shape == (0, 3)
        grid = np.broadcast_to(points, (2, 3, 5, 2))
        np.testing.assert_array_equal(sector_minima(grid, CIRCLE, 4, 5.0)[1, 2],
                                      [0.75, 0.25, 0.75, 5.0])
        with pytest.raises(ValueError, match="n_sectors"):
            sector_minima(points, CIRCLE, 0, 5.0)
        # distances as a list, points of another dtype: converted as numpy does
        got = sector_minima(points.astype(np.float32), CIRCLE, 4, 5.0, [0.5] * 5)
    with obstacle.use_native(False):
        want = sector_minima(points.astype(np.float32), CIRCLE, 4, 5.0, [0.5] * 5)
    assert_same(got, want)


@requires_native
def test_a_finite_distance_of_a_nan_point_is_numpys_to_place():
    """numpy casts the nan bearing to an index (platform-defined); the kernel declines and the
    reference answers."""
    points = np.array([[[NAN, NAN], [1.0, 0.0]]])
    d = np.array([[0.5, 0.75]])
    want_out = np.empty((1, 4))
    assert obstacle._EXTENSION.sector_minima(want_out, points, d, 0, 0.25, 0.0, 5.0) is False
    with obstacle.use_native(True), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        got = sector_minima(points, CIRCLE, 4, 5.0, d)
    with obstacle.use_native(False), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        want = sector_minima(points, CIRCLE, 4, 5.0, d)
    assert_same(got, want)


# ----------------------------------------------------------------------- bad arguments


def _detect_args(n: int = 2, m: int = 3) -> list:
    points = np.zeros((n, m, 2))
    return [points.copy(), np.empty((n, m)), np.empty(n), np.empty(n), np.empty((n, 2)),
            np.empty((n, 2)), np.empty(n, dtype=np.int64), points, np.zeros((n, 2)),
            np.full(n, 0.5), 0, 0.25, 0.0]


def _read_only(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a.setflags(write=False)
    return a


@requires_native
def test_bad_arguments_raise_and_release_their_buffers():
    kernel = obstacle._EXTENSION
    good = _detect_args()
    kernel.detect(*good)
    bad = {
        0: [np.zeros((2, 3, 2), np.float32), np.zeros((2, 4, 2)), np.zeros((2, 3, 4))[..., ::2],
            _read_only(good[0]), "points"],
        1: [np.empty((2, 4)), np.empty((3, 2)), np.empty((2, 3), np.float32), _read_only(good[1]),
            np.empty(6)],
        2: [np.empty(3), np.empty((2, 1)), _read_only(good[2]), np.empty(4)[::2]],
        3: [np.empty(1), np.empty(2, np.int64), None],
        4: [np.empty((2, 3)), np.empty(4), _read_only(good[4])],
        5: [np.empty((2, 1)), np.empty((2, 2), np.float32), None],
        6: [np.empty(2, np.int32), np.empty(2), np.empty(3, np.int64),
            _read_only(good[6])],
        7: [np.zeros((2, 3, 3)), np.zeros((2, 3)), np.zeros(6), np.zeros((2, 3, 2), np.float32),
            np.zeros((2, 3, 4))[..., :2], None],
        8: [np.zeros(2), np.zeros((2, 3)), np.zeros((3, 2)), np.zeros((2, 2), np.float32)],
        9: [np.zeros(3), np.zeros((2, 1)), np.zeros(2, np.float32), "gate", None],
        10: [2, -1, "circle", None],
        11: ["R", None],
        12: ["b"],
    }
    assert_rejected(kernel.detect, good, bad)
    with pytest.raises(TypeError, match="13 arguments"):
        kernel.detect(*good[:-1])

    good = [np.empty((2, 4)), np.zeros((2, 3, 2)), np.zeros((2, 3)), 1, 0.3, 0.2, 5.0]
    kernel.sector_minima(*good)
    bad = {
        0: [np.empty((2, 0)), np.empty(4), np.empty((3, 4)), np.empty((2, 4), np.float32),
            _read_only(good[0]), np.empty((2, 8))[:, ::2]],
        1: [np.zeros((2, 3, 3)), np.zeros(2), np.zeros((2, 3, 2), np.int64), [[0.0, 0.0]]],
        2: [np.zeros((2, 4)), np.zeros(6), np.zeros((2, 3), np.float32)],
        3: [3, "rectangle"],
        4: [None],
        6: ["far", None],
    }
    assert_rejected(kernel.sector_minima, good, bad)
    with pytest.raises(TypeError, match="7 arguments"):
        kernel.sector_minima(*good, None)

    good = [np.empty((2, 3, 2)), np.zeros((2, 3)), np.ones(3), np.zeros(3), np.zeros(2)]
    kernel.lidar_points(*good)
    bad = {
        0: [np.empty((2, 3, 3)), np.empty((2, 3)), _read_only(good[0]),
            np.empty((2, 3, 2), np.float32)],
        1: [np.zeros((2, 4)), np.zeros(()), np.zeros((2, 3), np.float32), np.zeros((2, 6))[:, ::2]],
        2: [np.ones(4), np.ones((1, 3)), np.ones(3, np.float32)],
        3: [np.zeros(2), None],
        4: [np.zeros(3), np.zeros((1, 2)), (0.0, 0.0)],
    }
    assert_rejected(kernel.lidar_points, good, bad)
    with pytest.raises(TypeError, match="5 arguments"):
        kernel.lidar_points()


@requires_native
def test_outputs_may_be_the_points_themselves():
    """``points_out`` may be ``points`` (detect_points gates sensor_points' new array in
    place); a separate output leaves the input alone."""
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.0, 1.0, (4, 9, 2))
    person = points[:, 2].copy()
    args = [np.empty((4, 9)), np.empty(4), np.empty(4), np.empty((4, 2)), np.empty((4, 2)), None]
    separate, inplace = np.empty_like(points), points.copy()
    obstacle._EXTENSION.detect(separate, *args, points, person, 0.3, 0, 0.25, 0.0)
    obstacle._EXTENSION.detect(inplace, *args, inplace, person, 0.3, 0, 0.25, 0.0)
    assert_same(inplace, separate)
    assert np.isnan(separate[:, 2]).all() and not np.isnan(points).any()


# --------------------------------------------------------------------- switch, import


def test_environment_switch():
    script = ("import numpy as np; from follow_env.controller import obstacle as o; "
              "from follow_env.controller.robot import OutlineConfig; "
              "p = np.array([[[1.0, 0.0], [-1.0, -0.0], [0.0, -0.5]]]); "
              "print(o.NATIVE, o.sector_minima(p, OutlineConfig(), 4, 5.0).tolist())")
    check_native_switch("follow_env.controller.obstacle_native", script,
                        lambda used: f"{used} [[0.75, 0.25, 0.75, 5.0]]",
                        supported=libm_differs(("arctan2",)) is None)
    if not obstacle.NATIVE:
        with pytest.raises(RuntimeError, match="not loaded"), obstacle.use_native(True):
            pass


@requires_native
def test_use_native_restores():
    with obstacle.use_native(False):
        assert obstacle._SWITCH.active is None
        with obstacle.use_native(True):
            assert obstacle._SWITCH.active is obstacle._EXTENSION
        assert obstacle._SWITCH.active is None
    assert obstacle._SWITCH.active is obstacle._EXTENSION


@requires_native
def test_the_import_check_refuses_a_kernel_that_differs():
    real = obstacle._EXTENSION
    assert obstacle._problem(real) is None

    def off_by_one_step(*args):
        real.detect(*args)
        args[2][...] = np.nextafter(args[2], INF)  # the nearest distances, one step up

    wrong = types.SimpleNamespace(ABI=real.ABI, lidar_points=real.lidar_points,
                                  detect=off_by_one_step, sector_minima=real.sector_minima)
    assert "other numbers" in obstacle._problem(wrong)
    stale = types.SimpleNamespace(ABI=real.ABI + 1)
    assert "stale" in obstacle._problem(stale)


def test_a_stale_kernel_is_not_used_at_import():
    """A warning and numpy, or an ImportError when the kernels are required."""
    code = ("import sys, types; name = 'follow_env.controller.obstacle_native'; "
            "sys.modules[name] = types.SimpleNamespace(ABI=-1); "
            "import follow_env.controller.obstacle as o; print(o.NATIVE)")
    env = {key: value for key, value in os.environ.items() if key != "FOLLOW_ENV_NATIVE"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == "False" and "stale" in out.stderr
    out = subprocess.run([sys.executable, "-c", code], env={**env, "FOLLOW_ENV_NATIVE": "1"},
                         capture_output=True, text=True)
    assert out.returncode != 0 and "ImportError" in out.stderr and "stale" in out.stderr


def test_without_the_extension_the_reference_answers():
    """No extension (or FOLLOW_ENV_NATIVE=0): everything works through numpy."""
    code = ("import sys; sys.modules['follow_env.controller.obstacle_native'] = None\n"
            "import numpy as np\n"
            "from follow_env.controller import obstacle as o\n"
            "from follow_env.controller.readings import LidarScan, Readings\n"
            "from follow_env.controller.robot import OutlineConfig\n"
            "scan = LidarScan(angles=np.array([0.0, 1.5]), ranges=np.array([[2.0, 1.0]]))\n"
            "obs = Readings(t=np.zeros(1), camera=None, wheel_speeds=np.zeros((1, 2)),\n"
            "               imu_yaw=np.zeros(1), lidar=scan)\n"
            "reading, points, d = o.detect_points(obs, OutlineConfig())\n"
            "print(o.NATIVE, reading.d.tolist(), o.sector_minima(points, OutlineConfig(), 2,\n"
            "                                                  5.0, d).tolist())\n")
    env = {key: value for key, value in os.environ.items() if key != "FOLLOW_ENV_NATIVE"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True)  # unset: a missing extension is no error
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False [0.75] [[5.0, 0.75]]"


# ---------------------------------------------------------------------- env end to end


@requires_native
@pytest.mark.parametrize("sensors", [None, ["lidar", "ir", "ultrasonic"]],
                         ids=["lidar", "lidar+ir+ultrasonic"])
def test_a_batched_episode_is_the_same_with_the_kernels_on_and_off(sensors):
    """Observations, rewards, terminations and info of a vector env of 4 over 120 steps."""
    from follow_env.envs.vector import PersonFollowVectorEnv

    config = {} if sensors is None else {"sensors": {"obstacle_sensors": sensors}}

    def play(native: bool) -> list:
        steps = []
        with obstacle.use_native(native):
            env = PersonFollowVectorEnv(num_envs=4, config=config)
            try:
                obs, _ = env.reset(seed=7)
                steps.append(obs)
                rng = np.random.default_rng(7)
                for _ in range(120):
                    action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
                    obs, reward, terminated, truncated, info = env.step(action)
                    steps.append((obs, reward, terminated, truncated,
                                  {k: v for k, v in info.items() if isinstance(v, np.ndarray)}))
            finally:
                env.close()
        return steps

    on, off = play(True), play(False)
    assert_same(on[0], off[0], "reset")
    for t, (a, b) in enumerate(zip(on[1:], off[1:])):
        for k in range(4):
            assert np.array_equal(a[k], b[k]), (t, k)
        assert a[4].keys() == b[4].keys()
        for key in a[4]:
            assert np.array_equal(a[4][key], b[4][key], equal_nan=True), (t, key)
