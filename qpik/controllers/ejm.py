"""The Extended Jacobian Method (paper §3: eqs. 3.1–3.5; Baillieul 1985, Seraji 1989).

The task x_E = f_E(θ) (m rows, any frame task of the scenario) is augmented with r = n − m
kinematic functions, the optimality conditions of an objective g(θ):

    N    = det(J_a) [J_a⁻¹ J_b ; −I_r] = [adj(J_a) J_b ; −det(J_a) I_r]      (eq. 3.3, n×r, J_E N = 0)
    f_c  = Nᵀ ∇g                                                            (f_c = 0 at an optimum)
    J_ext = [J_E ; J_c],  J_c = ∂f_c/∂θ = Σ_i ∇g_i ∂N_i/∂θ + Nᵀ ∇²g           (n×n, eq. 3.2)

where J_a holds the first m columns of J_E and J_b the others, for any degree of redundancy r ≥ 1
(one row of f_c for a 7-joint arm with a pose task, four with a position task). The objective is the
paper's g = Σ 1/d_j over the control points (``objective="points"``, second derivatives in closed form),
over the link segments (``objective="segments"``), or over the links' closest points to every
obstacle (``objective="links"``, :mod:`qpik.closest_points`: the collision bodies by coal on a 3D arm),
the 3D form; for the last two the second derivatives are finite differences of f_c (central for the
segments, forward for the links: n evaluations of coal's distances instead of 2n), since the closest point
slides along the link. ``objective="auto"`` (default) is "points" when control points are
named, else "links".

Per sample k, from θ⁽⁰⁾ = θ(k−1), the transpose-Jacobian iteration of eq. 3.5:

    ε = [x_E,ref(k) − f_E(θ⁽ⁱ⁾) ; f_cd(k) − f_c(θ⁽ⁱ⁾)];  stop when ‖ε‖ ≤ ε_d
    u = J_extᵀ ε;   θ⁽ⁱ⁺¹⁾ = θ⁽ⁱ⁾ ⊕ γ u

The paper's γ = 1 ("K elimination", ``step_rule="unit"``) diverges on the paper's arm, whose
‖J_ext‖² is far above 2; the default ``step_rule="optimal"`` takes γ = εᵀv / vᵀv with v = J_ext u
(the minimiser of the linearised ‖ε − γ v‖); ``step_rule="fixed"`` uses γ = ``step``. Reaching
``max_iter`` is the status "max_iter". ``ejm-newton`` replaces the step by θ⁽ⁱ⁺¹⁾ = θ⁽ⁱ⁾ ⊕ J_ext⁻¹ ε,
scaled down to at most ``step_limit`` rad per joint and iteration.

f_cd = 0 is the paper's choice. Since θ0 is not an optimum of g, the first sample then jumps to the
nearest optimum; ``ramp_samples`` = K > 0 instead follows Seraji's ramp f_cd(k) = (1 − s(k)) f_c(θ0)
with s(k) = 3τ² − 2τ³, τ = min(1, k/K).

With a safety distance ``d_s`` (off by default, the paper's method), every iteration's step goes
through the safety filter of :mod:`qpik.controllers.safety` (pairs of the link model held at d_s, the
task given up as little as possible); an iteration that the filter stops (a step below
``SAFE_STEP_TOL``) ends the sample as converged on the constraint.

Per sample, ``StepResult.info`` records σ_min(J_E), det J_a, det J_ext, ‖f_c‖, the final ‖ε‖, g, the
sample's joint step ‖Δθ‖₁ in degrees and the cumulative number of algorithmic-singularity
crossings (det J_ext changes sign between samples while det J_a keeps its sign and J_E its rank).
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.closest_points import ClosestPoints, PairDistances, link_distance_model
from qpik.constraints import check_obstacles
from qpik.constraints.damper import SELF_SAFETY_DISTANCE
from qpik.controllers.base import build_params
from qpik.controllers.gpm import resolve_avoid
from qpik.controllers.safety import SafetyFilter, check_safety
from qpik.controllers.step_limit import StepLimit
from qpik.distances import DistanceModel, link_segments
from qpik.exceptions import InputError, UnknownNameError
from qpik.geometry import Circle, Obstacle
from qpik.planar import PlanarArm
from qpik.potentials import (
    PlanarChain,
    distance_curvature,
    inverse_distance,
    joint_kinematic_hessian,
    planar_points,
    planar_segments,
    point_distance_hessian,
    point_jacobian_derivative,
    select_control_points,
)
from qpik.result import StepResult
from qpik.robot import BodyPoint, Robot, Segment
from qpik.state import KinematicState
from qpik.tasks import FrameTask
from qpik.vecmath import all_finite

log = logging.getLogger(__name__)

OBJECTIVES = ("auto", "links", "points", "segments")
#: an iteration whose filtered step moves no joint more than this [rad] has converged on the safety distances
SAFE_STEP_TOL = 1e-6
#: with the safety filter, halvings of a Newton step whose iterate enters an obstacle
BACKTRACKS = 8
STEP_RULES = ("optimal", "unit", "fixed")
KINEMATICS = ("auto", "planar", "pinocchio")
HESSIANS = ("analytic", "fd")


# ============================================================================ adjugate null space (eq. 3.3)
def adjugate(A: np.ndarray) -> np.ndarray:
    """adj(A) (m×m), with A adj(A) = det(A) I; closed form for m ≤ 3 (valid when A is singular)."""
    m = A.shape[0]
    if m == 1:
        return np.ones((1, 1))
    if m == 2:
        return np.array([[A[1, 1], -A[0, 1]], [-A[1, 0], A[0, 0]]])
    if m == 3:
        a1, a2, a3 = A
        return np.column_stack([np.cross(a2, a3), np.cross(a3, a1), np.cross(a1, a2)])
    with np.errstate(divide="ignore", invalid="ignore"):  # a singular A: det 0 (the adjugate needs inv)
        return np.linalg.det(A) * np.linalg.inv(A)


def adjugate_derivative(A: np.ndarray, dA: np.ndarray) -> np.ndarray:
    """∂adj(A)/∂θ_k (m, m, n) for dA (m, m, n) with dA[:, :, k] = ∂A/∂θ_k."""
    m, n = A.shape[0], dA.shape[2]
    if m == 1:
        return np.zeros((1, 1, n))
    if m == 2:
        out = np.empty((2, 2, n))
        out[0, 0], out[0, 1] = dA[1, 1], -dA[0, 1]
        out[1, 0], out[1, 1] = -dA[1, 0], dA[0, 0]
        return out
    if m == 3:
        a1, a2, a3 = A
        d1, d2, d3 = (dA[i].T for i in range(3))  # (n, 3)
        cols = [
            np.cross(d2, a3) + np.cross(a2, d3),
            np.cross(d3, a1) + np.cross(a3, d1),
            np.cross(d1, a2) + np.cross(a1, d2),
        ]  # each (n, 3): ∂(column c)/∂θ_k
        return np.stack([c.T for c in cols], axis=1)
    adj = adjugate(A)
    Ainv = np.linalg.inv(A)
    tr = np.einsum("ij,jik->k", Ainv, dA)
    return adj[:, :, None] * tr - np.einsum("ij,jlk,lm->imk", adj, dA, Ainv)


def adjugate_nullspace(JE: np.ndarray) -> tuple[np.ndarray, float]:
    """N = [adj(J_a) J_b ; −det(J_a) I_r] (n×r) and det(J_a) for J_E (m×n), J_a its first m columns."""
    m, n = JE.shape
    if n <= m:
        raise InputError(f"EJM needs a redundant arm (n > m), got n = {n} joints for m = {m} task rows")
    Ja, Jb = JE[:, :m], JE[:, m:]
    with np.errstate(divide="ignore", invalid="ignore"):  # det of a singular J_a is 0, an indicator
        det_m = float(np.linalg.det(Ja)) if m > 2 else 0.0
    det = det_m if m > 2 else (Ja[0, 0] * Ja[1, 1] - Ja[0, 1] * Ja[1, 0] if m == 2 else Ja[0, 0])
    N = np.empty((n, n - m))
    if m >= 4:  # adj(J_a) J_b = det(J_a) J_a⁻¹ J_b: one solve instead of the adjugate's inverse
        with np.errstate(divide="ignore", invalid="ignore"):
            N[:m] = det * np.linalg.solve(Ja, Jb)
    else:
        N[:m] = adjugate(Ja) @ Jb
    N[m:] = -det * np.eye(n - m)
    return N, float(det)


def adjugate_nullspace_derivative(JE: np.ndarray, dJE: np.ndarray) -> np.ndarray:
    """∂N/∂θ_k (n, r, n) from J_E (m×n) and dJE (m, n, n) with dJE[:, :, k] = ∂J_E/∂θ_k.

    ∂N_top = ∂adj(J_a) J_b + adj(J_a) ∂J_b;  ∂N_bottom = −∂det(J_a) I_r with ∂det = tr(adj(J_a) ∂J_a).
    """
    m, n = JE.shape
    Ja, Jb = JE[:, :m], JE[:, m:]
    dJa, dJb = dJE[:, :m], dJE[:, m:]
    adj = adjugate(Ja)
    dadj = adjugate_derivative(Ja, dJa)
    ddet = np.einsum("ij,jik->k", adj, dJa)
    dN = np.zeros((n, n - m, n))
    dN[:m] = np.einsum("ijk,jr->irk", dadj, Jb) + np.einsum("ij,jrk->irk", adj, dJb)
    idx = np.arange(n - m)
    dN[m + idx, idx, :] = -ddet
    return dN


# ============================================================================ the extended system
@dataclass(frozen=True)
class ExtendedSystem:
    """The EJM quantities at one configuration (eqs. 3.1–3.3).

    Attributes:
        e: task error x_E,ref − f_E(θ) (m,) [m] (or [rad] for orientation rows).
        JE: task Jacobian (m, n).
        N: adjugate null-space matrix (n, r).
        det_ja: det of the first m columns of J_E.
        g: objective Σ 1/d [m⁻¹].
        grad: ∇g (n,).
        fc: f_c = Nᵀ∇g (r,).
        Jc: ∂f_c/∂θ (r, n).
    """

    e: np.ndarray
    JE: np.ndarray
    N: np.ndarray
    det_ja: float
    g: float
    grad: np.ndarray
    fc: np.ndarray
    Jc: np.ndarray

    @property
    def J_ext(self) -> np.ndarray:
        """[J_E ; J_c] (n×n)."""
        return np.vstack([self.JE, self.Jc])

    def epsilon(self, fcd: np.ndarray | float = 0.0) -> np.ndarray:
        """ε = [e ; f_cd − f_c] (n,)."""
        return np.concatenate([self.e, fcd - self.fc])


def _target_rows(task: FrameTask) -> np.ndarray:
    """The tracked position rows of the task's target [m] (none for an orientation-only task)."""
    if not task.position_rows.size:
        return np.zeros(0)
    if task.target_position is None:
        raise task._missing()
    return task.target_position[task.position_rows]


