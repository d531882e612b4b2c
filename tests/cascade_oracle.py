"""The plain cascade, as the oracle of qpik.problem's cascade: every level's rows stacked anew from the public
API of the terms (tasks' error and Jacobian, constraints' evaluate) and solved by a fresh qpsolvers call."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import qpsolvers

from qpik.constraints import Bounds, Equality, Inequality

TOL = 1e-7
#: recorded data of the tests
DATA = Path(__file__).resolve().parent / "data"


@dataclass(frozen=True)
class Rows:
    """One level's rows at a state: tasks A x = b (weights w), inequalities G x ≤ h, box lower ≤ x ≤ upper, hard
    equalities A_eq x = b_eq."""

    A: np.ndarray
    b: np.ndarray
    w: np.ndarray
    G: np.ndarray
    h: np.ndarray
    lower: np.ndarray | None
    upper: np.ndarray | None
    A_eq: np.ndarray | None = None
    b_eq: np.ndarray | None = None


def level_rows(problem, state, dt) -> list[Rows]:
    nv = problem.robot.nv
    out = []
    for level in problem.levels:
        A = [np.asarray(t.jacobian(state), float) for t in level.tasks]
        b = [t.gain * np.asarray(t.error(state), float) for t in level.tasks]
        w = [np.broadcast_to(np.asarray(t.weight, float), (t.dim,)) for t in level.tasks]
        G, h, lower, upper, A_eq, b_eq = [], [], None, None, [], []
        for c in level.constraints:
            v = c.evaluate(state, dt)
            if isinstance(v, Equality):
                A_eq.append(v.A)
                b_eq.append(v.b)
            elif isinstance(v, Inequality):
                G.append(v.G)
                h.append(v.h)
            elif isinstance(v, Bounds) and not getattr(c, "hard", False):  # hard boxes: hard_box below
                lower = v.lower if lower is None else np.maximum(lower, v.lower)
                upper = v.upper if upper is None else np.minimum(upper, v.upper)
        stack = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)  # noqa: E731
        out.append(
            Rows(
                np.vstack(A) if A else np.zeros((0, nv)),
                stack(b, 0),
                stack(w, 0),
                np.vstack(G) if G else np.zeros((0, nv)),
                stack(h, 0),
                lower,
                upper,
                np.vstack(A_eq) if A_eq else None,
                np.concatenate(b_eq) if b_eq else None,
            )
        )
    return out


def residual(rows: Rows, x: np.ndarray) -> float:
    """‖max(0, G x − h)‖ ⊕ box violation ⊕ ‖A_eq x − b_eq‖ ⊕ ‖W^{1/2}(A x − b)‖."""
    total = 0.0
    if rows.A_eq is not None:
        r = rows.A_eq @ x - rows.b_eq
        total += float(r @ r)
    if len(rows.h):
        v = np.maximum(rows.G @ x - rows.h, 0.0)
        total += float(v @ v)
    if rows.lower is not None:
        v = np.maximum(np.maximum(rows.lower - x, x - rows.upper), 0.0)
        total += float(v @ v)
    if len(rows.b):
        r = rows.A @ x - rows.b
        total += float(r @ (rows.w * r))
    return float(np.sqrt(total))


def hard_box(problem, state, dt) -> tuple[np.ndarray, np.ndarray]:
    """The intersection of every level's hard Bounds (never softened: velocity limits), which hold at every level."""
    nv = problem.robot.nv
    lower, upper = np.full(nv, -np.inf), np.full(nv, np.inf)
    for level in problem.levels:
        for c in level.constraints:
            if getattr(c, "hard", False):
                v = c.evaluate(state, dt)
                lower, upper = np.maximum(lower, v.lower), np.minimum(upper, v.upper)
    return lower, upper


def cascade(problem, state, dt, solver: str = "daqp") -> tuple[np.ndarray, tuple[float, ...]]:
    """(Δq, per-level residuals) of the plain cascade (Kanoun, Lamiraux & Wieber 2011), the hard boxes held
    from the first level on; a level's equalities are hard rows of its QP (feasible problems only), frozen for
    the levels below."""
    levels = level_rows(problem, state, dt)
    hard_G, hard_lo, hard_up = [], [], []
    box_lo, box_hi = hard_box(problem, state, dt)
    nv = problem.robot.nv
    x = np.zeros(nv)
    for rows in levels:
        n_in = len(rows.h)
        n_box = nv if rows.lower is not None else 0
        ns = n_in + 2 * n_box
        n = nv + ns
        H = np.zeros((n, n))
        H[:nv, :nv] = (problem.damping if len(rows.b) else 1e-9) * np.eye(nv)
        g = np.zeros(n)
        if len(rows.b):
            AtW = rows.A.T * rows.w
            H[:nv, :nv] += AtW @ rows.A
            g[:nv] = -(AtW @ rows.b)
        H[nv:, nv:] = np.eye(ns)
        C, lo, up = [], [], []
        if rows.A_eq is not None:  # the level's own equalities, hard, frozen below as they are
            hard_G.append(rows.A_eq)
            hard_lo.append(rows.b_eq)
            hard_up.append(rows.b_eq)
        for Gh, low, u in zip(hard_G, hard_lo, hard_up, strict=True):
            C.append(np.hstack([Gh, np.zeros((len(Gh), ns))]))
            lo.append(low)
            up.append(u)
        if n_in:
            C.append(np.hstack([rows.G, -np.eye(n_in), np.zeros((n_in, 2 * n_box))]))
            lo.append(np.full(n_in, -np.inf))
            up.append(rows.h)
        if n_box:
            e = np.eye(nv)
            C.append(np.hstack([-e, np.zeros((nv, n_in)), -e, np.zeros((nv, nv))]))
            lo.append(np.full(nv, -np.inf))
            up.append(-rows.lower)
            C.append(np.hstack([e, np.zeros((nv, n_in)), np.zeros((nv, nv)), -e]))
            lo.append(np.full(nv, -np.inf))
            up.append(rows.upper)
        C = np.vstack(C) if C else np.zeros((0, n))
        lo, up = (np.concatenate(lo), np.concatenate(up)) if len(C) else (np.zeros(0), np.zeros(0))
        eq = lo == up
        ineq_up = np.isfinite(up) & ~eq
        ineq_lo = np.isfinite(lo) & ~eq
        Gq = np.vstack([C[ineq_up], -C[ineq_lo]])
        hq = np.concatenate([up[ineq_up], -lo[ineq_lo]])
        lb = np.concatenate([np.where(np.isfinite(box_lo), box_lo, -1e30), np.zeros(ns)])
        ub = np.concatenate([np.where(np.isfinite(box_hi), box_hi, 1e30), np.full(ns, 1e30)])
        sol = qpsolvers.solve_qp(H, g, Gq if len(Gq) else None, hq if len(hq) else None, C[eq] if eq.any() else None,
                                 up[eq] if eq.any() else None, lb, ub, solver=solver)  # fmt: skip
        assert sol is not None, "oracle level infeasible"
        x, s = sol[:nv], sol[nv:]
        if n_in:
            hard_G.append(rows.G)
            hard_lo.append(np.full(n_in, -np.inf))
            hard_up.append(rows.h + s[:n_in])
        if n_box:
            box_lo = np.maximum(box_lo, rows.lower - s[n_in : n_in + nv])
            box_hi = np.minimum(box_hi, rows.upper + s[n_in + nv :])
        if len(rows.b):
            fixed = rows.A @ x
            hard_G.append(rows.A)
            hard_lo.append(fixed)
            hard_up.append(fixed)
    return x, tuple(residual(r, x) for r in levels)
