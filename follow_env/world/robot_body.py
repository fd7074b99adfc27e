"""The robot base as a pymunk body driven through its wheels (patent [0092]-[0098]).

The base is a dynamic body with the robot's outline (circle or rectangle, ``OutlineConfig``).
It is driven like a top-down tank: a kinematic *control body* carries the velocity the wheels
ask for, and two joints tie the base to it

* a ``PivotJoint`` at the base centre, ``max_bias = 0`` (match velocities, never positions)
  and ``max_force`` = traction ``friction * mass * G``: the floor can push the base toward the
  wheel velocity with at most the friction force, in any direction, so a differential base
  does not slide sideways unless something pushes harder than its tyres grip;
* a ``GearJoint``, ``max_bias = 0`` and ``max_force`` = the friction torque
  ``friction * mass * G * arm`` (``arm`` = mean distance of the wheel contacts from the
  centre), which makes the base turn at the wheel yaw rate.

The velocity of the control body is the body twist that forward kinematics (the least-squares
inverse of the controller's wheel matrix, :func:`forward_matrix`, applied by
:func:`body_twists`) gives for the actual wheel speeds of the drive modules
(:class:`~follow_env.world.drive.WheelDrive`: PI loop + first-order motor per wheel), rotated
into the world frame. An obstacle therefore really pushes back: the joints can only pull the
base as hard as traction allows, and the wheels keep spinning (slip) while the base is held.

The per-physics-step accessors (:meth:`steer`, :meth:`clamp_speed`, :meth:`position`) call
Chipmunk through pymunk's own cffi ``lib`` (``pymunk.cp``) instead of the ``Body``
properties: the same C functions the properties call, without the Python wrappers (a third
of the cost of a physics step). ``tests/test_world.py`` checks them against the properties.
They are the reference of the compiled period loop (``follow_env/world/physics_native.c``),
which repeats their arithmetic in C (lengths as ``sqrt(x * x + y * y)`` in both).
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

from follow_env.controller.motion import make_kinematics
from follow_env.controller.robot import BaseConfig, OutlineConfig, RobotConfig
from follow_env.world.config import CollisionType, G

_cp = pymunk.cp  # Chipmunk's C functions through pymunk's cffi lib

__all__ = [
    "RobotBody",
    "body_twists",
    "forward_matrix",
    "outline_moment",
    "torque_limit",
    "traction_arm",
    "traction_force",
]


def traction_force(base: BaseConfig) -> float:
    """Largest force the floor can exert on the base, ``friction * mass * G`` [N]."""
    return base.friction * base.mass * G


def traction_arm(base: BaseConfig) -> float:
    """Mean distance of the wheel contact points from the base centre [m].

    differential: ``track_width / 2``; mecanum: ``hypot(half_length, half_width)``;
    omni3: ``omni_radius``.
    """
    arms = {
        "differential": 0.5 * base.track_width,
        "mecanum": math.hypot(base.half_length, base.half_width),
        "omni3": base.omni_radius,
    }
    return arms[base.kind]


def torque_limit(base: BaseConfig) -> float:
    """Largest yaw torque the floor can exert, ``traction_force * traction_arm`` [N m]."""
    return traction_force(base) * traction_arm(base)


def outline_moment(outline: OutlineConfig, mass: float) -> float:
    """Moment of inertia of a uniform base about its centre [kg m^2].

    Circle of radius ``R``: ``m R^2 / 2``; rectangle ``L x W``: ``m (L^2 + W^2) / 12``.
    """
    if outline.shape == "circle":
        return 0.5 * mass * outline.radius**2
    return mass * (outline.length**2 + outline.width**2) / 12.0


def forward_matrix(base: BaseConfig) -> np.ndarray:
    """The (3, n_wheels) forward kinematics map, wheel speeds [rad/s] -> body twist.

    The least-squares inverse ``pinv(J)`` of the base's wheel matrix ``J`` (patent [0097],
    ``Kinematics.wheel_matrix()``), computed once per robot; for a differential base the
    ``vy`` row is zero.
    """
    return np.linalg.pinv(make_kinematics(base).wheel_matrix())


def body_twists(wheel_speeds: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """Forward kinematics of wheel speeds with a leading batch shape.

    Written out as elementwise products summed wheel by wheel, in a fixed order, instead of a
    matrix product: a product's rounding can depend on how many rows it is given, and a world
    must move the same whatever batch it is stepped in (``docs/batching.md``).

    Args:
        wheel_speeds: (..., n_wheels) wheel angular speeds [rad/s].
        forward: (3, n_wheels) map of :func:`forward_matrix`.

    Returns:
        (..., 3) robot-frame body twists ``(vx [m/s], vy [m/s], wz [rad/s])``.
    """
    twist = wheel_speeds[..., 0:1] * forward[:, 0]
    for k in range(1, forward.shape[1]):
        twist += wheel_speeds[..., k:k + 1] * forward[:, k]
    return twist


def _outline_shape(body: pymunk.Body, outline: OutlineConfig) -> pymunk.Shape:
    if outline.shape == "circle":
        return pymunk.Circle(body, outline.radius)
    return pymunk.Poly.create_box(body, (outline.length, outline.width))


class RobotBody:
    """The robot base in a pymunk space: dynamic body, outline shape, control body, joints.

    Args:
        space: the space to add the bodies, shape and joints to.
        robot: outline, base (mass, friction, wheels) and head of the robot.
        pose: (3,) start pose (x [m], y [m], yaw [rad]) in the world frame.
        friction: Coulomb friction of the outline against what it touches.
        elasticity: restitution of the outline's contacts, in [0, 1].

    Attributes:
        body: the dynamic base body (position = base centre, angle = yaw).
        shape: its outline shape, collision type ``CollisionType.ROBOT``.
        control: the kinematic control body.
        pivot: the traction ``PivotJoint``; ``pivot.max_force == traction_force(base)``.
        gear: the yaw ``GearJoint``; ``gear.max_force == torque_limit(base)``.
    """

    def __init__(self, space: pymunk.Space, robot: RobotConfig, pose: np.ndarray,
                 friction: float, elasticity: float) -> None:
        base = robot.base
        self.robot = robot
        self.body = pymunk.Body(base.mass, outline_moment(robot.outline, base.mass))
        self.shape = _outline_shape(self.body, robot.outline)
        self.shape.collision_type = CollisionType.ROBOT
        self.shape.friction = friction
        self.shape.elasticity = elasticity
        self.control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.pivot = pymunk.PivotJoint(self.control, self.body, (0.0, 0.0), (0.0, 0.0))
        self.pivot.max_bias = 0.0
        self.pivot.max_force = traction_force(base)
        self.gear = pymunk.GearJoint(self.control, self.body, 0.0, 1.0)
        self.gear.max_bias = 0.0
        self.gear.max_force = torque_limit(base)
        space.add(self.body, self.shape, self.control, self.pivot, self.gear)
        self._body, self._control = self.body._body, self.control._body  # Chipmunk handles
        self.set_pose(pose)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["_body"], state["_control"]  # cffi pointers: rebuilt from the bodies
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._body, self._control = self.body._body, self.control._body

    @property
    def pose(self) -> np.ndarray:
        """(3,) (x [m], y [m], yaw [rad]) of the base in the world frame (yaw unwrapped)."""
        x, y = self.body.position
        return np.array([x, y, self.body.angle])

    @property
    def twist_world(self) -> np.ndarray:
        """(3,) (vx [m/s], vy [m/s], wz [rad/s]) of the base in the world frame."""
        vx, vy = self.body.velocity
        return np.array([vx, vy, self.body.angular_velocity])

    def set_pose(self, pose: np.ndarray) -> None:
        """Place the base (and its control body) at rest at ``pose`` (x [m], y [m], yaw [rad])."""
        x, y, yaw = (float(v) for v in pose)
        for body in (self.body, self.control):
            body.position = (x, y)
            body.angle = yaw
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0
        if self.body.space is not None:
            self.body.space.reindex_shapes_for_body(self.body)

    def steer(self, vx: float, vy: float, wz: float, dt: float) -> None:
        """Give the control body the robot-frame twist ``(vx, vy, wz)`` for the coming step.

        The linear part is rotated by the heading at mid-step (``angle + wz dt / 2``), so a
        turning base moves along the chord of its arc (midpoint rule).
        """
        heading = _cp.cpBodyGetAngle(self._body) + 0.5 * wz * dt
        c, s = math.cos(heading), math.sin(heading)
        _cp.cpBodySetVelocity(self._control, (c * vx - s * vy, s * vx + c * vy))
        _cp.cpBodySetAngularVelocity(self._control, wz)

    def position(self) -> tuple[float, float, float]:
        """``(x [m], y [m], yaw [rad])`` of the base as floats (fast :attr:`pose`)."""
        p = _cp.cpBodyGetPosition(self._body)
        return p.x, p.y, _cp.cpBodyGetAngle(self._body)

    def velocity(self) -> tuple[float, float, float]:
        """``(vx [m/s], vy [m/s], wz [rad/s])``, world frame (fast :attr:`twist_world`)."""
        v = _cp.cpBodyGetVelocity(self._body)
        return v.x, v.y, _cp.cpBodyGetAngularVelocity(self._body)

    def sync_control(self) -> None:
        """Move the control body onto the base, so the two never drift apart.

        The joints have ``max_bias = 0`` and act on velocities only, so this changes no force;
        it only keeps the kinematic body's integrated position bounded.
        """
        self.control.position = self.body.position
        self.control.angle = self.body.angle

    def clamp_speed(self, max_speed: float, max_spin: float) -> tuple[float, float, float]:
        """Scale the base velocity down to ``max_speed`` [m/s] and its spin to ``max_spin``.

        Returns:
            The base's world-frame velocity after the clamp, ``(vx [m/s], vy [m/s],
            wz [rad/s])``.
        """
        body = self._body
        v = _cp.cpBodyGetVelocity(body)
        vx, vy = v.x, v.y
        speed = math.sqrt(vx * vx + vy * vy)  # not math.hypot: the compiled loop's formula
        if speed > max_speed:
            scale = max_speed / speed
            vx, vy = vx * scale, vy * scale
            _cp.cpBodySetVelocity(body, (vx, vy))
        w = _cp.cpBodyGetAngularVelocity(body)
        if abs(w) > max_spin:
            w = math.copysign(max_spin, w)
            _cp.cpBodySetAngularVelocity(body, w)
        return vx, vy, w
