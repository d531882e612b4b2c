"""The viewer's geometry: colours, transforms, and the meshcat shapes of every obstacle type.

Conventions: world frame z-up, metres. Meshcat's camera lives in ``/Cameras/default/rotated``, a
frame turned by +90° about x (three.js is y-up): a world offset (x, y, z) is (x, z, −y) there.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.scenarios.base import Scenario

#: RGB of the obstacles
OBSTACLE_RGB = (0.80, 0.12, 0.16)
#: RGB of the reference path
PATH_RGB = (0.10, 0.55, 0.20)
#: RGB of the first arm's end-effector trace
TRACE_RGB = (0.50, 0.15, 0.75)
#: RGB of the control points and their influence spheres
CONTROL_POINT_RGB = (0.05, 0.65, 0.70)
#: opacity of the influence spheres
INFLUENCE_OPACITY = 0.18
#: RGB of an active closest-point segment (d < influence radius)
ACTIVE_RGB = (0.95, 0.10, 0.85)
#: RGB of an inactive closest-point segment
INACTIVE_RGB = (0.55, 0.55, 0.58)
#: colours (RGBA) of the ghost arms, second trajectory onwards
GHOST_RGBA = (
    (0.20, 0.45, 0.90, 0.45),
    (0.15, 0.70, 0.30, 0.45),
    (0.90, 0.30, 0.65, 0.45),
    (0.55, 0.40, 0.15, 0.45),
    (0.10, 0.65, 0.75, 0.45),
    (0.45, 0.45, 0.45, 0.45),
)

#: controller parameters that give the influence radius [m], looked up in this order
INFLUENCE_PARAMS = ("d_infl", "rho0")


def rgb_int(rgb: Sequence[float]) -> int:
    """An RGB triple in [0, 1] as the 0xRRGGBB integer meshcat takes."""
    r, g, b = (round(255 * float(np.clip(c, 0.0, 1.0))) for c in rgb[:3])
    return (r << 16) + (g << 8) + b


def translation(p: Sequence[float] | np.ndarray) -> np.ndarray:
    """The 4×4 transform of a translation by ``p`` [m]."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(p, dtype=float)[:3]
    return T


def rotation_to(axis_from: np.ndarray, axis_to: np.ndarray) -> np.ndarray:
    """A rotation taking the unit vector ``axis_from`` onto ``axis_to`` (3×3)."""
    n = np.linalg.norm(axis_to)
    if n < 1e-12:
        return np.eye(3)
    return pin.Quaternion.FromTwoVectors(axis_from, axis_to / n).toRotationMatrix()


_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])
X_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])  # three.js y → z


