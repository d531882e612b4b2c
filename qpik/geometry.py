"""Obstacles and the analytic distance from robot primitives (points, segments) to them.

Conventions: positions in the world frame [m]; a distance ``d`` is signed, from the obstacle's
surface (negative inside); the unit normal ``n`` points from the obstacle towards the robot's
closest point, so that moving that point by δp changes the distance by nᵀδp to first order.

The planar circle is an infinite cylinder whose axis is parallel to z through ``center``: distances
are measured in the xy-plane and its normal has no z component.
"""

from __future__ import annotations

import dataclasses
import functools
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import coal
import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError
from qpik.validation import has_boolean

__all__ = ["Box", "Capsule", "Circle", "Cylinder", "HalfSpace", "Obstacle", "Sphere"]

_EPS = 1e-12


@dataclass(frozen=True)
class PrimitiveDistance:
    """Distances of K robot primitives to one obstacle (arrays, one entry per primitive).

    Attributes:
        d: signed distances (K,) [m].
        p_robot: closest points on the robot (K, 3) [m].
        p_obstacle: closest points on the obstacle surface (K, 3) [m].
        normal: unit normals from obstacle to robot (K, 3).
    """

    d: np.ndarray
    p_robot: np.ndarray
    p_obstacle: np.ndarray
    normal: np.ndarray


#: largest coordinate, extent (radius, length, side, offset) and angle an obstacle may have [m] or [rad]:
#: beyond it coal's GJK and the squared distances lose every digit of a robot-sized clearance
MAX_COORDINATE = 1e6
#: largest obstacle speed [m/s] (per axis)
MAX_SPEED = 1e6
#: the fields that say where an obstacle is and how it moves, not what it is (its position, orientation and
#: velocity): obstacles that differ only in these are the same obstacles, moved (:attr:`Obstacle.shape_key`)
POSE_FIELDS = frozenset({"center", "rpy", "axis", "offset", "velocity"})


def _finite_vector(value, size: int, what: str, bound: float = MAX_COORDINATE, unit: str = "m") -> np.ndarray:
    """``value`` as a float array of ``size`` finite entries of magnitude at most ``bound``.

    Raises:
        InputError: not numbers (booleans included), the wrong size, a NaN/infinite or too large entry.
    """
    if has_boolean(value):
        raise InputError(f"{what} must be {size} numbers, got {value!r} (booleans are not numbers)")
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be {size} numbers, got {value!r}") from None
    if arr.size != size:
        raise InputError(f"{what} must have {size} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be finite, got {arr.tolist()}")
    if np.abs(arr).max() > bound:
        raise InputError(f"{what} must be at most {bound:g} {unit} in magnitude, got {arr.tolist()}")
    return arr


def _positive(value, what: str, bound: float = MAX_COORDINATE) -> float:
    """``value`` as a positive finite float of at most ``bound`` [m].

    Raises:
        InputError: not a number (a boolean included), not positive, not finite or beyond ``bound``.
    """
    if has_boolean(value):
        raise InputError(f"{what} must be a number, got {value!r} (booleans are not numbers)")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number, got {value!r}") from None
    if not np.isfinite(x) or x <= 0:
        raise InputError(f"{what} must be a positive finite number, got {value!r}")
    if x > bound:
        raise InputError(f"{what} must be at most {bound:g} m, got {value!r}")
    return x


def _unit_vector(value, what: str) -> np.ndarray:
    """``value`` (3 finite numbers, not all zero) divided by its length. A vector of unit length already (to
    1e-15) is kept bit for bit, so that a moved copy (``dataclasses.replace``) keeps its :attr:`Obstacle.shape_key`.

    Raises:
        InputError: not 3 finite numbers, or a zero vector.
    """
    v = _finite_vector(value, 3, what)
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise InputError(f"{what} must be a non-zero vector, got {v.tolist()}")
    return v if abs(norm - 1.0) <= 1e-15 else v / norm


def _velocity(value, size: int, what: str) -> np.ndarray:
    """A validated obstacle velocity (``size`` entries, each at most MAX_SPEED in magnitude) [m/s]."""
    return _finite_vector(value, size, f"{what} velocity", MAX_SPEED, "m/s")


