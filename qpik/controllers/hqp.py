"""Strictly prioritised QP (HQP): an ordered list of levels solved as a cascade with frozen slacks.

Kanoun, Lamiraux & Wieber 2011 (shared THEORY §4): level k solves

    min ½‖w_k‖² (+ ½‖W^{1/2}(A_k Δq − b_k)‖² for its equality tasks) + ½ε‖Δq‖²
    s.t. G_k Δq − w_k ≤ h_k            (the level's own inequalities, softened)
         G_j Δq ≤ h_j + w_j*  for j < k (inequalities of higher levels, slacks frozen)
         A_j Δq = A_j Δq_j*   for j < k (equality tasks of higher levels, residual frozen)

so a lower level can never degrade a higher one. Inequalities are allowed at any level. A level is
a "+"-joined set of items; ``levels`` is their ordered list (any number ≥ 2):

- ``dampers``: the velocity dampers of every link × obstacle pair ([m] per sample, see qpik.constraints);
- ``limits`` (= ``joint_limits`` + ``velocity_limits``): the joint position and velocity boxes [rad];
- ``tracking``: the end-effector task J Δq = e [m];
- ``posture``: Δq = k_p (q_ref ⊖ q) [rad] (q_ref = the scenario's q0);
- ``potential``: Δq = −κ_g ∇g, the EJM objective's descent (needs qpik.potentials).

Default stack (paper scene): ``dampers+limits``, ``tracking``, ``posture``. When the point reached
by the levels above already satisfies an inequality-only level, its slacks are zero without a
solve (exact: the minimum of ½‖w‖² is 0). A level-1 slack > 0 means the hard set was infeasible:
its rows are named in ``StepResult.conflicts`` with status "relaxed". Residuals: each level's
‖violation‖ (inequalities) plus weighted task error, at the returned Δq, in ``StepResult.residuals``
and ``info['residual_level1']``, ….

Per sample the cascade (:meth:`HQPController.step`) evaluates every item once and fills buffers laid
out at construction (each level's H, g, A, bounds, solver workspace; the frozen rows of the levels
above). An equality level without inequalities of its own is first solved in closed form, as the
equality-constrained QP

    min ½‖E Δq − b‖² + ½ε‖Δq‖²   s.t.  F Δq = f (frozen equalities),  G_A Δq = u_A,

where G_A are the frozen pair rows of a guessed active set (a warm start: the rows found at their bound
by the level above, or at the previous sample; empty while every pair row is inactive, h = +inf). That
point is accepted when the KKT conditions of the level's QP hold — the multipliers of the G_A rows are
≥ 0, every other pair row and the box are met, F Δq = f to 1e-9 — which, the QP being strictly convex,
makes it the level's solution; otherwise the QP backend solves the level and its active set becomes the
next guess. The closed form and the residuals run in C (qpik/_qp_kernel.c) when the extension is
built; without it the same cascade runs on numpy, with the closed form (KKT system of the objective and
the frozen equalities, box checked) only where no pair row is active.
:meth:`HQPController.step_reference` is the plain cascade (every level's rows stacked anew and
solved), the same Δq to solver tolerance.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpik.controllers.base import Controller, StepResult
from qpik.controllers.qp import CONFLICT_TOL, QPParams, QPTerms, inside_conflicts, potential_gradient_function
from qpik.exceptions import InputError, UnknownNameError
from qpik.kernels import contiguous as _contiguous
from qpik.kernels import qp as _qpk
from qpik.paths import Reference
from qpik.planar import PlanarQP, select_planar
from qpik.solvers import check_solver, make_solver
from qpik.state import KinematicState

log = logging.getLogger(__name__)

LEVEL_ITEMS = ("dampers", "limits", "joint_limits", "velocity_limits", "tracking", "posture", "potential")
_EQUALITY_ITEMS = ("tracking", "posture", "potential")


@dataclass(frozen=True)
class HQPParams(QPParams):
    """QPParams plus the priority stack.

    Attributes:
        levels: ordered levels, highest priority first; each a "+"-joined set of LEVEL_ITEMS.
        posture_gain: k_p, fraction of q_ref ⊖ q corrected per sample by the posture level [1].
    """

    levels: tuple[str, ...] = ("dampers+limits", "tracking", "posture")
    posture_gain: float = 0.05

    def validate(self) -> None:
        super().validate()
        if len(self.levels) < 2:
            raise InputError(f"levels needs at least 2 levels, got {list(self.levels)}")
        seen: set[str] = set()
        for level in self.levels:
            items = [i.strip() for i in level.split("+") if i.strip()]
            if not items:
                raise InputError(f"empty level in {list(self.levels)}")
            for item in items:
                if item not in LEVEL_ITEMS:
                    raise UnknownNameError("HQP level item", item, LEVEL_ITEMS)
                expanded = ("joint_limits", "velocity_limits") if item == "limits" else (item,)
                for e in expanded:
                    if e in seen:
                        raise InputError(f"{e!r} appears in more than one level of {list(self.levels)}")
                    seen.add(e)


def parse_levels(levels: tuple[str, ...]) -> list[tuple[str, ...]]:
    """Levels as tuples of items, with ``limits`` expanded."""
    out = []
    for level in levels:
        items: list[str] = []
        for item in (i.strip() for i in level.split("+") if i.strip()):
            items.extend(("joint_limits", "velocity_limits") if item == "limits" else (item,))
        out.append(tuple(items))
    return out


@dataclass(frozen=True)
class LevelRows:
    """One level's rows at a sample: soft inequalities G Δq ≤ h, box, equality tasks A Δq = b."""

    G: np.ndarray
    h: np.ndarray
    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    box_names: tuple[str, ...]
    A: np.ndarray
    b: np.ndarray
    w: np.ndarray


