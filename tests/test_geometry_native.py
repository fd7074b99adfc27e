"""The compiled geometry kernels (``follow_env.geometry_native``) against the numpy reference.

``follow_env.geometry`` keeps its numpy implementations (``_ray_cast_numpy`` and friends) as
the reference; the public functions call the C kernels when they are built. The two run the
same formulas, but numpy's matrix products go through BLAS (fused multiply-adds on most
CPUs), so they agree to rounding, not bit for bit: distances to 1e-9 m and the same ``inf``
(no hit) / ``0`` (origin inside) classification, for every ray from an origin clear (by
1e-9 m) of every boundary and edge line. Where an answer is ambiguous within
rounding (a ray aimed exactly at a polygon vertex, a tangent ray, a sight line grazing an
obstacle) the native answer must be the reference's answer for an input within 1e-10 of it
(for a tangent ray: a boundary point no farther than those answers). The compiled ray test
is watertight at polygon vertices (a ray through a vertex hits one of its two edges), where
numpy's two rounded quotients can both miss.
``distance_to_geometry`` and the circle clearance use no BLAS and agree bit for bit.

The batched queries (N worlds in one call, docs/batching.md) must give, in row ``i``, exactly
the single-world answer of the same implementation for world ``i``, and the compiled batch
must agree with the numpy batch as the single-world kernels do.

Every native-vs-numpy test is skipped when the extension is not built (CI builds it).
"""

from __future__ import annotations

import importlib.util
import math
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from follow_env import geometry
from follow_env.controller.robot import OutlineConfig
from follow_env.geometry import (
    CircleBatch,
    GeometryBatch,
    StaticGeometry,
    _distance_to_geometry_numpy,
    _outline_clearance_numpy,
    _ray_cast_numpy,
    _segment_blocked_numpy,
    distance_to_geometry,
    outline_clearance,
    outline_clearance_batch,
    ray_cast,
    ray_cast_batch,
    segment_blocked,
    segment_blocked_batch,
)

requires_native = pytest.mark.skipif(
    not geometry.NATIVE,
    reason="follow_env.geometry_native is not built (pip install -e . needs a C compiler) or "
           "FOLLOW_ENV_NATIVE=0: only the numpy reference is available")

CIRCLE = OutlineConfig(shape="circle", radius=0.25)
RECT = OutlineConfig(shape="rectangle", length=0.6, width=0.4)
TOL = 1e-9
NUDGE = 1e-10  # input perturbation that explains an answer ambiguous within rounding

# ---------------------------------------------------------------------------- scenes

coords = st.floats(-5.0, 5.0, allow_nan=False)


@st.composite
def worlds(draw, allow_empty: bool = True) -> StaticGeometry:
    """Random circles, boxes and walls in a 10 x 10 m square (possibly none at all)."""
    circles = draw(st.lists(st.tuples(coords, coords, st.floats(0.05, 1.5)), max_size=5))
    boxes = draw(st.lists(st.tuples(coords, coords, st.floats(0.05, 3.0), st.floats(0.05, 3.0),
                                    st.floats(-math.pi, math.pi)), max_size=4))
    walls = draw(st.lists(st.tuples(coords, coords, coords, coords, st.floats(0.05, 0.4))
                          .filter(lambda w: math.hypot(w[2] - w[0], w[3] - w[1]) > 0.05),
                          max_size=3))
    if not allow_empty and not (circles or boxes or walls):
        circles = [(0.0, 0.0, 1.0)]
    return StaticGeometry.from_obstacles(circles, boxes, walls)


dynamic_circles = st.one_of(
    st.none(),
    st.lists(st.tuples(coords, coords, st.floats(0.05, 0.5)), max_size=3).map(
        lambda c: np.array(c, dtype=float).reshape(-1, 3)))


@st.composite
def origins(draw, static: StaticGeometry) -> np.ndarray:
    """A random point, or one inside an obstacle (a circle centre or a polygon centroid)."""
    inner = [c[:2] for c in static.circles] + [p.mean(axis=0) for p in static.polygons]
    if inner and draw(st.booleans()):
        return np.array(draw(st.sampled_from(inner)), dtype=float)
    return np.array([draw(coords), draw(coords)])


max_ranges = st.sampled_from([0.3, 1.0, 4.0, 30.0, math.inf])
directions = st.lists(st.floats(-2 * math.pi, 2 * math.pi), min_size=1, max_size=40).map(
    lambda d: np.array(d, dtype=float))


def pillars() -> tuple[StaticGeometry, np.ndarray]:
    """A fixed pillars-like scene with two pedestrians."""
    static = StaticGeometry.from_obstacles(
        circles=[(2.0, 1.0, 0.3), (4.0, -1.5, 0.25), (-2.0, 2.5, 0.3), (-3.5, -1.0, 0.4)],
        boxes=[(3.0, 3.5, 1.0, 0.6, 0.3), (-4.0, 3.0, 0.8, 0.8, 0.0),
               (1.0, -3.0, 2.0, 1.0, 0.0)],
        walls=[(-6.0, -5.0, 9.0, -5.0, 0.2), (-6.0, 5.5, 9.0, 5.5, 0.2)])
    return static, np.array([[1.5, -0.8, 0.25], [3.2, 1.6, 0.25]])


