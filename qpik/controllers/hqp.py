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
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from qpik.controllers.base import Controller, StepResult
from qpik.controllers.qp import CONFLICT_TOL, QPParams, QPTerms, inside_conflicts, potential_gradient_function
from qpik.exceptions import InputError, UnknownNameError
from qpik.paths import Reference
from qpik.solvers import check_solver, make_solver
from qpik.state import KinematicState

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
        self._potential = potential_gradient_function(scenario) if "potential" in used else None
        self._solvers: dict[tuple, object] = {}
        self._eye = np.eye(self.nv)
        self._reg = self.params.damping * self._eye
        self._empty_rows = np.zeros((0, self.nv))

    def reset(self, state: KinematicState) -> None:
        for s in self._solvers.values():
            s.reset()

    def set_obstacles(self, obstacles) -> None:
        """Obstacles moved: the dampers follow (solvers are rebuilt if the number of pairs changed)."""
        before = len(self.terms.damper.names)
        self.terms.damper.set_obstacles(obstacles)
        if len(self.terms.damper.names) != before:
            self._solvers.clear()

    def _solver(self, key: tuple, n: int, m: int):
        s = self._solvers.get(key)
        if s is None or s.n != n or s.m != m:
            s = self._solvers[key] = make_solver(self.solver_name, n, m)
        return s

    # ----------------------------------------------------------------- rows
    def level_rows(self, state: KinematicState, reference: Reference) -> list[LevelRows]:
        """Every level's rows at ``state``."""
        t, nv = self.terms, self.nv
        cache: dict[str, object] = {}
        out = []
        inf = np.full(nv, np.inf)
        for items in self.levels:
            Gs, hs, names = [], [], []
            lower, upper, box_names = -inf, inf, ()
            As, bs, ws = [], [], []
            for item in items:
                if item == "dampers":
                    ineq = t.damper.evaluate(state, t.dt)
                    Gs.append(ineq.G)
                    hs.append(ineq.h)
                    names.extend(ineq.names)
                elif item in ("joint_limits", "velocity_limits"):
                    c = t.joint_limits if item == "joint_limits" else t.velocity_limits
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

    # ----------------------------------------------------------------- cascade
    def step(self, state: KinematicState, reference: Reference) -> StepResult:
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
        jl = self._bounds_cache.get("joint_limits")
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