def segment_transform(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Transform of a unit-height y-cylinder stretched from a to b (scale in the matrix)."""
    d = b - a
    length = float(np.linalg.norm(d))
    T = np.eye(4)
    T[:3, :3] = rotation_to(_Y, d) @ np.diag([1.0, max(length, 1e-6), 1.0])
    T[:3, 3] = 0.5 * (a + b)
    return T


def decompose(T: np.ndarray) -> tuple[list[float], list[float], list[float]]:
    """(position, quaternion [x, y, z, w], scale) of a 4×4 transform whose scale is along its columns."""
    scale = np.linalg.norm(T[:3, :3], axis=0)
    R = T[:3, :3] / np.where(scale > 0, scale, 1.0)
    u, _, vt = np.linalg.svd(R)  # re-orthonormalise (scales of 1e-6 lose precision)
    R = u @ vt
    q = pin.Quaternion(R).coeffs()  # x, y, z, w
    return [float(v) for v in T[:3, 3]], [float(v) for v in q], [float(v) for v in scale]


def influence_radius(params: Mapping[str, Any] | None) -> float | None:
    """The influence radius [m] from a controller's parameters (``d_infl`` of qp, ``rho0`` of gpm), or None."""
    for name in INFLUENCE_PARAMS:
        value = (params or {}).get(name)
        if value is None:
            continue
        try:
            radius = float(value)
        except (TypeError, ValueError):
            continue
        if math.isfinite(radius) and radius > 0:
            return radius
    return None


def node_name(text: str) -> str:
    """``text`` as a meshcat node name (characters outside [A-Za-z0-9_.+-] replaced by _)."""
    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", str(text)) or "_"


def _vec(obstacle: Any, names: Sequence[str], size: int | None = None) -> np.ndarray | None:
    for name in names:
        value = getattr(obstacle, name, None)
        if value is not None:
            arr = np.asarray(value, dtype=float).reshape(-1)
            if size is None or arr.size >= size:
                return arr
    return None


def _center3(obstacle: Any) -> np.ndarray | None:
    c = getattr(obstacle, "center3", None)
    if c is None:
        c = _vec(obstacle, ("center", "position", "origin"))
    if c is None:
        return None
    c = np.asarray(c, dtype=float).reshape(-1)
    return np.concatenate([c, np.zeros(3 - c.size)]) if c.size < 3 else c[:3]


def _rotation_of(obstacle: Any) -> np.ndarray:
    R = getattr(obstacle, "rotation", None)
    if R is None:
        return np.eye(3)
    R = np.asarray(R, dtype=float)
    return R if R.shape == (3, 3) else np.eye(3)


@dataclass(frozen=True)
class _Part:
    """One drawable piece of an obstacle: meshcat geometry, its transform in the obstacle's frame."""

    name: str
    geometry: Any
    local: np.ndarray


def obstacle_parts(obstacle: Any, scene_size: float) -> list[_Part] | None:
    """The pieces that draw ``obstacle`` in its frame (see :func:`_obstacle_pose`), None when unknown.

    Circle (the planar infinite z-cylinder): a flat-topped cylinder of height 0.4 r about z = 0.
    Sphere, Box (size or half extents, optional rotation), Cylinder (axis, length), Capsule (two end
    points and a radius), HalfSpace (unit normal and offset: a thin slab on its boundary).
    """
    import meshcat.geometry as mg

    kind = type(obstacle).__name__.lower()
    radius = getattr(obstacle, "radius", None)
    if kind == "circle" and radius is not None:
        return [_Part("shape", mg.Cylinder(0.4 * radius, radius), X_TO_Z_UP)]
    if kind == "sphere" and radius is not None:
        return [_Part("shape", mg.Sphere(radius), np.eye(4))]
    if kind in ("box", "cuboid"):
        half = _vec(obstacle, ("half_extents", "half_sizes", "half_size", "halfside"), 3)
        size = 2.0 * half if half is not None else _vec(obstacle, ("size", "sizes", "lengths", "extents"), 3)
        if size is not None:
            return [_Part("shape", mg.Box([float(v) for v in size[:3]]), np.eye(4))]
    if kind == "cylinder" and radius is not None:
        length = getattr(obstacle, "length", None) or getattr(obstacle, "height", None)
        if length is None and getattr(obstacle, "half_length", None) is not None:
            length = 2.0 * obstacle.half_length
        if length is not None:
            axis = _vec(obstacle, ("axis",), 3)
            local = np.eye(4)
            local[:3, :3] = rotation_to(_Y, _Z if axis is None else axis[:3])
            return [_Part("shape", mg.Cylinder(float(length), radius), local)]
    if kind == "capsule" and radius is not None:
        ends = [_vec(obstacle, names, 3) for names in (("a", "p0", "start", "point_a"), ("b", "p1", "end", "point_b"))]
        if ends[0] is not None and ends[1] is not None:
            c = _center3(obstacle)
            c = 0.5 * (ends[0][:3] + ends[1][:3]) if c is None else c
            a, b = ends[0][:3] - c, ends[1][:3] - c
            body = segment_transform(a, b)
            length = float(np.linalg.norm(b - a))
            body[:3, :3] = body[:3, :3] @ np.diag([1.0, 1.0 / max(length, 1e-6), 1.0])
            parts = [_Part("body", mg.Cylinder(length, radius), body)] if length > 1e-9 else []
            return [
                *parts,
                _Part("cap_a", mg.Sphere(radius), translation(a)),
                _Part("cap_b", mg.Sphere(radius), translation(b)),
            ]
    if kind in ("halfspace", "plane"):
        normal = _vec(obstacle, ("normal", "n"), 2)
        if normal is not None:
            n = np.concatenate([normal, np.zeros(3 - normal.size)])[:3] if normal.size < 3 else normal[:3]
            n = n / max(np.linalg.norm(n), 1e-12)
            thickness = 0.02 * scene_size
            local = np.eye(4)
            local[:3, :3] = rotation_to(_Z, n)
            local[:3, 3] = -0.5 * thickness * n  # the slab lies on the obstacle's side of the boundary
            return [_Part("shape", mg.Box([2.0 * scene_size, 2.0 * scene_size, thickness]), local)]
    return None


def obstacle_pose(obstacle: Any) -> np.ndarray:
    """World transform of an obstacle's frame: its centre (or, for a half-space, its boundary point)."""
    kind = type(obstacle).__name__.lower()
    T = np.eye(4)
    if kind in ("halfspace", "plane"):
        normal = _vec(obstacle, ("normal", "n"), 2)
        point = _vec(obstacle, ("point",), 2)
        if normal is None:
            return T
        n = np.zeros(3)
        n[: min(3, normal.size)] = normal[:3]
        n = n / max(float(np.linalg.norm(n)), 1e-12)
        if point is not None:
            T[: min(3, point.size), 3] = point[:3]
        else:
            offset = float(getattr(obstacle, "offset", getattr(obstacle, "d", 0.0)) or 0.0)
            T[:3, 3] = offset * n
        return T
    if kind == "capsule" and _center3(obstacle) is None:
        a = _vec(obstacle, ("a", "p0", "start", "point_a"), 3)
        b = _vec(obstacle, ("b", "p1", "end", "point_b"), 3)
        if a is not None and b is not None:
            T[:3, 3] = 0.5 * (a[:3] + b[:3])
        return T
    T[:3, :3] = _rotation_of(obstacle)
    c = _center3(obstacle)
    if c is not None:
        T[:3, 3] = c
    return T


def obstacle_extent(obstacle: Any) -> list[np.ndarray]:
    """A few points that bound the obstacle (for the camera), empty when unknown."""
    c = _center3(obstacle)
    if c is None:
        return []
    r = getattr(obstacle, "radius", None)
    if r is None:
        half = _vec(obstacle, ("half_extents", "half_sizes", "half_size"), 3)
        size = _vec(obstacle, ("size", "sizes", "lengths", "extents"), 3)
        r = (
            float(np.linalg.norm(half))
            if half is not None
            else (0.5 * float(np.linalg.norm(size)) if size is not None else 0.0)
        )
    return [c - r, c + r]


def obstacles_at(scenario: Scenario, k: int) -> tuple[Any, ...]:
    """The obstacles at sample k (moved by velocity · dt · k, as the simulation moves them)."""
    out = []
    for o in scenario.obstacles:
        v = getattr(o, "velocity", None)
        if v is not None and np.any(np.asarray(v)):
            out.append(o.moved(np.asarray(v, dtype=float) * scenario.dt * k))
        else:
            out.append(o)
    return tuple(out)
