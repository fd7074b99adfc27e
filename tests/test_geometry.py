"""Tests of follow_env.geometry: shapes, ray casting, distances and the exact outline clearance.

The clearance is the patent's ``d``: the shortest distance between the robot outline and the
obstacle outline ([0065], [0071]). Every expected number is worked out by hand in a comment.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from follow_env.config import ConfigError
from follow_env.controller.robot import OutlineConfig
from follow_env.geometry import (
    StaticGeometry,
    box_corners,
    cyclic_next,
    distance_to_geometry,
    outline_clearance,
    ray_cast,
    robot_outline_polygon,
    segment_blocked,
    wall_corners,
)

CIRCLE = OutlineConfig(shape="circle", radius=0.25)
RECT = OutlineConfig(shape="rectangle", length=0.6, width=0.4)


def pillar_and_wall() -> StaticGeometry:
    """A circle at (3, 0) r = 1 and a wall x = 5 from y = -2 to 2, 0.2 thick (face at 4.9)."""
    return StaticGeometry.from_obstacles(circles=[(3.0, 0.0, 1.0)],
                                         walls=[(5.0, -2.0, 5.0, 2.0, 0.2)])


# --------------------------------------------------------------------------------- shapes


def test_box_corners_rotated_by_hand():
    # box centre (1, 2), w = 2, h = 1, angle 90 deg: R(90)(x, y) = (-y, x)
    # (-1, -0.5) -> (0.5, -1) + (1, 2) = (1.5, 1); (1, -0.5) -> (0.5, 1) -> (1.5, 3)
    # (1, 0.5) -> (-0.5, 1) -> (0.5, 3);       (-1, 0.5) -> (-0.5, -1) -> (0.5, 1)
    corners = box_corners(1.0, 2.0, 2.0, 1.0, math.pi / 2)
    np.testing.assert_allclose(corners, [[1.5, 1.0], [1.5, 3.0], [0.5, 3.0], [0.5, 1.0]],
                               atol=1e-12)


def test_wall_corners_by_hand():
    # centre line (0, 0)-(4, 0), thickness 0.2: y in [-0.1, 0.1], x in [0, 4], flat ends
    corners = wall_corners(0.0, 0.0, 4.0, 0.0, 0.2)
    np.testing.assert_allclose(corners, [[0, -0.1], [4, -0.1], [4, 0.1], [0, 0.1]], atol=1e-12)


def test_from_obstacles_layout():
    static = StaticGeometry.from_obstacles(circles=[(0, 0, 1)], boxes=[(5, 5, 1, 1, 0.3)],
                                           walls=[(0, 3, 4, 3, 0.1)])
    assert static.circles.shape == (1, 3)
    assert static.segments.shape == (8, 4)  # 4 edges per box and per wall
    np.testing.assert_array_equal(static.poly_index, [0, 0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_array_equal(static.poly_starts, [0, 4])
    assert static.n_primitives == 9
    for polygon in static.polygons:  # counter-clockwise: positive shoelace area
        x, y = polygon[:, 0], polygon[:, 1]
        assert np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y) > 0.0


def test_from_polygons_reorients_clockwise_input():
    clockwise = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
    static = StaticGeometry.from_polygons(polygons=[clockwise])
    np.testing.assert_allclose(static.polygons[0], clockwise[::-1])


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"circles": [(0, 0, 1), (1, 1, -0.5)]}, "circles[1].radius"),
    ({"boxes": [(0, 0, 0.0, 1.0, 0.0)]}, "boxes[0].size"),
    ({"walls": [(0, 0, 1, 0, 0.0)]}, "walls[0].thickness"),
    ({"walls": [(1, 1, 1, 1, 0.1)]}, "walls[0]"),
])
def test_bad_obstacles_name_the_entry(kwargs, field):
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        StaticGeometry.from_obstacles(**kwargs)


def test_non_convex_polygon_rejected():
    arrow = np.array([[0, 0], [2, 0], [1, 0.5], [2, 1], [0, 1]], dtype=float)
    with pytest.raises(ConfigError, match=r"polygons\[0\]: must be convex"):
        StaticGeometry.from_polygons(polygons=[arrow])


# ------------------------------------------------------------------------------ ray_cast


def test_ray_to_circle_by_hand():
    # from the origin along +x to the circle at (3, 0) r = 1: 3 - 1 = 2
    t = ray_cast(np.zeros(2), np.array([0.0]), 10.0, pillar_and_wall())
    assert t[0] == pytest.approx(2.0, abs=1e-12)


def test_ray_to_wall_by_hand():
    # from (0, 1.5) along +x, above the circle: the wall face x = 5 - 0.1 = 4.9
    t = ray_cast(np.array([0.0, 1.5]), np.array([0.0]), 10.0, pillar_and_wall())
    assert t[0] == pytest.approx(4.9, abs=1e-12)
    # slanted from (0, 1.5) toward (4.9, 1.9) (below the wall's end y = 2, above the circle
    # top y = 1): length hypot(4.9, 0.4) = 4.916299
    t = ray_cast(np.array([0.0, 1.5]), np.array([math.atan2(0.4, 4.9)]), 10.0,
                 pillar_and_wall())
    assert t[0] == pytest.approx(math.hypot(4.9, 0.4), abs=1e-12)


def test_tangent_ray_touches_circle():
    # circle (3, 1) r = 1 touches the x axis at (3, 0): the +x ray hits at 3
    static = StaticGeometry.from_obstacles(circles=[(3.0, 1.0, 1.0)])
    assert ray_cast(np.zeros(2), np.array([0.0]), 10.0, static)[0] == pytest.approx(3.0)


def test_misses_behind_max_range_and_empty():
    static = pillar_and_wall()
    # straight up from the origin: nothing (the wall spans y in [-2, 2] at x = 5)
    assert ray_cast(np.zeros(2), np.array([math.pi / 2]), 10.0, static)[0] == math.inf
    # from (5.5, 0) along +x: the wall and the circle are behind
    assert ray_cast(np.array([5.5, 0.0]), np.array([0.0]), 10.0, static)[0] == math.inf
    # the circle at 2 m is beyond max_range 1.5
    assert ray_cast(np.zeros(2), np.array([0.0]), 1.5, static)[0] == math.inf
    assert ray_cast(np.zeros(2), np.array([0.0]), 10.0, StaticGeometry.empty())[0] == math.inf


def test_origin_inside_obstacle_reads_zero():
    # (3, 0) is the circle centre, (5, 0) is inside the wall: solid obstacles read 0
    t = ray_cast(np.array([[3.0, 0.0], [5.0, 0.0], [0.0, 0.0]]), np.array([0.0, 1.0, 0.0]),
                 10.0, pillar_and_wall())
    np.testing.assert_allclose(t, [0.0, 0.0, 2.0])


def test_ray_grazing_a_wall_corner():
    # wall y in [-0.1, 0.1], x in [0, 4]; from (-1, 0.1) along +x the ray runs along the top
    # face (parallel, ignored) and hits the left edge at its end point (0, 0.1): t = 1
    static = StaticGeometry.from_obstacles(walls=[(0.0, 0.0, 4.0, 0.0, 0.2)])
    assert ray_cast(np.array([-1.0, 0.1]), np.array([0.0]), 10.0, static)[0] == \
        pytest.approx(1.0)


def test_dynamic_circles_and_per_ray_origins():
    static = pillar_and_wall()
    # a pedestrian at (1, 0) r = 0.5 is hit first: 1 - 0.5 = 0.5
    dynamic = np.array([[1.0, 0.0, 0.5]])
    assert ray_cast(np.zeros(2), np.array([0.0]), 10.0, static, dynamic)[0] == \
        pytest.approx(0.5)
    # per-ray origins give the same as one shared origin each
    directions = np.linspace(-math.pi, math.pi, 17)
    origins = np.array([[-1.0, 0.3]] * 17)
    np.testing.assert_array_equal(ray_cast(origins, directions, 10.0, static, dynamic),
                                  ray_cast(origins[0], directions, 10.0, static, dynamic))


# ------------------------------------------------------------------------ line of sight


def test_segment_blocked_by_pillar_and_pedestrian():
    static = StaticGeometry.from_obstacles(circles=[(2.0, 0.0, 0.3)])
    assert segment_blocked(np.zeros(2), np.array([4.0, 0.0]), static)
    assert not segment_blocked(np.zeros(2), np.array([4.0, 2.0]), static)
    # the segment ends before the pillar's near side (1.7)
    assert not segment_blocked(np.zeros(2), np.array([1.6, 0.0]), static)
    pedestrian = np.array([[2.0, 1.0, 0.25]])
    assert segment_blocked(np.zeros(2), np.array([4.0, 2.0]), static, pedestrian)


# ------------------------------------------------------------------- distance_to_geometry


def test_distance_to_geometry_by_hand():
    static = pillar_and_wall()
    points = np.array([[0.0, 0.0], [5.0, 0.5], [0.0, 3.0]])
    d, nearest = distance_to_geometry(points, static)
    # (0, 0): circle 3 - 1 = 2 at (2, 0); wall face 4.9 is farther
    # (5, 0.5): inside the wall -> 0, nearest = the point itself
    # (0, 3): circle: hypot(3, 3) - 1 = 3.242641; wall corner (4.9, 2): hypot(4.9, 1) = 5.0010
    np.testing.assert_allclose(d, [2.0, 0.0, math.hypot(3, 3) - 1.0], atol=1e-12)
    s = 1.0 / math.sqrt(2.0)
    np.testing.assert_allclose(nearest, [[2.0, 0.0], [5.0, 0.5], [3.0 - s, s]], atol=1e-12)


def test_distance_with_nothing_is_inf():
    d, nearest = distance_to_geometry(np.zeros((2, 2)), StaticGeometry.empty())
    assert np.isinf(d).all() and np.isnan(nearest).all()


# ---------------------------------------------------------------------- outline polygon


def test_robot_outline_polygon():
    # rectangle 0.6 x 0.4 at (1, 2) facing +y: X along world y, so corners (1 +- 0.2, 2 +- 0.3)
    corners = robot_outline_polygon(RECT, np.array([1.0, 2.0, math.pi / 2]))
    np.testing.assert_allclose(corners, [[1.2, 1.7], [1.2, 2.3], [0.8, 2.3], [0.8, 1.7]],
                               atol=1e-12)
    ring = robot_outline_polygon(CIRCLE, np.array([0.0, 0.0, 0.0]), n_circle=8)
    assert ring.shape == (8, 2)
    np.testing.assert_allclose(np.hypot(ring[:, 0], ring[:, 1]), 0.25)
    np.testing.assert_allclose(ring[0], [0.25, 0.0])


# --------------------------------------------------------------------- outline_clearance


def test_circle_outline_clearance_by_hand():
    # centre distance to the circle at (3, 0) r = 1 is 2; minus the robot radius 0.25 = 1.75
    d, obstacle_point, robot_point = outline_clearance(CIRCLE, np.zeros(3), pillar_and_wall())
    assert d == pytest.approx(1.75)
    np.testing.assert_allclose(obstacle_point, [2.0, 0.0])
    np.testing.assert_allclose(robot_point, [0.25, 0.0])


def test_rectangle_clearance_to_circle_by_hand():
    # box |X| <= 0.3, |Y| <= 0.2; circle (1, 0.5) r = 0.2: nearest box point is the corner
    # (0.3, 0.2); hypot(0.7, 0.3) = 0.761577 - 0.2 = 0.561577
    static = StaticGeometry.from_obstacles(circles=[(1.0, 0.5, 0.2)])
    d, obstacle_point, robot_point = outline_clearance(RECT, np.zeros(3), static)
    assert d == pytest.approx(math.hypot(0.7, 0.3) - 0.2)
    np.testing.assert_allclose(robot_point, [0.3, 0.2])
    np.testing.assert_allclose(obstacle_point, np.array([1.0, 0.5]) - 0.2 * np.array(
        [0.7, 0.3]) / math.hypot(0.7, 0.3))
    # facing +y the long half-length 0.3 points at a circle (0, 1) r = 0.2: 1 - 0.3 - 0.2
    static = StaticGeometry.from_obstacles(circles=[(0.0, 1.0, 0.2)])
    d, _, robot_point = outline_clearance(RECT, np.array([0.0, 0.0, math.pi / 2]), static)
    assert d == pytest.approx(0.5)
    np.testing.assert_allclose(robot_point, [0.0, 0.3], atol=1e-12)


def test_rectangle_clearance_to_wall_by_hand():
    # wall along y = 1, 0.2 thick: face y = 0.9
    static = StaticGeometry.from_obstacles(walls=[(-5.0, 1.0, 5.0, 1.0, 0.2)])
    # yaw 0: half-width 0.2 -> 0.9 - 0.2 = 0.7
    assert outline_clearance(RECT, np.zeros(3), static)[0] == pytest.approx(0.7)
    # yaw 45 deg: corner (0.3, 0.2) goes to ((0.3 - 0.2) / sqrt 2, (0.3 + 0.2) / sqrt 2) =
    # (0.070711, 0.353553) -> d = 0.9 - 0.353553 = 0.546447
    d, _, robot_point = outline_clearance(RECT, np.array([0.0, 0.0, math.pi / 4]), static)
    assert d == pytest.approx(0.9 - 0.5 / math.sqrt(2.0))
    np.testing.assert_allclose(robot_point, [0.1 / math.sqrt(2), 0.5 / math.sqrt(2)])


def test_rectangle_clearance_vertex_to_face_by_hand():
    # a 0.4 x 0.4 box at (1, 0) turned 45 deg points a vertex at x = 1 - 0.2 sqrt(2) =
    # 0.717157 toward the robot's front face x = 0.3: d = 0.417157
    static = StaticGeometry.from_obstacles(boxes=[(1.0, 0.0, 0.4, 0.4, math.pi / 4)])
    d, obstacle_point, robot_point = outline_clearance(RECT, np.zeros(3), static)
    assert d == pytest.approx(0.7 - 0.2 * math.sqrt(2.0))
    np.testing.assert_allclose(obstacle_point, [1.0 - 0.2 * math.sqrt(2.0), 0.0], atol=1e-12)
    np.testing.assert_allclose(robot_point, [0.3, 0.0], atol=1e-12)


def test_rectangle_overlaps_give_zero():
    # a thin wall crossing the robot like a plus sign: no vertex of either inside the other
    crossing = StaticGeometry.from_obstacles(walls=[(0.0, -2.0, 0.0, 2.0, 0.1)])
    d, obstacle_point, robot_point = outline_clearance(RECT, np.zeros(3), crossing)
    assert d == 0.0
    np.testing.assert_allclose(obstacle_point, robot_point)
    assert abs(robot_point[0]) <= 0.05 + 1e-12 and abs(robot_point[1]) <= 0.2 + 1e-12
    # the robot entirely inside a big box
    inside = StaticGeometry.from_obstacles(boxes=[(0.0, 0.0, 4.0, 4.0, 0.0)])
    assert outline_clearance(RECT, np.zeros(3), inside)[0] == 0.0
    # overlapping a circle
    circle = StaticGeometry.from_obstacles(circles=[(0.4, 0.0, 0.2)])
    assert outline_clearance(RECT, np.zeros(3), circle)[0] == 0.0
    assert outline_clearance(CIRCLE, np.zeros(3), circle)[0] == 0.0


def test_clearance_without_obstacles_is_inf():
    for outline in (CIRCLE, RECT):
        d, obstacle_point, robot_point = outline_clearance(outline, np.zeros(3),
                                                           StaticGeometry.empty())
        assert d == math.inf and np.isnan(obstacle_point).all() and np.isnan(robot_point).all()


def test_dynamic_circles_count_for_clearance():
    # a pedestrian at (0, -1) r = 0.25 is nearer than the pillar: 1 - 0.2 - 0.25 = 0.55
    d, _, _ = outline_clearance(RECT, np.zeros(3), pillar_and_wall(), np.array([[0, -1, 0.25]]))
    assert d == pytest.approx(0.55)


# ------------------------------------------------------------------------- properties

coords = st.floats(-4.0, 4.0, allow_nan=False)


@st.composite
def worlds(draw):
    """Random circles, boxes and walls in a 8 x 8 m square."""
    circles = draw(st.lists(st.tuples(coords, coords, st.floats(0.1, 1.0)), max_size=4))
    boxes = draw(st.lists(st.tuples(coords, coords, st.floats(0.1, 2.0), st.floats(0.1, 2.0),
                                    st.floats(-math.pi, math.pi)), max_size=3))
    walls = draw(st.lists(st.tuples(coords, coords, coords, coords, st.floats(0.1, 0.3))
                          .filter(lambda w: math.hypot(w[2] - w[0], w[3] - w[1]) > 0.1),
                          max_size=2))
    return StaticGeometry.from_obstacles(circles, boxes, walls)


def on_boundary(point: np.ndarray, static: StaticGeometry) -> float:
    """Distance from ``point`` to the nearest circle rim or polygon edge [m]."""
    best = math.inf
    for cx, cy, r in static.circles:
        best = min(best, abs(math.hypot(point[0] - cx, point[1] - cy) - r))
    for x0, y0, x1, y1 in static.segments:
        e = np.array([x1 - x0, y1 - y0])
        u = np.clip(np.dot(point - (x0, y0), e) / np.dot(e, e), 0.0, 1.0)
        best = min(best, float(np.hypot(*(point - (x0, y0) - u * e))))
    return best


@settings(max_examples=150, deadline=None)
@given(worlds(), coords, coords, st.floats(-math.pi, math.pi))
def test_ray_hit_is_first_point_on_a_primitive(static, ox, oy, direction):
    origin = np.array([ox, oy])
    assume(distance_to_geometry(origin[None], static)[0][0] > 1e-6)
    t = ray_cast(origin, np.array([direction]), 20.0, static)[0]
    assert t >= 0.0
    if math.isfinite(t):
        hit = origin + t * np.array([math.cos(direction), math.sin(direction)])
        assert on_boundary(hit, static) < 1e-7
        before = origin + np.linspace(0.0, 0.999 * t, 25)[:, None] * np.array(
            [math.cos(direction), math.sin(direction)])
        assert (distance_to_geometry(before, static)[0] > 0.0).all()


@settings(max_examples=100, deadline=None)
@given(worlds(), coords, coords, st.floats(-math.pi, math.pi), coords, coords,
       st.sampled_from([CIRCLE, RECT]))
def test_clearance_invariant_under_translation(static, x, y, yaw, dx, dy, outline):
    shift = np.array([dx, dy])
    d = outline_clearance(outline, np.array([x, y, yaw]), static)[0]
    moved_circles = static.circles.copy()
    moved_circles[:, :2] += shift
    moved = StaticGeometry.from_polygons(moved_circles, [p + shift for p in static.polygons])
    d2, obstacle_point2, robot_point2 = outline_clearance(
        outline, np.array([x + dx, y + dy, yaw]), moved)
    assert d2 == pytest.approx(d, abs=1e-9)
    if math.isfinite(d):
        # the closest pair may differ where it is not unique (parallel faces), its length not
        assert math.hypot(*(robot_point2 - obstacle_point2)) == pytest.approx(d, abs=1e-9)
        assert distance_to_geometry(obstacle_point2[None], moved)[0][0] < 1e-9


@settings(max_examples=100, deadline=None)
@given(worlds(), coords, coords, st.floats(-math.pi, math.pi))
def test_rectangle_clearance_matches_dense_outline_sampling(static, x, y, yaw):
    # the exact clearance is a lower bound of the distance of any outline point, and points
    # sampled every 1 mm along the outline come within 0.5 mm of it (when not overlapping)
    d, obstacle_point, robot_point = outline_clearance(RECT, np.array([x, y, yaw]), static)
    corners = robot_outline_polygon(RECT, np.array([x, y, yaw]))
    samples = np.concatenate([
        a + np.linspace(0.0, 1.0, 600, endpoint=False)[:, None] * (b - a)
        for a, b in zip(corners, np.roll(corners, -1, axis=0))])
    sampled = distance_to_geometry(samples, static)[0].min()
    if not math.isfinite(d):
        assert not math.isfinite(sampled)
        return
    assert sampled >= d - 1e-9
    if d > 0.0:
        assert sampled <= d + 5e-4
        assert math.hypot(*(robot_point - obstacle_point)) == pytest.approx(d, abs=1e-9)
        assert distance_to_geometry(obstacle_point[None], static)[0][0] < 1e-9


def test_cyclic_next_is_each_vertex_successor():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_array_equal(cyclic_next(square), [[1, 0], [1, 1], [0, 1], [0, 0]])
    np.testing.assert_array_equal(cyclic_next(np.array([3.0, -1.0, 2.0])), [-1.0, 2.0, 3.0])
    rng = np.random.default_rng(5)
    for k in (1, 2, 7):
        a = rng.normal(size=(k, 2))
        np.testing.assert_array_equal(cyclic_next(a), np.roll(a, -1, axis=0))
