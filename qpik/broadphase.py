"""The broad phase: a lower bound of every pair's distance in one pass, from bounding capsules.

Every robot body gets a capsule fixed to its joint (the points within r of the segment a–b) that holds its
support points' balls (:mod:`qpik.support`), fitted once along their principal axis; every obstacle one in the
world, fitted once in its own frame and placed with it: a sphere is a capsule of zero length, a box, a capsule or
a cylinder gets the capsule of its corners or rims. A half-space is kept exact (its unit normal n and offset),
and a planar circle (an infinite z-cylinder) is a capsule measured in the xy-plane. The gap of a pair,

    capsules:    ‖c_A − c_B‖ − r_A − r_B       (c_A, c_B the closest points of the two segments)
    half-space:  min(nᵀa, nᵀb) − offset − r_A  (a, b the body's segment ends)

is a lower bound of the distance of the two shapes, since each capsule holds its shape. A pair whose gap is at
least the dampers' influence distance has an inactive row and needs no narrow phase (coal) at all: that is what
keeps a thousand far pairs at the price of the few that can touch (:class:`qpik.collision.CoalDistanceModel`).

The gaps are computed by the compiled distance kernel (qpik/_distance_kernel.c ``capsule_gaps``) when it is
built, on the live view of the joint placements; :meth:`Capsules.gaps_numpy` is its numpy twin, which the tests
compare with it.
"""

from __future__ import annotations

import numpy as np

from qpik.kernels import distance as _dk

#: capsule kinds: a capsule, a half-space (a = n, b[0] = offset), a capsule measured in the xy-plane (a circle)
CAPSULE, HALF_SPACE, XY_CAPSULE = 0, 1, 2
#: the frame of a capsule given in the world (an obstacle)
WORLD = -1
_EPS = 1e-12


