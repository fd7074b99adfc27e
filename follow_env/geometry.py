"""Planar geometry of the simulated world: obstacle shapes, ray casting and exact distances.

Everything here is in the world frame (x, y on the floor, angles counter-clockwise from +x)
and in metres, except where a function says it works in the robot frame. Obstacles are
solid: a circle ``(cx, cy, radius)`` or a convex polygon. Boxes and walls become polygons
(a wall is a box of the given thickness whose centre line runs from ``start`` to ``end``; its
ends are flat, not rounded). Polygons are stored counter-clockwise and flattened into edge
segments, so a query over every edge is one numpy expression.

The sensors (``follow_env.sensors``) cast their rays here and the oracle distance (the exact
shortest distance between the robot outline and the nearest obstacle, patent [0064]-[0071])
is :func:`outline_clearance`. Every per-step function is vectorised over rays,
points and primitives: there is no Python loop over rays, beams or obstacles.

Moving obstacles (pedestrians, and the person for the range sensors) are passed separately as
``dynamic_circles``: an ``(m, 3)`` array of ``(cx, cy, radius)``.

Two implementations: the numpy functions here (``_ray_cast_numpy`` and friends) are the
reference; the compiled extension ``follow_env.geometry_native``
(``follow_env/geometry_native.c``, built by ``pip install``) runs the same formulas as plain
C loops, which is much cheaper for the small scenes of one env step. The public functions
use the extension when it is built (:data:`NATIVE`), else numpy. ``FOLLOW_ENV_NATIVE=0`` in
the environment forces numpy at import, ``FOLLOW_ENV_NATIVE=1`` makes a missing extension an
ImportError; :func:`use_native` switches inside a ``with`` block (tests, benchmarks). The
two agree to rounding (numpy's matrix products use BLAS): distances to ~1e-15 m, except that
a ray or sight line grazing an obstacle within rounding (a tangent, a vertex) may come out
either way; the compiled ray test is watertight at polygon vertices, where numpy's rounded
quotients can let a ray through. ``distance_to_geometry`` and the circle clearance agree bit
for bit.

N worlds in lockstep (docs/batching.md): :class:`GeometryBatch` packs the N worlds' static
obstacles (a world batch keeps it from one reset to the next) and :class:`CircleBatch` their
moving circles (a sequence of the per-world ``(m_i, 3)`` arrays in one packed array);
:func:`ray_cast_batch`, :func:`segment_blocked_batch` and :func:`outline_clearance_batch` answer
for all N worlds in one compiled call, row ``i`` exactly the single-world answer for world ``i``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from follow_env.config import ConfigError, require
from follow_env.controller.robot import OutlineConfig
from follow_env.native import Switch, load_extension

NO_CIRCLES = np.zeros((0, 3))
"""An empty ``(0, 3)`` circle array: no dynamic obstacles."""

CIRCLE_OUTLINE_VERTICES = 32
"""Vertices of the polygon that draws a circular robot outline."""

_EPS = 1e-12

_PACK_LAYOUT = 2
"""Version of the :attr:`StaticGeometry.packed` layout; the extension must report the same."""


def _problem(extension) -> str | None:
    """Why the built kernels cannot be used (a stale packing layout), or None."""
    layout = getattr(extension, "PACK_LAYOUT", None)
    if layout != _PACK_LAYOUT:
        return (f"follow_env.geometry_native is stale (layout {layout}, need {_PACK_LAYOUT}); "
                "rebuild it with pip install -e .")
    return None


_EXTENSION = load_extension("follow_env.geometry_native", _problem, "using numpy")
NATIVE: bool = _EXTENSION is not None
"""True when the compiled kernels ``follow_env.geometry_native`` loaded (and are used by
default)."""

_SWITCH = Switch(_EXTENSION, "follow_env.geometry_native")  # .active: what the functions call
use_native = _SWITCH.use
"""``with use_native(False):`` the numpy reference inside the block (``True``: the kernels;
RuntimeError when they are not loaded)."""


def box_corners(cx: float, cy: float, w: float, h: float, angle: float) -> np.ndarray:
    """Corners of a rotated box, counter-clockwise.

    Args:
        cx, cy: box centre [m].
        w: extent along the box's own x axis [m].
        h: extent along the box's own y axis [m].
        angle: rotation of the box's x axis from the world +x axis [rad].

    Returns:
        (4, 2) corners [m], counter-clockwise, starting at the local (-w/2, -h/2) corner.
    """
    c, s = math.cos(angle), math.sin(angle)
    local = np.array([[-0.5 * w, -0.5 * h], [0.5 * w, -0.5 * h],
                      [0.5 * w, 0.5 * h], [-0.5 * w, 0.5 * h]])
    rotation = np.array([[c, -s], [s, c]])
    return local @ rotation.T + np.array([cx, cy])


def wall_corners(x0: float, y0: float, x1: float, y1: float, thickness: float) -> np.ndarray:
    """Corners of a thick wall: the box of width ``thickness`` around ``(x0, y0)-(x1, y1)``.

    The box extends ``thickness / 2`` to each side of the centre line and ends flush with the
    end points (no end caps).

    Args:
        x0, y0: start of the centre line [m].
        x1, y1: end of the centre line [m].
        thickness: wall thickness [m].

    Returns:
        (4, 2) corners [m], counter-clockwise.
    """
    length = math.hypot(x1 - x0, y1 - y0)
    return box_corners(0.5 * (x0 + x1), 0.5 * (y0 + y1), length, thickness,
                       math.atan2(y1 - y0, x1 - x0))


def cyclic_next(a: np.ndarray) -> np.ndarray:
    """Each entry's successor along the first axis, the first after the last: the next
    vertex of each vertex of a polygon (``np.roll(a, -1, axis=0)``, without its overhead)."""
    return np.concatenate((a[1:], a[:1]))


def _signed_area(polygon: np.ndarray) -> float:
    """Shoelace area of a (k, 2) polygon [m^2]; positive when counter-clockwise."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.dot(x, cyclic_next(y)) - np.dot(cyclic_next(x), y))


def _convex_ccw(polygon: np.ndarray, where: str) -> np.ndarray:
    """Return ``polygon`` counter-clockwise, or raise ConfigError if it is not convex."""
    polygon = np.asarray(polygon, dtype=float)
    require(polygon.ndim == 2 and polygon.shape[0] >= 3 and polygon.shape[1] == 2, where,
            f"must be a (k >= 3, 2) array of vertices, got shape {polygon.shape}")
    require(bool(np.isfinite(polygon).all()), where, "vertices must be finite")
    area = _signed_area(polygon)
    require(abs(area) > _EPS, where, "must have a non-zero area")
    if area < 0.0:
        polygon = polygon[::-1].copy()
    edges = cyclic_next(polygon) - polygon
    turns = edges[:, 0] * cyclic_next(edges[:, 1]) - edges[:, 1] * cyclic_next(edges[:, 0])
    require(bool((turns >= -_EPS).all()), where, "must be convex")
    return polygon