# ---------------------------------------------------------------------------- helpers


def same(a: float, b: float) -> bool:
    """Equal to TOL with the same classification: inf (no hit), 0 (inside), finite."""
    if math.isinf(a) or math.isinf(b):
        return a == b
    return (a == 0.0) == (b == 0.0) and abs(a - b) <= TOL


def native_ray_cast(*args) -> np.ndarray:
    with geometry.use_native(True):
        return ray_cast(*args)


def assert_rays_match(origins_: np.ndarray, dirs: np.ndarray, max_range: float,
                      static: StaticGeometry, dynamic, strict: bool) -> None:
    """Native ray_cast equals the reference; with ``strict=False`` a ray that is ambiguous
    within rounding may instead give the reference's answer at a direction or origin within
    NUDGE, or (tangent to a circle) a boundary point no farther than those answers."""
    got = native_ray_cast(origins_, dirs, max_range, static, dynamic)
    want = _ray_cast_numpy(origins_, dirs, max_range, static, dynamic)
    assert got.shape == want.shape and got.dtype == np.float64
    per_ray = np.asarray(origins_).ndim == 2
    for i in np.flatnonzero([not same(g, w) for g, w in zip(got, want)]):
        message = f"ray {i}: native {got[i]!r} vs numpy {want[i]!r}"
        assert not strict, message
        o = np.asarray(origins_[i] if per_ray else origins_, dtype=float)
        nudged = [(o, dirs[i] + k * NUDGE) for k in (-1, 1)]
        nudged += [(o + shift, dirs[i]) for shift in NUDGE * np.array(
            [[1, 0], [-1, 0], [0, 1], [0, -1]])]
        alternatives = [_ray_cast_numpy(oo, np.array([dd]), max_range, static, dynamic)[0]
                        for oo, dd in nudged]
        if any(same(got[i], a) for a in alternatives):
            continue  # a discontinuity: hit or miss, which edge
        # a steep spot: a ray tangent to a circle, where t = b - sqrt(~0) moves by ~1e-5 for
        # a 1e-10 nudge. The reference is ambiguous there; the native hit must be a point on
        # an obstacle boundary no farther than the nudged hits
        hits = [a for a in [want[i], *alternatives] if math.isfinite(a) and a > 0.0]
        assert hits and math.isfinite(got[i]) and got[i] > 0.0, (message, alternatives)
        assert got[i] <= max(hits) + 1e-4, (message, alternatives)
        hit = o + got[i] * np.array([math.cos(dirs[i]), math.sin(dirs[i])])
        assert boundary_distance(hit, static, dynamic) < 1e-7, (message, alternatives)


def boundary_distance(point: np.ndarray, static: StaticGeometry, dynamic) -> float:
    """Distance from ``point`` to the nearest circle rim or polygon edge [m]."""
    circles = static.circles if dynamic is None else np.concatenate((static.circles, dynamic))
    best = math.inf
    for cx, cy, r in circles:
        best = min(best, abs(math.hypot(point[0] - cx, point[1] - cy) - r))
    for x0, y0, x1, y1 in static.segments:
        e = np.array([x1 - x0, y1 - y0])
        u = np.clip(np.dot(point - (x0, y0), e) / np.dot(e, e), 0.0, 1.0)
        best = min(best, float(np.hypot(*(point - (x0, y0) - u * e))))
    return best


def clear_of_lines(point: np.ndarray, static: StaticGeometry, dynamic,
                   margin: float = 1e-9) -> bool:
    """Is ``point`` farther than ``margin`` from every circle rim and every edge's line?"""
    if boundary_distance(point, static, dynamic) <= margin:
        return False
    for x0, y0, x1, y1 in static.segments:
        ex, ey = x1 - x0, y1 - y0
        if abs(ex * (point[1] - y0) - ey * (point[0] - x0)) <= margin * math.hypot(ex, ey):
            return False
    return True


