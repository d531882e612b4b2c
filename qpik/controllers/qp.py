"""Weighted QP controller: end-effector tracking as the objective, distances and limits as hard rows.

Per sample (shared THEORY §4), with Δq [rad] the decision variable:

    min  ½‖J Δq − e‖²_W + ½ λ‖Δq‖² + ½ w_p‖Δq − k_p (q_ref ⊖ q)‖²  (+ ½ w_g‖Δq + κ_g ∇g‖², optional)
    s.t. −nᵢᵀJᵢ Δq ≤ ξ (dᵢ − d_s)/(d_infl − d_s) − nᵢᵀ v_obs,i dt     for every link × obstacle pair
         q_min ⊖ q ≤ Δq ≤ q_max ⊖ q ;  |Δq| ≤ q̇_max dt

e = x_ref − x (closed loop, the paper's δx of eq. 2.1), J the task Jacobian, W = diag(weights).
The dampers act on all links of the arm (``scenario.links``), not only on control points.

Infeasibility (documented order). The hard problem is solved first. When it has no solution, the
damper rows are softened with slacks w ≥ 0 penalised by ½ρ‖w‖² (``slack_weight``); if that still
fails, the joint position limits are softened too. Velocity limits are never softened: the box
|Δq| ≤ q̇_max dt always contains Δq = 0, so the last relaxation is always feasible. Rows that needed
a slack are named in ``StepResult.conflicts`` and the status is "relaxed". A pair already inside
d_s (or a joint outside its limits) is reported the same way even when the hard rows could be met:
the step is then a recovering motion. When no solve succeeds the step is Δq = 0 with status
"failed" and a message.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from qpik.constraints import Inequality, JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.controllers.base import Controller, StepResult
from qpik.exceptions import InputError
from qpik.kernels import contiguous as _contiguous
from qpik.kernels import qp as _qpk
from qpik.paths import Reference
from qpik.planar import PlanarQP, check_kinematics, select_planar
from qpik.solvers import check_solver, make_solver
from qpik.state import KinematicState
from qpik.tasks import FrameTask

log = logging.getLogger(__name__)

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: a slack (or violation) above this counts as a conflict [m] or [rad]
CONFLICT_TOL = 1e-7


@dataclass(frozen=True)
class QPParams:
    """Parameters of the QP controllers (names as in the JSON's params).

    Attributes:
        d_s: safety distance [m]: no link comes closer to an obstacle (to first order per sample).
        d_infl: influence distance [m]: pairs closer than this get a damper row.
        xi: ξ, the damper's largest approach per sample at d = d_infl [m per sample]; 0 < ξ ≤ d_infl − d_s.
        damping: λ, weight of ½‖Δq‖² [m²/rad²] (keeps the problem strictly convex).
        weights: task row weights W (empty: all 1) [1].
        posture: w_p, weight of the posture term [m²/rad²] (0: off).
        posture_gain: k_p, fraction of the posture error q_ref ⊖ q corrected per sample [1].
        potential: w_g, weight of the term that follows −κ_g ∇g of the EJM objective (0: off; needs
            qpik.potentials).
        potential_gain: κ_g [rad² per unit of g].
        feed_forward: subtract the obstacles' own motion nᵀ v_obs dt in the dampers.
        joint_limits: include joint position limits.
        velocity_limits: include velocity limits.
        velocity_scale: fraction of the URDF's q̇_max allowed [1].
        slack_weight: ρ, weight of ½‖w‖² on slacks when constraints must be relaxed [1/m²].
        kinematics: "auto" (the closed-form planar path of :mod:`qpik.planar` when it applies: a
            planar chain, an xy task, circles, no potential term), "planar" (required) or "pinocchio"
            (always the general path). Both paths give the same Δq up to rounding.
    """

    d_s: float = 0.05
    d_infl: float = 0.3
    xi: float = 0.25
    damping: float = 1e-3
    weights: tuple[float, ...] = ()
    posture: float = 0.0
    posture_gain: float = 0.1
    potential: float = 0.0
    potential_gain: float = 0.01
    feed_forward: bool = True
    joint_limits: bool = True
    velocity_limits: bool = True
    velocity_scale: float = 1.0
    slack_weight: float = 1e6
    kinematics: str = "auto"

    def validate(self) -> None:
        check_kinematics(self.kinematics)
        if not (self.d_s >= 0 and self.d_infl > self.d_s):
            raise InputError(f"need 0 ≤ d_s < d_infl [m], got d_s={self.d_s}, d_infl={self.d_infl}")
        if not (0 < self.xi <= self.d_infl - self.d_s + 1e-12):
            raise InputError(f"xi must be in (0, d_infl - d_s] = (0, {self.d_infl - self.d_s:g}] m, got {self.xi}")
        for name in ("damping", "posture", "posture_gain", "potential", "potential_gain"):
            if getattr(self, name) < 0:
                raise InputError(f"{name} must be ≥ 0, got {getattr(self, name)}")
        if self.damping == 0 and self.posture == 0:
            log.debug("damping = 0: the QP may be only semidefinite")
        if any(w <= 0 for w in self.weights):
            raise InputError(f"weights must be positive, got {list(self.weights)}")
        if not self.slack_weight > 0:
            raise InputError(f"slack_weight must be > 0, got {self.slack_weight}")
        if not self.velocity_scale > 0:
            raise InputError(f"velocity_scale must be > 0, got {self.velocity_scale}")


class TaskTerms:
    """The tracking task's (J, e), with lean paths for a FrameTask (position rows, or the full pose).

    The lean paths read the Jacobian and the placement straight from the state's data and give the
    same values as ``task.jacobian`` and ``task.error``; the reference orientation R_ref R₀ is kept
    while the reference's rotation stays the same object (a path that does not rotate).
    """

    def __init__(self, task, weights: tuple[float, ...]):
        self.task = task
        self.dim = task.dim
        if weights and len(weights) != task.dim:
            raise InputError(f"weights needs {task.dim} entries (one per task row of {task.name}), got {len(weights)}")
        self.w = np.array(weights, dtype=float) if weights else np.ones(task.dim)
        self.sqrt_w = np.sqrt(self.w)
        #: True when every weight is 1 (JᵀW J is then JᵀJ)
        self.unit_weights = bool(np.all(self.w == 1.0))
        frame = isinstance(task, FrameTask)
        self._fast = frame and task.rotation_rows.size == 0
        self._pose = frame and task.rotation_rows.size == 3 and task.position_rows.size == 3
        if self._fast:
            rows = task.position_rows
            contiguous = np.array_equal(rows, np.arange(rows[0], rows[0] + rows.size))
            self._rows = slice(int(rows[0]), int(rows[0]) + rows.size) if contiguous else rows
        if self._fast or self._pose:
            self._fid = task.frame_id
            self._rotation0 = task.rotation0
            self._last_rotation: np.ndarray | None = None
            self._R_ref = None

    def evaluate(self, state: KinematicState, reference: Reference) -> tuple[np.ndarray, np.ndarray]:
        """(J (dim, nv), e = x_ref − x (dim,))."""
        if self._fast:
            data = state.data
            J = pin.getFrameJacobian(state.model, data, self._fid, _LWA)[self._rows]
            e = (reference.position - data.oMf[self._fid].translation)[self._rows]
            return J, e
        if self._pose:
            data = state.data
            M = data.oMf[self._fid]
            rotation = reference.rotation
            if rotation is not self._last_rotation:
                self._R_ref = rotation @ self._rotation0
                self._last_rotation = rotation
            e = np.concatenate((reference.position - M.translation, pin.log3(self._R_ref @ M.rotation.T)))
            return pin.getFrameJacobian(state.model, data, self._fid, _LWA), e
        return self.task.jacobian(state), self.task.error(state, reference)


def potential_gradient_function(scenario):
    """∇g(state) [m⁻¹/rad] of the EJM objective g = Σ 1/d_j over the control points (qpik.potentials).

    Imported lazily: the QP controllers run without qpik.potentials unless a potential term is asked for.

    Raises:
        InputError: qpik.potentials is not available, or the scenario has no control points or obstacles.
    """
    try:
        from qpik.potentials import inverse_distance
    except ImportError:
        raise InputError("potential > 0 needs qpik.potentials.inverse_distance, which is not available") from None
    if not scenario.control_points or not scenario.obstacles:
        raise InputError(f"potential > 0 needs control points and obstacles; scenario {scenario.name!r} lacks them")
    model = scenario.control_point_distances()

    def gradient(state: KinematicState) -> np.ndarray:
        ds = model.evaluate(state)
        return inverse_distance(np.maximum(ds.d, 1e-6), ds.rows).grad

    return gradient


class QPTerms:
    """Everything the QP controllers evaluate per sample: task, dampers, limits (shared by qp and hqp)."""

    def __init__(self, scenario, params: QPParams):
        robot = scenario.robot
        self.nv = robot.nv
        self.dt = scenario.dt
        self.task = TaskTerms(scenario.task(), params.weights)
        self.damper = VelocityDamper(
            scenario.link_distances(),
            params.d_s,
            params.d_infl,
            params.xi,
            feed_forward=params.feed_forward,
            robot_model=robot.model,
        )
        self.joint_limits = JointPositionLimits(robot) if params.joint_limits else None
        self.velocity_limits = VelocityLimits(robot, params.velocity_scale) if params.velocity_limits else None
        self.model = robot.model
        self.vector_joints = robot.vector_joints  # q_ref ⊖ q = q_ref − q, without pin.difference
        self.q_ref = np.array(scenario.q0)
        self.box_names_lo = ()
        self._inf = np.full(self.nv, np.inf)
        self._box_lo, self._box_hi = np.empty(self.nv), np.empty(self.nv)

    def box(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray, object, object]:
        """(lower, upper) of the intersected box [rad], and the two Bounds (or None)."""
        jl = self.joint_limits.evaluate(state, self.dt) if self.joint_limits is not None else None
        vl = self.velocity_limits.evaluate(state, self.dt) if self.velocity_limits is not None else None
        if jl is not None and vl is not None:
            return np.maximum(jl.lower, vl.lower), np.minimum(jl.upper, vl.upper), jl, vl
        b = jl or vl
        if b is None:
            return -self._inf, self._inf, None, None
        return b.lower, b.upper, jl, vl

    def box_arrays(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray, bool]:
        """(lower, upper) of the intersected box [rad], and whether q is outside its limits.

        The hot path of :meth:`box`: no Bounds objects. The velocity box always contains 0, so q lies
        outside a joint limit exactly when the intersected box excludes 0 by more than CONFLICT_TOL.
        With the compiled QP kernel (vector joints: q_lim − q) the arrays are these terms' buffers, valid
        until the next call; otherwise they are new.
        """
        jl, vl = self.joint_limits, self.velocity_limits
        if _qpk is not None and (jl is None or jl._vector):
            lo, hi = self._box_lo, self._box_hi
            limits = (jl._lo, jl._hi) if jl is not None else (None, None)
            vdt = vl.arrays(self.dt)[1] if vl is not None else None
            return lo, hi, _qpk.box(*limits, vdt, state.q, lo, hi, CONFLICT_TOL)
        if jl is not None:
            lo, hi = jl.arrays(state)
            if vl is not None:
                vlo, vhi = vl.arrays(self.dt)
                np.maximum(lo, vlo, out=lo)
                np.minimum(hi, vhi, out=hi)
            outside = bool(lo.max() > CONFLICT_TOL or hi.min() < -CONFLICT_TOL)
            return lo, hi, outside
        if vl is not None:
            vlo, vhi = vl.arrays(self.dt)
            return vlo.copy(), vhi.copy(), False
        return -self._inf, self._inf.copy(), False

    def posture_error(self, state: KinematicState) -> np.ndarray:
        """q_ref ⊖ q [rad] (a new array; q_ref − q when every joint is a vector-space joint)."""
        if self.vector_joints:
            return self.q_ref - state.q
        return pin.difference(self.model, state.q, self.q_ref)


def inside_conflicts(terms: QPTerms, jl, dq: np.ndarray | None = None) -> list[str]:
    """Rows already violated at the current state: pairs inside d_s, joints outside their limits."""
    out = [n for n, d in zip(terms.damper.names, terms.damper.last_d, strict=True) if d < terms.damper.d_s]
    if jl is not None:
        bad = (jl.lower > CONFLICT_TOL) | (jl.upper < -CONFLICT_TOL)
        out += [n for n, b in zip(jl.names, bad, strict=True) if b]
    return out


class SoftSolver:
    """Solve min ½xᵀHx + gᵀx with some inequality rows softened by slacks w ≥ 0 (½ρ‖w‖²).

    Used for relaxation: rows G Δq ≤ h (dampers) get slacks; with ``soft_limits`` the joint
    position limits become rows ±Δq ≤ ±bound with slacks too, and only the velocity box stays hard.
    """

    def __init__(self, solver_name: str | None, nv: int, rows: int, soft_limits: bool, rho: float):
        self.nv, self.rows, self.soft_limits, self.rho = nv, rows, soft_limits, rho
        ns = rows + (2 * nv if soft_limits else 0)
        self.ns = ns
        self.solver = make_solver(solver_name, nv + ns, ns)
        self.solver.declare_equalities(np.zeros(ns, dtype=bool))  # every row an inequality
        self.H = np.zeros((nv + ns, nv + ns))
        self.H[nv:, nv:] = rho * np.eye(ns)
        self.g = np.zeros(nv + ns)
        self.A = np.zeros((ns, nv + ns))
        self.A[:, nv:] = -np.eye(ns)
        if soft_limits:
            self.A[rows : rows + nv, :nv] = np.eye(nv)
            self.A[rows + nv :, :nv] = -np.eye(nv)
        self.l = np.full(ns, -np.inf)
        self.u = np.empty(ns)
        self.lb = np.zeros(nv + ns)
        self.ub = np.full(nv + ns, np.inf)

    def solve(self, H, g, G, h, lo, hi, jl_lo=None, jl_hi=None):
        nv, r = self.nv, self.rows
        self.H[:nv, :nv] = H
        self.g[:nv] = g
        self.A[:r, :nv] = G
        self.u[:r] = h
        self.lb[:nv] = lo
        self.ub[:nv] = hi
        if self.soft_limits:
            self.u[r : r + nv] = jl_hi
            self.u[r + nv :] = -jl_lo
        sol = self.solver.solve(self.H, self.g, self.A, self.l, self.u, self.lb, self.ub)
        return sol


class QPController(Controller):
    """One weighted QP per sample (module doc)."""

    name = "qp"
    Params = QPParams
    uses_solver = True

    def __init__(self, scenario, params=None, solver=None):
        super().__init__(scenario, params, solver)
        self.solver_name = check_solver(solver)
        self.terms = QPTerms(scenario, self.params)
        self._planar = select_planar(
            self.params.kinematics, lambda: PlanarQP(scenario, self.terms, self.params), f"qp on {scenario.name!r}"
        )
        self._setup()

    def _setup(self) -> None:
        p, nv = self.params, self.terms.nv
        self.m = len(self.terms.damper.names)
        self.solver = make_solver(self.solver_name, nv, self.m)
        self.solver.declare_equalities(np.zeros(self.m, dtype=bool))  # damper rows: inequalities only
        self._soft: dict[bool, SoftSolver] = {}
        self._l = np.full(self.m, -np.inf)
        self._reg_value = p.damping + p.posture + (p.potential if p.potential > 0 else 0.0)
        self._reg = self._reg_value * np.eye(nv)
        self._posture_coef = p.posture * p.posture_gain
        self._H, self._g = np.empty((nv, nv)), np.empty(nv)
        self._A0 = np.zeros((0, nv))
        self._potential = potential_gradient_function(self.scenario) if p.potential > 0 else None
        self.last_feasible = np.zeros(nv)

    def reset(self, state: KinematicState) -> None:
        self.solver.reset()
        for s in self._soft.values():
            s.solver.reset()
        if self._planar is not None:
            state.lazy = True  # the planar step reads only q: Pinocchio runs when someone reads its data

    def set_obstacles(self, obstacles) -> None:
        """Obstacles moved: the dampers follow (the problem is rebuilt if the number of pairs changed)."""
        self.terms.damper.set_obstacles(obstacles)
        if self._planar is not None:
            try:
                self._planar.set_obstacles(self.terms.damper.distances.obstacles)
            except InputError as err:
                log.debug("qp: general path from now on (%s)", err)
                self._planar = None
        if len(self.terms.damper.names) != self.m:
            self._setup()

    def objective(self, state: KinematicState, reference: Reference) -> tuple[np.ndarray, np.ndarray]:
        """(H, g) of the QP's cost ½ΔqᵀHΔq + gᵀΔq at ``state`` (with the compiled QP kernel: the
        controller's buffers, valid until the next call)."""
        p = self.params
        task = self.terms.task
        J, e = task.evaluate(state, reference)
        if _qpk is not None:
            H, g = self._H, self._g
            posture = self.terms.posture_error(state) if p.posture > 0 else None
            w = None if task.unit_weights else task.w
            _qpk.ls_objective(_contiguous(J), _contiguous(e), w, self._reg_value, self._posture_coef, posture, H, g)
            if self._potential is not None:
                g += (p.potential * p.potential_gain) * self._potential(state)
            return H, g
        if task.unit_weights:
            JtW = J.T
            H = JtW @ J
        else:
            JtW = J.T * task.w
            H = JtW @ J
        H += self._reg
        g = JtW @ e
        np.negative(g, out=g)
        if p.posture > 0:
            g -= self._posture_coef * self.terms.posture_error(state)
        if self._potential is not None:
            g += (p.potential * p.potential_gain) * self._potential(state)
        return H, g

    def step(self, state: KinematicState, reference: Reference) -> StepResult:
        terms = self.terms
        if self._planar is not None:
            return self._step_planar(state, reference)
        H, g = self.objective(state, reference)
        lo, hi, outside = terms.box_arrays(state)
        if self.m:
            ineq = terms.damper.evaluate(state, terms.dt)
            sol = self.solver.solve(H, g, ineq.G, self._l, ineq.h, lo, hi)
            inside = outside or terms.damper.last_d.min() < terms.damper.d_s
        else:
            ineq = None
            sol = self.solver.solve(H, g, self._A0, self._l, self._l, lo, hi)
            inside = outside
        if sol.ok:
            return self._accepted(state, sol, inside)
        if ineq is None:
            ineq = terms.damper.evaluate(state, terms.dt)
        _, _, jl, vl = terms.box(state)
        return self._relax(H, g, ineq, lo, hi, jl, vl, sol)

    def _step_planar(self, state: KinematicState, reference: Reference) -> StepResult:
        """:meth:`step` with every term from :class:`qpik.planar.PlanarQP` (same QP, same solver)."""
        terms = self.terms
        pt = self._planar.evaluate(state.q, reference.position)
        if self.m:
            terms.damper.last_d = pt.d
            sol = self.solver.solve(pt.H, pt.g, pt.G, self._l, pt.h, pt.lower, pt.upper)
            inside = pt.outside or pt.d_min < terms.damper.d_s
        else:
            sol = self.solver.solve(pt.H, pt.g, self._A0, self._l, self._l, pt.lower, pt.upper)
            inside = pt.outside
        if sol.ok:
            return self._accepted(state, sol, inside)
        _, _, jl, vl = terms.box(state)
        return self._relax(pt.H, pt.g, Inequality(pt.G, pt.h, terms.damper.names), pt.lower, pt.upper, jl, vl, sol)

    def _accepted(self, state: KinematicState, sol, inside: bool) -> StepResult:
        """The step of a successful hard solve; rows already violated at ``state`` make it "relaxed"."""
        dq = sol.x
        self.last_feasible = dq
        conflicts = inside_conflicts(self.terms, self._joint_bounds(state)) if inside else None
        if conflicts:
            return StepResult(
                dq,
                "relaxed",
                sol.iterations,
                conflicts=tuple(conflicts),
                message="recovering: rows violated at the current state: " + ", ".join(conflicts),
            )
        return StepResult(dq, "ok", sol.iterations)

    def _joint_bounds(self, state: KinematicState):
        jl = self.terms.joint_limits
        return jl.evaluate(state, self.terms.dt) if jl is not None else None

    def _relax(self, H, g, ineq, lo, hi, jl, vl, first) -> StepResult:
        terms, p = self.terms, self.params
        iterations = first.iterations
        for soft_limits in (False, True):
            if soft_limits and jl is None:
                break
            soft = self._soft.get(soft_limits)
            if soft is None:
                soft = SoftSolver(self.solver_name, terms.nv, self.m, soft_limits, p.slack_weight)
                self._soft[soft_limits] = soft
            if soft_limits:
                vlo = vl.lower if vl is not None else np.full(terms.nv, -np.inf)
                vhi = vl.upper if vl is not None else np.full(terms.nv, np.inf)
                sol = soft.solve(H, g, ineq.G, ineq.h, vlo, vhi, jl.lower, jl.upper)
            else:
                sol = soft.solve(H, g, ineq.G, ineq.h, lo, hi)
            iterations += sol.iterations
            if not sol.ok:
                continue
            dq = sol.x[: terms.nv]
            w = sol.x[terms.nv :]
            names = [n for n, s in zip(ineq.names, w[: self.m], strict=True) if s > CONFLICT_TOL]
            if soft_limits:
                wl = np.maximum(w[self.m : self.m + terms.nv], w[self.m + terms.nv :])
                names += [n for n, s in zip(jl.names, wl, strict=True) if s > CONFLICT_TOL]
            for n in inside_conflicts(terms, jl):
                if n not in names:
                    names.append(n)
            self.last_feasible = dq
            what = "dampers and joint limits" if soft_limits else "dampers"
            return StepResult(
                dq,
                "relaxed",
                iterations,
                conflicts=tuple(names),
                message=f"hard rows infeasible ({first.status}); relaxed {what}: " + ", ".join(names),
            )
        conflicts = tuple(inside_conflicts(terms, jl))
        return StepResult(
            np.zeros(terms.nv),
            "failed",
            iterations,
            conflicts=conflicts,
            message=f"no QP solution ({first.status}), even relaxed; Δq = 0",
        )