def _check_circles(circles: np.ndarray, where: str) -> np.ndarray:
    circles = np.asarray(circles, dtype=float).reshape(-1, 3)
    require(bool(np.isfinite(circles).all()), where, "must be finite")
    bad = np.flatnonzero(circles[:, 2] <= 0.0)
    if bad.size:
        raise ConfigError(f"{where}[{bad[0]}].radius: must be > 0 [m], "
                          f"got {circles[bad[0], 2]}")
    return circles


@dataclass(frozen=True, eq=False)
class StaticGeometry:
    """The static obstacles of one episode, laid out for vectorised queries.

    Build it with :meth:`from_obstacles` (circles, boxes, walls) or :meth:`from_polygons`;
    the constructor takes already flattened arrays and expects every polygon
    counter-clockwise with its edges contiguous in ``segments``.

    Attributes:
        circles: (nc, 3) circles ``(cx, cy, radius)`` [m].
        segments: (ns, 4) polygon edges ``(x0, y0, x1, y1)`` [m]; edge ``i`` of a polygon runs
            from its vertex ``i`` to vertex ``i + 1``.
        poly_index: (ns,) index into ``polygons`` of the polygon each edge belongs to.
        polygons: the convex polygons, each a (k, 2) counter-clockwise vertex array [m].
        p0: (ns, 2) edge start points [m] (derived).
        e: (ns, 2) edge vectors ``end - start`` [m] (derived).
        e_len2: (ns,) squared edge lengths [m^2] (derived).
        poly_starts: (npoly,) index of each polygon's first edge in ``segments`` (derived).
        edge_cross: (ns, 2) rows ``(ey, -ex)``: ``edge_cross @ v = v x e`` (derived).
        p0_perp: (ns, 2) rows ``(-p0y, p0x)``: ``p0_perp @ v = p0 x v`` [m] (derived).
        p0_cross_e: (ns,) ``p0 x e`` [m^2] (derived, for ray_cast).
        packed: circles, edges and polygon bounding circles as one float64 byte string for
            the compiled kernels (derived; layout in :func:`_pack_static`).
    """

    circles: np.ndarray = field(default_factory=lambda: NO_CIRCLES.copy())
    segments: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    poly_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    polygons: tuple[np.ndarray, ...] = ()
    p0: np.ndarray = field(init=False, repr=False)
    e: np.ndarray = field(init=False, repr=False)
    e_len2: np.ndarray = field(init=False, repr=False)
    poly_starts: np.ndarray = field(init=False, repr=False)
    edge_cross: np.ndarray = field(init=False, repr=False)
    p0_perp: np.ndarray = field(init=False, repr=False)
    p0_cross_e: np.ndarray = field(init=False, repr=False)
    packed: bytes = field(init=False, repr=False)

    def __post_init__(self) -> None:
        circles = _check_circles(self.circles, "circles")
        segments = np.asarray(self.segments, dtype=float).reshape(-1, 4)
        poly_index = np.asarray(self.poly_index, dtype=int).reshape(-1)
        require(poly_index.shape[0] == segments.shape[0], "poly_index",
                f"needs one entry per segment ({segments.shape[0]}), got {poly_index.shape[0]}")
        require(bool((np.diff(poly_index) >= 0).all()), "poly_index",
                "edges of each polygon must be contiguous and in polygon order")
        p0 = segments[:, :2].copy()
        e = segments[:, 2:] - segments[:, :2]
        e_len2 = np.einsum("ij,ij->i", e, e)
        require(bool((e_len2 > 0.0).all()), "segments", "every edge must have a length > 0")
        starts = np.flatnonzero(np.r_[True, poly_index[1:] != poly_index[:-1]]) \
            if poly_index.size else np.zeros(0, dtype=int)
        edge_cross = np.column_stack((e[:, 1], -e[:, 0]))
        p0_perp = np.column_stack((-p0[:, 1], p0[:, 0]))
        p0_cross_e = p0[:, 0] * e[:, 1] - p0[:, 1] * e[:, 0]
        for name, value in (("circles", circles), ("segments", segments),
                            ("poly_index", poly_index), ("polygons", tuple(self.polygons)),
                            ("p0", p0), ("e", e), ("e_len2", e_len2), ("poly_starts", starts),
                            ("edge_cross", edge_cross), ("p0_perp", p0_perp),
                            ("p0_cross_e", p0_cross_e),
                            ("packed", _pack_static(circles, segments, e, e_len2, p0_cross_e,
                                                    starts))):
            object.__setattr__(self, name, value)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["packed"]  # rebuilt on loading: always this version's layout
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        object.__setattr__(self, "packed", _pack_static(
            self.circles, self.segments, self.e, self.e_len2, self.p0_cross_e, self.poly_starts))

    @classmethod
    def empty(cls) -> StaticGeometry:
        """A world without static obstacles."""
        return cls()

    @classmethod
    def from_polygons(cls, circles: Sequence[Sequence[float]] | np.ndarray = (),
                      polygons: Sequence[np.ndarray] = ()) -> StaticGeometry:
        """Build from circles and convex polygons (any orientation; stored counter-clockwise).

        Args:
            circles: (nc, 3) ``(cx, cy, radius)`` [m].
            polygons: convex (k, 2) vertex arrays [m].

        Raises:
            ConfigError: a radius <= 0, or a polygon that is degenerate or not convex.
        """
        ccw = tuple(_convex_ccw(p, f"polygons[{i}]") for i, p in enumerate(polygons))
        if ccw:
            segments = np.concatenate([np.hstack([p, cyclic_next(p)]) for p in ccw])
            poly_index = np.concatenate([np.full(len(p), i) for i, p in enumerate(ccw)])
        else:
            segments, poly_index = np.zeros((0, 4)), np.zeros(0, dtype=int)
        return cls(circles=np.asarray(circles, dtype=float).reshape(-1, 3), segments=segments,
                   poly_index=poly_index, polygons=ccw)

    @classmethod
    def from_obstacles(cls, circles: Sequence[Sequence[float]] = (),
                       boxes: Sequence[Sequence[float]] = (),
                       walls: Sequence[Sequence[float]] = ()) -> StaticGeometry:
        """Build from the scenario's obstacle list.

        Args:
            circles: ``(cx, cy, radius)`` tuples [m].
            boxes: ``(cx, cy, w, h, angle)`` tuples [m, m, m, m, rad] (see :func:`box_corners`).
            walls: ``(x0, y0, x1, y1, thickness)`` tuples [m] (see :func:`wall_corners`).

        Raises:
            ConfigError: naming the entry, e.g. ``"boxes[1].size: must be > 0"``.
        """
        polygons = []
        for i, (cx, cy, w, h, angle) in enumerate(boxes):
            require(w > 0.0 and h > 0.0, f"boxes[{i}].size", f"must be > 0 [m], got ({w}, {h})")
            polygons.append(box_corners(cx, cy, w, h, angle))
        for i, (x0, y0, x1, y1, thickness) in enumerate(walls):
            require(thickness > 0.0, f"walls[{i}].thickness", f"must be > 0 [m], got {thickness}")
            require(math.hypot(x1 - x0, y1 - y0) > 0.0, f"walls[{i}]",
                    "start and end must differ")
            polygons.append(wall_corners(x0, y0, x1, y1, thickness))
        return cls.from_polygons(circles, polygons)

    @property
    def n_primitives(self) -> int:
        """Number of circles plus number of polygon edges."""
        return int(self.circles.shape[0] + self.segments.shape[0])