def on_outline(point_world: np.ndarray, pose: np.ndarray) -> float:
    """How far a world point is from the RECT outline at ``pose`` [m] (0 on it)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = point_world - pose[:2]
    x, y = c * d[0] + s * d[1], -s * d[0] + c * d[1]
    hx, hy = 0.5 * RECT.length, 0.5 * RECT.width
    outside = math.hypot(max(abs(x) - hx, 0.0), max(abs(y) - hy, 0.0))
    return outside if outside > 0.0 else min(hx - abs(x), hy - abs(y))


# -------------------------------------------------------------------------- switching


def test_switching_and_environment_variable():
    script = "import follow_env.geometry as g; print(g.NATIVE)"
    env = dict(os.environ, FOLLOW_ENV_NATIVE="0")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == "False"
    env.pop("FOLLOW_ENV_NATIVE")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, check=True)
    built = importlib.util.find_spec("follow_env.geometry_native") is not None
    assert out.stdout.strip() == str(built)  # used automatically when built
    with geometry.use_native(False):
        assert geometry._SWITCH.active is None
        t = ray_cast(np.zeros(2), np.array([0.0]), 10.0,
                     StaticGeometry.from_obstacles(circles=[(3.0, 0.0, 1.0)]))
        assert t[0] == pytest.approx(2.0)
    if not geometry.NATIVE:
        with pytest.raises(RuntimeError, match="not loaded"), geometry.use_native(True):
            pass


@requires_native
def test_use_native_restores_and_required_flag():
    with geometry.use_native(False):
        with geometry.use_native(True):
            assert geometry._SWITCH.active is geometry._EXTENSION
        assert geometry._SWITCH.active is None
    assert geometry._SWITCH.active is geometry._EXTENSION
    env = dict(os.environ, FOLLOW_ENV_NATIVE="1")
    out = subprocess.run([sys.executable, "-c", "import follow_env.geometry as g; print(g.NATIVE)"],
                         env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


# --------------------------------------------------------------------------- ray_cast


@requires_native
@settings(max_examples=300, deadline=None)
@given(st.data(), worlds(), dynamic_circles, directions, max_ranges)
def test_shared_origin_rays_match_numpy(data, static, dynamic, dirs, max_range):
    origin = data.draw(origins(static))
    # exact agreement unless the origin is within rounding of an obstacle's boundary or of an
    # edge's line (a ray along it may then graze a vertex, see the vertex test below)
    strict = clear_of_lines(origin, static, dynamic)
    assert_rays_match(origin, dirs, max_range, static, dynamic, strict=strict)


@requires_native
@settings(max_examples=200, deadline=None)
@given(st.data(), worlds(), dynamic_circles, directions, max_ranges)
def test_per_ray_origins_match_numpy(data, static, dynamic, dirs, max_range):
    starts = np.array([data.draw(origins(static)) for _ in dirs]).reshape(-1, 2)
    strict = all(clear_of_lines(o, static, dynamic) for o in starts)
    assert_rays_match(starts, dirs, max_range, static, dynamic, strict=strict)
    # per-ray origins all equal to one point give exactly the shared-origin answer
    same_origin = np.repeat(starts[:1], len(dirs), axis=0)
    np.testing.assert_array_equal(
        native_ray_cast(same_origin, dirs, max_range, static, dynamic),
        native_ray_cast(starts[0], dirs, max_range, static, dynamic))


@requires_native
@settings(max_examples=150, deadline=None)
@given(worlds(allow_empty=False), dynamic_circles, coords, coords, max_ranges)
def test_rays_at_vertices_and_tangents_match_numpy(static, dynamic, ox, oy, max_range):
    # rays aimed exactly at every polygon vertex and tangent to every circle: hit or miss
    # (and which edge) is decided by rounding, so each native answer must be the numpy
    # answer for a ray within 1e-10
    origin = np.array([ox, oy])
    # an origin on (the line of) an edge aims along it at the edge's vertices: the ray grazes
    # the edge and the reference itself is rounding noise there (t and s are noise / noise)
    assume(clear_of_lines(origin, static, dynamic, 1e-6))
    targets = [v for p in static.polygons for v in p]
    dirs = [math.atan2(v[1] - oy, v[0] - ox) for v in targets]
    circles = static.circles if dynamic is None else np.concatenate((static.circles, dynamic))
    for cx, cy, r in circles:
        f = math.hypot(cx - ox, cy - oy)
        if f > r:
            centre = math.atan2(cy - oy, cx - ox)
            dirs += [centre + math.asin(r / f), centre - math.asin(r / f), centre]
    if dirs:
        assert_rays_match(origin, np.array(dirs), max_range, static, dynamic, strict=False)
        starts = np.repeat(origin[None], len(dirs), axis=0)
        assert_rays_match(starts, np.array(dirs), max_range, static, dynamic, strict=False)


@requires_native
@pytest.mark.parametrize(("origin", "direction", "expected"), [
    ((-3.0, -1.0), 0.0, 2.0),        # along the bottom edge's line: its parallel edge is
                                     # skipped, the left edge is hit at its end point (-1, -1)
    ((-3.0, 1.0), 0.0, 2.0),         # the same along the top edge
    ((-3.0, 0.0), 0.0, 2.0),         # square on the left face
    ((0.0, 0.0), 1.0, 0.0),          # inside the box
    ((-1.0, 0.5), math.pi, 0.0),     # on its boundary counts as inside
    ((-3.0, 4.0), 0.0, math.inf),    # passes above
    ((5.0, 0.0), 0.0, math.inf),     # the box is behind
    ((-3.0, 0.0), math.pi / 2, 1.5),  # the circle (-3, 2.5) r = 1 above
    ((-3.0, 3.5), math.pi, 0.0),     # on the circle's rim counts as inside
    ((-5.0, 2.5), 0.0, 1.0),         # into the circle head on
    ((-5.0, 1.5), 0.0, 2.0),         # tangent to the circle: touches it at (-3, 1.5)
])
def test_hand_cases_match(origin, direction, expected):
    static = StaticGeometry.from_obstacles(circles=[(-3.0, 2.5, 1.0)],
                                           boxes=[(0.0, 0.0, 2.0, 2.0, 0.0)])
    origin = np.array(origin)
    got = native_ray_cast(origin, np.array([direction]), 10.0, static)
    want = _ray_cast_numpy(origin, np.array([direction]), 10.0, static)
    assert got[0] == want[0] == pytest.approx(expected, abs=1e-12)


@requires_native
def test_empty_geometry_max_range_and_single_ray():
    empty = StaticGeometry.empty()
    np.testing.assert_array_equal(native_ray_cast(np.zeros(2), np.zeros(5), 10.0, empty),
                                  np.full(5, np.inf))
    assert native_ray_cast(np.zeros(2), np.zeros(0), 10.0, empty).shape == (0,)
    # only dynamic circles
    dyn = np.array([[2.0, 0.0, 0.5]])
    assert native_ray_cast(np.zeros(2), np.array([0.0]), 10.0, empty, dyn)[0] == 1.5
    # the hit at exactly max_range counts, a hair beyond it does not
    assert native_ray_cast(np.zeros(2), np.array([0.0]), 1.5, empty, dyn)[0] == 1.5
    assert native_ray_cast(np.zeros(2), np.array([0.0]), 1.4999, empty, dyn)[0] == math.inf
    static, dynamic = pillars()
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    for max_range in (0.5, 2.0, 8.0, 100.0):
        assert_rays_match(np.array([0.3, 0.2]), angles, max_range, static, dynamic, strict=True)


@requires_native
def test_inputs_that_need_converting():
    static, dynamic = pillars()
    dirs = np.linspace(-3.0, 3.0, 24)
    want = _ray_cast_numpy(np.array([0.3, 0.2]), dirs, 8.0, static, dynamic)
    with geometry.use_native(True):
        # lists, a strided view, integer origins, (1, 2) origins, dynamic circles as tuples
        np.testing.assert_allclose(ray_cast([0.3, 0.2], list(dirs), 8.0, static,
                                            [tuple(c) for c in dynamic]), want, atol=TOL)
        np.testing.assert_allclose(ray_cast(np.array([[0.3, 0.2]]), np.repeat(dirs, 2)[::2],
                                            8, static, dynamic), want, atol=TOL)
        np.testing.assert_allclose(ray_cast(np.array([0, 0]), dirs, 8.0, static, dynamic),
                                   _ray_cast_numpy(np.zeros(2), dirs, 8.0, static, dynamic),
                                   atol=TOL)
        np.testing.assert_allclose(ray_cast(np.array([0.3, 0.2]), dirs, 8.0, static,
                                            dynamic.T.copy().T), want, atol=TOL)
        assert ray_cast(np.zeros(2), dirs, 8.0, static, np.zeros((0, 3))).shape == (24,)
        with pytest.raises(ValueError):
            ray_cast(np.zeros((3, 2)), dirs, 8.0, static, dynamic)  # neither 1 nor n origins
        with pytest.raises(ValueError):
            ray_cast(np.zeros(2), dirs, 8.0, static, np.zeros(4))  # not (m, 3)
    with pytest.raises(ValueError, match="malformed"):
        geometry._EXTENSION.ray_cast(np.empty(1), np.zeros(2), np.zeros(1), 1.0, b"\0" * 8,
                                     None)


@requires_native
def test_pickled_geometry_still_works_natively():
    static, dynamic = pillars()
    copy = pickle.loads(pickle.dumps(static))
    dirs = np.linspace(-3.0, 3.0, 12)
    np.testing.assert_array_equal(native_ray_cast(np.zeros(2), dirs, 8.0, copy, dynamic),
                                  native_ray_cast(np.zeros(2), dirs, 8.0, static, dynamic))


# --------------------------------------------------------------------- segment_blocked


def stable_blocked(a: np.ndarray, b: np.ndarray, static: StaticGeometry, dynamic) -> bool | None:
    """The reference answer if every end point nudge by 1e-9 agrees with it, else None."""
    answer = _segment_blocked_numpy(a, b, static, dynamic)
    for shift in 1e-9 * np.array([[1, 0], [-1, 0], [0, 1], [0, -1]]):
        if (_segment_blocked_numpy(a + shift, b, static, dynamic) != answer or
                _segment_blocked_numpy(a, b + shift, static, dynamic) != answer):
            return None
    return answer


@requires_native
@settings(max_examples=300, deadline=None)
@given(st.data(), worlds(), dynamic_circles)
def test_segment_blocked_matches_numpy_away_from_tangency(data, static, dynamic):
    a = data.draw(origins(static))
    b = data.draw(origins(static))
    want = stable_blocked(a, b, static, dynamic)
    with geometry.use_native(True):
        got = segment_blocked(a, b, static, dynamic)
        assert isinstance(got, bool)
        if want is not None:
            assert got == want
        point = stable_blocked(a, a, static, dynamic)  # a point: inside an obstacle?
        if point is not None:
            assert segment_blocked(a, a, static, dynamic) == point


@requires_native
def test_segment_blocked_hand_cases():
    static = StaticGeometry.from_obstacles(circles=[(2.0, 0.0, 1.0)],
                                           boxes=[(0.0, 4.0, 2.0, 2.0, 0.0)])
    cases = [((0.0, 0.0), (4.0, 0.0), True),    # through the circle
             ((0.0, 0.0), (1.0, 0.0), True),    # ends exactly on its surface
             ((0.0, 0.0), (0.9, 0.0), False),   # ends short of it
             ((2.0, 0.0), (2.0, 0.0), True),    # a point inside
             ((-3.0, 0.0), (-3.0, 0.0), False),  # a point outside
             ((-3.0, 4.0), (3.0, 4.0), True),   # through the box
             ((-3.0, 4.0), (-1.0, 4.0), True),  # ends on its face
             ((-3.0, 6.5), (3.0, 6.5), False),  # passes above it
             ((0.0, 4.0), (0.0, 9.0), True)]    # starts inside it
    with geometry.use_native(True):
        for a, b, expected in cases:
            a, b = np.array(a), np.array(b)
            assert segment_blocked(a, b, static) is expected, (a, b)
            assert _segment_blocked_numpy(a, b, static) is expected, (a, b)
        # tuples and lists, dynamic circles as a list
        assert segment_blocked((0.0, -3.0), [0.0, 3.0], static, [(0.0, 0.0, 0.2)])
        assert not segment_blocked((0.0, -3.0), [0.0, -2.0], static, [(0.0, 0.0, 0.2)])


# ----------------------------------------------------------------- distance_to_geometry


def assert_same_arrays(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape and a.dtype == b.dtype
    np.testing.assert_array_equal(a, b)  # nan == nan here


@requires_native
@settings(max_examples=300, deadline=None)
@given(st.data(), worlds(), dynamic_circles, st.integers(0, 12))
def test_distance_to_geometry_matches_numpy_exactly(data, static, dynamic, n):
    points = np.array([data.draw(origins(static)) for _ in range(n)]).reshape(-1, 2)
    vertices = np.concatenate([p for p in static.polygons] or [np.zeros((0, 2))])
    for query in (points, vertices, points[:1]):
        with geometry.use_native(True):
            got = distance_to_geometry(query, static, dynamic)
        want = _distance_to_geometry_numpy(query, static, dynamic)
        assert_same_arrays(got[0], want[0])
        assert_same_arrays(got[1], want[1])


@requires_native
def test_distance_to_geometry_shapes_and_empty():
    static, dynamic = pillars()
    with geometry.use_native(True):
        d, nearest = distance_to_geometry(np.array([0.3, 0.2]), static, dynamic)  # (2,) point
        assert d.shape == (1,) and nearest.shape == (1, 2)
        d, nearest = distance_to_geometry([[0.3, 0.2], [2.0, 1.0]], static, dynamic)
        assert d[1] == 0.0 and nearest[1].tolist() == [2.0, 1.0]
        d, nearest = distance_to_geometry(np.zeros((3, 2)), StaticGeometry.empty())
        assert np.isinf(d).all() and np.isnan(nearest).all() and nearest.shape == (3, 2)
        assert distance_to_geometry(np.zeros((0, 2)), static)[0].shape == (0,)


# ----------------------------------------------------------------------- clearances


@requires_native
@settings(max_examples=300, deadline=None)
@given(worlds(), dynamic_circles, coords, coords, st.floats(-math.pi, math.pi))
def test_circle_clearance_matches_numpy_exactly(static, dynamic, x, y, yaw):
    pose = np.array([x, y, yaw])
    with geometry.use_native(True):
        d, obstacle_point, robot_point = outline_clearance(CIRCLE, pose, static, dynamic)
    d_ref, obstacle_ref, robot_ref = _outline_clearance_numpy(CIRCLE, pose, static, dynamic)
    assert type(d) is float and d == d_ref
    assert_same_arrays(obstacle_point, obstacle_ref)
    assert_same_arrays(robot_point, robot_ref)


@requires_native
@settings(max_examples=300, deadline=None)
@given(worlds(), dynamic_circles, coords, coords, st.floats(-math.pi, math.pi))
def test_rectangle_clearance_matches_numpy(static, dynamic, x, y, yaw):
    pose = np.array([x, y, yaw])
    with geometry.use_native(True):
        d, obstacle_point, robot_point = outline_clearance(RECT, pose, static, dynamic)
    d_ref, obstacle_ref, robot_ref = _outline_clearance_numpy(RECT, pose, static, dynamic)
    assert type(d) is float
    if math.isinf(d_ref):
        assert d == d_ref and np.isnan(obstacle_point).all() and np.isnan(robot_point).all()
        return
    assert d == pytest.approx(d_ref, abs=TOL)
    if (np.abs(obstacle_point - obstacle_ref).max() > TOL or
            np.abs(robot_point - robot_ref).max() > TOL):
        # the closest pair is not unique (parallel faces) and rounding picked another one:
        # it must still be a closest pair, obstacle point on an obstacle, robot point on the
        # outline
        assert math.hypot(*(robot_point - obstacle_point)) == pytest.approx(d, abs=TOL)
        assert _distance_to_geometry_numpy(obstacle_point[None], static,
                                           dynamic)[0][0] <= TOL
        assert abs(on_outline(robot_point, pose)) <= TOL or d == 0.0


@requires_native
def test_clearance_hand_cases_and_inputs():
    static, dynamic = pillars()
    with geometry.use_native(True):
        for outline in (CIRCLE, RECT):
            # a list pose, dynamic circles as a list; nothing at all
            got = outline_clearance(outline, [0.3, 0.2, 0.4], static, dynamic.tolist())
            want = _outline_clearance_numpy(outline, np.array([0.3, 0.2, 0.4]), static,
                                            dynamic)
            assert got[0] == pytest.approx(want[0], abs=TOL)
            np.testing.assert_allclose(got[1], want[1], atol=TOL)
            np.testing.assert_allclose(got[2], want[2], atol=TOL)
            d, obstacle_point, robot_point = outline_clearance(outline, np.zeros(3),
                                                               StaticGeometry.empty())
            assert d == math.inf and np.isnan(obstacle_point).all()
            assert np.isnan(robot_point).all()
            # overlapping: one common point, a fresh array each
            d, obstacle_point, robot_point = outline_clearance(outline, np.array([2.0, 1.0, 0]),
                                                               static, dynamic)
            assert d == 0.0 and obstacle_point is not robot_point
            np.testing.assert_array_equal(obstacle_point, robot_point)


# ------------------------------------------------------------- review regressions


@requires_native
def test_open_polygon_edges_are_not_culled():
    # one edge that is no closed loop: its bounding circle must hold both of its ends
    static = StaticGeometry(segments=np.array([[5.0, 1.0, 5.0, -1.0]]), poly_index=np.array([0]))
    directions = np.array([0.0, 0.1])
    expected = _ray_cast_numpy(np.zeros(2), directions, 10.0, static)
    assert np.allclose(expected, [5.0, 5.0 / math.cos(0.1)])
    with geometry.use_native(True):
        assert np.allclose(ray_cast(np.zeros(2), directions, 10.0, static), expected)


@requires_native
@pytest.mark.parametrize("b", [(1e200, 0.0), (math.nan, 0.0), (math.inf, 3.0)])
def test_line_of_sight_from_inside_a_circle_is_blocked_whatever_the_end(b):
    static = StaticGeometry.from_obstacles(circles=[(0.0, 0.0, 0.5)])
    with geometry.use_native(True):
        assert segment_blocked(np.zeros(2), np.array(b), static)


def test_numpy_reference_edge_cases():
    # an endless sight line in an empty world sees nothing
    assert not _segment_blocked_numpy(np.zeros(2), np.array([math.inf, 0.0]),
                                      StaticGeometry.empty())
    # a NaN pedestrian does not hide that the origin is inside a static circle
    static = StaticGeometry.from_obstacles(circles=[(0.0, 0.0, 1.0)])
    ranges = _ray_cast_numpy(np.zeros(2), np.array([0.0, 1.0]), 8.0, static,
                             np.array([[math.nan, 5.0, 0.5]]))
    assert np.array_equal(ranges, [0.0, 0.0])


def test_pickle_rebuilds_the_packed_layout():
    static = StaticGeometry.from_obstacles(circles=[(1.0, 2.0, 0.3)],
                                           boxes=[(3.0, 0.0, 1.0, 0.5, 0.2)])
    state = static.__getstate__()
    assert "packed" not in state
    copy = pickle.loads(pickle.dumps(static))
    assert copy.packed == static.packed


# ------------------------------------------------------------------------------ batches


@st.composite
def batches(draw, max_worlds: int = 4) -> tuple[GeometryBatch, list]:
    """1 to ``max_worlds`` random worlds with their own dynamic circles (or none)."""
    n = draw(st.integers(1, max_worlds))
    statics = [draw(worlds()) for _ in range(n)]
    return GeometryBatch.of(statics), [draw(dynamic_circles) for _ in range(n)]


def both(fn, *args):
    """``fn(*args)`` with the compiled kernels and with the numpy reference."""
    with geometry.use_native(True):
        native = fn(*args)
    with geometry.use_native(False):
        reference = fn(*args)
    return native, reference


@requires_native
@settings(max_examples=50, deadline=None)
@given(st.data(), batches(), st.integers(1, 12), max_ranges, st.booleans())
def test_ray_cast_batch_rows_are_the_single_world_casts(data, batch, k, max_range, per_ray):
    geometry_batch, dynamic = batch
    n = geometry_batch.n
    dirs = np.array([[data.draw(st.floats(-2 * math.pi, 2 * math.pi)) for _ in range(k)]
                     for _ in range(n)])
    if per_ray:
        starts = np.array([[data.draw(origins(s)) for _ in range(k)]
                           for s in geometry_batch.statics])
    else:
        starts = np.array([data.draw(origins(s)) for s in geometry_batch.statics])
    native, reference = both(ray_cast_batch, starts, dirs, max_range, geometry_batch, dynamic)
    assert native.shape == reference.shape == (n, k)
    for i, static in enumerate(geometry_batch.statics):
        single_native, single_reference = both(ray_cast, starts[i], dirs[i], max_range, static,
                                               dynamic[i])
        np.testing.assert_array_equal(native[i], single_native)
        np.testing.assert_array_equal(reference[i], single_reference)
        strict = all(clear_of_lines(o, static, dynamic[i]) for o in starts[i].reshape(-1, 2))
        assert_rays_match(starts[i], dirs[i], max_range, static, dynamic[i], strict=strict)


@requires_native
@settings(max_examples=50, deadline=None)
@given(st.data(), batches())
def test_segment_blocked_batch_rows_are_the_single_world_answers(data, batch):
    geometry_batch, dynamic = batch
    a = np.array([data.draw(origins(s)) for s in geometry_batch.statics])
    b = np.array([data.draw(origins(s)) for s in geometry_batch.statics])
    native, reference = both(segment_blocked_batch, a, b, geometry_batch, dynamic)
    assert native.dtype == reference.dtype == bool
    assert native.shape == reference.shape == (geometry_batch.n,)
    for i, static in enumerate(geometry_batch.statics):
        single_native, single_reference = both(segment_blocked, a[i], b[i], static, dynamic[i])
        assert native[i] == single_native and reference[i] == single_reference
        want = stable_blocked(a[i], b[i], static, dynamic[i])
        if want is not None:
            assert native[i] == want


@requires_native
@settings(max_examples=50, deadline=None)
@given(st.data(), batches(), st.sampled_from([CIRCLE, RECT]))
def test_outline_clearance_batch_rows_are_the_single_world_answers(data, batch, outline):
    geometry_batch, dynamic = batch
    n = geometry_batch.n
    poses = np.array([[data.draw(coords), data.draw(coords),
                       data.draw(st.floats(-math.pi, math.pi))] for _ in range(n)])
    native, reference = both(outline_clearance_batch, outline, poses, geometry_batch, dynamic)
    for result in (native, reference):
        assert [a.shape for a in result] == [(n,), (n, 2), (n, 2)]
    for i, static in enumerate(geometry_batch.statics):
        single_native, single_reference = both(outline_clearance, outline, poses[i], static,
                                               dynamic[i])
        for got, want in ((native, single_native), (reference, single_reference)):
            assert got[0][i] == want[0]
            np.testing.assert_array_equal(got[1][i], want[1])
            np.testing.assert_array_equal(got[2][i], want[2])
        if outline is CIRCLE:  # no BLAS on either side: bit for bit
            assert native[0][i] == reference[0][i] or (
                math.isinf(native[0][i]) and math.isinf(reference[0][i]))
        else:
            assert native[0][i] == pytest.approx(reference[0][i], abs=TOL)


def test_batches_of_circles_and_geometries():
    a, b = pillars()[0], StaticGeometry.empty()
    batch = GeometryBatch.of([a, b, a])
    assert batch.n == 3 and batch.statics == (a, b, a)
    assert batch.offsets.tolist() == [0, len(a.packed) // 8, len(a.packed) // 8 + 3,
                                      2 * len(a.packed) // 8 + 3]
    copy = pickle.loads(pickle.dumps(batch))
    np.testing.assert_array_equal(copy.packed, batch.packed)
    # a CircleBatch is the sequence of its worlds' (m_i, 3) arrays
    seq = CircleBatch.of([np.array([[1.0, 0.0, 0.2], [2.0, 1.0, 0.3]]), None,
                          np.array([[5.0, 5.0, 0.1]])])
    assert len(seq) == 3 and [a.shape for a in seq] == [(2, 3), (0, 3), (1, 3)]
    np.testing.assert_array_equal(seq[-1], [[5.0, 5.0, 0.1]])
    np.testing.assert_array_equal(seq[0], seq.world(0))
    with pytest.raises(IndexError, match="world 3"):
        seq[3]
    circles = CircleBatch.of([np.array([[1.0, 0.0, 0.2]]), None, np.zeros((0, 3))])
    assert circles.n == 3 and circles.offsets.tolist() == [0, 1, 1, 1]
    person = CircleBatch.of([[(1.0, 0.0, 0.2)], None, [(2.0, 2.0, 0.1), (3.0, 3.0, 0.1)]])
    people = np.array([[9.0, 9.0, 1.0], [8.0, 8.0, 1.0], [7.0, 7.0, 1.0]])
    both_kinds = person.append_each(people)
    for i in range(3):
        np.testing.assert_array_equal(both_kinds.world(i),
                                      np.concatenate((person.world(i), people[i:i + 1])))
    np.testing.assert_array_equal(CircleBatch.one_each(people).world(1), people[1:2])
    with pytest.raises(ValueError, match="offsets"):
        CircleBatch(np.zeros((2, 3)), np.array([0, 3]))


@pytest.mark.parametrize("worlds", [1, 3])
def test_append_each_to_worlds_without_circles_is_the_interleaved_batch(worlds):
    """A batch with no circles at all takes the extra ones as they are (a shortcut): the same
    circles, offsets, dtype and layout as interleaving them into worlds that have some, a new
    array that does not share the caller's."""
    rng = np.random.default_rng(worlds)
    people = rng.random((worlds, 3))
    none = CircleBatch.of([None] * worlds).append_each(people)
    # the interleaving path, then the worlds' own circles taken out again
    some = CircleBatch.of([[(5.0, 5.0, 0.5)]] * worlds).append_each(people)
    expected = np.concatenate([some.world(i)[1:] for i in range(worlds)])
    np.testing.assert_array_equal(none.circles, expected)
    assert none.offsets.tolist() == list(range(worlds + 1))
    assert none.offsets.dtype == some.offsets.dtype == np.int64
    assert none.circles.dtype == np.float64 and none.circles.flags.c_contiguous
    assert not np.shares_memory(none.circles, people)
    for i in range(worlds):
        np.testing.assert_array_equal(none.world(i), people[i:i + 1])
    fortran = np.asfortranarray(people)  # a column-major caller's array comes out row-major
    assert CircleBatch.of([None] * worlds).append_each(fortran).circles.flags.c_contiguous