def closest_on_segments(a: np.ndarray, b: np.ndarray, c: np.ndarray, axes: slice) -> np.ndarray:
    """Closest points to ``c`` on segments a→b (K, 3), measuring only the coordinates in ``axes``.

    s* = clip((c − a)·(b − a) / ‖b − a‖², 0, 1), p = a + s*(b − a) (dot products over ``axes``).
    """
    ab = b - a
    ab_axes = ab[:, axes]
    den = np.einsum("ij,ij->i", ab_axes, ab_axes)
    num = np.einsum("ij,ij->i", (c[axes] - a[:, axes]), ab_axes)
    s = num / np.maximum(den, _EPS)
    np.minimum(s, 1.0, out=s)
    np.maximum(s, 0.0, out=s)
    return a + s[:, None] * ab


@dataclass(frozen=True)
class Obstacle(ABC):
    """Base class: a named obstacle; shapes carry their geometry and a constant velocity [m/s].

    Attributes:
        name: the obstacle's name, unique in a scene (it names the distance rows and the conflicts).
    """

    name: str
    #: the surface has flat faces or straight sides a body can rest along (a plane, a box, a cylinder's side):
    #: a body paired with it holds damper rows at several support points (qpik.support)
    flat: ClassVar[bool] = False

    @functools.cached_property
    def shape_key(self) -> tuple:
        """What the obstacle is, apart from where it is and how it moves: its type, its name and every field
        but :data:`POSE_FIELDS` (a sphere's radius, a box's size, a half-space's normal).

        Distance models keep their pairs and row names while the keys of their obstacles stay equal, in
        order, and only re-place the obstacles. Computed once per obstacle (obstacles are frozen).
        """
        shape = (
            np.asarray(getattr(self, f.name)).tobytes()
            for f in dataclasses.fields(self)
            if f.name != "name" and f.name not in POSE_FIELDS
        )
        return (type(self), self.name, *shape)

    @abstractmethod
    def segment_distance(self, a: np.ndarray, b: np.ndarray) -> PrimitiveDistance:
        """Distances of the segments a→b (K, 3) to this obstacle (points: a = b).

        Args:
            a: the segments' first ends (K, 3) [m].
            b: their second ends (K, 3) [m]; a point where b = a.
        """

    @abstractmethod
    def moved(self, displacement: np.ndarray) -> Obstacle:
        """A copy translated by ``displacement`` [m].

        Args:
            displacement: the translation (3,) [m] (a circle takes its first two entries).
        """


def _round_distance(p: np.ndarray, c: np.ndarray, radius: float, axes: slice) -> PrimitiveDistance:
    """Distance of points p (K, 3) to a sphere (axes x, y, z) or a z-cylinder (axes x, y)."""
    diff = p - c
    if axes.stop == 2:
        diff[:, 2] = 0.0
    rho = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    if rho.min() > _EPS:
        normal = diff / rho[:, None]
    else:  # a point on the centre (axis): any direction is a normal
        normal = diff / np.maximum(rho, _EPS)[:, None]
        normal[rho <= _EPS] = np.array([1.0, 0.0, 0.0])
    d = rho - radius
    p_obstacle = p - d[:, None] * normal
    return PrimitiveDistance(d=d, p_robot=p, p_obstacle=p_obstacle, normal=normal)


@dataclass(frozen=True)
class _RoundObstacle(Obstacle):
    """A sphere (``_dim`` = 3) or a planar circle (``_dim`` = 2): centre [m], radius [m], velocity [m/s]."""

    center: np.ndarray | None = None
    radius: float = 1.0
    velocity: np.ndarray | None = None
    _dim: ClassVar[int] = 3
    _kind: ClassVar[str] = "sphere"

    def __post_init__(self):
        dim, what = self._dim, f"{self._kind} {self.name!r}"
        center = np.zeros(dim) if self.center is None else self.center
        velocity = np.zeros(dim) if self.velocity is None else self.velocity
        object.__setattr__(self, "center", _finite_vector(center, dim, f"{what} center"))
        object.__setattr__(self, "radius", _positive(self.radius, f"{what} radius"))
        object.__setattr__(self, "velocity", _velocity(velocity, dim, what))

    @property
    def center3(self) -> np.ndarray:
        """The centre as a 3D point (z = 0 for a circle) [m]."""
        return np.concatenate([self.center, np.zeros(3 - self._dim)])

    def segment_distance(self, a: np.ndarray, b: np.ndarray) -> PrimitiveDistance:
        """Distance from segments a→b (in the xy-plane for a circle)."""
        c = self.center3
        axes = slice(0, self._dim)
        return _round_distance(closest_on_segments(a, b, c, axes), c, self.radius, axes)

    def moved(self, displacement: np.ndarray):
        """A copy whose centre is moved by ``displacement`` [m] (its first two entries for a circle).

        Args:
            displacement: the translation (3,) [m].
        """
        return dataclasses.replace(self, center=self.center + np.asarray(displacement)[: self._dim])