class PinocchioExtended:
    """The extended system for any arm and frame task, from Pinocchio (kinematic Hessians, FD for segments).

    Args:
        robot: the robot.
        obstacles: the obstacles.
        links: the link segments of the "segments" objective.
        task: the end-effector task.
        points: control points of the "points" objective.
        objective: "points", "segments" or "links".
        hessian: "analytic" (kinematic Hessians; needs obstacles with a closed-form curvature) or "fd"
            (central differences of f_c, step ``fd_step`` [rad]).
        pairs: the links' closest points (:class:`qpik.closest_points.ClosestPoints`) of the safety filter and,
            without its self pairs (:meth:`~qpik.closest_points.ClosestPoints.obstacle_only`), of the "links"
            objective, or None.
    """

    def __init__(
        self, robot, obstacles, links, task: FrameTask, points, objective: str, hessian: str, fd_step: float,
        pairs: ClosestPoints | None = None,
    ):  # fmt: skip
        self.robot = robot
        self.model = robot.model
        self.task = task
        self.state = KinematicState(robot)
        self.links_objective = objective == "links"
        self.pairs = pairs
        #: the objective's pairs ("links"): the link model without its self pairs
        self.objective_pairs = pairs.obstacle_only() if pairs is not None and self.links_objective else None
        #: the link model's pairs at the last configuration evaluated with them (the safety filter's)
        self.last_pairs: PairDistances | None = None
        primitives = points if objective == "points" else links
        self.distances = DistanceModel(primitives, obstacles)
        if self.links_objective and pairs is None:
            raise InputError("the links objective needs the links' closest points (pairs=)")
        self.fd_step = fd_step
        self.analytic = hessian == "analytic" and objective == "points"
        if self.analytic and any(distance_curvature(o, np.array([1.0, 0.0, 0.0]), 1.0) is None for o in obstacles):
            log.info("EJM: an obstacle has no closed-form curvature; second derivatives by finite differences")
            self.analytic = False
        f = self.model.frames[task.frame_id]
        self._ee_joint = f.parentJoint

    def set_obstacles(self, obstacles) -> None:
        """Obstacles moved."""
        self.distances.set_obstacles(obstacles)
        for pairs in {id(x): x for x in (self.pairs, self.objective_pairs) if x is not None}.values():
            pairs.set_obstacles(obstacles)

    def _first_order(self, q: np.ndarray, with_error: bool, with_pairs: bool = False):
        st = self.state
        st.update(q)
        JE = self.task.jacobian(st)
        e = self.task.error(st) if with_error else None
        if with_pairs and self.pairs is not None:
            self.last_pairs = self.pairs.evaluate(st)
        if self.objective_pairs is not None:
            pairs = self.last_pairs if with_pairs and self.objective_pairs is self.pairs else None
            if pairs is None:
                pairs = self.objective_pairs.evaluate(st)
            d, rows, dset = pairs.obstacle_d, pairs.obstacle_rows, None
        else:
            dset = self.distances.evaluate(st, with_rows=True)
            d, rows = dset.d, dset.rows
        if np.any(d <= 0):
            raise _Penetration(float(d.min()))
        obj = inverse_distance(d, rows)
        N, det = adjugate_nullspace(JE)
        return e, JE, N, det, obj, dset

    def fc(self, q: np.ndarray) -> np.ndarray:
        """f_c(θ) (r,)."""
        _, _, N, _, obj, _ = self._first_order(q, False)
        return N.T @ obj.grad

    def _task_hessian(self) -> np.ndarray:
        st, task = self.state, self.task
        H = joint_kinematic_hessian(st, self._ee_joint, computed=True)
        p = st.data.oMf[task.frame_id].translation
        parts = []
        if task.position_rows.size:
            parts.append(point_jacobian_derivative(st, self._ee_joint, p, H)[task.position_rows])
        if task.rotation_rows.size:
            parts.append(H[3 + task.rotation_rows])
        return np.concatenate(parts, axis=0)

    def evaluate(self, q: np.ndarray) -> ExtendedSystem:
        """The extended system at ``q`` for the task's target (and the link model's pairs, in ``last_pairs``)."""
        e, JE, N, det, obj, dset = self._first_order(q, True, True)
        if self.analytic:
            st = self.state
            pin.computeJointKinematicHessians(self.model, st.data, st.q)
            dJE = self._task_hessian()
            d_hess = np.empty((len(dset.d), self.model.nv, self.model.nv))
            joints = np.tile(self.distances._joints, len(self.distances.obstacles))
            n_seg = len(self.distances.segments)
            for j in range(len(dset.d)):
                joint = int(joints[j])
                p = dset.p_robot[j]
                J_p = st.point_jacobian(joint, p)
                dJ_p = point_jacobian_derivative(st, joint, p, joint_kinematic_hessian(st, joint))
                H_p: Any = distance_curvature(self.distances.obstacles[j // n_seg], dset.normal[j], dset.d[j])
                d_hess[j] = point_distance_hessian(J_p, dJ_p, dset.normal[j], H_p)
            obj = inverse_distance(dset.d, dset.rows, d_hess)
            dN = adjugate_nullspace_derivative(JE, dJE)
            Jc = np.einsum("iak,i->ak", dN, obj.grad) + N.T @ obj.hess
        else:
            h = self.fd_step
            n = self.model.nv
            Jc = np.empty((n - JE.shape[0], n))
            fc = N.T @ obj.grad
            for k in range(n):
                dq = np.zeros(n)
                dq[k] = h
                up = self.fc(pin.integrate(self.model, q, dq))
                if self.links_objective:  # forward differences: n evaluations of f_c (coal's) instead of 2n
                    Jc[:, k] = (up - fc) / h
                else:
                    Jc[:, k] = (up - self.fc(pin.integrate(self.model, q, -dq))) / (2 * h)
        return ExtendedSystem(e, JE, N, det, obj.g, obj.grad, N.T @ obj.grad, Jc)


class _Penetration(Exception):
    """A distance of the objective is ≤ 0: g = Σ 1/d is undefined there."""

    def __init__(self, d: float):
        self.d = d
        super().__init__(f"a distance of the EJM objective is {d:.4g} m ≤ 0 (g = Σ 1/d is undefined)")


class PlanarExtended:
    """The extended system for a planar chain (:class:`PlanarChain`), circles and an xy point task.

    Same interface and values as :class:`PinocchioExtended` (the tests check it), evaluated in
    closed form with numpy on small arrays; finite differences of f_c are one batched call.

    Raises:
        InputError: the scenario is not planar in that sense (the message says why).
    """

    def __init__(self, robot, obstacles, links, task: FrameTask, points, objective: str, hessian: str, fd_step: float):
        self.model = robot.model
        self.chain = PlanarChain.from_robot(robot)
        self.arm = PlanarArm(robot)
        if task.rotation_rows.size or list(task.position_rows) != [0, 1]:
            raise InputError("the planar EJM path needs an xy position task (task type position2d)")
        if not obstacles or not all(isinstance(o, Circle) for o in obstacles):
            raise InputError("the planar EJM path needs circle obstacles")
        self.task = task
        f = self.model.frames[task.frame_id]
        self.ee_joint, self.ee_local = planar_points(
            robot, [BodyPoint("ee", f.parentJoint, np.array(f.placement.translation))]
        )
        self.objective = objective
        self.analytic = hessian == "analytic" and objective == "points"
        self.fd_step = fd_step
        n = self.chain.n
        self.n = n
        if objective == "points":
            pj, pl = planar_points(robot, points)
            self.p_joint = np.concatenate([self.ee_joint, pj])
            self.p_local = np.concatenate([self.ee_local, pl])
        else:
            sj, self.seg_a, self.seg_b = planar_segments(links)
            self.p_joint, self.p_local = self.ee_joint, self.ee_local
            self.seg_joint = sj
            self.seg_mask, _ = PlanarChain.masks(sj, n)
        self.mask, self.mask2 = PlanarChain.masks(self.p_joint, n)
        self.set_obstacles(obstacles)
        self._fd_dirs = np.vstack([np.zeros(n), fd_step * np.eye(n), -fd_step * np.eye(n)])
        self._eye_r = np.eye(n - 2)
        c = self.chain
        self._sign_l = c.sign.tolist()
        self._pj_l, self._pl_l = self.p_joint.tolist(), self.p_local.tolist()
        self._mask3 = self.mask[:, :, None]
        self._S = np.outer(c.sign, c.sign)
        self._maxidx = c._maxidx
        self._negss_l = (-self._S).tolist()
        self._maxidx_l = c._maxidx.tolist()

    def set_obstacles(self, obstacles) -> None:
        """Obstacles moved."""
        self.centers = np.array([o.center for o in obstacles], dtype=float).reshape(-1, 2)
        self.radii = np.array([o.radius for o in obstacles], dtype=float)
        self._circles = [((float(c[0]), float(c[1])), float(r)) for c, r in zip(self.centers, self.radii, strict=True)]

    # ------------------------------------------------------------------ batched pieces
    def _nullspace(self, JE: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Batched N (B, n, r) and det J_a (B,) for JE (B, 2, n)."""
        a, b, c, d = JE[:, 0, 0], JE[:, 0, 1], JE[:, 1, 0], JE[:, 1, 1]
        det = a * d - b * c
        Jb = JE[:, :, 2:]
        top0 = d[:, None] * Jb[:, 0] - b[:, None] * Jb[:, 1]
        top1 = -c[:, None] * Jb[:, 0] + a[:, None] * Jb[:, 1]
        N = np.concatenate([top0[:, None], top1[:, None], -det[:, None, None] * self._eye_r], axis=1)
        return N, det

    def _segment_objective(self, cs, o):
        """Distances (B, O·K), rows (B, O·K, n) of the link segments to the circles."""
        a = PlanarChain.points(cs, o, self.seg_joint, self.seg_a)  # (B, K, 2)
        b = PlanarChain.points(cs, o, self.seg_joint, self.seg_b)
        ab = b - a
        C = self.centers[:, None, None, :]  # (O, 1, 1, 2)
        s = np.clip(np.sum((C - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-24), 0.0, 1.0)
        pc = a + s[..., None] * ab  # (O, B, K, 2)
        diff = pc - C
        rho = np.sqrt(np.sum(diff * diff, axis=-1))
        nrm = diff / rho[..., None]
        d = rho - self.radii[:, None, None]
        B = cs.shape[0]
        n_obs, K = len(self.radii), len(self.seg_joint)
        pc_flat = np.moveaxis(pc, 0, 1).reshape(B, n_obs * K, 2)
        mask = np.tile(self.seg_mask, (n_obs, 1))
        J, _ = self.chain.jacobians(pc_flat, o, mask)  # (B, OK, 2, n)
        nrm_flat = np.moveaxis(nrm, 0, 1).reshape(B, n_obs * K, 2)
        rows = np.einsum("bpi,bpin->bpn", nrm_flat, J)
        return np.moveaxis(d, 0, 1).reshape(B, n_obs * K), rows

    def _batch_fc(self, Q: np.ndarray):
        """e-less batched first-order pieces: JE (B, 2, n), p_E (B, 2), N, det, g (B,), grad (B, n), fc (B, r)."""
        cs, o = self.arm.frames_batch(Q)
        p = PlanarChain.points(cs, o, self.p_joint, self.p_local)
        J, D = self.chain.jacobians(p, o, self.mask)
        JE = J[:, 0]
        if self.objective == "points":
            diff = p[:, None, 1:, :] - self.centers[None, :, None, :]  # (B, O, Pc, 2)
            rho = np.sqrt(np.sum(diff * diff, axis=-1))
            nrm = diff / rho[..., None]
            d = (rho - self.radii[None, :, None]).reshape(Q.shape[0], -1)
            rows = np.einsum("bopi,bpin->bopn", nrm, J[:, 1:]).reshape(Q.shape[0], -1, self.n)
        else:
            d, rows = self._segment_objective(cs, o)
            rho = nrm = None
        if np.any(d <= 0):
            raise _Penetration(float(d.min()))
        inv = 1.0 / d
        grad = -np.einsum("bj,bjn->bn", inv * inv, rows)
        N, det = self._nullspace(JE)
        fc = np.einsum("bnr,bn->br", N, grad)
        return p, J, D, JE, N, det, inv.sum(axis=1), grad, fc, (d, rows, rho, nrm)

    def fc(self, q: np.ndarray) -> np.ndarray:
        """f_c(θ) (r,)."""
        return self._batch_fc(q[None])[8][0]

    def evaluate(self, q: np.ndarray) -> ExtendedSystem:
        """The extended system at ``q`` for the task's target."""
        e, JE, N, det, g, grad, fc, Jc = self.fast(q, _target_rows(self.task))
        return ExtendedSystem(e, JE, N, float(det), float(g), grad, fc, Jc)

    def fast(self, q: np.ndarray, x_ref: np.ndarray):
        """(e, JE, N, det J_a, g, ∇g, f_c, J_c) as arrays: the inner loop's evaluation."""
        if not self.analytic:
            p, _, _, JE, N, det, g, grad, fc, _ = self._batch_fc(q[None] + self._fd_dirs)
            n = self.n
            Jc = (fc[1 : 1 + n] - fc[1 + n :]).T / (2.0 * self.fd_step)
            return x_ref - p[0, 0], JE[0], N[0], det[0], g[0], grad[0], fc[0], Jc
        return self._fast_points(q, x_ref)

    def _fast_points(self, q: np.ndarray, x_ref: np.ndarray):
        """:meth:`lists` as numpy arrays."""
        e, JE, N, det, g, grad, fc, Jc = self.lists(q.tolist(), float(x_ref[0]), float(x_ref[1]))
        return np.array(e), np.array(JE), np.array(N), det, g, np.array(grad), np.array(fc), np.array(Jc)

    def lists(self, qs: list[float], xr: float, yr: float):
        """Closed-form evaluation for the points objective on Python floats (n is small, so this beats numpy).

        With D_k = p − o_k (k ≤ j, else 0), a_k = n·D_k, s the joint signs and ρ = ‖p − C‖ per pair,
        ∇d_k = s_k n·(ẑ × D_k) and ∇²d_kl = s_k s_l (D_k·D_l)/ρ − ∇d_k∇d_l/ρ − s_k s_l a_max(k,l), so

            ∇²g_kl = Σ_j (2/d³ + 1/(d²ρ)) ∇d_k∇d_l − s_k s_l [Σ_j (D_k·D_l)/(d²ρ) − Σ_j a_max(k,l)/d²].

        Returns:
            (e, J_E rows, N rows, det J_a, g, ∇g, f_c, J_c rows) as lists of floats.

        Raises:
            _Penetration: a control point on or inside a circle.
        """
        n = self.n
        rng = range(n)
        sign = self._sign_l
        o, w = self.arm.frames(qs)  # qpik.planar.PlanarArm: the one Python copy of the planar kinematics
        origins = [(x.real, x.imag) for x in o]
        CS = [(x.real, x.imag) for x in w]
        Ds = []  # per point: list of (Dx, Dy) for k ≤ j
        for j, (lx, ly) in zip(self._pj_l, self._pl_l, strict=True):
            c, s = CS[j]
            px = origins[j][0] + c * lx - s * ly
            py = origins[j][1] + s * lx + c * ly
            Ds.append((px, py, [(px - origins[k][0], py - origins[k][1]) for k in range(j + 1)]))
        # end-effector: J_E and ∂J_E/∂θ
        pex, pey, DE = Ds[0]
        JEx = [0.0] * n
        JEy = [0.0] * n
        for k, (dx, dy) in enumerate(DE):
            JEx[k] = -sign[k] * dy
            JEy[k] = sign[k] * dx
        # objective over control point × circle pairs
        grad = [0.0] * n
        hess = [[0.0] * n for _ in rng]
        Abar = [0.0] * n
        G = [[0.0] * n for _ in rng]
        g = 0.0
        for px, py, Dp in Ds[1:]:
            W2 = 0.0
            for (cx, cy), radius in self._circles:
                ex, ey = px - cx, py - cy
                rho = math.sqrt(ex * ex + ey * ey)
                d = rho - radius
                if d <= 0.0:
                    raise _Penetration(d)
                nx, ny = ex / rho, ey / rho
                inv = 1.0 / d
                w3 = inv * inv
                w2 = w3 / rho
                w1 = 2.0 * w3 * inv + w2
                g += inv
                W2 += w2
                row = [sign[k] * (ny * dx - nx * dy) for k, (dx, dy) in enumerate(Dp)]
                for k, (dx, dy) in enumerate(Dp):
                    Abar[k] += w3 * (nx * dx + ny * dy)
                    rk = w1 * row[k]
                    grad[k] -= w3 * row[k]
                    hk = hess[k]
                    for m_, rm in enumerate(row):
                        hk[m_] += rk * rm
            for k, (dxk, dyk) in enumerate(Dp):
                Gk = G[k]
                for m_, (dxm, dym) in enumerate(Dp):
                    Gk[m_] += W2 * (dxk * dxm + dyk * dym)
        for k in rng:
            hk, Gk = hess[k], G[k]
            for m_ in rng:
                hk[m_] -= sign[k] * sign[m_] * (Gk[m_] - Abar[k if k > m_ else m_])
        # N (eq. 3.3), f_c and J_c for m = 2
        a0, b0, c0, d0 = JEx[0], JEx[1], JEy[0], JEy[1]
        det = a0 * d0 - b0 * c0
        r = n - 2
        N0 = [d0 * JEx[2 + a] - b0 * JEy[2 + a] for a in range(r)]
        N1 = [-c0 * JEx[2 + a] + a0 * JEy[2 + a] for a in range(r)]
        g0, g1 = grad[0], grad[1]
        fc = [N0[a] * g0 + N1[a] * g1 - det * grad[2 + a] for a in range(r)]
        w0 = d0 * g0 - c0 * g1
        w1_ = -b0 * g0 + a0 * g1
        # ∂J_E[i, col]/∂θ_k = −s_col s_k (p_E − o_max(col, k))_i for col, k ≤ j_E, else 0
        ne = len(DE)
        dJx = [[0.0] * n for _ in rng]
        dJy = [[0.0] * n for _ in rng]
        S, mx = self._negss_l, self._maxidx_l
        for col in range(ne):
            Sc, mc, rx, ry = S[col], mx[col], dJx[col], dJy[col]
            for k in range(ne):
                D = DE[mc[k]]
                f = Sc[k]
                rx[k] = f * D[0]
                ry[k] = f * D[1]
        dx0, dx1, dy0, dy1 = dJx[0], dJx[1], dJy[0], dJy[1]
        u0 = [g0 * dy1[k] - g1 * dy0[k] for k in rng]
        u1 = [-g0 * dx1[k] + g1 * dx0[k] for k in rng]
        ddet = [d0 * dx0[k] + a0 * dy1[k] - b0 * dy0[k] - c0 * dx1[k] for k in rng]
        h0, h1 = hess[0], hess[1]
        Jc = []
        for a in range(r):
            ca = 2 + a
            Jb0, Jb1 = JEx[ca], JEy[ca]
            n0, n1 = N0[a], N1[a]
            h2, dxa, dya = hess[ca], dJx[ca], dJy[ca]
            ga = grad[ca]
            Jc.append(
                [
                    Jb0 * u0[k]
                    + Jb1 * u1[k]
                    + w0 * dxa[k]
                    + w1_ * dya[k]
                    - ga * ddet[k]
                    + n0 * h0[k]
                    + n1 * h1[k]
                    - det * h2[k]
                    for k in rng
                ]
            )
        N = [N0, N1] + [[-det if b == a else 0.0 for b in range(r)] for a in range(r)]
        return [xr - pex, yr - pey], [JEx, JEy], N, det, g, grad, fc, Jc


def make_extended(
    robot, obstacles, links, task, points, objective: str, hessian: str, kinematics: str, fd_step: float,
    pairs: ClosestPoints | None = None,
):  # fmt: skip
    """The evaluator of the extended system: planar closed form when possible (``kinematics="auto"``; the
    planar path covers the points and segments objectives without the safety filter: no ``pairs``)."""
    args = (robot, obstacles, links, task, points, objective, hessian, fd_step)
    if pairs is not None:
        if kinematics == "planar":
            raise InputError(
                "kinematics='planar' does not apply here: the planar EJM path covers the points and segments "
                "objectives without d_s"
            )
        return PinocchioExtended(*args, pairs=pairs)
    if kinematics in ("auto", "planar"):
        try:
            return PlanarExtended(*args)
        except InputError as err:
            if kinematics == "planar":
                raise InputError(f"kinematics='planar' does not apply here: {err}") from None
            log.debug("EJM: general Pinocchio path (%s)", err)
    return PinocchioExtended(*args)


# ============================================================================ controllers
def _check_choice(value: str, choices: tuple[str, ...], what: str) -> None:
    if value not in choices:
        raise UnknownNameError(what, value, choices)


@dataclass(frozen=True)
class EJMParams:
    """Parameters of the transpose-Jacobian EJM (eq. 3.5).

    Attributes:
        objective: "points" (the paper: g = Σ 1/d over the control points), "segments" (over the link
            segments), "links" (over the links' closest points to every obstacle: the 3D form) or "auto"
            (points when control points are named, else links).
        control_points: frames whose origins are the control points (empty: the scenario's, J3 and J4).
        eps_d: ε_d, the iteration stops when ‖ε‖ ≤ ε_d (mixed units: [m] task rows, f_c rows).
        step_rule: "optimal" (γ = εᵀv/vᵀv, v = J_ext J_extᵀ ε), "unit" (the paper's γ = 1; diverges here)
            or "fixed" (γ = ``step``).
        step: γ of the "fixed" rule.
        max_iter: iteration cap per sample; reaching it is the status "max_iter". The iteration converges
            like (1 − 1/κ²)ⁱ with κ = cond(J_ext), so the cap decides where it gives up near an
            algorithmic singularity; 2000 (≈ twice the typical count) keeps a full run to seconds.
        ramp_samples: K of Seraji's ramp f_cd(k) = (1 − s(k)) f_c(θ0) (0: f_cd = 0, the paper).
        kinematics: "auto" (closed-form planar path when it applies), "planar" or "pinocchio".
        hessian: "analytic" or "fd" (central differences of f_c); the segments and links objectives always use
            finite differences (forward for the links).
        fd_step: finite-difference step [rad].
        divergence: ‖ε‖ above this factor times its start value ends the sample as "failed".
        d_s: safety distance [m] of the safety filter on every iteration's step (module doc); None: off.
        d_s_self: safety distance of the link model's self pairs [m] (with d_s).
        limit_step: scale a sample's step beyond the URDF velocity limits down to them ("limited"); off, it
            is kept and flagged "over_velocity" (the paper's scenes: EJM's first-sample jump stays visible).
    """

    objective: str = "auto"
    control_points: tuple[str, ...] = ()
    eps_d: float = 1e-3
    step_rule: str = "optimal"
    step: float = 1e-4
    max_iter: int = 2000
    ramp_samples: int = 0
    kinematics: str = "auto"
    hessian: str = "analytic"
    fd_step: float = 1e-6
    divergence: float = 1e6
    d_s: float | None = None
    d_s_self: float = SELF_SAFETY_DISTANCE
    limit_step: bool = True

    def validate(self) -> None:
        _validate_shared(self)
        _check_choice(self.step_rule, STEP_RULES, "EJM step rule")
        if not self.step > 0:
            raise InputError(f"step (γ) must be > 0, got {self.step}")
        if not self.divergence > 1:
            raise InputError(f"divergence must be > 1, got {self.divergence}")


def _validate_shared(p) -> None:
    """Checks common to the parameters of ``ejm`` and ``ejm-newton``."""
    _check_choice(p.objective, OBJECTIVES, "EJM objective")
    _check_choice(p.kinematics, KINEMATICS, "EJM kinematics")
    _check_choice(p.hessian, HESSIANS, "EJM hessian")
    if not p.eps_d > 0:
        raise InputError(f"eps_d (ε_d) must be > 0, got {p.eps_d}")
    if p.max_iter < 1:
        raise InputError(f"max_iter must be ≥ 1, got {p.max_iter}")
    if p.ramp_samples < 0:
        raise InputError(f"ramp_samples must be ≥ 0, got {p.ramp_samples}")
    if not p.fd_step > 0:
        raise InputError(f"fd_step must be > 0, got {p.fd_step}")
    check_safety(p.d_s, p.d_s_self, "EJM")


@dataclass(frozen=True)
class EJMNewtonParams:
    """Parameters of the Newton variant θ⁽ⁱ⁺¹⁾ = θ⁽ⁱ⁾ ⊕ J_ext⁻¹ ε.

    Attributes:
        objective, control_points, eps_d, ramp_samples, kinematics, hessian, fd_step, d_s, d_s_self: as
            for ``ejm``.
        max_iter: iteration cap per sample ("max_iter" status).
        step_limit: largest joint change per iteration [rad] (the Newton step is scaled down to it).
        limit_step: as for ``ejm``.
    """

    objective: str = "auto"
    control_points: tuple[str, ...] = ()
    eps_d: float = 1e-3
    max_iter: int = 50
    step_limit: float = 0.2
    ramp_samples: int = 0
    kinematics: str = "auto"
    hessian: str = "analytic"
    fd_step: float = 1e-6
    d_s: float | None = None
    d_s_self: float = SELF_SAFETY_DISTANCE
    limit_step: bool = True

    def validate(self) -> None:
        _validate_shared(self)
        if not self.step_limit > 0:
            raise InputError(f"step_limit must be > 0 [rad], got {self.step_limit}")


class _EJMBase(ABC):
    """Shared set-up: task, evaluator, Seraji ramp and the per-sample indicators.

    Args:
        robot: the robot.
        task: the task (a FrameTask; its target set by the caller); m = task.dim < nv.
        obstacles: the obstacles of g = Σ 1/d.
        points: the control points of the "points" objective (BodyPoint or frame names; default: the
            ``control_points`` parameter, else :func:`qpik.potentials.default_control_points`).
        links: the link segments of the "segments" objective (default :func:`qpik.distances.link_segments`).
        distances: the link model of the "links" objective and of the safety filter (the interface of
            :class:`qpik.distances.DistanceModel`, e.g. a scenario's ``link_distances()``; default
            :func:`qpik.closest_points.link_distance_model`). Given with ``obstacles``, it is set to them.
        **params: the method's parameters by name.
    """

    name: str
    Params: type

    @abstractmethod
    def _iterate(self, state: KinematicState, k: int) -> StepResult:
        """One sample's iteration (transpose or Newton)."""

    def __init__(
        self,
        robot: Robot,
        task: FrameTask,
        obstacles: Sequence[Obstacle] = (),
        points: Sequence[BodyPoint | str] = (),
        links: Sequence[Segment] | None = None,
        distances: Any = None,
        **params: Any,
    ):
        self.robot, self.task = robot, task
        self.params = p = build_params(self.Params, params, type(self).__name__)
        obstacles = check_obstacles(list(obstacles), type(self).__name__)
        if not obstacles:
            raise InputError("EJM needs obstacles (g = Σ 1/d is empty without them)")
        m, n = self.task.dim, self.robot.nv
        if n <= m:
            raise InputError(f"EJM needs n > m: the arm has {n} joints and the task {m} rows")
        #: the objective that runs: "points", "segments" or "links"
        named = bool(points) or bool(p.control_points)
        self.objective = p.objective if p.objective == "segments" else resolve_avoid(p.objective, named)
        points = select_control_points(robot, points, p.control_points) if self.objective == "points" else ()
        links = link_segments(robot) if links is None else list(links)
        pairs = None
        if self.objective == "links" or p.d_s is not None:
            if distances is None:
                distances = link_distance_model(robot, obstacles)
            else:
                distances.set_obstacles(obstacles)
            pairs = ClosestPoints(robot, distances, math.inf)
        self.extended = make_extended(
            robot, obstacles, links, task, points, self.objective, p.hessian, p.kinematics, p.fd_step, pairs
        )
        self.safety = SafetyFilter(p.d_s, p.d_s_self) if p.d_s is not None else None
        if self.safety is not None and pairs is not None:
            self.safety.prepare(pairs.obstacle_pairs, pairs.pair_count, n)
        self.limit = StepLimit(robot, p.limit_step)
        self._k = 0
        self._planar = isinstance(self.extended, PlanarExtended)
        self.fc0 = np.zeros(n - m)
        self._prev_det_ext = np.nan
        self._prev_det_a = np.nan
        self.crossings = 0

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Obstacles moved."""
        self.extended.set_obstacles(check_obstacles(list(obstacles), f"{type(self).__name__}.set_obstacles"))

    def solve(self, state: KinematicState, dt: float) -> StepResult:
        """One sample of the iteration towards the task's target (the k-th solve since :meth:`reset`)."""
        if self._k == 0 and not hasattr(self, "_reset_done"):
            self.reset(state)
        self._k += 1
        target = _target_rows(self.task)
        if not all_finite(target):
            return StepResult(
                np.zeros(self.robot.nv), "failed", 0, message=f"task {self.task.name!r}: non-finite target"
            )
        self._start: tuple[PairDistances, np.ndarray] | None = None
        result = self.limit.apply(self._iterate(state, self._k), dt)
        if self.safety is None or self._start is None:
            return result
        return self._filter_sample(result, dt, *self._start)

    def _filter_sample(self, result: StepResult, dt: float, pairs: PairDistances, JE: np.ndarray) -> StepResult:
        """The sample's step, after the velocity bound, through the safety filter at θ(k−1) (its ``pairs`` and
        ``JE``) with the velocity box (the iterations filter each of their steps at their own iterate, but the
        velocity bound scales the sample's whole step afterwards, and a long step is only safe to first order at
        its start)."""
        dq, status, held = self.safety.apply(  # type: ignore[union-attr]
            pairs.d, pairs.rows, pairs.obstacle_pairs, result.dq, JE, self.limit.box(dt)
        )
        if not held:
            return result
        info = {**result.info, "held_pairs": float(max(held, result.info.get("held_pairs", 0.0)))}
        if status == "relaxed" and result.status == "ok":
            return StepResult(dq, status, result.iterations, result.residuals, info=info,
                              message="the safety distances conflict: some softened")  # fmt: skip
        return StepResult(dq, result.status, result.iterations, result.residuals, info=info, message=result.message)

    def reset(self, state: KinematicState) -> None:
        """Record f_c(θ0) for the ramp, and clear the singularity bookkeeping (sample counter back to 0)."""
        self._reset_done = True
        self._k = 0
        try:
            self.fc0 = self.extended.fc(np.array(state.q))
        except _Penetration:
            self.fc0 = np.zeros(self.robot.nv - self.task.dim)
        self._prev_det_ext = np.nan
        self._prev_det_a = np.nan
        self.crossings = 0

    def target(self, k: int) -> np.ndarray:
        """f_cd(k): 0 (the paper) or Seraji's ramp (1 − s(k)) f_c(θ0)."""
        K = self.params.ramp_samples
        if K <= 0:
            return np.zeros_like(self.fc0)
        tau = min(1.0, k / K)
        return (1.0 - (3.0 * tau * tau - 2.0 * tau**3)) * self.fc0

    def _eval(self, q, x_ref):
        """(e, JE, N, det J_a, g, ∇g, f_c, J_c) at q."""
        if self._planar:
            return self.extended.fast(q, x_ref)
        s = self.extended.evaluate(q)
        return s.e, s.JE, s.N, s.det_ja, s.g, s.grad, s.fc, s.Jc

    def _info(self, q0, q, ev, eps_norm) -> dict[str, float]:
        _, JE, _, det_a, g, _, fc, Jc = ev
        J_ext = np.vstack([JE, Jc])
        with np.errstate(divide="ignore", invalid="ignore"):  # a singular J_ext has det 0 (reported)
            det_ext = float(np.linalg.det(J_ext))
        sv = np.linalg.svd(JE, compute_uv=False)
        sigma = float(sv[-1])
        if (
            np.isfinite(self._prev_det_ext)
            and np.sign(det_ext) != np.sign(self._prev_det_ext)
            and np.sign(det_a) == np.sign(self._prev_det_a)
            and sigma > 1e-6 * sv[0]
        ):
            self.crossings += 1
        self._prev_det_ext, self._prev_det_a = det_ext, float(det_a)
        dq = pin.difference(self.robot.model, q0, q)
        return {
            "sigma_min_JE": sigma,
            "det_Ja": float(det_a),
            "det_Jext": det_ext,
            "fc_norm": float(np.linalg.norm(fc)),
            "eps_norm": float(eps_norm),
            "g": float(g),
            "dq_l1_deg": float(np.degrees(np.abs(dq).sum())),
            "algorithmic_crossings": float(self.crossings),
        }

    def _remember_start(self, JE: Any) -> None:
        """Keep the link model's pairs and J_E at θ(k−1) for :meth:`_filter_sample` (with the safety filter)."""
        pairs = getattr(self.extended, "last_pairs", None)
        self._start = (pairs, np.asarray(JE)) if self.safety is not None and pairs is not None else None

    def _safe(self, delta: np.ndarray, J: Any, box: np.ndarray | None = None) -> tuple[np.ndarray, int, str]:
        """An iteration's step through the safety filter (:mod:`qpik.controllers.safety`) at the configuration
        evaluated last, in the metric of the rows ``J`` (J_ext: the least-squares step of the extended system
        under the distances): (step, pairs held on their safety distance, the filter's status). The step is
        ``delta`` itself when no pair is in the way."""
        pairs = getattr(self.extended, "last_pairs", None)
        if self.safety is None or pairs is None:
            return delta, 0, "ok"
        step, status, held = self.safety.apply(pairs.d, pairs.rows, pairs.obstacle_pairs, delta, np.asarray(J), box)
        return step, held, status

    def _safety_result(self, result: StepResult, held: int, relaxed: bool) -> StepResult:
        """``result`` with the safety filter's record: ``info["held_pairs"]``, status "relaxed" when it had to
        soften conflicting distances."""
        if self.safety is None:
            return result
        status, message = result.status, result.message
        if relaxed and status == "ok":
            status, message = "relaxed", "the safety distances conflict: some softened"
        info = {**result.info, "held_pairs": float(held)}
        return StepResult(result.dq, status, result.iterations, result.residuals, info=info, message=message)


def _eps_norm(ev: tuple, fcd: np.ndarray) -> float:
    """‖ε‖ = ‖[e ; f_cd − f_c]‖ of an evaluation (e, J_E, N, det J_a, g, ∇g, f_c, J_c)."""
    e, fc = np.asarray(ev[0]), np.asarray(ev[6])
    r = fcd - fc
    return math.sqrt(float(e @ e) + float(r @ r))


def _stability_note(gamma: float, J_ext: np.ndarray) -> str:
    """Why a transpose step may blow up: θ ⊕ γJᵀε is stable near a solution only for γ < 2/σ_max(J_ext)²."""
    bound = 2.0 / float(np.linalg.norm(J_ext, 2)) ** 2
    if gamma > bound:
        return f"; γ = {gamma:.3g} exceeds 2/σ_max(J_ext)² = {bound:.3g}, so the iteration diverged"
    return ""


class ExtendedJacobian(_EJMBase):
    """EJM with the transpose-Jacobian iteration of eq. 3.5 (see the module docstring)."""

    name = "ejm"
    Params = EJMParams

    def _eval_lists(self, qs: list[float], x_ref: np.ndarray):
        """The evaluation as Python lists (e, J_E rows, N, det J_a, g, ∇g, f_c, J_c rows)."""
        if self._planar and self.extended.analytic:
            return self.extended.lists(qs, float(x_ref[0]), float(x_ref[1]))
        e, JE, N, det, g, grad, fc, Jc = self._eval(np.array(qs), x_ref)
        return e.tolist(), JE.tolist(), N, det, g, grad, fc.tolist(), Jc.tolist()

    def _iterate(self, state: KinematicState, k: int) -> StepResult:
        # The loop runs on Python floats: n is small, and numpy's per-call overhead would dominate.
        p = self.params
        model = self.robot.model
        q0 = np.array(state.q)
        qs = q0.tolist()
        x_ref = _target_rows(self.task)
        fcd = self.target(k).tolist()
        n = model.nv
        rng = range(n)
        rule = p.step_rule
        eps_d2 = p.eps_d * p.eps_d
        try:
            ev = self._eval_lists(qs, x_ref)
        except _Penetration as err:
            return StepResult(np.zeros(n), "failed", 0, message=str(err))
        self._remember_start(ev[1])
        start = None
        it, held, relaxed = 0, 0, False
        gamma = 0.0
        rows: list[list[float]] = []
        while True:
            e, JE, _, _, _, _, fc, Jc = ev
            eps = e + [t - f for t, f in zip(fcd, fc, strict=True)]
            nrm2 = math.fsum(x * x for x in eps)
            nrm = math.sqrt(nrm2)
            if start is None:
                start = nrm
            if nrm2 <= eps_d2:
                status, message = "ok", ""
                break
            if not math.isfinite(nrm) or nrm > p.divergence * max(start, 1.0):
                msg = f"transpose iteration diverged at iteration {it} (‖ε‖ {start:.3g} → {nrm:.3g})"
                if it > 0:
                    msg += _stability_note(gamma, np.array(rows))
                return StepResult(np.zeros(n), "failed", it, (nrm,), message=msg)
            if it >= p.max_iter:
                status, message = "max_iter", f"‖ε‖ = {nrm:.3g} > ε_d = {p.eps_d:g} after {it} iterations"
                break
            rows = JE + Jc  # J_ext, row by row
            u = [0.0] * n
            for ei, row in zip(eps, rows, strict=True):
                for k in rng:
                    u[k] += ei * row[k]
            if rule == "optimal":
                ev_ = vv = 0.0
                for ei, row in zip(eps, rows, strict=True):
                    vi = 0.0
                    for k in rng:
                        vi += row[k] * u[k]
                    ev_ += ei * vi
                    vv += vi * vi
                gamma = ev_ / vv if vv > 0.0 else 0.0
                if gamma == 0.0:
                    status, message = "max_iter", f"stationary point of ‖ε‖ (J_extᵀε = 0) with ‖ε‖ = {nrm:.3g}"
                    break
            elif rule == "unit":
                gamma = 1.0
            else:
                gamma = p.step
            step = gamma * np.array(u)
            if self.safety is not None:
                step, held, filtered = self._safe(step, rows)
                relaxed = relaxed or filtered == "relaxed"
                if held and float(np.abs(step).max()) <= SAFE_STEP_TOL:
                    status, message = "ok", ""  # converged on the safety distances
                    break
            qs = pin.integrate(model, np.array(qs), step).tolist()
            it += 1
            try:
                ev = self._eval_lists(qs, x_ref)
            except _Penetration as err:
                msg = f"iteration {it}: {err}" + _stability_note(gamma, np.array(rows))
                return StepResult(np.zeros(n), "failed", it, (nrm,), message=msg)
        q = np.array(qs)
        dq = pin.difference(model, q0, q)
        info = self._info(q0, q, tuple(np.asarray(x, dtype=float) for x in ev), nrm)
        return self._safety_result(StepResult(dq, status, it, (nrm,), info=info, message=message), held, relaxed)


class ExtendedJacobianNewton(_EJMBase):
    """EJM with Newton steps θ⁽ⁱ⁺¹⁾ = θ⁽ⁱ⁾ ⊕ J_ext⁻¹ ε, limited to ``step_limit`` rad per joint."""

    name = "ejm-newton"
    Params = EJMNewtonParams

    def _advance(self, q: np.ndarray, delta: np.ndarray, x_ref: np.ndarray, merit: tuple | None = None):
        """(θ ⊕ δ, its evaluation), or None when a filtered step cannot lower ‖ε‖.

        With the safety filter, a step whose iterate puts an objective pair inside an obstacle (the first-order
        filter missed it) is halved, up to BACKTRACKS times (then _Penetration); a step the filter changed
        (``merit`` = (‖ε‖ now, f_cd)) is halved until ‖ε‖ decreases (a line search: the filtered Gauss-Newton
        steps of an extended system that the distances make inconsistent may cycle), and None means none does.
        """
        model = self.robot.model
        for _ in range(BACKTRACKS if self.safety is not None else 0):
            q_new = pin.integrate(model, q, delta)
            try:
                ev = self._eval(q_new, x_ref)
            except _Penetration:
                delta = 0.5 * delta
                continue
            if merit is None or _eps_norm(ev, merit[1]) < merit[0]:
                return q_new, ev
            delta = 0.5 * delta
        if merit is not None:
            return None
        q_new = pin.integrate(model, q, delta)
        return q_new, self._eval(q_new, x_ref)

    def _iterate(self, state: KinematicState, k: int) -> StepResult:
        p = self.params
        model = self.robot.model
        q0 = np.array(state.q)
        q = q0
        x_ref = _target_rows(self.task)
        fcd = self.target(k)
        m = self.task.dim
        eps = np.empty(model.nv)
        try:
            ev = self._eval(q, x_ref)
        except _Penetration as err:
            return StepResult(np.zeros(model.nv), "failed", 0, message=str(err))
        self._remember_start(ev[1])
        it, held, relaxed = 0, 0, False
        while True:
            e, JE, _, _, _, _, fc, Jc = ev
            eps[:m] = e
            eps[m:] = fcd - fc
            nrm = float(np.sqrt(eps @ eps))
            if nrm <= p.eps_d:
                status, message = "ok", ""
                break
            if it >= p.max_iter:
                status, message = "max_iter", f"‖ε‖ = {nrm:.3g} > ε_d = {p.eps_d:g} after {it} iterations"
                break
            J_ext = np.vstack([JE, Jc])
            try:
                delta = np.linalg.solve(J_ext, eps)
            except np.linalg.LinAlgError:
                delta = None
            if delta is None or not np.all(np.isfinite(delta)):
                status, message = "singular", f"J_ext is singular at iteration {it} (‖ε‖ = {nrm:.3g})"
                break
            if self.safety is not None:
                # a pair in the way: the Gauss-Newton step min ‖J_ext δ − ε‖ under the distances, within step_limit
                step, held, filtered = self._safe(delta, J_ext, np.full(model.nv, p.step_limit))
                relaxed = relaxed or filtered == "relaxed"
                if held and float(np.abs(step).max()) <= SAFE_STEP_TOL:
                    status, message = "ok", ""  # converged on the safety distances
                    break
                delta = step if step is not delta else delta
            big = float(np.abs(delta).max())
            if big > p.step_limit:
                delta *= p.step_limit / big
            it += 1
            try:
                moved = self._advance(q, delta, x_ref, (nrm, fcd) if held else None)
            except _Penetration as err:
                return StepResult(np.zeros(model.nv), "failed", it, message=str(err))
            if moved is None:
                status, message = "ok", ""  # no step along the safety distances lowers ‖ε‖: converged on them
                break
            q, ev = moved
        dq = pin.difference(model, q0, q)
        info = self._info(q0, q, ev, nrm)
        return self._safety_result(StepResult(dq, status, it, (nrm,), info=info, message=message), held, relaxed)
