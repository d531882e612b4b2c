"""A level's terms at one state: its tasks as rows (A, b, w), its inequalities (G, h), its box (lower, upper), its
hard equalities (A_eq, b_eq).

Laid out once (at the problem's first solve, when every constraint has said whether it gives an
Inequality or Bounds and how many rows), then refilled every solve into buffers that never change
size. Tasks whose Jacobian is the identity (a posture, a potential descent) with a scalar weight are
also kept apart, so that a weighted level folds them into H and g without stacking nv rows.

Faster variants of terms plug in here, chosen at layout: the joint-position and velocity boxes of one
level in one compiled call (qpik/_qp_kernel.c ``box``), and a fused evaluator (qpik.planar) that gives a
planar chain's frame task, dampers and box in one pass; both give the terms' own values (the tests
compare them).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpik.constraints.base import Bounds, Constraint, Equality, Inequality
from qpik.constraints.joint_limits import JointPositionLimits
from qpik.constraints.velocity_limits import VelocityLimits
from qpik.exceptions import InputError
from qpik.kernels import qp as _qpk
from qpik.problem.aux import AuxBounds, PaddedConstraint
from qpik.problem.finite import as_matrix, as_vector, describe_value, is_rows
from qpik.problem.level import Level
from qpik.state import KinematicState
from qpik.tasks.base import Task
from qpik.vecmath import least

#: a slack (or violation) above this counts as a conflict [m] or [rad]
CONFLICT_TOL = 1e-7

TaskSource = Callable[[KinematicState], tuple[np.ndarray, np.ndarray]]
RowSource = Callable[[KinematicState, float], Any]


def _level_source(constraint: Constraint) -> RowSource:
    """What the level calls for a constraint's rows: its ``level_source()`` where it has one (the same rows into
    buffers of its own, valid until the next call: a damper of many pairs), else its ``evaluate``."""
    source = getattr(constraint, "level_source", None)
    return source() if source is not None else constraint.evaluate


@dataclass(eq=False)
class TaskSlot:
    """One task's place in its level: rows ``rows`` of A, b, w; ``identity``: J = I with a scalar weight."""

    task: Task
    rows: slice
    identity: bool
    source: TaskSource | None
    weight: Any = None
    #: the size d of a leading identity, J = [I_d 0] with a scalar weight (a posture over x = [Δq; a],
    #: qpik.problem.aux; d = nv for J = I), folded by a weighted level; 0: not one
    folds: int = 0

    def values(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """(J, e) of the task at ``state`` (from the fused evaluator when one covers it)."""
        if self.source is not None:
            return self.source(state)
        task = self.task
        return task.jacobian(state), task.error(state)

    def error(self, state: KinematicState) -> np.ndarray:
        """e of the task at ``state`` (a folded identity task needs no Jacobian)."""
        return self.task.error(state) if self.source is None else self.source(state)[1]


@dataclass(eq=False)
class ConstraintSlot:
    """One constraint's place in its level: rows ``rows`` of G, h (inequalities) or of A_eq, b_eq (equalities), or a
    box (bounds)."""

    constraint: Constraint
    kind: str
    rows: slice
    source: RowSource


class RowBlock:
    """Tasks stacked as rows A Δq = b with weights w: A the Jacobians, b = gain · e.

    Args:
        slots: the tasks' slots (their rows are renumbered within the block).
        nv: number of joint velocity coordinates.
        state: a state at which the constant Jacobians are written once.
    """

    def __init__(self, slots: list[TaskSlot], nv: int, state: KinematicState):
        self.nv = nv
        self.slots: list[tuple[TaskSlot, slice]] = []
        r = 0
        for slot in slots:
            self.slots.append((slot, slice(r, r + slot.task.dim)))
            r += slot.task.dim
        self.n = r
        self.A = np.zeros((r, nv))
        self.b = np.zeros(r)
        self.w = np.ones(r)
        self.unit_weights = True
        #: every row has a weight > 0 (a cascade freezes only those rows for the levels below)
        self.positive = True
        self._weights: list[object] = [None] * len(self.slots)
        for slot, rows in self.slots:
            if getattr(slot.task, "constant_jacobian", False):
                self.A[rows] = slot.task.jacobian(state)
        direct = len(self.slots) == 1 and not getattr(slots[0].task, "constant_jacobian", False)
        #: the one task of a block whose arrays are handed on as they are (None: the rows are stacked)
        self._direct_slot = slots[0] if direct else None
        self._J_shape, self._e_shape = (r, nv), (r,)
        #: per task: (its slot, its rows of A and of b as views, whether its Jacobian was written once)
        self._stacking = [
            (slot, self.A[rows], self.b[rows], bool(getattr(slot.task, "constant_jacobian", False)))
            for slot, rows in self.slots
        ]
        self.refresh_weights()

    def refresh_weights(self) -> None:
        """Read the tasks' weights into w (when a task's weight object changed).

        Raises:
            InputError: a weight that is not positive and finite.
        """
        changed = False
        for i, (slot, rows) in enumerate(self.slots):
            weight = slot.task.weight
            if weight is not self._weights[i]:
                w = np.asarray(weight, dtype=float)
                if not np.all(np.isfinite(w) & (w >= 0)):
                    raise InputError(f"task {slot.task.name!r}: weight must be finite and ≥ 0, got {weight!r}")
                self.w[rows] = w
                self._weights[i] = weight
                changed = True
        if changed:
            self.unit_weights = bool(np.all(self.w == 1.0))
            self.positive = bool(np.all(self.w > 0.0))

    def evaluate(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) at ``state`` (a single task's own arrays as they are, contiguous, when its gain is 1).

        Raises:
            InputError: a task's Jacobian or error of the wrong shape.
        """
        direct = self._direct_slot
        if direct is not None:
            task = direct.task
            if task.weight is not self._weights[0]:
                self.refresh_weights()
            if task.gain == 1.0:
                J, e = (task.jacobian(state), task.error(state)) if direct.source is None else direct.source(state)
                if not (is_rows(J, self._J_shape) and is_rows(e, self._e_shape)):
                    J, e = self._converted(task, J, e)
                return J, e
        self.refresh_weights()
        for slot, A_rows, b_rows, constant in self._stacking:
            task = slot.task
            J, e = slot.values(state)
            if not (is_rows(e, b_rows.shape) and (constant or is_rows(J, A_rows.shape))):
                J, e = self._converted(task, J, e, constant)
            if not constant:
                A_rows[...] = J
            if task.gain == 1.0:
                b_rows[...] = e
            else:
                np.multiply(e, task.gain, out=b_rows)
        return self.A, self.b

    def _converted(self, task: Task, J: Any, e: Any, constant: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(J, e) as contiguous float64 arrays of the task's shapes (converted from lists, integers, float32).

        Raises:
            InputError: another shape, or entries that are not real numbers (the task named).
        """
        shapes = f"expected jacobian ({task.dim}, {self.nv}) and error ({task.dim},)"
        e = as_vector(e, task.dim, f"task {task.name!r}: error() ({shapes})")
        if not constant:
            J = as_matrix(J, (task.dim, self.nv), f"task {task.name!r}: jacobian() ({shapes})")
        return J, e


def _native(constraint: Constraint) -> RowSource:
    """A constraint's rows source: a padded constraint's own rows (over Δq, written by the level into its wider
    rows, qpik.problem.aux), any other constraint's level source (:func:`_level_source`)."""
    if isinstance(constraint, PaddedConstraint):
        return _Narrow(_level_source(constraint.constraint), constraint.nv)
    return _level_source(constraint)


class _Narrow:
    """A padded constraint's own rows source (``nv`` columns: the level writes them into its wider rows)."""

    def __init__(self, source: RowSource, nv: int):
        self.source, self.nv = source, nv

    def __call__(self, state: KinematicState, dt: float) -> Any:
        return self.source(state, dt)


def _width(slot: ConstraintSlot, nv: int) -> int:
    """The columns a constraint's source writes: Δq's for a padded constraint's own rows, else the level's."""
    return slot.source.nv if isinstance(slot.source, _Narrow) else nv


class LevelTerms:
    """The terms of one level, laid out (see the module doc).

    Args:
        level: the level.
        index: its 0-based rank.
        nv: number of joint velocity coordinates.
        state: a state to lay out at (every constraint is evaluated once).
        dt: the sample time [s].
        sources: faster sources for some terms (term → callable), from a fused evaluator.

    Raises:
        InputError: a constraint returning something else than Inequality or Bounds, a row count that
            differs from its names, a box of the wrong size, a task whose Jacobian or error has the wrong shape.
    """

    def __init__(
        self,
        level: Level,
        index: int,
        nv: int,
        state: KinematicState,
        dt: float,
        sources: dict[Any, Callable[..., Any]] | None = None,
    ):
        sources = sources or {}
        self.level, self.index, self.nv = level, index, nv
        self.label = level.name or f"level {index + 1}"
        eye = np.eye(nv)
        # tasks: every task is a block of rows; identity tasks are also folded in weighted levels
        r = 0
        self.tasks: list[TaskSlot] = []
        for t in level.tasks:
            J = np.asarray(t.jacobian(state), dtype=float)
            if J.shape != (t.dim, nv):
                raise InputError(f"task {t.name!r}: jacobian has shape {J.shape}, expected ({t.dim}, {nv})")
            constant, d = bool(getattr(t, "constant_jacobian", False)), t.dim
            identity = constant and d == nv and np.array_equal(J, eye)
            # over x = [Δq; a] (qpik.problem.aux) a posture's J is [I 0], its identity block Δq's
            leading = constant and d == state.model.nv and np.array_equal(J[:, :d], eye[:d, :d]) and not J[:, d:].any()
            folds = d if leading and np.ndim(t.weight) == 0 else 0
            self.tasks.append(TaskSlot(t, slice(r, r + d), identity, sources.get(id(t)), folds=folds))
            r += d
        #: the tasks a weighted level folds into H and g, and the others
        self.identity_tasks = [s for s in self.tasks if s.folds]
        self.row_tasks = [s for s in self.tasks if not s.folds]
        self.identity_only = bool(self.tasks) and all(s.identity and np.ndim(s.task.weight) == 0 for s in self.tasks)
        #: every task's rows (a cascade level), and the rows of the tasks a weighted level does not fold
        self.rows = RowBlock(self.tasks, nv, state)
        self.unfolded = RowBlock(self.row_tasks, nv, state)
        self.n_eq = self.rows.n
        # constraints
        self.inequalities: list[ConstraintSlot] = []
        self.bounds: list[ConstraintSlot] = []
        self.equalities: list[ConstraintSlot] = []
        r = r_eq = 0
        for c in level.constraints:
            value = c.evaluate(state, dt)
            names = tuple(c.names)
            if isinstance(value, Equality):
                m = len(value.b)
                if len(names) != m or np.shape(value.A) != (m, nv):
                    raise InputError(
                        f"constraint {c!r}: {m} equality rows with A of shape {np.shape(value.A)} and {len(names)} "
                        f"names; expected one name per row and A of shape ({m}, {nv})"
                    )
                self.equalities.append(
                    ConstraintSlot(c, "equality", slice(r_eq, r_eq + m), sources.get(id(c)) or c.evaluate)
                )
                r_eq += m
            elif isinstance(value, Inequality):
                m = int(np.size(value.h))
                if len(names) != m or np.shape(value.G) != (m, nv):
                    raise InputError(
                        f"constraint {c!r}: {m} rows with G of shape {np.shape(value.G)} and {len(names)} names; "
                        f"expected one name per row and G of shape ({m}, {nv})"
                    )
                self.inequalities.append(
                    ConstraintSlot(c, "inequality", slice(r, r + m), sources.get(id(c)) or _native(c))
                )
                r += m
            elif isinstance(value, Bounds):
                if np.shape(value.lower) != (nv,) or np.shape(value.upper) != (nv,) or len(names) != nv:
                    raise InputError(f"constraint {c!r}: a Bounds box needs {nv} lower, upper and names")
                self.bounds.append(ConstraintSlot(c, "bounds", slice(0, nv), sources.get(id(c)) or c.evaluate))
            else:
                raise InputError(
                    f"constraint {c!r}: evaluate(state, dt) returned {type(value).__name__}; expected an "
                    "Inequality(G, h, names), Bounds(lower, upper, names) or Equality(A, b, names)"
                )
        self.n_in = r
        self.row_names = tuple(n for s in self.inequalities for n in s.constraint.names)
        self.G = np.zeros((r, nv))
        self.h = np.full(r, np.inf)
        self._G_shape, self._h_shape = (r, nv), (r,)
        #: per inequality constraint: (source, its rows of G and of h as views, its row count, the constraint);
        #: a padded constraint (qpik.problem.aux) writes its own Δq columns into the level's wider rows
        self._stacking = [
            (s.source, self.G[s.rows, : _width(s, nv)], self.h[s.rows], s.rows.stop - s.rows.start, s.constraint)
            for s in self.inequalities
        ]
        #: the one inequality constraint's arrays are the level's rows as they are (not a padded constraint's)
        self._hand_on = len(self.inequalities) == 1 and _width(self.inequalities[0], nv) == nv
        #: the level's hard equality rows A_eq Δq = b_eq: their count, names and buffers
        self.n_ec = r_eq
        self.equality_names = tuple(n for s in self.equalities for n in s.constraint.names)
        self.A_eq = np.zeros((r_eq, nv))
        self.b_eq = np.zeros(r_eq)
        self._eq_stacking = [
            (s.source, self.A_eq[s.rows], self.b_eq[s.rows], s.rows.stop - s.rows.start, s.constraint)
            for s in self.equalities
        ]
        self.n_box = nv if self.bounds else 0
        #: the Bounds never softened (``Constraint.hard``: velocity limits), and the others
        self.hard_bounds = [s for s in self.bounds if getattr(s.constraint, "hard", False)]
        self.soft_bounds = [s for s in self.bounds if not getattr(s.constraint, "hard", False)]
        self._soft_lo, self._soft_hi = np.full(nv, -np.inf), np.full(nv, np.inf)
        soft = [s.constraint for s in self.soft_bounds]
        #: the one JointPositionLimits of vector joints that makes the soft box, for the compiled box (or None)
        self._soft_kernel = (
            soft[0] if _qpk is not None and len(soft) == 1 and type(soft[0]) is JointPositionLimits and soft[0]._vector
            and len(soft[0]._lo) == nv else None
        )  # fmt: skip
        self.lower = np.full(nv, -np.inf)
        self.upper = np.full(nv, np.inf)
        self._box_source = self._fused_box(sources)
        #: a Bounds that may exclude Δq = 0 with nothing violated (``Constraint.moving``) is in the box
        self._moving = any(getattr(s.constraint, "moving", False) for s in self.bounds)
        self.constraint_names = tuple(n for c in level.constraints for n in c.names)
        self.row_counts = tuple(len(c.names) for c in level.constraints)

    # ----------------------------------------------------------------- layout helpers
    def _fused_box(self, sources: dict[Any, Callable[..., Any]]) -> Callable[[KinematicState, float], Any] | None:
        """One call for the box of a level whose bounds are a JointPositionLimits of vector joints and/or a
        VelocityLimits (compiled), or a fused evaluator's box; None: the generic intersection."""
        # over x = [Δq; a] (qpik.problem.aux): the joint boxes on Δq's entries, each aux box on its own
        aux = [s.constraint for s in self.bounds if isinstance(s.constraint, AuxBounds)]
        joint = [
            s.constraint.constraint if isinstance(s.constraint, PaddedConstraint) else s.constraint
            for s in self.bounds
            if not isinstance(s.constraint, AuxBounds)
        ]
        kinds = {type(c) for c in joint}
        if not joint or not kinds <= {JointPositionLimits, VelocityLimits} or len(kinds) != len(joint):
            return None
        key = tuple(sorted(id(s.constraint) for s in self.bounds))
        if key in sources:
            return sources[key]
        jl = next((c for c in joint if type(c) is JointPositionLimits), None)
        vl = next((c for c in joint if type(c) is VelocityLimits), None)
        if _qpk is None or (jl is not None and not jl._vector):
            return None
        lo, hi = self.lower, self.upper
        n = len(jl._lo) if jl is not None else len(vl._v)  # type: ignore[union-attr]
        joint_lo, joint_hi = lo[:n], hi[:n]
        if aux:
            lo[n:], hi[n:] = -np.inf, np.inf
        limits = (jl._lo, jl._hi) if jl is not None else (None, None)
        kernel_box = _qpk.box
        # without position limits q is not read, but the kernel sizes the box by it: a stand-in of nv entries
        # (q has nq ≠ nv entries on a robot with a floating or planar root or continuous joints)
        unread_q = None if jl is not None else np.zeros(n)

        def box(state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray, bool]:
            vdt = vl.arrays(dt)[1] if vl is not None else None
            q = state.q if unread_q is None else unread_q
            outside = bool(kernel_box(*limits, vdt, q, joint_lo, joint_hi, CONFLICT_TOL))
            for c in aux:
                c.aux_box(lo, hi)
            return lo, hi, outside

        return box

    @property
    def w(self) -> np.ndarray:
        """The weights of every task row."""
        return self.rows.w

    @property
    def unit_weights(self) -> bool:
        """Every task row has weight 1."""
        return self.rows.unit_weights

    def refresh_weights(self) -> None:
        """Read the tasks' weights (when a task's weight object changed)."""
        self.rows.refresh_weights()
        self.unfolded.refresh_weights()

    def task_rows(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) of every task of the level (:meth:`RowBlock.evaluate`)."""
        return self.rows.evaluate(state)

    def inequality_rows(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(G, h) of the level's inequalities (a single constraint's own arrays as they are).

        Raises:
            InputError: a constraint whose row count changed.
        """
        if self._hand_on:
            value = self.inequalities[0].source(state, dt)
            G, h = value.G, value.h
            if not (is_rows(h, self._h_shape) and is_rows(G, self._G_shape)):
                return self._converted(self.inequalities[0].constraint, G, h)
            return G, h
        for source, G_rows, h_rows, _, constraint in self._stacking:
            value = source(state, dt)
            G, h = value.G, value.h
            if not (is_rows(h, h_rows.shape) and is_rows(G, G_rows.shape)):
                G, h = self._converted(constraint, G, h, G_rows.shape[1])
            G_rows[...] = G
            h_rows[...] = h
        return self.G, self.h

    def _converted(
        self, constraint: Constraint, G: Any, h: Any, width: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(G, h) of ``constraint`` as contiguous float64 arrays of its laid-out shapes (converted from lists,
        integers, float32).

        Raises:
            InputError: another row count or width, or entries that are not real numbers (the constraint named).
        """
        m = len(constraint.names)
        if np.size(h) != m:
            raise InputError(
                f"constraint {constraint!r} returned {np.size(h)} rows after it was laid out with "
                f"{m}; a constraint's row count is fixed for the life of a problem"
            )
        h = as_vector(h, m, f"constraint {constraint!r}: h")
        G = as_matrix(G, (m, self.nv if width is None else width), f"constraint {constraint!r}: G")
        return G, h

    def equality_rows(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(A_eq, b_eq) of the level's equalities, stacked in the level's buffers.

        Raises:
            InputError: a constraint whose row count changed.
        """
        for source, A_rows, b_rows, m, constraint in self._eq_stacking:
            value = source(state, dt)
            if len(value.b) != m:
                raise self._resized(constraint, len(value.b))
            A_rows[...] = value.A
            b_rows[...] = value.b
        return self.A_eq, self.b_eq

    def _resized(self, constraint: Constraint, rows: int) -> InputError:
        return InputError(
            f"constraint {constraint!r} returned {rows} rows after it was laid out with "
            f"{len(constraint.names)}; a constraint's row count is fixed for the life of a problem"
        )

    def box(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """(lower, upper) of the level's box [rad] (the intersection of its Bounds), and whether it excludes 0
        (q outside a limit). The arrays are the level's buffers, valid until the next call."""
        if self._box_source is not None:
            return self._box_source(state, dt)
        lo, hi = self.lower, self.upper
        lo.fill(-np.inf)
        hi.fill(np.inf)
        outside = False
        for slot in self.bounds:
            lower, upper = self._sides(slot, slot.source(state, dt))
            np.maximum(lo, lower, out=lo)
            np.minimum(hi, upper, out=hi)
            if self._moving and not getattr(slot.constraint, "moving", False):
                excludes = max(lower.tolist()) > CONFLICT_TOL or min(upper.tolist()) < -CONFLICT_TOL
                outside = outside or excludes
        if not self._moving:
            outside = bool(self.bounds) and (max(lo.tolist()) > CONFLICT_TOL or min(hi.tolist()) < -CONFLICT_TOL)
        return lo, hi, outside

    def _sides(self, slot: ConstraintSlot, value: Any) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of a Bounds as float64 vectors of nv entries (converted, or InputError naming it)."""
        lower, upper, shape = value.lower, value.upper, (self.nv,)
        if is_rows(lower, shape) and is_rows(upper, shape):
            return lower, upper
        what = f"constraint {slot.constraint!r}: Bounds"
        return as_vector(lower, self.nv, f"{what} lower"), as_vector(upper, self.nv, f"{what} upper")

    def soft_box(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """(lower, upper) of the level's softenable Bounds only [rad] (±inf without any: a level of velocity
        limits alone), and whether it excludes 0: the box a cascade level softens, its hard box held apart
        (:meth:`hard_box_into`; the same side twice would be a degenerate pair of rows). Buffers of the level."""
        if not self.hard_bounds:
            return self.box(state, dt)
        lo, hi = self._soft_lo, self._soft_hi
        jl = self._soft_kernel
        if jl is not None:  # one vector JointPositionLimits: compiled
            outside = bool(_qpk.box(jl._lo, jl._hi, None, state.q, lo, hi, CONFLICT_TOL))
            return lo, hi, outside
        lo.fill(-np.inf)
        hi.fill(np.inf)
        for slot in self.soft_bounds:
            lower, upper = self._sides(slot, slot.source(state, dt))
            np.maximum(lo, lower, out=lo)
            np.minimum(hi, upper, out=hi)
        outside = bool(self.soft_bounds) and (max(lo.tolist()) > CONFLICT_TOL or min(hi.tolist()) < -CONFLICT_TOL)
        return lo, hi, outside

    def hard_box_into(self, state: KinematicState, dt: float, lo: np.ndarray, hi: np.ndarray) -> None:
        """Intersect the box of the level's hard Bounds (never softened: velocity limits) into lo, hi [rad]."""
        for slot in self.hard_bounds:
            c = slot.constraint
            lower, upper = c.arrays(dt) if type(c) is VelocityLimits else self._sides(slot, slot.source(state, dt))
            np.maximum(lo, lower, out=lo)
            np.minimum(hi, upper, out=hi)

    def box_names(self, state: KinematicState, dt: float) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Per coordinate, the names of the softenable Bounds rows that bound it below and above (the tightest
        of each side; the first listed on a tie). These are the rows a relaxation can soften: a hard box
        (velocity limits) is named only when the level has no other."""
        slots = self.soft_bounds or self.bounds
        lower_names: list[str] = []
        upper_names: list[str] = []
        lower: Any = None
        upper: Any = None
        for slot in slots:
            value: Any = slot.constraint.evaluate(state, dt)
            lo, hi = self._sides(slot, value)
            if lower is None:
                lower_names, upper_names, lower, upper = list(value.names), list(value.names), lo, hi
                continue
            for i, (tighter_lo, tighter_hi) in enumerate(
                zip((lo > lower).tolist(), (hi < upper).tolist(), strict=True)
            ):
                if tighter_lo:
                    lower_names[i] = value.names[i]
                if tighter_hi:
                    upper_names[i] = value.names[i]
            lower, upper = np.maximum(lower, lo), np.minimum(upper, hi)
        return tuple(lower_names), tuple(upper_names)

    def split_box(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(soft lower, soft upper, hard lower, hard upper): the box of the constraints that may be softened
        and of those that may not (``Constraint.hard``, e.g. velocity limits) [rad]."""
        nv = self.nv
        soft_lo, soft_hi = np.full(nv, -np.inf), np.full(nv, np.inf)
        hard_lo, hard_hi = np.full(nv, -np.inf), np.full(nv, np.inf)
        for slot in self.bounds:
            lower, upper = self._sides(slot, slot.constraint.evaluate(state, dt))
            lo, hi = (hard_lo, hard_hi) if getattr(slot.constraint, "hard", False) else (soft_lo, soft_hi)
            np.maximum(lo, lower, out=lo)
            np.minimum(hi, upper, out=hi)
        return soft_lo, soft_hi, hard_lo, hard_hi

    def nonfinite(self, index: int, G: Any, h: Any, lower: Any, upper: Any, state: KinematicState, dt: float,
                  objective: bool = False) -> tuple[str, tuple[str, ...]]:  # fmt: skip
        """(message, row names) for the entry ``index`` that :func:`qpik.problem.finite.first_nonfinite` found
        in this level's arrays; ``objective``: the task part was a weighted level's g (nv entries)."""
        m, nv = len(h) if h is not None else 0, self.nv
        if index < m:
            slot = next(s for s in self.inequalities if s.rows.start <= index < s.rows.stop)
            name = self.row_names[index]
            row = [describe_value(x) for x in np.asarray(G)[index].tolist() if not math.isfinite(x)]
            what = f"h = {describe_value(np.asarray(h)[index])}" if not row else f"G row holds {', '.join(row)}"
            return f"constraint {slot.constraint!r} gives a row that cannot be enforced ({name}: {what})", (name,)
        if index < m + nv:
            k = index - m
            for slot in self.bounds:
                lo, hi = self._sides(slot, slot.constraint.evaluate(state, dt))
                if not (lo[k] < np.inf and hi[k] > -np.inf):
                    name = slot.constraint.names[k]
                    what = f"lower {describe_value(lo[k])}, upper {describe_value(hi[k])}"
                    return (
                        f"constraint {slot.constraint!r} gives a box side that cannot be enforced ({name}: {what})",
                        (name,),
                    )
            return f"{self.label}'s box is not finite at coordinate {k}", ()
        for task_slot in self.tasks:
            J, e = task_slot.values(state)
            if not (np.all(np.isfinite(e)) and np.all(np.isfinite(J))):
                return f"task {task_slot.task.name!r} gives a non-finite error or Jacobian (its target?)", ()
        i = index - m - nv
        what = "objective" if objective else f"task row {i}"
        return f"{self.label}'s {what} is not finite", ()

    def violated_rows(self, h: np.ndarray | None, outside: bool, state: KinematicState, dt: float) -> list[str]:
        """Rows already violated at the state: inequalities with h < 0 at Δq = 0 (for a constraint that says
        which of its rows are violated, ``violated()``, those: a damper's pairs inside their safety distance,
        not the rows a moving obstacle tightens), and box sides that exclude 0."""
        out: list[str] = []
        if h is not None and self.n_in and least(h) < 0.0:
            for slot in self.inequalities:
                own = getattr(slot.constraint, "violated", None)
                if own is not None:
                    out += [slot.constraint.names[i] for i in np.flatnonzero(own()).tolist()]
                else:
                    out += [slot.constraint.names[i] for i in np.flatnonzero(h[slot.rows] < 0.0).tolist()]
        if outside:  # each Bounds that excludes Δq = 0 on a coordinate, whatever the order they are listed in
            for slot in self.bounds:
                if self._moving and getattr(slot.constraint, "moving", False):
                    continue  # a moving box's sides say no violation
                value: Any = slot.constraint.evaluate(state, dt)
                lo, hi = self._sides(slot, value)
                out += [
                    n
                    for n, a, b in zip(value.names, lo.tolist(), hi.tolist(), strict=True)
                    if (a > CONFLICT_TOL or b < -CONFLICT_TOL) and n not in out
                ]
        return out