@dataclass(frozen=True)
class Circle(_RoundObstacle):
    """A circle in the xy-plane (an infinite cylinder along z): centre (x, y) [m], radius [m],
    constant velocity of the centre (vx, vy) [m/s].

    Attributes:
        name: the obstacle's name.
        center: the centre (x, y) [m]; default the origin.
        radius: the radius [m], positive.
        velocity: the centre's constant velocity (vx, vy) [m/s]; default at rest.
    """

    _dim: ClassVar[int] = 2
    _kind: ClassVar[str] = "circle"


@dataclass(frozen=True)
class Sphere(_RoundObstacle):
    """A sphere: centre (x, y, z) [m], radius [m], constant velocity [m/s].

    Attributes:
        name: the obstacle's name.
        center: the centre (x, y, z) [m]; default the origin.
        radius: the radius [m], positive.
        velocity: the centre's constant velocity (3,) [m/s]; default at rest.
    """


# --------------------------------------------------------------------------- 3D shapes (coal)
#
# The shapes below are measured with coal (GJK/EPA, signed distance), the same library that measures
# the robot's URDF collision geometry in :mod:`qpik.collision`. Each one knows its coal shape
# (``coal_shape()``), its placement in the world (``placement()``, a pin.SE3) and a bounding sphere
# (``bounding_center``, ``bounding_radius``; infinite for a half-space) for the broadphase.


