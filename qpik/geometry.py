"""Obstacles and the analytic distance from robot primitives (points, segments) to them.

Conventions: positions in the world frame [m]; a distance ``d`` is signed, from the obstacle's
surface (negative inside); the unit normal ``n`` points from the obstacle towards the robot's
closest point, so that moving that point by δp changes the distance by nᵀδp to first order.

The planar circle is an infinite cylinder whose axis is parallel to z through ``center``: distances
are measured in the xy-plane and its normal has no z component.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from qpik.exceptions import InputError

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


def _finite_vector(value, size: int, what: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be {size} numbers, got {value!r}") from None
    if arr.size != size:
        raise InputError(f"{what} must have {size} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be finite, got {arr.tolist()}")
    return arr


def _positive(value, what: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number, got {value!r}") from None
    if not np.isfinite(x) or x <= 0:
        raise InputError(f"{what} must be a positive finite number, got {value!r}")
    return x


def closest_on_segments(a: np.ndarray, b: np.ndarray, c: np.ndarray, axes: slice) -> np.ndarray:
    """Closest points to ``c`` on segments a→b (K, 3), measuring only the coordinates in ``axes``."""
    ab = b - a
    ac = c - a
    den = np.einsum("ij,ij->i", ab[:, axes], ab[:, axes])
    num = np.einsum("ij,ij->i", ac[:, axes], ab[:, axes])
    s = np.clip(num / np.maximum(den, _EPS), 0.0, 1.0)
    return a + s[:, None] * ab


@dataclass(frozen=True)
class Obstacle(ABC):
    """Base class: a named obstacle; shapes carry their geometry and a constant velocity [m/s]."""

    name: str

    @abstractmethod
    def segment_distance(self, a: np.ndarray, b: np.ndarray) -> PrimitiveDistance:
        """Distances of the segments a→b (K, 3) to this obstacle (points: a = b)."""

    @abstractmethod
    def moved(self, displacement: np.ndarray) -> Obstacle:
        """A copy translated by ``displacement`` [m]."""


def _round_distance(p: np.ndarray, c: np.ndarray, radius: float, axes: slice) -> PrimitiveDistance:
    """Distance of points p (K, 3) to a sphere (axes x, y, z) or a z-cylinder (axes x, y)."""
    diff = np.zeros_like(p)
    diff[:, axes] = p[:, axes] - c[None, axes]
    rho = np.linalg.norm(diff, axis=1)
    normal = diff / np.maximum(rho, _EPS)[:, None]
    degenerate = rho < _EPS
    if np.any(degenerate):  # the point is on the centre: any direction is a normal
        normal[degenerate] = np.array([1.0, 0.0, 0.0])
    p_obstacle = p - (rho - radius)[:, None] * normal
    return PrimitiveDistance(d=rho - radius, p_robot=p, p_obstacle=p_obstacle, normal=normal)


@dataclass(frozen=True)
class Circle(Obstacle):
    """A circle in the xy-plane (an infinite cylinder along z): centre (x, y) [m], radius [m].

    Attributes:
        velocity: constant velocity of the centre (vx, vy) [m/s].
    """

    center: np.ndarray = field(default_factory=lambda: np.zeros(2))
    radius: float = 1.0
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self):
        object.__setattr__(self, "center", _finite_vector(self.center, 2, f"circle {self.name!r} center"))
        object.__setattr__(self, "radius", _positive(self.radius, f"circle {self.name!r} radius"))
        object.__setattr__(self, "velocity", _finite_vector(self.velocity, 2, f"circle {self.name!r} velocity"))

    @property
    def center3(self) -> np.ndarray:
        """The centre as a 3D point (z = 0) [m]."""
        return np.array([self.center[0], self.center[1], 0.0])

    def segment_distance(self, a: np.ndarray, b: np.ndarray) -> PrimitiveDistance:
        """Distance in the xy-plane from segments a→b to the circle."""
        c = self.center3
        p = closest_on_segments(a, b, c, slice(0, 2))
        return _round_distance(p, c, self.radius, slice(0, 2))

    def moved(self, displacement: np.ndarray) -> Circle:
        """A copy whose centre is moved by the first two entries of ``displacement`` [m]."""
        return Circle(self.name, self.center + np.asarray(displacement)[:2], self.radius, self.velocity)


@dataclass(frozen=True)
class Sphere(Obstacle):
    """A sphere: centre (x, y, z) [m], radius [m], constant velocity [m/s]."""

    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: float = 1.0
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        object.__setattr__(self, "center", _finite_vector(self.center, 3, f"sphere {self.name!r} center"))
        object.__setattr__(self, "radius", _positive(self.radius, f"sphere {self.name!r} radius"))
        object.__setattr__(self, "velocity", _finite_vector(self.velocity, 3, f"sphere {self.name!r} velocity"))

    @property
    def center3(self) -> np.ndarray:
        """The centre [m]."""
        return self.center

    def segment_distance(self, a: np.ndarray, b: np.ndarray) -> PrimitiveDistance:
        """Euclidean distance from segments a→b to the sphere."""
        p = closest_on_segments(a, b, self.center, slice(0, 3))
        return _round_distance(p, self.center, self.radius, slice(0, 3))

    def moved(self, displacement: np.ndarray) -> Sphere:
        """A copy whose centre is moved by ``displacement`` [m]."""
        return Sphere(self.name, self.center + np.asarray(displacement)[:3], self.radius, self.velocity)
