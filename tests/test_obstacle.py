"""Tests of module 1002, obstacle detection (patent [0064]-[0071], docs/design.md §2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from follow_env.config import ConfigError
from follow_env.controller.obstacle import (
    NO_OBSTACLE,
    ObstacleReading,
    clusters,
    detect,
    lidar_points,
    nearest_obstacle,
    outline_distance,
    ring_points,
    sector_minima,
)
from follow_env.controller.readings import LidarScan, RangeRing, Readings
from follow_env.controller.robot import OutlineConfig

CIRCLE = OutlineConfig(shape="circle", radius=0.25)
RECT = OutlineConfig(shape="rectangle", length=0.6, width=0.4)  # half extents (0.3, 0.2)


def _one(point: tuple[float, float], outline: OutlineConfig) -> ObstacleReading:
    return nearest_obstacle(np.array([point]), outline)


def _observation(**sensors: object) -> Readings:
    return Readings(t=0.0, camera=None, wheel_speeds=np.zeros(2), imu_yaw=0.0, **sensors)


# ------------------------------------------------------------- theta sign conventions
def test_obstacle_ahead_gives_theta_pi():
    """[0071]: r points from the obstacle to the robot. Circle R = 0.25, point (1, 0):
    d = 1 - 0.25 = 0.75, r = (0.25, 0) - (1, 0) = (-0.75, 0) (backwards), theta = pi."""
    reading = _one((1.0, 0.0), CIRCLE)
    assert reading.d == pytest.approx(0.75)
    assert reading.theta == pytest.approx(math.pi)
    np.testing.assert_allclose(reading.r, [-0.75, 0.0], atol=1e-12)
    np.testing.assert_allclose(reading.point, [1.0, 0.0])


def test_obstacle_on_the_right_gives_theta_plus_half_pi():
    """[0071], Y left by the right-hand rule: an obstacle on the right (0, -1) gives r
    pointing left, r = (0, -0.25) - (0, -1) = (0, 0.75), theta = +pi/2."""
    reading = _one((0.0, -1.0), CIRCLE)
    assert reading.d == pytest.approx(0.75)
    assert reading.theta == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(reading.r, [0.0, 0.75], atol=1e-12)


@pytest.mark.parametrize(
    ("point", "theta"),
    [
        ((0.0, 1.0), -math.pi / 2),  # left -> r points right
        ((-1.0, 0.0), 0.0),  # behind -> r points forward
        ((1.0, 1.0), -3 * math.pi / 4),  # front-left -> r = (-1, -1)/sqrt2 * d
    ],
)
def test_theta_other_directions(point, theta):
    """[0071]: theta = atan2(ry, rx) with r from obstacle to robot; e.g. (1, 1):
    |q| = 1.4142136, d = 1.1642136, r along (-1, -1): theta = atan2(-1, -1) = -3pi/4."""
    reading = _one(point, CIRCLE)
    assert reading.theta == pytest.approx(theta, abs=1e-12)
    assert reading.d == pytest.approx(math.hypot(*point) - 0.25)


def test_theta_pi_not_minus_pi():
    """theta lies in (-pi, pi]: dead ahead is +pi (no -0.0 sneaks into atan2)."""
    assert _one((2.0, 0.0), CIRCLE).theta == math.pi
    assert _one((2.0, 0.0), RECT).theta == math.pi
    assert _one((-2.0, 0.0), RECT).theta == 0.0


# --------------------------------------------------------------- outline distances
def test_rectangle_outline_distances_by_hand():
    """[0065]: shortest distance from the robot OUTLINE; rectangle 0.6 x 0.4, half (0.3, 0.2).

    (1.0, 0.1): front face, d = 1.0 - 0.3 = 0.7, closest (0.3, 0.1)
    (0.7, 0.5): corner region, delta = (0.7 - 0.3, 0.5 - 0.2) = (0.4, 0.3), d = 0.5,
                closest (0.3, 0.2)
    (0.0, -0.5): right face, d = 0.5 - 0.2 = 0.3, closest (0, -0.2)
    (-0.5, 0.0): rear face, d = 0.5 - 0.3 = 0.2, closest (-0.3, 0)
    (0.25, 0.0): inside, d = 0; nearest face: slack (0.3-0.25, 0.2-0) = (0.05, 0.2) ->
                 front face, closest (0.3, 0)
    (0.0, 0.15): inside, slack (0.3, 0.05) -> left face, closest (0, 0.2)
    """
    points = np.array([[1.0, 0.1], [0.7, 0.5], [0.0, -0.5], [-0.5, 0.0], [0.25, 0.0], [0.0, 0.15]])
    d, closest = outline_distance(points, RECT)
    np.testing.assert_allclose(d, [0.7, 0.5, 0.3, 0.2, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        closest,
        [[0.3, 0.1], [0.3, 0.2], [0.0, -0.2], [-0.3, 0.0], [0.3, 0.0], [0.0, 0.2]],
        atol=1e-12,
    )


def test_rectangle_readings_by_hand():
    """[0071] on a rectangle outline: r = closest - point.

    corner (0.7, 0.5): r = (0.3, 0.2) - (0.7, 0.5) = (-0.4, -0.3), d = 0.5,
                       theta = atan2(-0.3, -0.4) = -2.4980915
    right (0.0, -0.5): r = (0, -0.2) - (0, -0.5) = (0, 0.3), theta = +pi/2
    """
    corner = _one((0.7, 0.5), RECT)
    assert corner.d == pytest.approx(0.5)
    assert corner.theta == pytest.approx(-2.4980915, abs=1e-7)
    np.testing.assert_allclose(corner.r, [-0.4, -0.3], atol=1e-12)
    right = _one((0.0, -0.5), RECT)
    assert right.theta == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(right.r, [0.0, 0.3], atol=1e-12)


def test_circle_outline_distances_by_hand():
    """[0065] circle R = 0.25: d = max(|q| - R, 0); closest = R q/|q|.

    (0.6, 0.8): |q| = 1, d = 0.75, closest (0.15, 0.2); (0.1, 0): inside, d = 0,
    closest (0.25, 0).
    """
    d, closest = outline_distance(np.array([[0.6, 0.8], [0.1, 0.0]]), CIRCLE)
    np.testing.assert_allclose(d, [0.75, 0.0], atol=1e-12)
    np.testing.assert_allclose(closest, [[0.15, 0.2], [0.25, 0.0]], atol=1e-12)


def test_contact_gives_zero_d_and_a_pushing_direction():
    """In contact (point inside the outline) d = 0, r = (0, 0), and theta still points from
    the obstacle into the robot: a point at (0.1, 0) inside the front -> theta = pi;
    the robot centre itself -> the documented default, pi (as if dead ahead)."""
    for outline in (CIRCLE, RECT):
        reading = _one((0.1, 0.0), outline)
        assert reading.d == 0.0
        np.testing.assert_array_equal(reading.r, [0.0, 0.0])
        assert reading.theta == pytest.approx(math.pi)
    assert _one((0.0, 0.0), CIRCLE).theta == pytest.approx(math.pi)
    assert _one((0.0, -0.15), RECT).theta == pytest.approx(math.pi / 2)  # right face


def test_nearest_obstacle_picks_the_minimum():
    """[0065] shortest distance over all points; rectangle: (2, 0) -> 1.7, (0.7, 0.5) -> 0.5,
    (0, -0.5) -> 0.3: the nearest is (0, -0.5), d = 0.3. Non-finite rows are ignored."""
    points = np.array([[2.0, 0.0], [0.7, 0.5], [np.nan, 0.0], [0.0, -0.5], [np.inf, 1.0]])
    reading = nearest_obstacle(points, RECT)
    assert reading.d == pytest.approx(0.3)
    np.testing.assert_allclose(reading.point, [0.0, -0.5])


def test_no_points_gives_no_obstacle():
    """Nothing seen: d = inf, theta = nan, r and point nan."""
    for points in (np.empty((0, 2)), np.array([[np.nan, np.nan]])):
        reading = nearest_obstacle(points, CIRCLE)
        assert reading is NO_OBSTACLE
        assert reading.d == math.inf
        assert math.isnan(reading.theta)
        assert np.isnan(reading.r).all()
        assert np.isnan(reading.point).all()


# ----------------------------------------------------------------------- sensors
def test_lidar_points_by_hand():
    """[0065] 2D lidar: origin (0.1, 0); beams 0 (1 m), pi/2 (nan), pi (2 m), -pi/2 (inf):
    points (0.1 + 1, 0) = (1.1, 0) and (0.1 - 2, 0) = (-1.9, 0); one row per beam, nan rows
    for the beams without a return."""
    scan = LidarScan(
        angles=np.array([0.0, math.pi / 2, math.pi, -math.pi / 2]),
        ranges=np.array([1.0, np.nan, 2.0, np.inf]),
        origin=np.array([0.1, 0.0]),
    )
    nan = math.nan
    expected = [[1.1, 0.0], [nan, nan], [-1.9, 0.0], [nan, nan]]
    np.testing.assert_allclose(lidar_points(scan), expected, atol=1e-12)


def test_ir_ring_points_by_hand():
    """[0065] IR ring: mount + range * dir. (0.25, 0) facing 0 with 0.5 m -> (0.75, 0);
    (0, 0.25) facing pi/2 with 0.3 m -> (0, 0.55); a nan beam gives a nan row."""
    ring = RangeRing(
        positions=np.array([[0.25, 0.0], [0.0, 0.25], [-0.25, 0.0]]),
        directions=np.array([0.0, math.pi / 2, math.pi]),
        ranges=np.array([0.5, 0.3, np.nan]),
        half_angle=0.0,
        kind="ir",
    )
    np.testing.assert_allclose(ring_points(ring), [[0.75, 0.0], [0.0, 0.55], [math.nan] * 2],
                               atol=1e-12)


def test_ultrasonic_cone_uses_the_arc_point_nearest_the_robot():
    """Ultrasonic cone ([0065]; choice documented in obstacle.py): an echo at rho = 1 from a
    sensor at (0.25, 0) facing 0 with half-angle 0.26 lies on the arc; the conservative
    point is the arc edge: (0.25 + cos 0.26, sin 0.26) = (0.25 + 0.9663900, 0.2570806),
    |.| = 1.2432598 < 1.25 (the axis point), d = 1.2432598 - 0.25 = 0.9932598."""
    ring = RangeRing(
        positions=np.array([[0.25, 0.0]]),
        directions=np.array([0.0]),
        ranges=np.array([1.0]),
        half_angle=0.26,
        kind="ultrasonic",
    )
    points = ring_points(ring)
    np.testing.assert_allclose(np.abs(points), [[1.2163900, 0.2570806]], atol=1e-7)
    reading = nearest_obstacle(points, CIRCLE)
    assert reading.d == pytest.approx(0.9932598, abs=1e-7)


def test_ultrasonic_cone_containing_the_centre_direction():
    """A cone whose arc crosses the line back through the robot centre: a sensor at (0.25, 0)
    facing pi (inward), rho = 1: the nearest arc point is (0.25 - 1, 0) = (-0.75, 0)."""
    ring = RangeRing(
        positions=np.array([[0.25, 0.0]]),
        directions=np.array([math.pi]),
        ranges=np.array([1.0]),
        half_angle=0.26,
        kind="ultrasonic",
    )
    np.testing.assert_allclose(ring_points(ring), [[-0.75, 0.0]], atol=1e-12)


def test_ultrasonic_cone_on_a_rectangle_by_hand():
    """Rectangle half (0.3, 0.2), sensor on the front face (0.3, 0) facing 0, half-angle 0.26,
    rho = 1: arc edge (0.3 + 0.9663900, +-0.2570806) is beside the box by 0.2570806 - 0.2:
    d = hypot(0.9663900, 0.0570806) = 0.9680743 < 1.0 (the axis point)."""
    ring = RangeRing(
        positions=np.array([[0.3, 0.0]]),
        directions=np.array([0.0]),
        ranges=np.array([1.0]),
        half_angle=0.26,
        kind="ultrasonic",
    )
    reading = nearest_obstacle(ring_points(ring, RECT), RECT)
    assert reading.d == pytest.approx(0.9680743, abs=1e-7)


_mount_angle = st.floats(-math.pi, math.pi)


@settings(max_examples=100, deadline=None)
@given(
    _mount_angle,
    st.floats(-1.0, 1.0),
    st.floats(0.05, 0.6),
    st.floats(0.05, 3.0),
    st.sampled_from([CIRCLE, RECT]),
)
def test_ultrasonic_point_is_conservative(bearing, skew, half_angle, rho, outline):
    """The chosen cone point is at range rho from the mount within the cone, never farther
    from the outline than the axis point, and (arc outside the outline) no farther than the
    nearest of 2001 points sampled densely along the arc."""
    mount = np.array([[0.25 * math.cos(bearing), 0.25 * math.sin(bearing)]])
    axis = bearing + skew
    ring = RangeRing(
        positions=mount,
        directions=np.array([axis]),
        ranges=np.array([rho]),
        half_angle=half_angle,
        kind="ultrasonic",
    )
    point = ring_points(ring, outline)
    axis_point = mount + rho * np.array([[math.cos(axis), math.sin(axis)]])
    d_cone, _ = outline_distance(point, outline)
    d_axis, _ = outline_distance(axis_point, outline)
    assert d_cone[0] <= d_axis[0] + 1e-12
    sweep = axis + np.linspace(-half_angle, half_angle, 2001)
    dense, _ = outline_distance(
        mount + rho * np.column_stack((np.cos(sweep), np.sin(sweep))), outline
    )
    if dense.min() > 0.0:
        assert d_cone[0] <= dense.min() + 1e-9
    offset = point[0] - mount[0]
    assert math.hypot(*offset) == pytest.approx(rho)
    off_axis = math.atan2(
        math.sin(math.atan2(offset[1], offset[0]) - axis),
        math.cos(math.atan2(offset[1], offset[0]) - axis),
    )
    assert abs(off_axis) <= half_angle + 1e-9


def test_detect_pools_the_named_fitted_sensors():
    """[0065]: any of the sensors; detect() takes the union of the named, fitted ones.

    lidar sees (2, 0) -> d = 1.75 (circle 0.25); IR sees (0, -0.25) + 0.5*(0, -1) =
    (0, -0.75) -> d = 0.5, theta = +pi/2 (obstacle on the right).
    """
    lidar = LidarScan(angles=np.array([0.0]), ranges=np.array([2.0]))
    ir = RangeRing(
        positions=np.array([[0.0, -0.25]]),
        directions=np.array([-math.pi / 2]),
        ranges=np.array([0.5]),
    )
    obs = _observation(lidar=lidar, ir=ir)
    both = detect(obs, CIRCLE)
    assert both.d == pytest.approx(0.5)
    assert both.theta == pytest.approx(math.pi / 2)
    only_lidar = detect(obs, CIRCLE, ("lidar",))
    assert only_lidar.d == pytest.approx(1.75)
    assert only_lidar.theta == pytest.approx(math.pi)
    assert detect(obs, CIRCLE, ("ultrasonic",)) is NO_OBSTACLE  # named but not fitted
    assert detect(_observation(), CIRCLE) is NO_OBSTACLE


def test_detect_rejects_unknown_sensor_names():
    """An unknown sensor name raises ConfigError naming the choices."""
    with pytest.raises(ConfigError, match="lidar"):
        detect(_observation(), CIRCLE, ("sonar",))


# ------------------------------------------------------------------ sector minima
def test_sector_minima_by_hand():
    """Extension: 4 sectors of width pi/2 starting at -pi; circle R = 0.25.

    (1, 0): bearing 0 -> k = floor((0 + pi) / (pi/2)) = 2, d = 0.75
    (-1, 0): bearing pi -> k = 4 mod 4 = 0, d = 0.75
    (0, -2): bearing -pi/2 -> k = 1, d = 1.75
    (0, -0.5): bearing -pi/2 -> k = 1, d = 0.25 (minimum of sector 1)
    sector 3 (bearings [pi/2, pi)) is empty -> range_max = 5; (10, 0) is capped at 5.
    """
    points = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, -2.0], [0.0, -0.5], [10.0, 0.0]])
    np.testing.assert_allclose(sector_minima(points, CIRCLE, 4, 5.0), [0.75, 0.25, 0.75, 5.0])
    np.testing.assert_array_equal(sector_minima(np.empty((0, 2)), CIRCLE, 3, 5.0), [5.0] * 3)
    with pytest.raises(ValueError, match="n_sectors"):
        sector_minima(points, CIRCLE, 0, 5.0)


# ------------------------------------------------------------------------ clusters
def test_clusters_split_at_gaps_and_wrap_around():
    """Extension: points split where consecutive (bearing-ordered) points are > 0.3 apart.

    Front group (1, -0.1), (1, 0.1): d = |(1, 0.1)| - 0.25 = 1.0049876 - 0.25 = 0.7549876.
    Right group (0, -2): d = 1.75. Rear group across the +-pi seam: (-0.8, 0.1), (-0.8,
    -0.1) are 0.2 apart -> one cluster, d = 0.8062258 - 0.25 = 0.5562258.
    Nearest first: rear, front, right.
    """
    points = np.array([[1.0, -0.1], [1.0, 0.1], [0.0, -2.0], [-0.8, 0.1], [-0.8, -0.1]])
    groups = clusters(points, CIRCLE, gap=0.3)
    assert [g.d for g in groups] == pytest.approx([0.5562258, 0.7549876, 1.75], abs=1e-7)
    assert groups[0].point[0] == pytest.approx(-0.8)
    assert groups[2].theta == pytest.approx(math.pi / 2)
    assert clusters(np.empty((0, 2)), CIRCLE) == []
    single = clusters(np.array([[1.0, 0.0]]), CIRCLE)
    assert len(single) == 1 and single[0].d == pytest.approx(0.75)


# ------------------------------------------------------------------------ properties
_xy = st.floats(-3.0, 3.0, allow_nan=False, allow_subnormal=False)
_points = st.lists(st.tuples(_xy, _xy), min_size=1, max_size=30).map(np.array)
_outlines = st.one_of(
    st.builds(OutlineConfig, shape=st.just("circle"), radius=st.floats(0.05, 1.0)),
    st.builds(
        OutlineConfig,
        shape=st.just("rectangle"),
        length=st.floats(0.05, 1.5),
        width=st.floats(0.05, 1.5),
    ),
)


def _inside(points: np.ndarray, outline: OutlineConfig) -> np.ndarray:
    if outline.shape == "circle":
        return np.hypot(points[:, 0], points[:, 1]) <= outline.radius
    return (np.abs(points[:, 0]) <= 0.5 * outline.length) & (
        np.abs(points[:, 1]) <= 0.5 * outline.width
    )


def _boundary(outline: OutlineConfig, n: int = 4000) -> np.ndarray:
    """Dense samples of the outline boundary, for a brute-force distance."""
    if outline.shape == "circle":
        a = np.linspace(-math.pi, math.pi, n)
        return outline.radius * np.column_stack((np.cos(a), np.sin(a)))
    hx, hy = 0.5 * outline.length, 0.5 * outline.width
    s = np.linspace(-1.0, 1.0, n // 4)
    return np.concatenate(
        [
            np.column_stack((np.full_like(s, hx), hy * s)),
            np.column_stack((np.full_like(s, -hx), hy * s)),
            np.column_stack((hx * s, np.full_like(s, hy))),
            np.column_stack((hx * s, np.full_like(s, -hy))),
        ]
    )


@settings(max_examples=150, deadline=None)
@given(_points, _outlines)
def test_outline_distance_is_nonnegative_and_zero_only_inside(points, outline):
    """[0065]: d >= 0; d == 0 exactly on/inside the outline; outside, d matches a brute-force
    distance to the boundary and |q - closest| == d with closest on the boundary."""
    d, closest = outline_distance(points, outline)
    inside = _inside(points, outline)
    assert (d >= 0.0).all()
    assert (d[inside] == 0.0).all()
    assert (d[~inside] > 0.0).all()
    boundary = _boundary(outline)
    brute = np.min(np.linalg.norm(points[:, None, :] - boundary[None], axis=2), axis=1)
    spacing = 2.0 * (outline.length + outline.width + 2 * math.pi * outline.radius) / 4000
    out = ~inside
    assert (d[out] <= brute[out] + 1e-9).all()
    assert (brute[out] - d[out] <= spacing).all()
    np.testing.assert_allclose(np.linalg.norm(points - closest, axis=1)[out], d[out], atol=1e-9)
    on_boundary, _ = outline_distance(closest, outline)
    np.testing.assert_allclose(on_boundary, 0.0, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(_points, _outlines)
def test_reading_is_the_minimum_over_points(points, outline):
    """[0071]: d is the minimum outline distance over all points; r has length d and angle
    theta; outside the outline the obstacle point plus r lands on the outline."""
    reading = nearest_obstacle(points, outline)
    d, _ = outline_distance(points, outline)
    assert reading.d == pytest.approx(d.min(), abs=1e-12)
    assert -math.pi < reading.theta <= math.pi
    np.testing.assert_allclose(
        reading.r,
        reading.d * np.array([math.cos(reading.theta), math.sin(reading.theta)]),
        atol=1e-12,
    )
    if reading.d > 0.0:
        landed, _ = outline_distance((reading.point + reading.r)[None], outline)
        assert landed[0] == pytest.approx(0.0, abs=1e-9)
    minima = sector_minima(points, outline, 8, 10.0)
    assert minima.min() == pytest.approx(min(d.min(), 10.0), abs=1e-12)
    groups = clusters(points, outline, gap=0.3)
    assert groups[0].d == pytest.approx(d.min(), abs=1e-12)


def test_lidar_scan_is_a_value():
    """A scan's arrays are read-only copies: a driver cannot refill one scan in place, so
    consumers that cache per scan object (lidar_points) never see stale data."""
    ranges = np.array([0.6])
    scan = LidarScan(angles=np.array([0.0]), ranges=ranges)
    ranges[0] = 2.0  # the caller's array, not the scan's
    np.testing.assert_allclose(lidar_points(scan), [[0.6, 0.0]])
    with pytest.raises(ValueError):
        scan.ranges[0] = 2.0
