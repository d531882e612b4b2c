"""Support points: the rows that hold a body off a flat face.

A body's distance to a plane is the least height of its points above the plane; for a convex hull, the
least over its vertices. One witness point per pair gives the gradient of whichever vertex is lowest
now: the first-order row then promises a clearance that the next step does not have as soon as the body
rolls and another vertex becomes the lowest, and a damper on that one row can fall into a two-step cycle
(each step holds the vertex the last step let in). So a body paired with a flat-faced obstacle holds
rows at several of its points, each the exact first-order distance of that point to the contact plane:

    d_k = nᵀ(p_k − p_O) ≤ dist(p_k, obstacle),   ∂d_k/∂q = nᵀ J(p_k)        (1×nv, [m]/[rad])

with n the pair's unit normal (obstacle → body) and p_O the obstacle's witness point. For a convex
obstacle, the plane through p_O normal to n supports it (it separates the two witness points), so a
point's height above that plane is a lower bound of its distance to the obstacle, and the least height
over a convex body's support points is the pair's distance d itself. The points kept are the lowest
along n, at least :data:`SUPPORT_SPACING` apart and within :data:`SUPPORT_BAND` of the lowest: the lowest is
the witness, the others are where the body can touch next (of points equally low to :data:`SUPPORT_TIE`, the
body's first). Each row is a smooth function of q (one point on one body), so the set of rows does not switch
from one step to the next while the contact plane stays (a face contact).

A body's support points, fixed to its joint, are chosen once from its collision geometry
(:func:`geometry_support_points`): a convex hull's vertices, a box's corners, the two end centres of a
capsule and the centre of a sphere (each with its radius: the surface point is the centre minus r·n), a
cylinder's rims as circumscribed polygons (conservative by at most r(1/cos(π/m) − 1)).

The selection runs in the compiled distance kernel (qpik/_distance_kernel.c ``support_select``) when it is
built; :meth:`SupportPoints.select` keeps the numpy twin, which the tests compare with it.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from qpik.kernels import distance as _dk

#: how many support points a body × flat-obstacle pair holds rows for (1: the witness point alone)
CONTACT_POINTS = 4
#: least distance between two support points held for one pair [m]: points closer than this move together
SUPPORT_SPACING = 0.01
#: support points higher than this above a body's lowest one are not held [m]: to reach the plane first, the body
#: would have to turn by that much about its lowest point in one sample
SUPPORT_BAND = 0.02
#: support points closer than this in height [m] are equally low: the first one (in the body's order) is taken,
#: so that rounding does not reorder structural ties (the vertices of a symmetric hull)
SUPPORT_TIE = 1e-7
#: sides of the polygons that stand for a cylinder's rims
CYLINDER_SIDES = 12


def geometry_support_points(obj: pin.GeometryObject) -> tuple[np.ndarray, np.ndarray]:
    """The support points of a collision geometry in its joint's frame [m] (m, 3) and their radii [m] (m,).

    For any unit direction u, min_k (uᵀp_k − r_k) ≤ min over the body of uᵀx (equal for hulls, boxes,
    spheres and capsules): the points bound the body from below along every direction. A geometry of another
    kind (a cone, an ellipsoid) gets no points (its pairs keep the witness row alone).
    """
    geom = obj.geometry
    radius = 0.0
    if isinstance(geom, coal.ConvexBase):
        local = np.array(geom.points(), dtype=float).reshape(-1, 3)
    elif isinstance(geom, coal.BVHModelBase):
        local = np.array(geom.vertices(), dtype=float).reshape(-1, 3)
    elif isinstance(geom, coal.Box):
        h = np.asarray(geom.halfSide, dtype=float)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        local = signs * h
    elif isinstance(geom, coal.Sphere):
        local, radius = np.zeros((1, 3)), float(geom.radius)
    elif isinstance(geom, coal.Capsule):
        local, radius = np.array([[0.0, 0.0, -geom.halfLength], [0.0, 0.0, geom.halfLength]]), float(geom.radius)
    elif isinstance(geom, coal.Cylinder):
        a = 2 * np.pi * np.arange(CYLINDER_SIDES) / CYLINDER_SIDES
        r = float(geom.radius) / np.cos(np.pi / CYLINDER_SIDES)  # the circumscribed polygon holds the rim
        rim = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(CYLINDER_SIDES)])
        ends = np.array([[0.0, 0.0, -geom.halfLength], [0.0, 0.0, geom.halfLength]])
        local = np.concatenate([rim + ends[0], rim + ends[1]])
    else:
        return np.zeros((0, 3)), np.zeros(0)
    M = obj.placement
    points = local @ np.asarray(M.rotation).T + np.asarray(M.translation)
    return points, np.full(len(points), radius)


class SupportPoints:
    """The support points of a set of bodies (module doc), packed for the selection.

    Args:
        bodies: per body, its joint index and its support points and radii (:func:`geometry_support_points`).
        count: points held per pair (K).
        spacing: least distance between two held points of one pair [m].
    """

    def __init__(self, bodies: list[tuple[int, np.ndarray, np.ndarray]], count: int = CONTACT_POINTS,
                 spacing: float = SUPPORT_SPACING):  # fmt: skip
        self.count, self.spacing = int(count), float(spacing)
        self.joint = np.array([j for j, _, _ in bodies], dtype=int)
        self.sizes = np.array([len(p) for _, p, _ in bodies], dtype=int)
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(int) if bodies else np.zeros(0, int)
        rows = [np.column_stack([p, r]) for _, p, r in bodies if len(p)]
        #: every body's points, one after the other: (x, y, z, radius) in the joint frame [m]
        self.points = np.ascontiguousarray(np.concatenate(rows) if rows else np.zeros((0, 4)))
        consts = [float(len(bodies)), float(self.count), self.spacing, SUPPORT_BAND]
        for j, o, m in zip(self.joint.tolist(), self.offsets.tolist(), self.sizes.tolist(), strict=True):
            consts += [float(j), float(o), float(m)]
        self._consts = np.array(consts)
        self.native = _dk is not None

    def select(self, frames: np.ndarray, bodies: np.ndarray, normals: np.ndarray, p_obstacle: np.ndarray,
               cutoff: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """The K lowest support points along each pair's normal, at least ``spacing`` apart.

        Args:
            frames: the joint placements (njoints, 12), R column-major then t (``KinematicState.joint_frames``).
            bodies: each pair's body (A,).
            normals: each pair's unit normal, obstacle → body (A, 3).
            p_obstacle: each pair's witness point on the obstacle [m] (A, 3).
            cutoff: points higher than this above the contact plane are not held [m].

        Returns:
            (heights (A, K) [m], +inf where fewer points are held; the points on the body's surface in the
            world (A, K, 3) [m]), the lowest first.
        """
        A, K = len(bodies), self.count
        heights, points = np.full((A, K), np.inf), np.zeros((A, K, 3))
        if not A:
            return heights, points
        if self.native:
            _dk.support_select(frames, self._consts, self.points, np.asarray(bodies, dtype=float),
                               np.ascontiguousarray(normals), np.ascontiguousarray(p_obstacle), float(cutoff),
                               heights, points)  # fmt: skip
            return heights, points
        return self._select_numpy(frames, bodies, normals, p_obstacle, cutoff, heights, points)

    def _select_numpy(self, frames, bodies, normals, p_obstacle, cutoff, heights, points):
        """The numpy twin of the compiled ``support_select`` (same points, same order)."""
        spacing2 = self.spacing * self.spacing
        for a, b in enumerate(np.asarray(bodies, dtype=int).tolist()):
            o, m = int(self.offsets[b]), int(self.sizes[b])
            F = frames[self.joint[b]]
            Rt, t = F[:9].reshape(3, 3), F[9:12]  # rows of Rt are the columns of R (column-major)
            n = normals[a]
            local = self.points[o : o + m]
            h = local[:, :3] @ (Rt @ n) + float((t - p_obstacle[a]) @ n) - local[:, 3]
            free = h < min(float(h.min()) + SUPPORT_BAND, cutoff)
            for k in range(self.count):
                if not free.any():
                    break
                i = int(np.flatnonzero(free & (h <= h[free].min() + SUPPORT_TIE))[0])
                heights[a, k] = h[i]
                points[a, k] = Rt.T @ local[i, :3] + t - local[i, 3] * n
                free &= ((local[:, :3] - local[i, :3]) ** 2).sum(axis=1) >= spacing2
                free[i] = False
        return heights, points


class RowLayout:
    """The damper rows of a distance model's pairs, in pair order: one per pair, or ``count`` for the pairs that
    hold support points; a pair's rows are named "body/other", then "body#2/other" … "body#K/other".

    Args:
        pairs: the pairs' (body, other) names (P), "other" an obstacle or, for a self pair, a body.
        multi: the pairs that hold ``count`` rows.
        count: rows per such pair (K).
    """

    def __init__(self, pairs: list[tuple[str, str]], multi: np.ndarray, count: int):
        counts = np.ones(len(pairs), dtype=int)
        counts[multi] = count
        self.count = int(count)
        #: the pair of each row (R,)
        self.pair = np.repeat(np.arange(len(pairs)), counts)
        #: the pairs that hold several rows, ascending (M,)
        self.multi = np.asarray(multi, dtype=int)
        #: the first row of each pair (P,)
        self.first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)
        #: whether each pair holds several rows (P,)
        self.is_multi = counts > 1
        self._multi_rows = self.first[self.multi, None] + np.arange(self.count)[None, :]
        self.names = tuple(
            f"{a}/{b}" if i == 0 else f"{a}#{i + 1}/{b}"
            for (a, b), c in zip(pairs, counts.tolist(), strict=True)
            for i in range(c)
        )

    def rows_of(self, pairs: np.ndarray) -> np.ndarray:
        """The rows (len(pairs)·K,) of some of the multi-row ``pairs`` (a subset of :attr:`multi`), pair-major."""
        return self._multi_rows[np.searchsorted(self.multi, pairs)].reshape(-1)

    def expand(self, d: np.ndarray, rows: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, ...]:
        """Per-pair values (P,), (P, nv), (P, 3) repeated onto the rows (new arrays)."""
        return d[self.pair], rows[self.pair], normal[self.pair]
