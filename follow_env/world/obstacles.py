"""Static obstacles as pymunk shapes: circles (pillars), boxes and thick walls.

The shapes are built from the very ``StaticGeometry`` (:mod:`follow_env.geometry`) that the
simulated sensors ray-cast against, so physics and sensors see one geometry. Walls
are boxes of their thickness, never zero-width segments, so a fast body cannot tunnel
through one.

Tuples, world frame (as ``Scenario.circles()`` / ``boxes()`` / ``walls()`` give them):
    circle ``(cx, cy, radius)`` [m]; box ``(cx, cy, w, h, angle)`` [m, m, m, m, rad] (``w``
    along the box's own x axis, rotated by ``angle``); wall ``(x0, y0, x1, y1, thickness)``
    [m].
"""

from __future__ import annotations

from collections.abc import Sequence

import pymunk

from follow_env.geometry import StaticGeometry
from follow_env.world.config import CollisionType

__all__ = [
    "BoxTuple",
    "CircleTuple",
    "WallTuple",
    "add_static_geometry",
    "add_static_obstacles",
    "smallest_feature",
]

CircleTuple = tuple[float, float, float]
BoxTuple = tuple[float, float, float, float, float]
WallTuple = tuple[float, float, float, float, float]


def add_static_geometry(space: pymunk.Space, static: StaticGeometry, friction: float,
                        elasticity: float) -> list[pymunk.Shape]:
    """Add every circle and polygon of ``static`` as a static shape on ``space.static_body``.

    Args:
        space: the space.
        static: the obstacles (circles and convex polygons, world frame) [m].
        friction: Coulomb friction of the obstacle surfaces.
        elasticity: restitution of the obstacle surfaces, in [0, 1].

    Returns:
        The new shapes (circles, then polygons), collision type ``CollisionType.OBSTACLE``.
    """
    body = space.static_body
    shapes: list[pymunk.Shape] = [pymunk.Circle(body, float(r), (float(cx), float(cy)))
                                  for cx, cy, r in static.circles]
    shapes += [pymunk.Poly(body, [(float(x), float(y)) for x, y in polygon])
               for polygon in static.polygons]
    for shape in shapes:
        shape.collision_type = CollisionType.OBSTACLE
        shape.friction = friction
        shape.elasticity = elasticity
    space.add(*shapes)
    return shapes


def add_static_obstacles(space: pymunk.Space, circles: Sequence[CircleTuple],
                         boxes: Sequence[BoxTuple], walls: Sequence[WallTuple],
                         friction: float, elasticity: float
                         ) -> tuple[StaticGeometry, list[pymunk.Shape]]:
    """Build the sensors' ``StaticGeometry`` from plain tuples and add it as static shapes.

    Args:
        space: the space.
        circles: ``(cx, cy, radius)`` tuples [m].
        boxes: ``(cx, cy, w, h, angle)`` tuples [m, rad].
        walls: ``(x0, y0, x1, y1, thickness)`` tuples [m].
        friction: Coulomb friction of the obstacle surfaces.
        elasticity: restitution of the obstacle surfaces, in [0, 1].

    Returns:
        ``(static, shapes)``: the geometry the sensors see and the pymunk shapes built from it.

    Raises:
        ConfigError: a radius, box size or wall thickness <= 0, or a wall of length 0.
    """
    static = StaticGeometry.from_obstacles(circles, boxes, walls)
    return static, add_static_geometry(space, static, friction, elasticity)


def smallest_feature(circles: Sequence[CircleTuple], boxes: Sequence[BoxTuple],
                     walls: Sequence[WallTuple]) -> float:
    """Half-size of the thinnest obstacle [m]: the least circle radius, half box side or
    half wall thickness; ``inf`` when there are no obstacles."""
    sizes = [r for _, _, r in circles]
    sizes += [0.5 * min(w, h) for _, _, w, h, _ in boxes]
    sizes += [0.5 * t for *_, t in walls]
    return min(sizes, default=float("inf"))