@pytest.mark.parametrize("native", [False, pytest.param(True, marks=requires_native)])
def test_batch_shapes_are_checked(native):
    static, dynamic = pillars()
    batch = GeometryBatch.of([static, static])
    with geometry.use_native(native):
        with pytest.raises(ValueError, match="directions"):
            ray_cast_batch(np.zeros((2, 2)), np.zeros(5), 1.0, batch)
        with pytest.raises(ValueError, match="origins"):
            ray_cast_batch(np.zeros((2, 3, 2)), np.zeros((2, 5)), 1.0, batch)
        with pytest.raises(ValueError, match="circles"):
            ray_cast_batch(np.zeros((2, 2)), np.zeros((2, 5)), 1.0, batch, [dynamic])
        with pytest.raises(ValueError, match="a, b"):
            segment_blocked_batch(np.zeros((3, 2)), np.zeros((2, 2)), batch)
        with pytest.raises(ValueError, match="poses"):
            outline_clearance_batch(CIRCLE, np.zeros((2, 2)), batch)
        # no worlds at all
        empty = GeometryBatch.of([])
        assert ray_cast_batch(np.zeros((0, 2)), np.zeros((0, 4)), 1.0, empty).shape == (0, 4)
        assert segment_blocked_batch(np.zeros((0, 2)), np.zeros((0, 2)), empty).shape == (0,)
        # lists and non-contiguous arrays are converted
        dirs = np.zeros((2, 10))[:, ::2]
        np.testing.assert_array_equal(
            ray_cast_batch([[0.0, 0.0], [0.0, 0.0]], dirs, 8.0, batch, [dynamic, None]),
            [ray_cast(np.zeros(2), dirs[0], 8.0, static, dynamic),
             ray_cast(np.zeros(2), dirs[1], 8.0, static)])