try:  # LAPACK through scipy (a dependency of qpsolvers): ≈1 µs against ≈4 µs for np.linalg.solve's wrapper
    from scipy.linalg.lapack import dgesv as _dgesv
    from scipy.linalg.lapack import dposv as _dposv

    def _spd_solve(H: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, int]:
        """x with H x = b for H symmetric positive definite; info ≠ 0 when H is not."""
        _, x, info = _dposv(H, b)
        return x, info

    def _solve(K: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, int]:
        """x with K x = b (LU with partial pivoting); info ≠ 0 when K is singular."""
        _, _, x, info = _dgesv(K, b)
        return x, info

except ImportError:  # pragma: no cover - scipy is installed with qpsolvers

    def _spd_solve(H: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, int]:
        try:
            return np.linalg.solve(H, b), 0
        except np.linalg.LinAlgError:
            return b, 1

    _solve = _spd_solve  # type: ignore[assignment]  # (H, b) for the (K, b) of the scipy variant


def _within(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> bool:
    """lower ≤ x ≤ upper entrywise (False for a NaN), on Python floats: for the few entries of a Δq
    this costs a third of the numpy comparisons."""
    return all(a <= v <= b for v, a, b in zip(x.tolist(), lower.tolist(), upper.tolist(), strict=False))


@dataclass(eq=False)
class _LevelPlan:
    """One level's fixed layout (sizes, row offsets) and its per-sample buffers (see HQPController._plan)."""

    k: int
    items: tuple[str, ...]
    dampers: bool
    box: tuple[str, ...]
    eq: tuple[str, ...]
    n_in: int
    n_box: int
    n_eq: int
    ns: int
    mi: int
    me: int
    n: int
    m: int
    # the per-sample buffers (arrays), allocated by HQPController._plan
    H: Any = None
    g: Any = None
    A: Any = None
    lo: Any = None
    up: Any = None
    lb: Any = None
    ub: Any = None
    E: Any = None
    w: Any = None
    b: Any = None
    K: Any = None
    rhs: Any = None
    tracking: slice | None = None
    identity_only: bool = False
    unit_weights: bool = True
    single_identity: bool = False
    Ec: Any = None
    bc: Any = None
    closed_form: bool = False
    solver: Any = None
    own_rows: Any = None
    own_values: Any = None
    above_rows: Any = None
    above_values: Any = None


class HQPController(Controller):
    """Strict priorities by a cascade of QPs (module doc)."""

    name = "hqp"
    Params = HQPParams
    uses_solver = True

    def __init__(self, scenario, params=None, solver=None):
        super().__init__(scenario, params, solver)
        self.solver_name = check_solver(solver)
        qp_fields = {f.name for f in dataclasses.fields(QPParams)}
        base = QPParams(**{k: v for k, v in dataclasses.asdict(self.params).items() if k in qp_fields})
        self.terms = QPTerms(scenario, base)
        self.levels = parse_levels(self.params.levels)
        self.nv = self.terms.nv
        used = {i for lv in self.levels for i in lv}
        if "joint_limits" not in used:
            self.terms.joint_limits = None
        if "velocity_limits" not in used:
            self.terms.velocity_limits = None
        self._potential: Any = potential_gradient_function(scenario) if "potential" in used else None
        #: the closed-form planar terms (dampers, box) of qpik.planar, or None (``kinematics``)
        self._planar = select_planar(
            self.params.kinematics, lambda: PlanarQP(scenario, self.terms, base), f"hqp on {scenario.name!r}"
        )
        self._solvers: dict[tuple, Any] = {}
        self._eye = np.eye(self.nv)
        self._eps = float(self.params.damping)
        self._reg = self._eps * self._eye
        self._empty_rows = np.zeros((0, self.nv))
        self._uses_tracking = "tracking" in used
        self._limits_together = any(
            len([i for i in lv if i in ("joint_limits", "velocity_limits")]) == 2 for lv in self.levels
        )
        self._uses_posture = "posture" in used
        self._box_lo = np.full(self.nv, -np.inf)
        self._box_hi = np.full(self.nv, np.inf)
        self._residual_names = tuple(f"residual_level{i + 1}" for i in range(len(self.levels)))
        self._plan()

    def reset(self, state: KinematicState) -> None:
        self._active.fill(0.0)
        for s in self._solvers.values():
            s.reset()
        for lp in self._plans:
            if lp.solver is not None:
                lp.solver.reset()

    def set_obstacles(self, obstacles) -> None:
        """Obstacles moved: the dampers follow (solvers are rebuilt if the number of pairs changed)."""
        before = len(self.terms.damper.names)
        self.terms.damper.set_obstacles(obstacles)
        if self._planar is not None:
            try:
                self._planar.set_obstacles(self.terms.damper.distances.obstacles)
            except InputError as err:
                log.debug("hqp: general path from now on (%s)", err)
                self._planar = None
        if len(self.terms.damper.names) != before:
            self._solvers.clear()
            self._plan()

    def _solver(self, key: tuple, n: int, m: int):
        s = self._solvers.get(key)
        if s is None or s.n != n or s.m != m:
            s = self._solvers[key] = make_solver(self.solver_name, n, m)
        return s

    # ----------------------------------------------------------------- rows
    def level_rows(self, state: KinematicState, reference: Reference) -> list[LevelRows]:
        """Every level's rows at ``state``."""
        t, nv = self.terms, self.nv
        cache: dict[str, Any] = {}
        out = []
        inf = np.full(nv, np.inf)
        for items in self.levels:
            Gs, hs = [], []
            names: list[str] = []
            box_names: tuple[str, ...]
            lower, upper, box_names = -inf, inf, ()
            As, bs, ws = [], [], []
            for item in items:
                if item == "dampers":
                    ineq = t.damper.evaluate(state, t.dt)
                    Gs.append(ineq.G)
                    hs.append(ineq.h)
                    names.extend(ineq.names)
                elif item in ("joint_limits", "velocity_limits"):
                    c: Any = t.joint_limits if item == "joint_limits" else t.velocity_limits
                    bnd = c.evaluate(state, t.dt)
                    cache[item] = bnd
                    if box_names:
                        tighter_lo, tighter_hi = bnd.lower > lower, bnd.upper < upper
                        box_names = tuple(
                            b if (lo or hi) else a
                            for a, b, lo, hi in zip(box_names, bnd.names, tighter_lo, tighter_hi, strict=True)
                        )
                    else:
                        box_names = bnd.names
                    lower, upper = np.maximum(lower, bnd.lower), np.minimum(upper, bnd.upper)
                elif item == "tracking":
                    J, e = t.task.evaluate(state, reference)
                    As.append(J)
                    bs.append(e)
                    ws.append(t.task.w)
                elif item == "posture":
                    As.append(self._eye)
                    bs.append(self.params.posture_gain * t.posture_error(state))
                    ws.append(np.ones(nv))
                elif item == "potential":
                    As.append(self._eye)
                    bs.append(-self.params.potential_gain * self._potential(state))
                    ws.append(np.ones(nv))
            G = np.vstack(Gs) if len(Gs) > 1 else (Gs[0] if Gs else self._empty_rows)
            h = np.concatenate(hs) if len(hs) > 1 else (hs[0] if hs else np.zeros(0))
            A = np.vstack(As) if len(As) > 1 else (As[0] if As else self._empty_rows)
            b = np.concatenate(bs) if len(bs) > 1 else (bs[0] if bs else np.zeros(0))
            w = np.concatenate(ws) if len(ws) > 1 else (ws[0] if ws else np.zeros(0))
            out.append(LevelRows(G, h, tuple(names), lower, upper, box_names, A, b, w))
        self._bounds_cache = cache
        return out

    @staticmethod
    def level_residual(rows: LevelRows, dq: np.ndarray) -> float:
        """‖max(0, G Δq − h)‖ ⊕ box violation ⊕ ‖W^{1/2}(A Δq − b)‖ (Euclidean norm of all parts)."""
        total = 0.0
        if len(rows.h):
            v = np.maximum(rows.G @ dq - rows.h, 0.0)
            total += float(v @ v)
        if rows.box_names:
            v = np.maximum(np.maximum(rows.lower - dq, dq - rows.upper), 0.0)
            total += float(v @ v)
        if len(rows.b):
            r = rows.A @ dq - rows.b
            total += float(r @ (rows.w * r))
        return float(np.sqrt(total))

    # ----------------------------------------------------------------- lean cascade: layout
    def _plan(self) -> None:
        """Lay out every level's QP once (sizes are fixed: pairs, task rows, joints) and its buffers."""
        nv, t = self.nv, self.terms
        m_d = len(t.damper.names)
        inf = np.inf
        plans: list[_LevelPlan] = []
        mi = me = 0  # frozen inequality and equality rows before the level
        for k, items in enumerate(self.levels):
            box = tuple(i for i in items if i in ("joint_limits", "velocity_limits"))
            eq = tuple(i for i in items if i in _EQUALITY_ITEMS)
            n_in = m_d if "dampers" in items else 0
            n_box = nv if box else 0
            n_eq = sum(t.task.dim if i == "tracking" else nv for i in eq)
            ns = n_in + 2 * n_box
            n, m = nv + ns, mi + me + ns
            lp = _LevelPlan(k, items, "dampers" in items, box, eq, n_in, n_box, n_eq, ns, mi, me, n, m)
            lp.H = np.zeros((n, n))
            if ns:
                lp.H[nv:, nv:] = np.eye(ns)
            if not eq:  # an inequality-only level minimises its slacks; the tiny ε only picks a minimiser
                lp.H[:nv, :nv] = 1e-9 * self._eye
            lp.g = np.zeros(n)
            lp.A = np.zeros((m, n))
            lp.lo = np.full(m, -inf)
            lp.up = np.full(m, inf)
            r = mi + me
            if n_in:
                lp.A[r : r + n_in, nv : nv + n_in] = -np.eye(n_in)
                r += n_in
            if n_box:
                lp.A[r : r + nv, :nv] = -self._eye
                lp.A[r : r + nv, nv + n_in : nv + n_in + nv] = -self._eye
                lp.A[r + nv : r + 2 * nv, :nv] = self._eye
                lp.A[r + nv : r + 2 * nv, nv + n_in + nv :] = -self._eye
            lp.lb = np.zeros(n)
            lp.ub = np.full(n, inf)
            # equality rows of this level, as they are frozen for the levels below (posture/potential: I)
            lp.E = np.zeros((n_eq, nv))
            lp.w = np.ones(n_eq)
            lp.b = np.zeros(n_eq)
            r = 0
            for item in eq:
                if item == "tracking":
                    lp.tracking = slice(r, r + t.task.dim)
                    lp.w[lp.tracking] = t.task.w
                    r += t.task.dim
                else:
                    lp.E[r : r + nv] = self._eye
                    r += nv
            lp.identity_only = bool(eq) and "tracking" not in eq
            lp.single_identity = lp.identity_only and n_eq == nv
            lp.unit_weights = bool(np.all(lp.w == 1.0))
            if lp.identity_only:  # H = (k + ε) I, constant
                lp.H[:nv, :nv] = self._reg + (n_eq // nv) * self._eye
            # the closed form pays off when checking it costs little: no pair rows of its own, and the
            # frozen pair rows only in samples where every one of them is inactive (``step``)
            lp.closed_form = bool(eq) and not ns
            if lp.closed_form and me:
                lp.K = np.zeros((nv + me, nv + me))
                lp.K[:nv, :nv] = lp.H[:nv, :nv]
                lp.rhs = np.zeros(nv + me)
            lp.solver = None
            plans.append(lp)
            mi += n_in
            me += n_eq
        self._plans = plans
        #: the warm active set of the frozen pair rows (1.0: at its bound), kept from level to level and
        #: from sample to sample (qpik/_qp_kernel.c's level_qp)
        self._active = np.zeros(m_d)
        self._frozen_G = np.zeros((mi, nv))
        self._frozen_up = np.full(mi, inf)
        self._frozen_E = np.zeros((me, nv))
        self._frozen_f = np.zeros(me)
        for lp in plans:
            if lp.single_identity:
                self._frozen_E[lp.me : lp.me + nv] = self._eye
            # views: the rows this level freezes, and the frozen rows of the levels above it
            lp.own_rows = self._frozen_E[lp.me : lp.me + lp.n_eq]
            lp.own_values = self._frozen_f[lp.me : lp.me + lp.n_eq]
            lp.above_rows, lp.above_values = self._frozen_E[: lp.me], self._frozen_f[: lp.me]

    def _level_solver(self, lp: _LevelPlan):
        if lp.solver is None or lp.solver.n != lp.n or lp.solver.m != lp.m:
            lp.solver = make_solver(self.solver_name, lp.n, lp.m)
            equalities = np.zeros(lp.m, dtype=bool)  # the frozen task rows of the levels above
            equalities[lp.mi : lp.mi + lp.me] = True
            lp.solver.declare_equalities(equalities)
        return lp.solver

    # ----------------------------------------------------------------- lean cascade: step
    def step(self, state: KinematicState, reference: Reference) -> StepResult:
        """One sample of the cascade (module doc): Δq, per-level residuals, level-1 conflicts."""
        t, nv, p = self.terms, self.nv, self.params
        plans = self._plans
        lower: Any
        upper: Any
        rows: Any
        x_cf: Any
        # every item once
        planar_box = None
        if self._planar is not None:
            pt = self._planar.evaluate(state.q, reference.position)
            G_all, h_all = pt.G, pt.h
            planar_box = (pt.lower, pt.upper)
            if len(t.damper.names):
                t.damper.last_d = pt.d
            else:
                G_all = h_all = None
        elif len(t.damper.names):
            ineq = t.damper.evaluate(state, t.dt)
            G_all, h_all = ineq.G, ineq.h
        else:
            G_all = h_all = None
        J = e = None
        if self._uses_tracking:
            J, e = (pt.J, pt.e) if self._planar is not None else t.task.evaluate(state, reference)
        posture = p.posture_gain * t.posture_error(state) if self._uses_posture else None
        potential = -p.potential_gain * self._potential(state) if self._potential is not None else None
        jl_lo = jl_hi = None
        if t.joint_limits is not None and not (planar_box is not None and self._limits_together):
            jl_lo, jl_hi = t.joint_limits.arrays(state)
        vl = t.velocity_limits.arrays(t.dt) if t.velocity_limits is not None else None
        frozen_G, frozen_up, frozen_E, frozen_f = self._frozen_G, self._frozen_up, self._frozen_E, self._frozen_f
        box_lo, box_hi = self._box_lo, self._box_hi
        box_fresh = True  # box_lo, box_hi not set yet this sample (±inf)
        # the frozen pair rows: the dampers' own (G, h) while their level is met without slack
        frozen_rows = (G_all, h_all)
        # every pair row inactive (h = +inf: every d ≥ d_infl): they bound nothing, as if absent
        pairs_idle = h_all is None or not len(h_all) or min(h_all.tolist()) == math.inf
        if pairs_idle and len(self._active):
            self._active.fill(0.0)  # no row can be at its bound: the warm active set starts empty
        x = None  # Δq of the levels solved so far (None: 0, nothing solved yet)
        iterations = 0
        conflicts: list[str] = []
        boxes = []
        outside = None  # q outside its joint limits (the joint box excludes 0)
        for lp in plans:
            mi, me = lp.mi, lp.me
            lower = upper = None
            if lp.n_box:
                if planar_box is not None and len(lp.box) == 2:
                    lower, upper = planar_box  # max(q_min − q, −q̇_max dt), min(q_max − q, q̇_max dt)
                else:
                    lower, upper = self._level_box(lp.box, jl_lo, jl_hi, vl)
                lo_max, hi_min = max(lower.tolist()), min(upper.tolist())
                if outside is None and "joint_limits" in lp.box:
                    # the velocity box holds 0, so the intersected box excludes 0 iff the joint box does
                    outside = lo_max > CONFLICT_TOL or hi_min < -CONFLICT_TOL
            boxes.append((lower, upper))
            objective = False  # lp.H, lp.g filled for this sample
            if lp.eq:
                self._level_tasks(lp, J, e, posture, potential)
            else:  # inequality-only: zero slack without a solve when x meets the rows
                if x is None:  # at Δq = 0: G·0 ≤ h + tol and lower − tol ≤ 0 ≤ upper + tol
                    ok = not lp.n_in or min(h_all.tolist()) >= -CONFLICT_TOL
                    if ok and lp.n_box:
                        ok = lo_max <= CONFLICT_TOL and hi_min >= -CONFLICT_TOL
                else:
                    ok = not lp.n_in or bool(np.all(G_all @ x <= h_all + CONFLICT_TOL))
                    if ok and lp.n_box:
                        ok = _within(x, lower - CONFLICT_TOL, upper + CONFLICT_TOL)
                if ok:
                    if lp.n_box:
                        if box_fresh:
                            box_lo[:] = lower
                            box_hi[:] = upper
                            box_fresh = False
                        else:
                            np.maximum(box_lo, lower, out=box_lo)
                            np.minimum(box_hi, upper, out=box_hi)
                    continue
            if box_fresh:
                box_lo.fill(-np.inf)
                box_hi.fill(np.inf)
                box_fresh = False
            if lp.closed_form and lp.unit_weights and _qpk is not None:
                # compiled: the level on the warm active set of the frozen pair rows (none while all idle)
                x_cf = np.empty(nv)
                frozen = (lp.above_rows, lp.above_values) if me else (None, None)
                rows = (*frozen_rows, self._active) if mi and not pairs_idle else (None, None, None)
                if _qpk.level_qp(lp.Ec, lp.bc, self._eps, *frozen, *rows, box_lo, box_hi, x_cf) == 1:
                    x = x_cf
                    self._freeze_equalities(lp, x)
                    continue
            elif lp.closed_form and (not mi or pairs_idle):
                x_cf = self._closed_form(lp, frozen_E[:me], frozen_f[:me])
                objective = True
                if x_cf is not None:
                    x = x_cf
                    self._freeze_equalities(lp, x)
                    continue
            if lp.eq and not objective:
                self._level_objective(lp)
            sol = self._solve_planned(lp, G_all, h_all, lower, upper, frozen_rows)
            iterations += sol.iterations
            if not sol.ok:
                x0 = np.zeros(nv) if x is None else x
                return self._fallback(lp.k, sol, self.level_rows(state, reference), iterations, x0)
            x = sol.x[:nv]
            slack = sol.x[nv:]
            if mi and _qpk is not None:  # the rows at their bound: the next level's (or sample's) guess
                G_f, up_f = frozen_rows
                self._active[:] = G_f @ x >= up_f - 1e-9
            if lp.n_in:
                w_in = slack[: lp.n_in]
                frozen_G[mi : mi + lp.n_in] = G_all
                frozen_up[mi : mi + lp.n_in] = h_all + w_in
                frozen_rows = (frozen_G, frozen_up)
                if lp.k == 0:
                    conflicts += [n for n, s in zip(t.damper.names, w_in, strict=True) if s > CONFLICT_TOL]
            if lp.n_box:
                n_in = lp.n_in
                w_lo, w_hi = slack[n_in : n_in + nv], slack[n_in + nv :]
                np.maximum(box_lo, lower - w_lo, out=box_lo)
                np.minimum(box_hi, upper + w_hi, out=box_hi)
                if lp.k == 0:
                    names = self._box_names(lp.box, state)
                    conflicts += [n for n, a, b in zip(names, w_lo, w_hi, strict=True) if max(a, b) > CONFLICT_TOL]
            if lp.eq:
                self._freeze_equalities(lp, x)
        if x is None:
            x = np.zeros(nv)
        for n in self._inside_lean(state, outside):
            if n not in conflicts:
                conflicts.append(n)
        if _qpk is not None:  # :meth:`_residual`, inlined: one compiled call per level
            sq, eye, rows = _qpk.residual_sq, self._eye, (G_all, h_all) if not pairs_idle else (None, None)
            residuals = tuple(
                math.sqrt(
                    sq(
                        x,
                        *(rows if lp.n_in else (None, None)),
                        *box,
                        (eye if lp.single_identity else lp.Ec) if lp.eq else None,
                        lp.bc if lp.eq else None,
                        None if lp.unit_weights else lp.w,
                    )
                )
                for lp, box in zip(plans, boxes, strict=True)
            )
        else:
            residuals = tuple(
                self._residual(lp, x, G_all, h_all, box, pairs_idle) for lp, box in zip(plans, boxes, strict=True)
            )
        info = dict(zip(self._residual_names, residuals, strict=True))
        if conflicts:
            message = "level-1 rows relaxed or violated: " + ", ".join(conflicts)
            return StepResult(x, "relaxed", max(iterations, 1), residuals, tuple(conflicts), info, message)
        return StepResult(x, "ok", max(iterations, 1), residuals, (), info, "")

    def _freeze_equalities(self, lp: _LevelPlan, x: np.ndarray) -> None:
        """Freeze the level's equalities for the levels below: E Δq = E Δq* (into the level's views of the
        frozen rows, ``lp.own_rows``, ``lp.own_values``)."""
        if lp.single_identity:
            lp.own_values[:] = x  # E = I (set once in the frozen rows)
            return
        lp.own_rows[:] = lp.Ec
        np.matmul(lp.Ec, x, out=lp.own_values)

    def _level_box(self, box, jl_lo, jl_hi, vl):
        """(lower, upper) of a level's box items [rad] (new arrays or read-only cached ones)."""
        if box == ("velocity_limits",):
            return vl
        if box == ("joint_limits",):
            return jl_lo, jl_hi
        return np.maximum(jl_lo, vl[0]), np.minimum(jl_hi, vl[1])

    def _box_names(self, box, state) -> tuple[str, ...]:
        """Per joint, the name of the item that bounds it (as :meth:`level_rows` names it)."""
        t = self.terms
        lower: Any = None
        upper: Any = None
        names: tuple[str, ...] = ()
        for item in box:
            c: Any = t.joint_limits if item == "joint_limits" else t.velocity_limits
            bnd = c.evaluate(state, t.dt)
            if names:
                names = tuple(
                    b if (lo or hi) else a
                    for a, b, lo, hi in zip(names, bnd.names, bnd.lower > lower, bnd.upper < upper, strict=True)
                )
                lower, upper = np.maximum(lower, bnd.lower), np.minimum(upper, bnd.upper)
            else:
                names, lower, upper = bnd.names, bnd.lower, bnd.upper
        return names

    def _level_tasks(self, lp: _LevelPlan, J, e, posture, potential) -> None:
        """The level's equality rows E Δq = b of this sample (``lp.Ec``, ``lp.bc``)."""
        nv = self.nv
        if len(lp.eq) == 1:
            item = lp.eq[0]
            if item == "tracking":  # contiguous: the compiled kernel reads it in place
                lp.Ec, lp.bc = _contiguous(J), _contiguous(e)
            else:
                lp.Ec, lp.bc = lp.E, (posture if item == "posture" else potential)
        else:
            b = lp.b
            r = 0
            for item in lp.eq:
                if item == "tracking":
                    lp.E[lp.tracking] = J
                    b[lp.tracking] = e
                    r += len(e)
                else:
                    b[r : r + nv] = posture if item == "posture" else potential
                    r += nv
            lp.Ec, lp.bc = lp.E, b

    def _level_objective(self, lp: _LevelPlan) -> None:
        """The level's objective ½‖W^{1/2}(EΔq − b)‖² + ½ε‖Δq‖² in ``lp.H``, ``lp.g`` (from :meth:`_level_tasks`).

        A level of identities only (posture, potential; W = 1) has the constant H = (k + ε) I, set once.
        """
        nv = self.nv
        if lp.identity_only:
            if lp.n_eq == nv:
                np.negative(lp.bc, out=lp.g[:nv])
            else:
                np.negative(lp.bc.reshape(-1, nv).sum(axis=0), out=lp.g[:nv])
            return
        E = lp.Ec
        EtW = E.T if lp.unit_weights else E.T * lp.w
        H = lp.H[:nv, :nv]
        np.matmul(EtW, E, out=H)
        H += self._reg
        g = lp.g[:nv]
        np.matmul(EtW, lp.bc, out=g)
        np.negative(g, out=g)

    def _closed_form(self, lp: _LevelPlan, E, f) -> np.ndarray | None:
        """The numpy closed form: the level's solution when the relaxation without inequalities meets the box,
        else None (``lp.H``, ``lp.g`` are filled either way; the frozen pair rows are inactive here, the
        caller's condition).

        Without frozen equalities: H Δq = −g, i.e. (EᵀWE + εI) Δq = EᵀW b (Cholesky, LAPACK dposv); with
        them (E Δq = f) the KKT system [H Eᵀ; E 0] (LU, dgesv), accepted when E Δq = f holds to 1e-9 (a
        singular or ill-conditioned system is left to the QP). With the QP kernel built, unit-weight levels
        go through its ``level_qp`` instead, which also takes the warm active set of the frozen pair rows.
        """
        nv = self.nv
        box_lo, box_hi = self._box_lo, self._box_hi
        self._level_objective(lp)
        if not len(f):
            if lp.identity_only:
                x = lp.g[:nv] / -lp.H[0, 0]
            else:
                x, info = _spd_solve(lp.H[:nv, :nv], -lp.g[:nv])
                if info:
                    return None
        else:
            K, rhs = lp.K, lp.rhs
            if not lp.identity_only:
                K[:nv, :nv] = lp.H[:nv, :nv]
            K[:nv, nv:] = E.T
            K[nv:, :nv] = E
            np.negative(lp.g[:nv], out=rhs[:nv])
            rhs[nv:] = f
            sol, info = _solve(K, rhs)
            if info:
                return None
            x = sol[:nv]
            r = E @ x
            r -= f
            if not float(r @ r) <= 1e-18:  # also false for NaN
                return None
        if not _within(x, box_lo, box_hi):
            return None
        return x

    def _solve_planned(self, lp: _LevelPlan, G_all, h_all, lower, upper, frozen_rows):
        """The level's QP in the buffers laid out by :meth:`_plan`; ``frozen_rows``: (G, h + w*) of the
        pair rows frozen above (the only source of frozen inequalities: dampers sit in one level)."""
        nv, mi, me = self.nv, lp.mi, lp.me
        if not lp.ns and not me:  # only frozen inequalities: their arrays as they are
            G, up = frozen_rows if mi else (self._empty_rows, lp.up)
            return self._level_solver(lp).solve(lp.H, lp.g, G, lp.lo, up, self._box_lo, self._box_hi)
        A, lo, up = lp.A, lp.lo, lp.up
        if mi:
            A[:mi, :nv] = frozen_rows[0]
            up[:mi] = frozen_rows[1]
        if me:
            A[mi : mi + me, :nv] = self._frozen_E[:me]
            lo[mi : mi + me] = self._frozen_f[:me]
            up[mi : mi + me] = self._frozen_f[:me]
        r = mi + me
        if lp.n_in:
            A[r : r + lp.n_in, :nv] = G_all
            up[r : r + lp.n_in] = h_all
            r += lp.n_in
        if lp.n_box:
            np.negative(lower, out=up[r : r + nv])
            up[r + nv : r + 2 * nv] = upper
        if not lp.ns:
            return self._level_solver(lp).solve(lp.H, lp.g, A, lo, up, self._box_lo, self._box_hi)
        lp.lb[:nv] = self._box_lo
        lp.ub[:nv] = self._box_hi
        return self._level_solver(lp).solve(lp.H, lp.g, A, lo, up, lp.lb, lp.ub)

    def _residual(self, lp: _LevelPlan, x, G_all, h_all, box, pairs_idle: bool = False) -> float:
        """:meth:`level_residual` of a level at x, from the arrays of this sample (``pairs_idle``: every
        pair row has h = +inf, so none is violated), on numpy; :meth:`step` calls the compiled
        ``residual_sq`` instead when the QP kernel is built."""
        total = 0.0
        if lp.n_in and not pairs_idle:
            v = G_all @ x
            v -= h_all
            total += sum(e * e for e in v.tolist() if e > 0.0)
        if lp.n_box:
            lower, upper = box
            for v, a, b in zip(x.tolist(), lower.tolist(), upper.tolist(), strict=False):
                e = a - v if v < a else (v - b if v > b else 0.0)
                total += e * e
        if lp.eq:
            if lp.single_identity:
                r = x - lp.bc
            else:
                r = lp.Ec @ x
                r -= lp.bc
            total += float(r @ r) if lp.unit_weights else float(r @ (lp.w * r))
        return math.sqrt(total)

    def _inside_lean(self, state, outside: bool | None) -> list[str]:
        """Rows already violated at the state (see :meth:`_inside`); ``outside``: q outside its joint limits."""
        t = self.terms
        if not len(t.damper.last_d):
            return []
        if outside is None and t.joint_limits is not None:
            lo, hi = t.joint_limits.arrays(state)
            outside = bool(lo.max() > CONFLICT_TOL or hi.min() < -CONFLICT_TOL)
        if min(t.damper.last_d.tolist()) >= t.damper.d_s and not outside:
            return []
        jl = t.joint_limits.evaluate(state, t.dt) if t.joint_limits is not None else None
        return inside_conflicts(t, jl)

    # ----------------------------------------------------------------- cascade
    def step_reference(self, state: KinematicState, reference: Reference) -> StepResult:
        """The plain cascade: every level's rows stacked anew (:meth:`level_rows`) and solved.

        :meth:`step` gives the same Δq to solver tolerance; this one is kept as its reference.
        """
        nv = self.nv
        levels = self.level_rows(state, reference)
        # accumulated hard rows: inequalities (h with frozen slack), equalities (frozen residual), box
        hard_G: list[np.ndarray] = []
        hard_lo: list[np.ndarray] = []
        hard_up: list[np.ndarray] = []
        box_lo = np.full(nv, -np.inf)
        box_hi = np.full(nv, np.inf)
        x = np.zeros(nv)
        iterations = 0
        conflicts: list[str] = []
        status = "ok"
        for k, rows in enumerate(levels):
            has_eq = len(rows.b) > 0
            n_in = len(rows.h)
            n_box = nv if rows.box_names else 0
            if not has_eq:
                ok_rows = n_in == 0 or bool(np.all(rows.G @ x <= rows.h + CONFLICT_TOL))
                ok_box = n_box == 0 or bool(np.all((x >= rows.lower - CONFLICT_TOL) & (x <= rows.upper + CONFLICT_TOL)))
                if ok_rows and ok_box:  # zero slack without a solve
                    if n_in:
                        hard_G.append(rows.G)
                        hard_lo.append(np.full(n_in, -np.inf))
                        hard_up.append(rows.h)
                    if n_box:
                        box_lo, box_hi = np.maximum(box_lo, rows.lower), np.minimum(box_hi, rows.upper)
                    continue
            sol = self._solve_level(k, rows, hard_G, hard_lo, hard_up, box_lo, box_hi)
            iterations += sol.iterations
            if not sol.ok:
                return self._fallback(k, sol, levels, iterations, x)
            x = sol.x[:nv]
            slack = sol.x[nv:]
            if n_in:
                w_in = slack[:n_in]
                hard_G.append(rows.G)
                hard_lo.append(np.full(n_in, -np.inf))
                hard_up.append(rows.h + w_in)
                if k == 0:
                    conflicts += [n for n, s in zip(rows.names, w_in, strict=True) if s > CONFLICT_TOL]
            if n_box:
                w_lo, w_hi = slack[n_in : n_in + nv], slack[n_in + nv :]
                box_lo = np.maximum(box_lo, rows.lower - w_lo)
                box_hi = np.minimum(box_hi, rows.upper + w_hi)
                if k == 0:
                    conflicts += [
                        n for n, a, b in zip(rows.box_names, w_lo, w_hi, strict=True) if max(a, b) > CONFLICT_TOL
                    ]
            if has_eq:
                fixed = rows.A @ x
                hard_G.append(rows.A)
                hard_lo.append(fixed)
                hard_up.append(fixed)
        inside = self._inside(levels)
        for n in inside:
            if n not in conflicts:
                conflicts.append(n)
        if conflicts:
            status = "relaxed"
        residuals = tuple(self.level_residual(r, x) for r in levels)
        info = {f"residual_level{i + 1}": r for i, r in enumerate(residuals)}
        message = ("level-1 rows relaxed or violated: " + ", ".join(conflicts)) if conflicts else ""
        return StepResult(x, status, max(iterations, 1), residuals, tuple(conflicts), info, message)

    def _inside(self, levels) -> list[str]:
        t = self.terms
        if not len(t.damper.last_d):
            return []
        jl: Any = self._bounds_cache.get("joint_limits")
        if t.damper.last_d.min() >= t.damper.d_s and (
            jl is None or not ((jl.lower > CONFLICT_TOL).any() or (jl.upper < -CONFLICT_TOL).any())
        ):
            return []
        return inside_conflicts(t, jl)

    def _solve_level(self, k, rows: LevelRows, hard_G, hard_lo, hard_up, box_lo, box_hi):
        """min ½‖slack‖² + ½‖W^{1/2}(AΔq − b)‖² + ½ε‖Δq‖² s.t. hard rows, box, softened own rows."""
        nv = self.nv
        n_in = len(rows.h)
        n_box = nv if rows.box_names else 0
        ns = n_in + 2 * n_box
        n = nv + ns
        m_hard = sum(len(g) for g in hard_G)
        m = m_hard + ns
        H = np.zeros((n, n))
        g = np.zeros(n)
        # an inequality-only level minimises its slacks; the tiny ε only picks one of the minimisers
        H[:nv, :nv] = self._reg if len(rows.b) else 1e-9 * self._eye
        if len(rows.b):
            AtW = rows.A.T * rows.w
            H[:nv, :nv] += AtW @ rows.A
            g[:nv] = -(AtW @ rows.b)
        if ns:
            H[nv:, nv:] = np.eye(ns)
        A = np.zeros((m, n))
        lo = np.empty(m)
        up = np.empty(m)
        if m_hard:
            A[:m_hard, :nv] = np.vstack(hard_G) if len(hard_G) > 1 else hard_G[0]
            lo[:m_hard] = np.concatenate(hard_lo) if len(hard_lo) > 1 else hard_lo[0]
            up[:m_hard] = np.concatenate(hard_up) if len(hard_up) > 1 else hard_up[0]
        r = m_hard
        if n_in:
            A[r : r + n_in, :nv] = rows.G
            A[r : r + n_in, nv : nv + n_in] = -np.eye(n_in)
            lo[r : r + n_in] = -np.inf
            up[r : r + n_in] = rows.h
            r += n_in
        if n_box:
            e = np.eye(nv)
            A[r : r + nv, :nv] = -e
            A[r : r + nv, nv + n_in : nv + n_in + nv] = -e
            lo[r : r + nv] = -np.inf
            up[r : r + nv] = -rows.lower
            r += nv
            A[r : r + nv, :nv] = e
            A[r : r + nv, nv + n_in + nv :] = -e
            lo[r : r + nv] = -np.inf
            up[r : r + nv] = rows.upper
        lb = np.concatenate([box_lo, np.zeros(ns)])
        ub = np.concatenate([box_hi, np.full(ns, np.inf)])
        return self._solver((k, ns > 0), n, m).solve(H, g, A, lo, up, lb, ub)

    def _fallback(self, k: int, sol, levels, iterations: int, x: np.ndarray) -> StepResult:
        """Level k could not be solved.

        Level 1: Δq = 0 (at rest; safe for static obstacles), status "failed". A lower level: the
        point of the levels above (it meets every higher priority), status "relaxed".
        """
        dq = np.zeros(self.nv) if k == 0 else x
        residuals = tuple(self.level_residual(r, dq) for r in levels)
        info = {f"residual_level{i + 1}": r for i, r in enumerate(residuals)}
        conflicts = (*self._inside(levels), f"level{k + 1}")
        return StepResult(
            dq,
            "failed" if k == 0 else "relaxed",
            max(iterations, 1),
            residuals,
            conflicts,
            info,
            message=f"level {k + 1} ({'+'.join(self.levels[k])}) has no solution ({sol.status}); Δq = 0",
        )
