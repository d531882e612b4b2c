"""Constraints: everything that yields a typed inequality on the joint displacement Δq.

Δq [rad] is the displacement of one sample (velocity = Δq/dt). Each constraint's ``evaluate(state,
dt)`` returns either an :class:`Inequality` (G Δq ≤ h) or a :class:`Bounds` box (lower ≤ Δq ≤ upper),
always with one name per row so that a conflict can be reported by name:

- :class:`VelocityDamper` (Faverjon & Tournassoud 1987; Kanoun, Lamiraux & Wieber 2011):
  for every robot-link × obstacle pair i with d_i < d_infl,

      n_iᵀ J_i Δq ≥ −ξ (d_i − d_s)/(d_infl − d_s) + n_iᵀ v_obs,i dt        (row name damper:LINK/OBSTACLE)

  written as −n_iᵀJ_i Δq ≤ ξ (d_i − d_s)/(d_infl − d_s) − n_iᵀ v_obs,i dt; h in [m] per sample.
  ξ [m] bounds how far a pair may approach in one sample at d_i = d_infl, so the damper lives in
  displacement units and does not change with dt (only the obstacle's feed-forward term scales with
  dt). With 0 < ξ ≤ d_infl − d_s, d(q ⊕ Δq) ≥ d_s to first order (the one-step invariant).
- :class:`JointPositionLimits`: q_min ≤ q ⊕ Δq ≤ q_max as the box (q_min ⊖ q) ≤ Δq ≤ (q_max ⊖ q)
  (pin.difference) [rad]; row names joint_limit:JOINT. Independent of dt.
- :class:`VelocityLimits`: |Δq| ≤ q̇_max dt [rad]; row names velocity_limit:JOINT. Linear in dt.

A row with h = +inf (a bound ±inf) is inactive: pairs outside the influence distance keep their
row with h = +inf, so a problem keeps its size from sample to sample (persistent solvers need that).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from qpik.distances import DistanceModel
from qpik.exceptions import InputError
from qpik.geometry import Circle, Sphere
from qpik.robot import Robot
from qpik.state import KinematicState
from qpik.vecmath import cross_rows

_EPS = 1e-12


@dataclass(frozen=True)
class Inequality:
    """Rows G Δq ≤ h; a row with h = +inf is inactive.

    Attributes:
        G: (m, nv) [unit of h]/[rad].
        h: (m,) in the units the producing constraint states ([m] for dampers).
        names: one name per row.
    """

    G: np.ndarray
    h: np.ndarray
    names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.names)

    @property
    def active(self) -> np.ndarray:
        """Boolean mask of the rows with a finite h."""
        return np.isfinite(self.h)

    def violation(self, dq: np.ndarray) -> np.ndarray:
        """max(0, G Δq − h) per row (0 for inactive rows), in the units of h."""
        if not len(self.names):
            return np.zeros(0)
        return np.maximum(self.G @ dq - self.h, 0.0)

    def restricted(self) -> Inequality:
        """Only the active rows."""
        mask = self.active
        return Inequality(self.G[mask], self.h[mask], tuple(n for n, a in zip(self.names, mask, strict=True) if a))


@dataclass(frozen=True)
class Bounds:
    """A box lower ≤ Δq ≤ upper on every joint [rad]; ±inf where a side is free.

    Attributes:
        lower: (nv,) [rad].
        upper: (nv,) [rad].
        names: one name per joint velocity coordinate.
    """

    lower: np.ndarray
    upper: np.ndarray
    names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.names)

    def violation(self, dq: np.ndarray) -> np.ndarray:
        """max(0, lower − Δq, Δq − upper) per coordinate [rad]."""
        return np.maximum(np.maximum(self.lower - dq, dq - self.upper), 0.0)


class Constraint(ABC):
    """Base class: ``names`` (one per row) and ``evaluate(state, dt)`` → Inequality or Bounds."""

    names: tuple[str, ...]

    @abstractmethod
    def evaluate(self, state: KinematicState, dt: float) -> Inequality | Bounds:
        """The rows at ``state`` for sample time ``dt`` [s]."""

    def set_obstacles(self, obstacles: Sequence) -> None:  # noqa: B027 - optional hook
        """Obstacles moved (constraints that depend on them override this)."""


def velocity_names(robot: Robot, prefix: str) -> tuple[str, ...]:
    """``prefix:JOINT`` per velocity coordinate (``JOINT[i]`` for multi-dof joints)."""
    names = []
    model = robot.model
    for j in range(1, model.njoints):
        nv = model.joints[j].nv
        for i in range(nv):
            names.append(f"{prefix}:{model.names[j]}" + (f"[{i}]" if nv > 1 else ""))
    return tuple(names)


class JointPositionLimits(Constraint):
    """q_min ≤ q ⊕ Δq ≤ q_max as the box q_min ⊖ q ≤ Δq ≤ q_max ⊖ q [rad] (independent of dt).

    Joints whose configuration is not a plain vector (nq ≠ nv: continuous, spherical, free-flyer)
    and limits beyond ±1e10 are free (±inf).
    """

    def __init__(self, robot: Robot):
        model = robot.model
        self.model = model
        self.names = velocity_names(robot, "joint_limit")
        lo, hi = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
        limited_q = np.zeros(model.nq, dtype=bool)
        limited_v = np.zeros(model.nv, dtype=bool)
        for j in range(1, model.njoints):
            jm = model.joints[j]
            if jm.nq == jm.nv:
                sq = slice(jm.idx_q, jm.idx_q + jm.nq)
                ok = np.isfinite(lo[sq]) & np.isfinite(hi[sq]) & (np.abs(lo[sq]) < 1e10) & (np.abs(hi[sq]) < 1e10)
                limited_q[sq] = ok
                limited_v[jm.idx_v : jm.idx_v + jm.nv] = ok
        self._limited_q, self._limited_v = limited_q, limited_v
        self._all = bool(limited_v.all()) and model.nq == model.nv
        self._lo, self._hi = lo, hi
        # vector-space joints only (revolute, prismatic, …): q_lim ⊖ q = q_lim − q
        self._vector = self._all and robot.vector_joints
        if self._vector:
            q = 0.5 * (lo + hi)
            self._vector = bool(np.array_equal(pin.difference(model, q, hi), hi - q))

    def arrays(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """(q_min ⊖ q, q_max ⊖ q) [rad] as two new arrays, without the Bounds wrapper (the hot path).

        When every joint is a plain vector joint (nq = nv, all limited) the difference is q_lim − q
        (exactly what pin.difference gives for such joints).
        """
        q = state.q
        if self._vector:
            return self._lo - q, self._hi - q
        b = self.evaluate(state)
        return b.lower, b.upper

    def evaluate(self, state: KinematicState, dt: float = 0.0) -> Bounds:
        """(q_min ⊖ q, q_max ⊖ q) [rad]; ``dt`` does not enter."""
        q = state.q
        if self._all:
            return Bounds(pin.difference(self.model, q, self._lo), pin.difference(self.model, q, self._hi), self.names)
        lo = pin.difference(self.model, q, np.where(self._limited_q, self._lo, q))
        hi = pin.difference(self.model, q, np.where(self._limited_q, self._hi, q))
        return Bounds(np.where(self._limited_v, lo, -np.inf), np.where(self._limited_v, hi, np.inf), self.names)


class VelocityLimits(Constraint):
    """|Δq| ≤ q̇_max dt [rad] (linear in dt); joints with q̇_max ≤ 0 or non-finite are free.

    Args:
        robot: the robot (q̇_max from its URDF).
        scale: fraction of q̇_max allowed (0 < scale).
    """

    def __init__(self, robot: Robot, scale: float = 1.0):
        if not (np.isfinite(scale) and scale > 0):
            raise InputError(f"velocity limit scale must be a positive number, got {scale}")
        self.names = velocity_names(robot, "velocity_limit")
        v = np.array(robot.v_max, dtype=float)
        self._v = np.where(np.isfinite(v) & (v > 0), v * scale, np.inf)
        self._dt: float | None = None
        self._arrays: tuple[np.ndarray, np.ndarray] = (self._v, self._v)

    def arrays(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(−q̇_max dt, q̇_max dt) [rad], computed once per dt (read-only arrays, the hot path)."""
        if dt != self._dt:
            upper = self._v * dt
            lower = -upper
            upper.setflags(write=False)
            lower.setflags(write=False)
            self._dt, self._arrays = dt, (lower, upper)
        return self._arrays

    def evaluate(self, state: KinematicState, dt: float) -> Bounds:
        """(−q̇_max dt, q̇_max dt) [rad]."""
        upper = self._v * dt
        return Bounds(-upper, upper, self.names)