@requires_native
def test_native_batch_kernels_validate_their_buffers():
    from follow_env import geometry_native as kernels
    static, dynamic = pillars()
    batch = GeometryBatch.of([static, static])
    out, org, dirs = np.empty((2, 3)), np.zeros((2, 2)), np.zeros((2, 3))
    circles = CircleBatch.of([dynamic, dynamic])
    kernels.ray_cast_batch(out, org, dirs, 8.0, batch.packed, batch.offsets, circles.circles,
                           circles.offsets)
    bad_offsets = batch.offsets.copy()
    bad_offsets[1] += 1  # world 0 would end inside world 1's header
    with pytest.raises(ValueError, match="malformed"):
        kernels.ray_cast_batch(out, org, dirs, 8.0, batch.packed, bad_offsets, None, None)
    with pytest.raises(ValueError, match="offsets"):
        kernels.ray_cast_batch(out, org, dirs, 8.0, batch.packed, batch.offsets[:-1], None,
                               None)
    with pytest.raises(TypeError, match="int64"):
        kernels.ray_cast_batch(out, org, dirs, 8.0, batch.packed,
                               batch.offsets.astype(np.int32), None, None)
    with pytest.raises(ValueError, match="both or neither"):
        kernels.ray_cast_batch(out, org, dirs, 8.0, batch.packed, batch.offsets,
                               circles.circles, None)
    with pytest.raises(ValueError, match="circle_offsets"):
        kernels.ray_cast_batch(out, org, dirs, 8.0, batch.packed, batch.offsets,
                               circles.circles, np.array([0, 1, 1]))
    with pytest.raises(ValueError, match="out"):
        kernels.ray_cast_batch(np.empty((2, 2)), org, dirs, 8.0, batch.packed, batch.offsets,
                               None, None)
    with pytest.raises(TypeError, match="writable"):
        read_only = np.empty((2, 3))
        read_only.setflags(write=False)
        kernels.ray_cast_batch(read_only, org, dirs, 8.0, batch.packed, batch.offsets, None,
                               None)
    with pytest.raises(TypeError, match="bool"):
        kernels.segment_blocked_batch(np.empty(2), org, org, batch.packed, batch.offsets, None,
                                      None)
    with pytest.raises(ValueError, match="shape"):
        kernels.clearance_batch(np.empty((2, 5)), 2, 0.3, 0.0, np.zeros((2, 3)), batch.packed,
                                batch.offsets, None, None)
    with pytest.raises(TypeError, match="expects 9"):
        kernels.clearance_batch(np.empty((2, 5)))