def _rotation(value, what: str) -> np.ndarray:
    """A rotation matrix from roll-pitch-yaw angles (3,) [rad] (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    rpy = _finite_vector(value, 3, what)
    return np.array(pin.rpy.rpyToMatrix(*rpy))


def _axis_rotation(axis: np.ndarray) -> np.ndarray:
    """A rotation whose z column is the unit ``axis`` (coal's capsules and cylinders lie along z)."""
    z = axis / np.linalg.norm(axis)
    x = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


_REQUEST = None


def _coal_request():
    global _REQUEST
    if _REQUEST is None:
        _REQUEST = coal.DistanceRequest()
        _REQUEST.enable_signed_distance = True
        if int(coal.__version__.split(".")[0]) < 3:  # coal 3 always computes them (and deprecates the flag)
            _REQUEST.enable_nearest_points = True
    return _REQUEST


def _coal_segment_distance(shape, placement: pin.SE3, a: np.ndarray, b: np.ndarray) -> PrimitiveDistance:
    """Signed distances of segments a→b (K, 3) to a coal ``shape`` at ``placement`` (a segment is a
    capsule of radius 0, a point a = b a sphere of radius 0)."""
    a = np.asarray(a, dtype=float).reshape(-1, 3)
    b = np.asarray(b, dtype=float).reshape(-1, 3)
    k = len(a)
    d = np.empty(k)
    p_robot = np.empty((k, 3))
    p_obstacle = np.empty((k, 3))
    normal = np.empty((k, 3))
    request = _coal_request()
    result = coal.DistanceResult()
    for i in range(k):
        ab = b[i] - a[i]
        length = float(np.linalg.norm(ab))
        if length < 1e-12:
            robot = coal.Sphere(0.0)
            M = pin.SE3(np.eye(3), a[i])
        else:
            robot = coal.Capsule(0.0, length)
            M = pin.SE3(_axis_rotation(ab), 0.5 * (a[i] + b[i]))
        result.clear()
        coal.distance(shape, placement, robot, M, request, result)
        d[i] = result.min_distance
        p_obstacle[i] = result.getNearestPoint1()
        p_robot[i] = result.getNearestPoint2()
        n = np.array(result.normal)
        norm = np.linalg.norm(n)
        if norm < 1e-9:  # deep inside with no defined direction: fall back to the witness points
            n = p_robot[i] - p_obstacle[i]
            norm = np.linalg.norm(n)
            n = n / norm if norm > 1e-12 else np.array([0.0, 0.0, 1.0])
        else:
            n = n / norm
        normal[i] = n
    return PrimitiveDistance(d=d, p_robot=p_robot, p_obstacle=p_obstacle, normal=normal)


@dataclass(frozen=True)
class Shape3D(Obstacle):
    """Base of the coal-measured obstacles: a placement, a bounding sphere, a constant velocity [m/s]."""

    flat: ClassVar[bool] = True

    def segment_distance(self, a: np.ndarray, b: np.ndarray) -> PrimitiveDistance:
        """Signed distances (coal) from segments a→b (K, 3) to this obstacle."""
        return _coal_segment_distance(self.coal_shape(), self.placement(), a, b)

    @abstractmethod
    def coal_shape(self):
        """A new coal collision geometry for this shape (in its own frame)."""

    @abstractmethod
    def placement(self) -> pin.SE3:
        """T_world_shape: the placement of the coal shape's frame in the world."""

    @property
    @abstractmethod
    def bounding_radius(self) -> float:
        """Radius of a sphere about ``bounding_center`` that holds the shape [m] (inf: unbounded)."""

    @property
    def bounding_center(self) -> np.ndarray:
        """Centre of the bounding sphere [m]."""
        return np.array(self.placement().translation)

    def bounding_gap(self, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Lower bounds (K,) of the distance from spheres (centres (K, 3), radii (K,)) to the shape [m].

        Args:
            centers: the spheres' centres (K, 3) [m].
            radii: their radii (K,) [m].
        """
        return np.linalg.norm(centers - self.bounding_center, axis=1) - radii - self.bounding_radius


@dataclass(frozen=True)
class Box(Shape3D):
    """A box: centre (3,) [m], full side lengths ``size`` (3,) [m], orientation ``rpy`` (3,) [rad]
    (R = Rz(yaw) Ry(pitch) Rx(roll), the URDF convention), constant ``velocity`` (3,) [m/s].

    Attributes:
        name: the obstacle's name.
        center: the box's centre (3,) [m]; default the origin.
        size: its full side lengths along its own axes (3,) [m], each positive; default 1 m.
        rpy: its orientation as roll, pitch, yaw (3,) [rad]; default aligned with the world.
        velocity: its constant velocity (3,) [m/s]; default at rest.
    """

    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    size: np.ndarray = field(default_factory=lambda: np.ones(3))
    rpy: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        object.__setattr__(self, "center", _finite_vector(self.center, 3, f"box {self.name!r} center"))
        size = _finite_vector(self.size, 3, f"box {self.name!r} size")
        for s in size:
            _positive(s, f"box {self.name!r} size entries")
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "rpy", _finite_vector(self.rpy, 3, f"box {self.name!r} rpy", unit="rad"))
        object.__setattr__(self, "velocity", _velocity(self.velocity, 3, f"box {self.name!r}"))

    def coal_shape(self):
        return coal.Box(*self.size)

    def placement(self) -> pin.SE3:
        return pin.SE3(_rotation(self.rpy, "box rpy"), self.center)

    @property
    def bounding_radius(self) -> float:
        return float(0.5 * np.linalg.norm(self.size))

    def moved(self, displacement: np.ndarray) -> Box:
        """A copy whose centre is moved by ``displacement`` [m].

        Args:
            displacement: the translation (3,) [m].
        """
        return dataclasses.replace(self, center=self.center + np.asarray(displacement)[:3])


@dataclass(frozen=True)
class Capsule(Shape3D):
    """A capsule: the points within ``radius`` [m] of the segment of ``length`` [m] centred at
    ``center`` (3,) along ``axis`` (3,), constant ``velocity`` (3,) [m/s].

    Attributes:
        name: the obstacle's name.
        center: the segment's midpoint (3,) [m]; default the origin.
        axis: the segment's direction (3,), normalised; default z.
        length: the segment's length [m], positive.
        radius: the radius about the segment [m], positive.
        velocity: its constant velocity (3,) [m/s]; default at rest.
    """

    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    length: float = 1.0
    radius: float = 0.1
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        kind = type(self).__name__.lower()
        object.__setattr__(self, "center", _finite_vector(self.center, 3, f"{kind} {self.name!r} center"))
        object.__setattr__(self, "axis", _unit_vector(self.axis, f"{kind} {self.name!r} axis"))
        object.__setattr__(self, "length", _positive(self.length, f"{kind} {self.name!r} length"))
        object.__setattr__(self, "radius", _positive(self.radius, f"{kind} {self.name!r} radius"))
        object.__setattr__(self, "velocity", _velocity(self.velocity, 3, f"{kind} {self.name!r}"))

    def coal_shape(self):
        return coal.Capsule(self.radius, self.length)

    def placement(self) -> pin.SE3:
        return pin.SE3(_axis_rotation(self.axis), self.center)

    @property
    def bounding_radius(self) -> float:
        return 0.5 * self.length + self.radius

    def moved(self, displacement: np.ndarray):
        """A copy whose centre is moved by ``displacement`` [m].

        Args:
            displacement: the translation (3,) [m].
        """
        return dataclasses.replace(self, center=self.center + np.asarray(displacement)[:3])


@dataclass(frozen=True)
class Cylinder(Capsule):
    """A solid cylinder of ``radius`` [m] and ``length`` [m] centred at ``center`` along ``axis``
    (flat ends), constant ``velocity`` (3,) [m/s].

    Attributes:
        name: the obstacle's name.
        center: the centre of the cylinder (3,) [m]; default the origin.
        axis: the direction of its axis (3,), normalised; default z.
        length: its length along the axis [m], positive.
        radius: its radius [m], positive.
        velocity: its constant velocity (3,) [m/s]; default at rest.
    """

    def coal_shape(self):
        return coal.Cylinder(self.radius, self.length)

    @property
    def bounding_radius(self) -> float:
        return float(np.hypot(0.5 * self.length, self.radius))


@dataclass(frozen=True)
class HalfSpace(Shape3D):
    """The half-space {x : nᵀx ≤ offset} (a floor, a wall, a table top): unit ``normal`` (3,) pointing
    out of the solid, ``offset`` [m]; constant ``velocity`` (3,) [m/s] (only its part along n matters).

    Attributes:
        name: the obstacle's name.
        normal: the unit normal n (3,) pointing out of the solid (normalised); default z (a floor).
        offset: the plane's offset along n [m]: the solid is nᵀx ≤ offset.
        velocity: its constant velocity (3,) [m/s]; default at rest.
    """

    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    offset: float = 0.0
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        object.__setattr__(self, "normal", _unit_vector(self.normal, f"half-space {self.name!r} normal"))
        try:
            offset = float(self.offset)
        except (TypeError, ValueError):
            raise InputError(f"half-space {self.name!r} offset must be a number, got {self.offset!r}") from None
        if has_boolean(self.offset) or not np.isfinite(offset) or abs(offset) > MAX_COORDINATE:
            raise InputError(
                f"half-space {self.name!r} offset must be a finite number of at most {MAX_COORDINATE:g} m "
                f"in magnitude, got {self.offset!r}"
            )
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "velocity", _velocity(self.velocity, 3, f"half-space {self.name!r}"))

    def coal_shape(self):
        return coal.Halfspace(self.normal, 0.0)

    def placement(self) -> pin.SE3:
        """The plane nᵀx = 0 translated to the point offset·n (so that moving it is a placement change)."""
        return pin.SE3(np.eye(3), self.offset * self.normal)

    @property
    def bounding_radius(self) -> float:
        return float("inf")

    @property
    def bounding_center(self) -> np.ndarray:
        return self.offset * self.normal

    def bounding_gap(self, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """nᵀc − offset − r: the exact distance of each sphere to the plane [m].

        Args:
            centers: the spheres' centres (K, 3) [m].
            radii: their radii (K,) [m].
        """
        return centers @ self.normal - self.offset - radii

    def moved(self, displacement: np.ndarray) -> HalfSpace:
        """A copy shifted by ``displacement`` [m] (its component along the normal).

        Args:
            displacement: the translation (3,) [m].
        """
        return dataclasses.replace(self, offset=self.offset + float(self.normal @ np.asarray(displacement)[:3]))