def fit_capsule(points: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The capsule (a, b, r) [m] along the principal axis of the points (m, 3) that holds their balls (m,).

    With u the axis, t_i the points' coordinates along it and ρ_i their distances to it, r = max(ρ_i + r_i);
    a ball is inside the capsule when its distance to the segment plus its radius is at most r, i.e. when
    t_i − s_i ≤ t_b and t_a ≤ t_i + s_i with s_i = √((r − r_i)² − ρ_i²): so t_b = max(t_i − s_i) and
    t_a = min(t_i + s_i) (both at their midpoint when t_a > t_b, a round shape).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    radii = np.asarray(radii, dtype=float).reshape(-1)
    centre = points.mean(axis=0)
    X = points - centre
    if len(points) < 2 or float(np.abs(X).max()) < _EPS:
        return centre, centre.copy(), float(radii.max() if len(radii) else 0.0) + 1e-9
    u = np.linalg.eigh(X.T @ X)[1][:, -1]
    t = X @ u
    rho = np.linalg.norm(X - np.outer(t, u), axis=1)
    r = float((rho + radii).max()) + 1e-9  # 1 nm for rounding: a bound, never less than the shape
    s = np.sqrt(np.maximum((r - radii) ** 2 - rho**2, 0.0))
    ta, tb = float((t + s).min()), float((t - s).max())
    if ta > tb:
        ta = tb = 0.5 * (ta + tb)
    return centre + ta * u, centre + tb * u, r


class Capsules:
    """Bounding capsules and the pairs measured between them (module doc).

    Args:
        count: number of capsules (bodies first, then obstacles); set each with :meth:`set`.
        pairs: (P, 2) capsule indices of each pair; the first is a body's capsule (kind CAPSULE).
    """

    def __init__(self, count: int, pairs: np.ndarray):
        #: per capsule: kind, frame (a joint, or WORLD), a (3), b (3), r  [m]
        self.table = np.zeros((count, 9))
        self.table[:, 1] = WORLD
        self.pairs = np.ascontiguousarray(np.asarray(pairs, dtype=float).reshape(-1, 2))
        self._i = self.pairs[:, 0].astype(int)
        self._j = self.pairs[:, 1].astype(int)
        self._out = np.empty(len(self.pairs))
        self._near = np.empty(len(self.pairs))
        self.native = _dk is not None

    def set(self, k: int, kind: int, frame: int, a, b, r: float) -> None:
        """Capsule ``k``: its kind, frame (a joint index, or WORLD), segment a–b in that frame [m], radius [m]."""
        self.table[k] = [float(kind), float(frame), *np.asarray(a, dtype=float), *np.asarray(b, dtype=float), r]

    def gaps(self, frames: np.ndarray, cutoff: float = np.inf) -> np.ndarray:
        """Every pair's gap [m] (P,), a lower bound of its distance; a pair whose capsules' bounding spheres are
        ``cutoff`` or more apart gets ``cutoff`` (also a lower bound), at less cost.

        Args:
            frames: the joint placements (njoints, 12), R column-major then t (``KinematicState.joint_frames``).
            cutoff: the distance beyond which a pair's gap need not be exact [m].
        """
        out = self._out
        if self.native:
            _dk.capsule_gaps(frames, self.table, self.pairs, float(cutoff), out, None)
            return out
        return self.gaps_numpy(frames, cutoff, out)

    def near(self, frames: np.ndarray, cutoff: float) -> np.ndarray:
        """The pairs whose gap is below ``cutoff`` [m] (those that may be closer than it), in order (:meth:`gaps`)."""
        if self.native:
            count = _dk.capsule_gaps(frames, self.table, self.pairs, float(cutoff), self._out, self._near)
            return self._near[:count].astype(int)
        return np.flatnonzero(self.gaps_numpy(frames, cutoff, self._out) < cutoff)

    def world(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The capsules' segment ends in the world (C, 3) each [m] (a half-space's rows as they are)."""
        T = self.table
        frame = T[:, 1].astype(int)
        a, b = T[:, 2:5].copy(), T[:, 5:8].copy()
        moving = np.flatnonzero((frame >= 0) & (T[:, 0] != HALF_SPACE))
        if len(moving):
            F = frames[frame[moving]]
            Rt = F[:, :9].reshape(-1, 3, 3)  # Rᵀ (column-major R)
            t = F[:, 9:12]
            a[moving] = np.einsum("kji,kj->ki", Rt, a[moving]) + t
            b[moving] = np.einsum("kji,kj->ki", Rt, b[moving]) + t
        return a, b

    def gaps_numpy(self, frames: np.ndarray, cutoff: float = np.inf, out: np.ndarray | None = None) -> np.ndarray:
        """The numpy twin of the compiled ``capsule_gaps`` (:meth:`gaps`)."""
        a, b = self.world(frames)
        kind, r = self.table[:, 0], self.table[:, 8]
        i, j = self._i, self._j
        p1, q1, p2, q2 = a[i], b[i], a[j], b[j]
        # the capsules' bounding spheres: about the midpoints (none for a half-space)
        centre, reach = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1) + r
        reach[kind == HALF_SPACE] = -np.inf
        apart = centre[i] - centre[j]
        apart[kind[j] == XY_CAPSULE, 2] = 0.0
        with np.errstate(invalid="ignore"):  # a half-space's −inf plus an infinite cut-off: NaN, never far
            total = reach[i] + reach[j] + cutoff
            far = (total > 0.0) & (np.einsum("ij,ij->i", apart, apart) >= total * total)
        # a capsule in the world (an obstacle) far from the sphere that holds every moving capsule (the robot)
        on_robot = self.table[:, 1] >= 0
        if on_robot.any():
            middle = centre[on_robot].mean(axis=0)
            robot = float((np.linalg.norm(centre[on_robot] - middle, axis=1) + reach[on_robot]).max())
            with np.errstate(invalid="ignore"):
                whole = robot + reach + cutoff
                off = np.einsum("ij,ij->i", centre - middle, centre - middle)
                far_from_robot = ~on_robot & (kind == CAPSULE) & (whole > 0.0) & (off >= whole * whole)
            far |= far_from_robot[j]
        flat = kind[j] == XY_CAPSULE
        if flat.any():  # a circle: measured in the xy-plane
            xy = np.ones((len(j), 3))
            xy[flat, 2] = 0.0
            p1, q1, p2, q2 = p1 * xy, q1 * xy, p2 * xy, q2 * xy
        gap = segment_distances(p1, q1, p2, q2) - r[i] - r[j]
        half = np.flatnonzero(kind[j] == HALF_SPACE)
        if len(half):
            n, offset = a[j[half]], self.table[j[half], 5]
            lower = np.minimum(np.einsum("ij,ij->i", p1[half], n), np.einsum("ij,ij->i", q1[half], n))
            gap[half] = lower - offset - r[i[half]]
        gap[far] = cutoff
        if out is None:
            return gap
        out[:] = gap
        return out


def segment_distances(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distances [m] (K,) between the segments p1–q1 and p2–q2 (K, 3) each, either possibly a point (Ericson,
    Real-Time Collision Detection §5.1.9: the closest points' parameters s, t in [0, 1], clamped in turn)."""
    d1, d2, w = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, w)
    c = np.einsum("ij,ij->i", d1, w)
    b = np.einsum("ij,ij->i", d1, d2)
    point1, point2 = a <= _EPS, e <= _EPS
    a_, e_ = np.where(point1, 1.0, a), np.where(point2, 1.0, e)
    denom = a * e - b * b
    skew = denom > 1e-12 * a * e
    s = np.where(skew, np.clip((b * f - c * e) / np.where(skew, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_
    s = np.where(t < 0.0, np.clip(-c / a_, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a_, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    s = np.where(point1, 0.0, np.where(point2, np.clip(-c / a_, 0.0, 1.0), s))
    t = np.where(point2, 0.0, np.where(point1, np.clip(f / e_, 0.0, 1.0), t))
    diff = (p1 + d1 * s[:, None]) - (p2 + d2 * t[:, None])
    return np.sqrt(np.einsum("ij,ij->i", diff, diff))