def _pack_static(circles: np.ndarray, segments: np.ndarray, e: np.ndarray, e_len2: np.ndarray,
                 p0_cross_e: np.ndarray, poly_starts: np.ndarray) -> bytes:
    """:attr:`StaticGeometry.packed`, float64 bytes ``[nc, ns, npoly, circles (nc, 3),
    edges (ns, 8) as (x0, y0, x1, y1, ex, ey, e_len2, p0_cross_e), polygons (npoly, 4) as
    (end, cx, cy, radius)]``: each polygon's edges end before edge ``end`` and its vertices lie
    in the circle ``(cx, cy, radius)`` (layout ``_PACK_LAYOUT``, see geometry_native.c)."""
    ns = segments.shape[0]
    polygons = np.zeros((poly_starts.size, 4))
    if poly_starts.size:
        polygons[:, 0] = np.append(poly_starts[1:], ns)
        for k, (start, end) in enumerate(zip(poly_starts, polygons[:, 0].astype(int))):
            # both ends of every edge: the constructor does not insist on closed loops
            vertices = np.vstack((segments[start:end, :2], segments[start:end, 2:]))
            centre = vertices.mean(axis=0)
            radius = np.hypot(*(vertices - centre).T).max()
            polygons[k, 1:] = centre[0], centre[1], radius
    edges = np.column_stack((segments, e, e_len2, p0_cross_e))
    return np.concatenate(([circles.shape[0], ns, poly_starts.size], circles.ravel(),
                           edges.ravel(), polygons.ravel())).astype(np.float64).tobytes()


def _float_array(values) -> np.ndarray:
    """``values`` as an aligned C-contiguous float64 array (copied only when needed)."""
    return np.require(np.asarray(values, dtype=np.float64), np.float64, ("C", "A"))


def _circle_array(dynamic_circles) -> np.ndarray | None:
    """Dynamic circles for the compiled kernels: None or an aligned contiguous (m, 3) array."""
    if dynamic_circles is None:
        return None
    return _float_array(np.asarray(dynamic_circles, dtype=np.float64).reshape(-1, 3))


def _all_circles(static: StaticGeometry, dynamic_circles: np.ndarray | None) -> np.ndarray:
    """Static and dynamic circles in one (m, 3) array."""
    if dynamic_circles is None or len(dynamic_circles) == 0:
        return static.circles
    dynamic = np.asarray(dynamic_circles, dtype=float).reshape(-1, 3)
    if static.circles.shape[0] == 0:
        return dynamic
    return np.concatenate((static.circles, dynamic))


def _inside_polygons(cross: np.ndarray, static: StaticGeometry) -> np.ndarray:
    """Which query points lie inside (or on) some polygon.

    Args:
        cross: (ns, n) ``cross(e, q - p0)`` of every edge against every query point; a point
            is inside a counter-clockwise convex polygon when it is >= 0 for all its edges.

    Returns:
        (n,) bool.
    """
    return (np.minimum.reduceat(cross, static.poly_starts, axis=0) >= 0.0).any(axis=0)