class _RoundPairs:
    """Fast, vectorised distances and rows for segments × circles/spheres (same values as DistanceModel).

    Segment end points come from one batched product with the joint placements, distances from
    broadcasting over (obstacles, segments), and the rows nᵀJ_p from the world Jacobian data.J
    (computeJointJacobians): for a point p fixed to body k, nᵀJ_p = [n ; p × n]ᵀ J_world restricted
    to the columns that support body k.
    """

    def __init__(self, model: DistanceModel, pin_model: pin.Model):
        segs = model.segments
        self.joints = [int(s.joint) for s in segs]
        self._joint_key = tuple(self.joints)
        K = len(segs)
        L = np.zeros((K, 4, 2))
        for k, s in enumerate(segs):
            L[k, :3, 0] = s.a
            L[k, 3, 0] = 1.0
            L[k, :3, 1] = np.asarray(s.b) - np.asarray(s.a)
        self._L = L
        nv = pin_model.nv
        support = np.zeros((K, nv))
        for k, j in enumerate(self.joints):
            for i in pin_model.supports[j]:
                if i > 0:
                    jm = pin_model.joints[i]
                    support[k, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        self._support = support
        self.set_obstacles(model.obstacles)

    @staticmethod
    def applicable(model) -> bool:
        return type(model) is DistanceModel and all(type(o) in (Circle, Sphere) for o in model.obstacles)

    def set_obstacles(self, obstacles) -> None:
        O = len(obstacles)  # noqa: E741
        self.count = O * len(self.joints)
        self._c = np.array([o.center3 for o in obstacles]).reshape(O, 1, 3)
        self._r = np.array([o.radius for o in obstacles]).reshape(O, 1)
        self._m = np.array([[1.0, 1.0, 0.0] if type(o) is Circle else [1.0, 1.0, 1.0] for o in obstacles])
        self._m = self._m.reshape(O, 1, 3)
        vel = np.zeros((O, 3))
        for i, o in enumerate(obstacles):
            v = np.asarray(o.velocity, dtype=float).reshape(-1)
            vel[i, : v.size] = v[:3]
        self.velocity = np.repeat(vel, len(self.joints), axis=0)
        self.moving = bool(np.any(vel))
        self._support_all = np.tile(self._support, (O, 1))

    def evaluate(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(d (P,), normals (P, 3), rows (P, nv)), obstacle-major like DistanceModel.names.

        With a the segment start, u its direction, c the centre and M = diag(mask) the metric (xy for
        circles), the closest point is p = a + s u with s = clip(−(a − c)ᵀM u / uᵀM u, 0, 1); the
        normal is M(p − c)/‖M(p − c)‖ and the row [n ; p × n]ᵀ J_world on the supporting columns.
        """
        E = state.joint_transforms(self._joint_key)[:, :3] @ self._L  # (K, 3, 2): [a, u] in world
        a, u = E[:, :, 0], E[:, :, 1]
        mask = self._m  # (O, 1, 3)
        um = u * mask  # (O, K, 3)
        w0 = (a - self._c) * mask  # M(a − c)
        s = (w0 * um).sum(axis=2)
        den = (um * um).sum(axis=2)
        np.maximum(den, _EPS, out=den)
        s /= den
        np.negative(s, out=s)
        np.maximum(s, 0.0, out=s)  # np.clip's wrapper costs ≈4 µs here
        np.minimum(s, 1.0, out=s)
        s = s[:, :, None]
        diff = w0 + s * um  # M(p − c)
        rho = np.sqrt((diff * diff).sum(axis=2))
        n = (diff / np.maximum(rho, _EPS)[:, :, None]).reshape(-1, 3)
        p = (a + s * u).reshape(-1, 3)
        rows = np.concatenate((n, cross_rows(p, n)), axis=1) @ state.data.J  # [n ; p × n]ᵀ J_world
        rows *= self._support_all
        return (rho - self._r).reshape(-1), n, rows


class VelocityDamper(Constraint):
    """Velocity dampers for every pair of a distance model (module doc; h in [m] per sample).

    Args:
        distances: any distance model (``evaluate(state) -> DistanceSet``, ``set_obstacles``,
            ``body_names``), e.g. ``scenario.link_distances()`` (all links of the arm).
        d_s: safety distance [m].
        d_infl: influence distance [m] (> d_s); pairs farther away are inactive (h = +inf).
        xi: ξ [m per sample], 0 < ξ ≤ d_infl − d_s.
        feed_forward: subtract the obstacles' own approach nᵀ v_obs dt [m].
        robot_model: the pin.Model, enabling the vectorised path for circles and spheres.

    Raises:
        InputError: distances out of order or ξ outside (0, d_infl − d_s].
    """

    def __init__(
        self,
        distances,
        d_s: float,
        d_infl: float,
        xi: float,
        feed_forward: bool = True,
        robot_model: pin.Model | None = None,
    ):
        if not (np.isfinite(d_s) and np.isfinite(d_infl) and d_infl > d_s):
            raise InputError(f"need d_infl > d_s (finite, in metres), got d_s={d_s}, d_infl={d_infl}")
        if not (0 < xi <= d_infl - d_s + 1e-12):
            raise InputError(
                f"xi must be in (0, d_infl - d_s] = (0, {d_infl - d_s:g}] m per sample for the damper to hold "
                f"d_s, got {xi}"
            )
        self.distances = distances
        self.d_s, self.d_infl, self.xi = float(d_s), float(d_infl), float(xi)
        self.gain = self.xi / (self.d_infl - self.d_s)
        self.feed_forward = feed_forward
        self._fast = (
            _RoundPairs(distances, robot_model)
            if robot_model is not None and _RoundPairs.applicable(distances)
            else None
        )
        #: the distance model gives the damper's terms without a DistanceSet (coal's sphere path)
        self._lean = hasattr(distances, "damper_terms")
        self._refresh_names()
        #: distances [m] of the last evaluate (for diagnosis)
        self.last_d = np.zeros(len(self.names))

    def _refresh_names(self) -> None:
        pair_names = getattr(self.distances, "names", None)
        if pair_names is None:
            body = tuple(self.distances.body_names)
            pair_names = tuple(f"{b}/{o.name}" for o in self.distances.obstacles for b in body)
        self.pair_names = tuple(pair_names)
        self.names = tuple(f"damper:{n}" for n in self.pair_names)

    def set_obstacles(self, obstacles: Sequence) -> None:
        """Move the obstacles (same or new set); the row names follow."""
        self.distances.set_obstacles(obstacles)
        if self._fast is not None:
            if _RoundPairs.applicable(self.distances):
                self._fast.set_obstacles(self.distances.obstacles)
            else:
                self._fast = None
        self._refresh_names()

    def measure(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """(d [m], rows nᵀJ [m/rad], normals, obstacle velocities [m/s] or None when all are at rest)."""
        fast = self._fast
        if fast is not None:
            d, n, rows = fast.evaluate(state)
            return d, rows, n, (fast.velocity if fast.moving else None)
        if self._lean:
            terms = self.distances.damper_terms(state)
            if terms is not None:
                return terms
        ds = self.distances.evaluate(state)
        v = ds.obstacle_velocity
        return ds.d, ds.rows, ds.normal, (v if len(v) and np.any(v) else None)

    def evaluate(self, state: KinematicState, dt: float) -> Inequality:
        """G = −nᵀJ (P, nv); h = ξ (d − d_s)/(d_infl − d_s) − nᵀ v_obs dt [m], +inf where d ≥ d_infl."""
        d, rows, n, v = self.measure(state)
        self.last_d = d
        h = self.gain * (d - self.d_s)
        if v is not None and self.feed_forward:
            h -= dt * np.einsum("ij,ij->i", n, v)
        h[d >= self.d_infl] = np.inf
        return Inequality(-rows, h, self.names)