def _hits_shared_origin(origin: np.ndarray, u: np.ndarray, static: StaticGeometry,
                        circles: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Ray parameters of every primitive for rays that all start at ``origin``.

    Circles (``f = c - o``): ``|t u - f|^2 = r^2`` gives the nearer root
    ``t = b - sqrt(b^2 - cc)`` with ``b = u . f`` and ``cc = |f|^2 - r^2`` (``cc <= 0``: the
    origin is inside). Edges (``w = p0 - o``, ``D = u x e``): ``o + t u = p0 + s e`` gives
    ``t = (w x e) / D`` and ``s = (w x u) / D``; a hit needs ``0 <= s <= 1``. Parallel pairs
    (``D = 0``) give ``inf``/``nan`` and never hit (the neighbouring edges do).
    ``w x e = cross(e, o - p0)`` is also the inside test of the origin. The three products
    with ``u`` (``b``, ``D``, ``w x u``) are one matrix product.

    Args:
        origin: (2,) the shared ray origin [m].
        u: (2, n) unit ray directions.
        static: the polygons.
        circles: (m, 3) static and dynamic circles [m].
        out: (m + ns, n) receives ``t`` [m]: circles first, then edges; negative or ``nan``
            where there is no hit.

    Returns:
        (1,) True when the origin lies inside an obstacle.
    """
    m, ns = circles.shape[0], static.segments.shape[0]
    ox, oy = origin
    f = circles[:, :2] - origin
    cc = np.einsum("ij,ij->i", f, f) - circles[:, 2] ** 2
    products = np.concatenate((f, static.edge_cross, static.p0_perp + np.array((oy, -ox)))) @ u
    b, u_cross_e, w_cross_u = products[:m], products[m:m + ns], products[m + ns:]
    np.subtract(b, np.sqrt(b * b - cc[:, None]), out=out[:m])
    w_cross_e = static.p0_cross_e - static.edge_cross @ origin
    np.divide(w_cross_e[:, None], u_cross_e, out=out[m:])
    s = w_cross_u / u_cross_e
    np.putmask(out[m:], (s < 0.0) | (s > 1.0), np.nan)
    inside = (m > 0 and bool((cc <= 0.0).any())) or (
        ns > 0 and (np.minimum.reduceat(w_cross_e, static.poly_starts) >= 0.0).any())
    return np.array([inside])


def _hits_per_ray(origins: np.ndarray, u: np.ndarray, static: StaticGeometry,
                  circles: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Ray parameters of every primitive for rays with their own origins.

    Same formulas as :func:`_hits_shared_origin`, broadcast over (primitive, ray).

    Args:
        origins: (n, 2) ray origins [m].
        u: (2, n) unit ray directions.
        static: the polygons.
        circles: (m, 3) static and dynamic circles [m].
        out: (m + ns, n) receives ``t`` [m] as in :func:`_hits_shared_origin`.

    Returns:
        (n,) True where a ray's origin lies inside an obstacle.
    """
    m = circles.shape[0]
    inside = np.zeros(origins.shape[0], dtype=bool)
    if m:
        fx = circles[:, 0:1] - origins[:, 0]
        fy = circles[:, 1:2] - origins[:, 1]
        b = fx * u[0] + fy * u[1]
        cc = fx * fx + fy * fy - (circles[:, 2] ** 2)[:, None]
        np.subtract(b, np.sqrt(b * b - cc), out=out[:m])
        inside |= (cc <= 0.0).any(axis=0)
    if static.segments.shape[0]:
        u_cross_e = static.edge_cross @ u
        w_cross_u = static.p0_perp @ u - (origins[:, 0] * u[1] - origins[:, 1] * u[0])
        w_cross_e = static.p0_cross_e[:, None] - static.edge_cross @ origins.T
        np.divide(w_cross_e, u_cross_e, out=out[m:])
        s = w_cross_u / u_cross_e
        np.putmask(out[m:], (s < 0.0) | (s > 1.0), np.nan)
        inside |= _inside_polygons(w_cross_e, static)
    return inside


def ray_cast(origins: np.ndarray, directions: np.ndarray, max_range: float,
             static: StaticGeometry, dynamic_circles: np.ndarray | None = None) -> np.ndarray:
    """Distance along each ray to the first obstacle it hits.

    Obstacles are solid: a ray starting inside one returns 0. Vectorised over rays x circles
    and rays x polygon edges (primitives along axis 0, rays along axis 1); a single shared
    origin (a lidar) takes a faster path. Compiled kernels when :data:`NATIVE`.

    Args:
        origins: (n, 2) ray origins in the world frame [m], or (2,) shared by every ray.
        directions: (n,) ray directions in the world frame [rad].
        max_range: hits farther than this are dropped [m].
        static: static obstacles.
        dynamic_circles: (m, 3) moving circles ``(cx, cy, radius)`` [m], or ``None``.

    Returns:
        (n,) distance to the first hit [m]; ``inf`` when nothing is hit within ``max_range``.
    """
    kernels = _SWITCH.active
    if kernels is None:
        return _ray_cast_numpy(origins, directions, max_range, static, dynamic_circles)
    try:
        out = np.empty(len(directions))
        kernels.ray_cast(out, origins, directions, max_range, static.packed, dynamic_circles)
    except TypeError:  # an input that is not a contiguous float64 array: convert it
        origins, directions = _float_array(origins), _float_array(directions)
        if directions.ndim != 1:
            return _ray_cast_numpy(origins, directions, max_range, static, dynamic_circles)
        out = np.empty(directions.shape[0])
        kernels.ray_cast(out, origins, directions, max_range, static.packed,
                         _circle_array(dynamic_circles))
    return out


def _ray_cast_numpy(origins: np.ndarray, directions: np.ndarray, max_range: float,
                    static: StaticGeometry, dynamic_circles: np.ndarray | None = None
                    ) -> np.ndarray:
    """:func:`ray_cast` in numpy (the reference implementation)."""
    origins = np.asarray(origins, dtype=float).reshape(-1, 2)
    directions = np.asarray(directions, dtype=float)
    n = directions.shape[0]
    circles = _all_circles(static, dynamic_circles)
    if circles.shape[0] + static.segments.shape[0] == 0:
        return np.full(n, np.inf)
    u = np.empty((2, n))
    np.cos(directions, out=u[0])
    np.sin(directions, out=u[1])
    t = np.empty((circles.shape[0] + static.segments.shape[0], n))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if origins.shape[0] == 1:
            inside = _hits_shared_origin(origins[0], u, static, circles, t)
        else:
            inside = _hits_per_ray(origins, u, static, circles, t)
        np.putmask(t, ~(t >= 0.0), np.inf)
    first = t.min(axis=0)
    np.putmask(first, first > max_range, np.inf)
    if inside.any():
        first = np.where(inside, 0.0, first)
    return first


def segment_blocked(a: np.ndarray, b: np.ndarray, static: StaticGeometry,
                    dynamic_circles: np.ndarray | None = None) -> bool:
    """Line of sight: does the segment from ``a`` to ``b`` touch any obstacle?

    Args:
        a: (2,) start, e.g. the camera position [m], world frame.
        b: (2,) end, e.g. the person's centre [m], world frame.
        static: static obstacles.
        dynamic_circles: (m, 3) moving circles [m] (leave the target itself out).

    Returns:
        True if an obstacle lies on the segment (``a`` inside an obstacle counts).
    """
    kernels = _SWITCH.active
    if kernels is None:
        return _segment_blocked_numpy(a, b, static, dynamic_circles)
    try:
        return kernels.segment_blocked(a, b, static.packed, dynamic_circles)
    except TypeError:
        return kernels.segment_blocked(a, b, static.packed, _circle_array(dynamic_circles))


def _segment_blocked_numpy(a: np.ndarray, b: np.ndarray, static: StaticGeometry,
                           dynamic_circles: np.ndarray | None = None) -> bool:
    """:func:`segment_blocked` in numpy (the reference): a ray cast of length ``|b - a|``.

    The compiled kernel tests the segment directly (no atan2/cos round trip); the two differ
    only where the segment grazes an obstacle within rounding.
    """
    dx, dy = float(b[0]) - float(a[0]), float(b[1]) - float(a[1])
    length = math.hypot(dx, dy)
    t = _ray_cast_numpy(np.asarray(a, dtype=float), np.array([math.atan2(dy, dx)]), length,
                        static, dynamic_circles)
    return bool(t[0] <= length and math.isfinite(t[0]))


def distance_to_geometry(points: np.ndarray, static: StaticGeometry,
                         dynamic_circles: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each point to the nearest obstacle, and that obstacle's nearest point.

    Args:
        points: (n, 2) query points in the world frame [m].
        static: static obstacles.
        dynamic_circles: (m, 3) moving circles [m], or ``None``.

    Returns:
        ``(distance, nearest)``: (n,) distances [m], 0 for a point inside an obstacle, ``inf``
        when there are no obstacles; (n, 2) nearest obstacle points [m] (the query point
        itself when inside, ``nan`` when there are no obstacles).
    """
    kernels = _SWITCH.active
    if kernels is None:
        return _distance_to_geometry_numpy(points, static, dynamic_circles)
    points = np.asarray(points, dtype=float)
    n = points.size // 2
    distance, nearest = np.empty(n), np.empty((n, 2))
    try:
        kernels.distance(distance, nearest, points, static.packed, dynamic_circles)
    except TypeError:
        kernels.distance(distance, nearest, _float_array(points), static.packed,
                         _circle_array(dynamic_circles))
    return distance, nearest


def _distance_to_geometry_numpy(points: np.ndarray, static: StaticGeometry,
                                dynamic_circles: np.ndarray | None = None
                                ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`distance_to_geometry` in numpy (the reference implementation)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    qx, qy = points[:, 0:1], points[:, 1:2]
    dists, near_x, near_y = [], [], []
    circles = _all_circles(static, dynamic_circles)
    if circles.shape[0]:
        dx = qx - circles[:, 0]
        dy = qy - circles[:, 1]
        radius = circles[:, 2]
        dc = np.hypot(dx, dy)
        scale = radius / np.maximum(dc, radius)
        dists.append(dc - radius)
        near_x.append(circles[:, 0] + dx * scale)
        near_y.append(circles[:, 1] + dy * scale)
    inside = np.zeros(points.shape[0], dtype=bool)
    if static.segments.shape[0]:
        ex, ey = static.e[:, 0], static.e[:, 1]
        wx = qx - static.p0[:, 0]
        wy = qy - static.p0[:, 1]
        u = np.clip((wx * ex + wy * ey) / static.e_len2, 0.0, 1.0)
        nx = static.p0[:, 0] + u * ex
        ny = static.p0[:, 1] + u * ey
        dists.append(np.hypot(qx - nx, qy - ny))
        near_x.append(nx)
        near_y.append(ny)
        inside = _inside_polygons((ex * wy - ey * wx).T, static)
    if not dists:
        return np.full(points.shape[0], np.inf), np.full(points.shape, np.nan)
    dist_all = np.hstack(dists)
    k = dist_all.argmin(axis=1)
    rows = np.arange(points.shape[0])
    distance = np.maximum(dist_all[rows, k], 0.0)
    nearest = np.column_stack((np.hstack(near_x)[rows, k], np.hstack(near_y)[rows, k]))
    distance[inside] = 0.0
    nearest[inside] = points[inside]
    return distance, nearest


def robot_outline_polygon(outline: OutlineConfig, pose: np.ndarray,
                          n_circle: int = CIRCLE_OUTLINE_VERTICES) -> np.ndarray:
    """The robot footprint as a world-frame polygon (for drawing and spawn checks).

    Args:
        outline: circle or rectangle footprint.
        pose: (3,) robot pose ``(x, y, yaw)`` [m, m, rad], world frame.
        n_circle: vertices used for a circular outline.

    Returns:
        (k, 2) counter-clockwise vertices [m]: the 4 rectangle corners, or ``n_circle``
        points on the circle (the first one straight ahead).
    """
    x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    if outline.shape == "rectangle":
        return box_corners(x, y, outline.length, outline.width, yaw)
    angles = yaw + np.linspace(0.0, 2.0 * math.pi, n_circle, endpoint=False)
    return np.column_stack((x + outline.radius * np.cos(angles),
                            y + outline.radius * np.sin(angles)))


def _circle_outline_clearance(radius: float, centre: np.ndarray, static: StaticGeometry,
                              circles: np.ndarray | None
                              ) -> tuple[float, np.ndarray, np.ndarray]:
    """Clearance of a circular robot: centre distance minus radius (see outline_clearance)."""
    dist, nearest = _distance_to_geometry_numpy(centre[None, :], static, circles)
    dc, obstacle_point = float(dist[0]), nearest[0]
    if not math.isfinite(dc):
        return math.inf, np.full(2, np.nan), np.full(2, np.nan)
    if dc <= radius:
        return 0.0, obstacle_point, obstacle_point.copy()
    robot_point = centre + (obstacle_point - centre) * (radius / dc)
    return dc - radius, obstacle_point, robot_point


def _point_box_distance(px: np.ndarray, py: np.ndarray, hx: float, hy: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance from robot-frame points to the box ``|X| <= hx, |Y| <= hy`` [m].

    Returns:
        ``(distance, bx, by)``: distances (0 inside) and the nearest box points.
    """
    bx = np.clip(px, -hx, hx)
    by = np.clip(py, -hy, hy)
    return np.hypot(px - bx, py - by), bx, by


def _segments_cross_box(p0: np.ndarray, p1: np.ndarray, hx: float, hy: float) -> np.ndarray:
    """Separating-axis test of each segment against the box ``|X| <= hx, |Y| <= hy``.

    Args:
        p0, p1: (ns, 2) segment end points in the robot frame [m].

    Returns:
        (ns,) True where the segment touches the box.
    """
    sep_x = (np.maximum(p0[:, 0], p1[:, 0]) < -hx) | (np.minimum(p0[:, 0], p1[:, 0]) > hx)
    sep_y = (np.maximum(p0[:, 1], p1[:, 1]) < -hy) | (np.minimum(p0[:, 1], p1[:, 1]) > hy)
    nx = p0[:, 1] - p1[:, 1]
    ny = p1[:, 0] - p0[:, 0]
    sep_n = np.abs(nx * p0[:, 0] + ny * p0[:, 1]) > hx * np.abs(nx) + hy * np.abs(ny)
    return ~(sep_x | sep_y | sep_n)


def _clip_to_box(p0: np.ndarray, p1: np.ndarray, hx: float, hy: float) -> np.ndarray:
    """A point of segment ``p0-p1`` inside the box (Liang-Barsky entry point).

    Only called for a segment that :func:`_segments_cross_box` says touches the box.
    """
    t_in, t_out = 0.0, 1.0
    for start, delta, half in ((p0[0], p1[0] - p0[0], hx), (p0[1], p1[1] - p0[1], hy)):
        if delta == 0.0:
            continue
        t_a, t_b = (-half - start) / delta, (half - start) / delta
        t_in = max(t_in, min(t_a, t_b))
        t_out = min(t_out, max(t_a, t_b))
    # t_in <= t_out for a touching segment; min() only guards against rounding
    return p0 + min(t_in, t_out) * (p1 - p0)


def _rectangle_outline_clearance(length: float, width: float, pose: np.ndarray,
                                 static: StaticGeometry, circles: np.ndarray
                                 ) -> tuple[float, np.ndarray, np.ndarray]:
    """Exact clearance of a rectangular robot (see outline_clearance), in the robot frame.

    The box is ``|X| <= hx, |Y| <= hy``. For disjoint convex shapes the closest pair has a
    vertex on one side, so the candidates are: circle centre to box minus radius; every
    polygon vertex to the box; every box corner to every polygon edge. Overlap (distance 0)
    is a touching candidate, a polygon edge crossing the box, or the centre inside a polygon.
    """
    hx, hy = 0.5 * length, 0.5 * width
    x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(yaw), math.sin(yaw)
    best_d, best_robot, best_obstacle = math.inf, None, None
    if circles.shape[0]:
        qx = c * (circles[:, 0] - x) + s * (circles[:, 1] - y)
        qy = -s * (circles[:, 0] - x) + c * (circles[:, 1] - y)
        dist, bx, by = _point_box_distance(qx, qy, hx, hy)
        k = int(np.argmin(dist - circles[:, 2]))
        robot_point = np.array([bx[k], by[k]])
        centre = np.array([qx[k], qy[k]])
        radius = float(circles[k, 2])
        if dist[k] > radius:
            best_d = float(dist[k]) - radius
            best_obstacle = centre + (robot_point - centre) * (radius / dist[k])
        else:
            best_d, best_obstacle = 0.0, robot_point
        best_robot = robot_point
    if static.segments.shape[0]:
        rot = np.array([[c, s], [-s, c]])
        p0 = (static.p0 - (x, y)) @ rot.T
        p1 = (static.segments[:, 2:] - (x, y)) @ rot.T
        e = p1 - p0
        # every polygon vertex is the start of one of its edges
        dv, bx, by = _point_box_distance(p0[:, 0], p0[:, 1], hx, hy)
        kv = int(np.argmin(dv))
        if dv[kv] < best_d:
            best_d, best_robot, best_obstacle = float(dv[kv]), np.array([bx[kv], by[kv]]), p0[kv]
        corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        wx = corners[:, 0:1] - p0[:, 0]
        wy = corners[:, 1:2] - p0[:, 1]
        u = np.clip((wx * e[:, 0] + wy * e[:, 1]) / static.e_len2, 0.0, 1.0)
        nx = p0[:, 0] + u * e[:, 0]
        ny = p0[:, 1] + u * e[:, 1]
        dc = np.hypot(corners[:, 0:1] - nx, corners[:, 1:2] - ny)
        kc = np.unravel_index(int(np.argmin(dc)), dc.shape)
        if dc[kc] < best_d:
            best_d = float(dc[kc])
            best_robot, best_obstacle = corners[kc[0]], np.array([nx[kc], ny[kc]])
        if best_d > 0.0:
            crossing = np.flatnonzero(_segments_cross_box(p0, p1, hx, hy))
            centre_cross = e[:, 1] * p0[:, 0] - e[:, 0] * p0[:, 1]
            centre_inside = _inside_polygons(centre_cross[:, None], static)[0]
            if crossing.size:
                best_d = 0.0
                best_robot = _clip_to_box(p0[crossing[0]], p1[crossing[0]], hx, hy)
                best_obstacle = best_robot
            elif centre_inside:
                best_d, best_robot, best_obstacle = 0.0, np.zeros(2), np.zeros(2)
    if best_robot is None:
        return math.inf, np.full(2, np.nan), np.full(2, np.nan)
    to_world = np.array([[c, -s], [s, c]])
    origin = np.array([x, y])
    return (best_d, to_world @ np.asarray(best_obstacle) + origin,
            to_world @ np.asarray(best_robot) + origin)


def outline_clearance(outline: OutlineConfig, pose: np.ndarray, static: StaticGeometry,
                      dynamic_circles: np.ndarray | None = None
                      ) -> tuple[float, np.ndarray, np.ndarray]:
    """Exact shortest distance between the robot outline and any obstacle (the oracle).

    Patent [0064]-[0071]: ``d`` is the distance between the robot's outline and the obstacle's
    outline. Circle outline: centre distance minus radius. Rectangle: exact polygon-polygon /
    polygon-circle distance.

    Args:
        outline: robot footprint.
        pose: (3,) robot pose ``(x, y, yaw)`` [m, m, rad], world frame.
        static: static obstacles.
        dynamic_circles: (m, 3) moving circles [m], or ``None``.

    Returns:
        ``(d, obstacle_point, robot_point)``: ``d`` [m] (0 when touching or overlapping,
        ``inf`` when there is no obstacle); the (2,) closest points on the obstacle and on the
        robot outline, world frame [m] (one common point when ``d == 0``, ``nan`` when there is
        no obstacle). ``r = robot_point - obstacle_point`` points from the obstacle to the robot.
    """
    kernels = _SWITCH.active
    if kernels is None:
        return _outline_clearance_numpy(outline, pose, static, dynamic_circles)
    try:
        d, ox, oy, rx, ry = _outline_clearance_native(kernels, outline, pose, static,
                                                      dynamic_circles)
    except TypeError:
        d, ox, oy, rx, ry = _outline_clearance_native(kernels, outline, pose, static,
                                                      _circle_array(dynamic_circles))
    return d, np.array((ox, oy)), np.array((rx, ry))


def _outline_clearance_native(kernels, outline: OutlineConfig, pose: np.ndarray,
                              static: StaticGeometry, dynamic_circles: np.ndarray | None
                              ) -> tuple[float, float, float, float, float]:
    """``(d, obstacle x, obstacle y, robot x, robot y)`` from the compiled kernels."""
    if outline.shape == "circle":
        return kernels.circle_clearance(outline.radius, pose, static.packed, dynamic_circles)
    return kernels.rectangle_clearance(outline.length, outline.width, pose, static.packed,
                                       dynamic_circles)


def _outline_clearance_numpy(outline: OutlineConfig, pose: np.ndarray, static: StaticGeometry,
                             dynamic_circles: np.ndarray | None = None
                             ) -> tuple[float, np.ndarray, np.ndarray]:
    """:func:`outline_clearance` in numpy (the reference implementation)."""
    pose = np.asarray(pose, dtype=float)
    if outline.shape == "circle":
        return _circle_outline_clearance(outline.radius, pose[:2], static, dynamic_circles)
    circles = _all_circles(static, dynamic_circles)
    return _rectangle_outline_clearance(outline.length, outline.width, pose, static, circles)


# ------------------------------------------------------------------------------- batches
#
# N worlds in lockstep (docs/batching.md): every batched query takes arrays with a leading
# world axis and answers row i from world i alone, with the same single-world routine (numpy:
# the reference functions above in a loop over worlds; compiled: one call for all N worlds
# that runs the single-world C routines world by world), so row i of a batched answer is
# bit for bit the single-world answer of the same implementation.


@dataclass(frozen=True, eq=False)
class GeometryBatch:
    """The static obstacles of N worlds, packed once (per reset) for the batched queries.

    Build it with :meth:`of`; the compiled kernels read all N worlds from one buffer.

    Attributes:
        statics: the N worlds' static obstacles, world ``i`` at index ``i``.
        packed: the N :attr:`StaticGeometry.packed` layouts concatenated, as one float64 array
            (derived).
        offsets: (N + 1,) int64: world ``i`` is ``packed[offsets[i]:offsets[i + 1]]``
            (derived).
    """

    statics: tuple[StaticGeometry, ...]
    packed: np.ndarray = field(init=False, repr=False)
    offsets: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        statics = tuple(self.statics)
        for i, static in enumerate(statics):
            if not isinstance(static, StaticGeometry):
                raise TypeError(f"statics[{i}]: expected a StaticGeometry, got "
                                f"{type(static).__name__}")
        sizes = np.array([len(s.packed) // 8 for s in statics], dtype=np.int64)
        offsets = np.zeros(len(statics) + 1, dtype=np.int64)
        np.cumsum(sizes, out=offsets[1:])
        packed = np.frombuffer(b"".join(s.packed for s in statics), dtype=np.float64)
        for name, value in (("statics", statics), ("packed", packed), ("offsets", offsets)):
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    def __getstate__(self) -> dict:
        return {"statics": self.statics}  # packed is rebuilt: always this version's layout

    def __setstate__(self, state: dict) -> None:
        object.__setattr__(self, "statics", state["statics"])
        self.__post_init__()

    @property
    def n(self) -> int:
        """Number of worlds N."""
        return len(self.statics)

    @classmethod
    def of(cls, statics: Sequence[StaticGeometry]) -> GeometryBatch:
        """The batch of these N geometries (packed now: keep it while they stay the same, as
        a world batch does from one reset to the next)."""
        return cls(tuple(statics))

    @classmethod
    def empty(cls, n: int) -> GeometryBatch:
        """N worlds without static obstacles."""
        return cls.of((_EMPTY_STATIC,) * n)


_EMPTY_STATIC = StaticGeometry.empty()


@dataclass(frozen=True, eq=False)
class CircleBatch:
    """The moving circles of N worlds concatenated, with per-world offsets.

    Attributes:
        circles: (M, 3) ``(cx, cy, radius)`` [m], world frame; world ``i`` owns rows
            ``offsets[i]:offsets[i + 1]``.
        offsets: (N + 1,) int64 row offsets.
    """

    circles: np.ndarray
    offsets: np.ndarray

    def __post_init__(self) -> None:
        circles = _contiguous(np.asarray(self.circles, dtype=np.float64).reshape(-1, 3))
        offsets = np.ascontiguousarray(self.offsets, dtype=np.int64)
        if (offsets.ndim != 1 or offsets.size < 1 or offsets[0] != 0
                or offsets[-1] != circles.shape[0] or bool((np.diff(offsets) < 0).any())):
            raise ValueError("CircleBatch.offsets: expected (N + 1,) non-decreasing offsets "
                             f"from 0 to {circles.shape[0]}, got {offsets}")
        object.__setattr__(self, "circles", circles)
        object.__setattr__(self, "offsets", offsets)

    @classmethod
    def _trusted(cls, circles: np.ndarray, offsets: np.ndarray) -> CircleBatch:
        """A batch of arrays already in shape (the constructors below; no checks)."""
        batch = object.__new__(cls)
        object.__setattr__(batch, "circles", circles)
        object.__setattr__(batch, "offsets", offsets)
        return batch

    @property
    def n(self) -> int:
        """Number of worlds N."""
        return self.offsets.shape[0] - 1

    # a sequence of the N worlds' (m_i, 3) circle arrays (views)
    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> np.ndarray:
        n = self.n
        if not -n <= i < n:
            raise IndexError(f"CircleBatch: world {i} out of range for {n} worlds")
        return self.world(i % n)

    def __iter__(self) -> Iterator[np.ndarray]:
        bounds = self.offsets.tolist()
        return (self.circles[lo:hi] for lo, hi in zip(bounds, bounds[1:]))

    @classmethod
    def of(cls, circles: Sequence[np.ndarray | None]) -> CircleBatch:
        """Concatenate one (m_i, 3) array (or ``None``: none) per world."""
        arrays = [NO_CIRCLES if c is None else np.asarray(c, dtype=np.float64).reshape(-1, 3)
                  for c in circles]
        offsets = np.zeros(len(arrays) + 1, dtype=np.int64)
        np.cumsum([a.shape[0] for a in arrays], out=offsets[1:])
        data = np.concatenate(arrays) if arrays else NO_CIRCLES.copy()
        return cls._trusted(data, offsets)

    @classmethod
    def one_each(cls, circles: np.ndarray) -> CircleBatch:
        """Exactly one circle per world: row ``i`` of the (N, 3) ``circles`` is world ``i``'s."""
        circles = _contiguous(np.asarray(circles, dtype=np.float64).reshape(-1, 3))
        return cls._trusted(circles, np.arange(circles.shape[0] + 1, dtype=np.int64))

    def copy(self) -> CircleBatch:
        """A batch of copies of these arrays (already checked: no checks again)."""
        return CircleBatch._trusted(self.circles.copy(), self.offsets.copy())

    def world(self, i: int) -> np.ndarray:
        """(m_i, 3) world ``i``'s circles (a view)."""
        return self.circles[self.offsets[i]:self.offsets[i + 1]]

    def append_each(self, extra: np.ndarray) -> CircleBatch:
        """This batch with one more circle at the end of every world's block.

        Args:
            extra: (N, 3) one circle per world [m] (e.g. the person, for the range sensors).
        """
        if self.circles.shape[0] == 0:  # nothing to interleave: the extra circles are it
            return CircleBatch.one_each(np.array(extra, dtype=np.float64))  # a copy
        extra = np.asarray(extra, dtype=np.float64).reshape(-1, 3)
        offsets = self.offsets + np.arange(self.n + 1)
        last = offsets[1:] - 1
        data = np.empty((self.circles.shape[0] + self.n, 3))
        own = np.ones(data.shape[0], dtype=bool)
        own[last] = False
        data[own] = self.circles
        data[last] = extra
        return CircleBatch._trusted(data, offsets)


def _contiguous(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous float64 array (the same array when it already is one)."""
    return np.ascontiguousarray(a, dtype=np.float64)


def _circle_batch(circles: CircleBatch | Sequence[np.ndarray | None] | None, n: int
                  ) -> CircleBatch | None:
    """The dynamic circles of a batched query as a CircleBatch of N worlds, or None."""
    if circles is None:
        return None
    if not isinstance(circles, CircleBatch):
        circles = CircleBatch.of(circles)
    if circles.n != n:
        raise ValueError(f"circles: expected {n} worlds, got {circles.n}")
    return circles


def _batch_args(geometry: GeometryBatch, circles: CircleBatch | None) -> tuple:
    """The (packed, offsets, circles, circle offsets) arguments of the compiled batch kernels."""
    if circles is None:
        return geometry.packed, geometry.offsets, None, None
    return geometry.packed, geometry.offsets, circles.circles, circles.offsets


def ray_cast_batch(origins: np.ndarray, directions: np.ndarray, max_range: float,
                   geometry: GeometryBatch,
                   circles: CircleBatch | Sequence[np.ndarray | None] | None = None
                   ) -> np.ndarray:
    """:func:`ray_cast` in each of N worlds: row ``i`` casts world ``i``'s rays in world ``i``.

    Args:
        origins: (N, 2) one origin shared by every ray of a world, or (N, k, 2) an origin per
            ray, world frame [m].
        directions: (N, k) ray directions, world frame [rad].
        max_range: hits farther than this are dropped [m].
        geometry: the N worlds' static obstacles.
        circles: the N worlds' moving circles (a :class:`CircleBatch`, or one (m_i, 3) array
            or ``None`` per world), or ``None`` for none at all.

    Returns:
        (N, k) distance to the first hit [m]; ``inf`` = nothing within ``max_range``, 0 = the
        origin is inside an obstacle.
    """
    n = geometry.n
    directions = _contiguous(directions)
    origins = _contiguous(origins)
    if directions.ndim != 2 or directions.shape[0] != n:
        raise ValueError(f"directions: expected ({n}, k), got {directions.shape}")
    k = directions.shape[1]
    if origins.shape not in ((n, 2), (n, k, 2)):
        raise ValueError(f"origins: expected ({n}, 2) or ({n}, {k}, 2), got {origins.shape}")
    circles = _circle_batch(circles, n)
    kernels = _SWITCH.active
    if kernels is None:
        return _ray_cast_batch_numpy(origins, directions, max_range, geometry, circles)
    out = np.empty((n, k))
    kernels.ray_cast_batch(out, origins, directions, float(max_range),
                           *_batch_args(geometry, circles))
    return out


def _ray_cast_batch_numpy(origins: np.ndarray, directions: np.ndarray, max_range: float,
                          geometry: GeometryBatch, circles: CircleBatch | None) -> np.ndarray:
    """:func:`ray_cast_batch` with the numpy reference, world by world."""
    out = np.empty(directions.shape)
    for i, static in enumerate(geometry.statics):
        out[i] = _ray_cast_numpy(origins[i], directions[i], max_range, static,
                                 None if circles is None else circles.world(i))
    return out


def segment_blocked_batch(a: np.ndarray, b: np.ndarray, geometry: GeometryBatch,
                          circles: CircleBatch | Sequence[np.ndarray | None] | None = None
                          ) -> np.ndarray:
    """:func:`segment_blocked` in each of N worlds.

    Args:
        a: (N, 2) segment starts (e.g. the camera lenses), world frame [m].
        b: (N, 2) segment ends (e.g. the people's centres) [m].
        geometry: the N worlds' static obstacles.
        circles: the N worlds' moving circles (leave each target out), as for
            :func:`ray_cast_batch`.

    Returns:
        (N,) bool: an obstacle of world ``i`` lies on its segment (``a[i]`` inside counts).
    """
    n = geometry.n
    a, b = _contiguous(a), _contiguous(b)
    if a.shape != (n, 2) or b.shape != (n, 2):
        raise ValueError(f"a, b: expected ({n}, 2) each, got {a.shape} and {b.shape}")
    circles = _circle_batch(circles, n)
    kernels = _SWITCH.active
    if kernels is None:
        return np.array([_segment_blocked_numpy(a[i], b[i], static,
                                                None if circles is None else circles.world(i))
                         for i, static in enumerate(geometry.statics)], dtype=bool).reshape(n)
    out = np.empty(n, dtype=bool)
    kernels.segment_blocked_batch(out, a, b, *_batch_args(geometry, circles))
    return out


def outline_clearance_batch(outline: OutlineConfig, poses: np.ndarray, geometry: GeometryBatch,
                            circles: CircleBatch | Sequence[np.ndarray | None] | None = None
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`outline_clearance` of N robots, robot ``i`` at ``poses[i]`` in world ``i``.

    Args:
        outline: the robot footprint (shared by the N robots).
        poses: (N, 3) robot poses ``(x, y, yaw)`` [m, m, rad], world frame.
        geometry: the N worlds' static obstacles.
        circles: the N worlds' moving circles, as for :func:`ray_cast_batch`.

    Returns:
        ``(d, obstacle_point, robot_point)``: (N,) clearances [m] (0 touching, ``inf`` no
        obstacle) and the (N, 2) closest points on the obstacle and on the robot outline,
        world frame [m] (``nan`` rows where there is no obstacle).
    """
    n = geometry.n
    poses = _contiguous(poses)
    if poses.shape != (n, 3):
        raise ValueError(f"poses: expected ({n}, 3), got {poses.shape}")
    circles = _circle_batch(circles, n)
    kernels = _SWITCH.active
    if kernels is None:
        return _outline_clearance_batch_numpy(outline, poses, geometry, circles)
    out = np.empty((n, 5))
    if outline.shape == "circle":
        kernels.clearance_batch(out, 0, outline.radius, 0.0, poses,
                                *_batch_args(geometry, circles))
    else:
        kernels.clearance_batch(out, 1, outline.length, outline.width, poses,
                                *_batch_args(geometry, circles))
    return out[:, 0], out[:, 1:3], out[:, 3:5]


def _outline_clearance_batch_numpy(outline: OutlineConfig, poses: np.ndarray,
                                   geometry: GeometryBatch, circles: CircleBatch | None
                                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`outline_clearance_batch` with the numpy reference, world by world."""
    n = geometry.n
    d, obstacle, robot = np.empty(n), np.empty((n, 2)), np.empty((n, 2))
    for i, static in enumerate(geometry.statics):
        d[i], obstacle[i], robot[i] = _outline_clearance_numpy(
            outline, poses[i], static, None if circles is None else circles.world(i))
    return d, obstacle, robot
