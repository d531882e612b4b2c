"""PathTask: follow a path with a progress variable, so that the reference waits while the arm is held off.

Trajectory tracking asks x(q_k) = x_ref(k) whatever happened before. Path following (shared THEORY §7) lets
the progress s [samples of the nominal schedule, real] move with the arm: the decision vector gains one
variable σ beside Δq, the deviation of this cycle's progress from its goal,

    s_goal = min(k, s + κ, s_end),     s_new = s_goal + σ,     s − s_goal ≤ σ ≤ 0

(k the cycle: on schedule s_goal = s + 1; behind it the reference catches up at most κ samples per
cycle; it never goes back, and it falls at most ``max_lag`` behind the clock: an obstacle that sits on the
path holds the hand in front of it for good, and only a reference that moves on draws the hand around).
With e = x_ref(s_goal) − x(q) and t = dx_ref/ds at s_goal [m or rad per sample], the rows are, to
first order, J Δq − t σ = e. The residual r = J Δq − t σ − e is split into its part along the path,
r_l = t̂t̂ᵀ r (lag), and across it, r_c = r − r_l (contour), and the task's cost is

    ½ w_c ‖r_c‖² + ½ w_l ‖r_l‖² + ½ w_p ‖t‖² σ²

(``contour_weight``, ``lag_weight`` [1]; ``progress_weight`` [1]: a sample of progress given up costs
w_p times the lag it removes, so w_p < 1 lets the reference wait). The variable the problem holds is
μ = ‖t‖ σ, the reference's move along the path [m or rad], so that its column is the unit tangent and the
problem's damping ½λμ² stays small against w_p. The rows are written pre-weighted:
W^{1/2} = √w_c (I − t̂t̂ᵀ) + √w_l t̂t̂ᵀ, then J Δq − t̂ μ = e, plus the row √w_p μ = 0.

A cycle (:meth:`PathTask.step`) on schedule first solves with σ = 0, the clock's step: while its predicted
lag |t̂ᵀ(e − J Δq)| stays within ``lag_tolerance`` [m] the step is exactly the trajectory run's (with
w_c = w_l = 1 the rows are the frame task's). Otherwise it solves again with σ free, and the reference
waits; behind the schedule (waiting, or catching up) it solves with σ free at once. :meth:`advance` then
moves s to s_goal + σ. On a planar chain the fused evaluator (qpik.planar) gives the frame task's J and e
and the dampers' rows, and the rows over [Δq; μ] are built from them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from qpik.exceptions import InputError
from qpik.paths import CirclePath, WaypointsPath
from qpik.tasks.base import Task
from qpik.tasks.frame import FrameTask

if TYPE_CHECKING:
    from qpik.result import StepResult
    from qpik.robot import Robot
    from qpik.state import KinematicState


#: the μ bound of the clock's step, [0, 0] (read-only: the box copies it)
_ZERO = np.zeros(1)
_ZERO.setflags(write=False)


def _positive(value: float, name: str, lower: float = 0.0, strict: bool = True) -> float:
    """A finite number above ``lower`` (or at least it when not ``strict``)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or (value <= lower if strict else value < lower):
        raise InputError(f"path task: {name} must be a finite number {'>' if strict else '≥'} {lower}, got {value!r}")
    return float(value)


class PathTask(Task):
    """A frame follows ``path`` with a progress variable (module doc).

    Args:
        robot: the robot.
        frame: the frame that follows the path.
        path: a path of :mod:`qpik.paths` (``at(s)``, ``rate(s)``, ``samples``, ``dt``).
        rows: the frame's rows, as for :class:`FrameTask` ("position", "pose", "position2d", …).
        start_rotation: the frame's world rotation at the start, which the path's relative rotation turns
            (needed for rows with orientation).
        contour_weight, lag_weight: w_c, w_l [1].
        progress_weight: w_p [1].
        catch_up: κ, most samples of progress per cycle (≥ 1) [samples].
        lag_tolerance: predicted lag [m or rad] up to which the clock's step is kept.
        max_lag: most time the reference may fall behind the clock [s] (an obstacle on the path holds the
            hand in front of it for good: past max_lag the reference moves on and draws the hand around).
        name: the task's name (default: the frame task's).

    Attributes:
        s: the progress [samples], 0 at the start; ``s_end`` = path.samples.
        cycle: the control cycles begun so far (k).
    """

    aux_dim = 1

    def __init__(
        self,
        robot: Robot,
        frame: str,
        path: Any,
        rows: str | Any = "position",
        start_rotation: np.ndarray | None = None,
        contour_weight: float = 1.0,
        lag_weight: float = 1.0,
        progress_weight: float = 0.1,
        catch_up: float = 2.0,
        lag_tolerance: float = 1e-3,
        max_lag: float = 1.0,
        name: str | None = None,
    ):
        if not (callable(getattr(path, "at", None)) and callable(getattr(path, "rate", None))):
            raise InputError(f"path task: the path must have at(s) and rate(s) (qpik.paths), got {type(path).__name__}")
        self.frame_task = FrameTask(robot, frame, rows=rows, name=name)
        self.robot = robot
        self.path = path
        self.name = self.frame_task.name
        self.dim = self.frame_task.dim + 1
        self.s_end = float(path.samples)
        self.contour_weight = _positive(contour_weight, "contour_weight")
        self.lag_weight = _positive(lag_weight, "lag_weight")
        self.progress_weight = _positive(progress_weight, "progress_weight")
        self.catch_up = _positive(catch_up, "catch_up", 1.0, strict=False)
        self.lag_tolerance = _positive(lag_tolerance, "lag_tolerance", strict=False)
        self.max_lag = _positive(max_lag, "max_lag", strict=False)
        self._max_behind = self.max_lag / float(path.dt)  # [samples]
        ft = self.frame_task
        if ft.rotation_rows.size and start_rotation is None:
            raise InputError(f"path task {self.name!r}: rows with orientation need start_rotation")
        self.start_rotation = None if start_rotation is None else np.array(start_rotation, dtype=float, order="C")
        self._rows = np.concatenate([ft.position_rows, 3 + ft.rotation_rows])  # into [x y z ωx ωy ωz]
        self._position_only = not ft.rotation_rows.size
        #: the rows are all of x y z (position) or all six (pose): the tangent needs no indexing
        self._all_rows = len(self._rows) in (3, 6) and np.array_equal(self._rows, np.arange(len(self._rows)))
        self._trusted = isinstance(path, (CirclePath, WaypointsPath))
        #: the path's point, rotation and rates in one call, where it has one (qpik.paths)
        self._frame_at = getattr(path, "frame_at", None) if self._trusted else None
        #: the frame's target rotation when the path does not turn it (its start rotation, set once)
        self._fixed_rotation = self.start_rotation is not None and self._trusted and not getattr(path, "rotates", True)
        self.reset()

    # ----------------------------------------------------------------- progress
    def reset(self) -> None:
        """Back to the start of the path (s = 0, cycle 0)."""
        self.s = 0.0
        self.cycle = 0
        self.goal = 0.0
        self.free = False
        self._unit = np.zeros(self.dim - 1)
        self._norm = 0.0
        self._sqrt_w = np.eye(self.dim - 1)
        #: W^{1/2} = scale · I when w_c = w_l (None: the matrix _sqrt_w, set at each aim)
        self._scale: float | None = math.sqrt(self.contour_weight) if self.contour_weight == self.lag_weight else None
        self._sqrt_progress = math.sqrt(self.progress_weight)
        #: μ's column of the rows, [−W^{1/2} t̂; √w_p] (zero where the path stands still)
        self._mu_column = np.zeros(self.dim)
        #: the (J, e) buffers of :meth:`rows` (made at its first call, for the Jacobian's width)
        self._buffers: tuple[np.ndarray, np.ndarray] | None = None
        self._aim(0.0)

    @property
    def completed(self) -> bool:
        """The progress reached the end of the path."""
        return self.s >= self.s_end - 1e-9

    def _aim(self, goal: float) -> None:
        """The frame's target at progress ``goal``, the tangent t and the weighting W^{1/2} there."""
        self.goal = goal
        self._column_stale = True
        ft = self.frame_task
        if self._frame_at is not None:
            position, rotation, dp, omega = self._frame_at(goal)
        else:
            position, rotation = self.path.at(goal)
            dp, omega = self.path.rate(goal)
        if not self._trusted:
            target_rotation = None if self.start_rotation is None else rotation @ self.start_rotation
            ft.set_target(position=position, rotation=target_rotation)
        else:  # a path of qpik.paths gives fresh, finite positions and rotations
            ft.target_position = position
            if self._fixed_rotation:
                if ft.target_rotation is not self.start_rotation:
                    ft.target_rotation = self.start_rotation
            elif self.start_rotation is not None:
                ft.target_rotation = rotation @ self.start_rotation
        if self._position_only:
            t = dp if self._all_rows else dp[self._rows]
        else:
            t = np.concatenate([dp, omega])
            if not self._all_rows:
                t = t[self._rows]
        values = t.tolist()
        norm = self._norm = math.sqrt(sum(x * x for x in values))
        column = self._mu_column
        if norm > 0.0 and self._scale is not None:  # W^{1/2} = scale · I (w_c = w_l): the frame task's rows
            # on Python floats: one array write
            self._unit = t / norm
            factor = -self._scale / norm
            column[:-1] = [factor * x for x in values]
            column[-1] = self._sqrt_progress
            return
        self._unit = t / norm if norm > 0 else t
        if norm == 0.0:  # the path stands still here: μ has no column, and W^{1/2} = √w_c I
            column.fill(0.0)
            if self._scale is None:
                self._sqrt_w = math.sqrt(self.contour_weight) * np.eye(len(t))
        else:  # W^{1/2} = √w_c (I − t̂t̂ᵀ) + √w_l t̂t̂ᵀ
            along = np.outer(t, t) / norm**2
            self._sqrt_w = np.sqrt(self.contour_weight) * (np.eye(len(t)) - along) + np.sqrt(self.lag_weight) * along
            np.matmul(self._sqrt_w, -self._unit, out=column[:-1])
            column[-1] = self._sqrt_progress

    def begin(self) -> None:
        """Start control cycle k + 1: the goal min(k + 1, s + κ, s_end), σ held at 0 (the clock's step)."""
        self.cycle += 1
        self.free = False
        self._aim(min(float(self.cycle), self.s + self.catch_up, self.s_end))

    def aux_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of μ = ‖t‖ σ [m or rad]: [0, 0] for the clock's step, once free
        [‖t‖ (max(s, k − max_lag/dt) − s_goal), 0]: never back, never more than max_lag behind the clock."""
        if not self.free:
            return _ZERO, _ZERO
        lowest = max(self.s, self.cycle - self._max_behind)
        return np.array([self._norm * min(lowest - self.goal, 0.0)]), _ZERO

    def predicted_lag(self, state: KinematicState, dq: np.ndarray) -> float:
        """|t̂ᵀ(e − J Δq)|: the error the clock's step leaves along the path, to first order [m or rad].

        Args:
            dq: a step Δq (nv) [rad].
        """
        if self._norm == 0.0:
            return 0.0
        ft = self.frame_task
        return abs(float(self._unit @ (ft.error(state) - ft.jacobian(state) @ dq)))

    def step(self, problem: Any, state: KinematicState, dt: float) -> StepResult:
        """One control cycle of ``problem`` (which holds this task): the clock's step, or the step with the
        progress free when the clock's leaves more than ``lag_tolerance`` of lag (module doc).

        Args:
            problem: the `Problem` that holds this task.
        """
        self.begin()
        if self.goal <= self.s + 1.0 + 1e-9:  # on schedule: the clock's step first
            result = problem.solve(state, dt)
            if result.status != "failed" and self.predicted_lag(state, result.dq) <= self.lag_tolerance:
                return result
        self.free = True  # behind the schedule (waiting or catching up), or the clock's step lags
        return problem.solve(state, dt)

    def sigma(self, result: StepResult) -> float:
        """The step's progress deviation σ = μ / ‖t‖ [samples] (0 on the clock's step).

        Args:
            result: the step the problem returned.
        """
        if not self.free or self._norm == 0.0 or not result.aux:
            return 0.0
        return float(result.aux.get(self.name, np.zeros(1))[0]) / self._norm

    def advance(self, result: StepResult) -> float:
        """Move the progress by the step's σ: s ← clip(s_goal + σ, s, s_end); returns the new s [samples].

        Args:
            result: the step the problem returned (its `aux[name]` holds μ).
        """
        self.s = min(max(self.goal + self.sigma(result), self.s), self.s_end)  # scalars: no numpy call
        return self.s

    def reference_position(self) -> np.ndarray:
        """The path's point at the current progress s [m]."""
        return self.path.at(self.s)[0]

    # ----------------------------------------------------------------- rows
    def error(self, state: KinematicState) -> np.ndarray:
        """[W^{1/2} e; 0] with e = x_ref(s_goal) − x(q) (dim,)."""
        return self.error_from(self.frame_task.error(state))

    def jacobian(self, state: KinematicState) -> np.ndarray:
        """[[W^{1/2} J, −W^{1/2} t̂], [0, √w_p]], shape (dim, nv + 1): Δq's columns, then μ's."""
        return self.jacobian_from(self.frame_task.jacobian(state))

    def rows(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """(J, e) of :meth:`jacobian` and :meth:`error` in buffers of the task's own, valid until the next call: the
        problem's hot path (qpik.problem.aux lays them out without a copy); μ's column and the last row are
        written at each aim, J's block and e from the frame task's."""
        ft = self.frame_task
        J, e = ft.jacobian(state), ft.error(state)
        buffers = self._buffers
        if buffers is None or buffers[0].shape[1] != J.shape[1] + 1:
            buffers = self._buffers = (np.zeros((self.dim, J.shape[1] + 1)), np.zeros(self.dim))
            self._column_stale = True
        J_out, e_out = buffers
        scale = self._scale
        if scale is None:
            np.matmul(self._sqrt_w, J, out=J_out[:-1, :-1])
            np.matmul(self._sqrt_w, e, out=e_out[:-1])
        elif scale == 1.0:
            J_out[:-1, :-1] = J
            e_out[:-1] = e
        else:
            np.multiply(J, scale, out=J_out[:-1, :-1])
            np.multiply(e, scale, out=e_out[:-1])
        if self._column_stale:  # μ's column changes at an aim only
            J_out[:, -1] = self._mu_column
            self._column_stale = False
        return J_out, e_out

    def error_from(self, e: np.ndarray) -> np.ndarray:
        """The task's error from its frame task's error e (a fused evaluator's, qpik.planar).

        Args:
            e: the frame task's error (its rows) [m, rad].
        """
        out = np.empty(self.dim)
        scale = self._scale
        if scale is None:
            np.matmul(self._sqrt_w, e, out=out[:-1])
        else:
            np.multiply(e, scale, out=out[:-1])
        out[-1] = 0.0
        return out

    def jacobian_from(self, J: np.ndarray) -> np.ndarray:
        """The task's Jacobian from its frame task's Jacobian J (a fused evaluator's, qpik.planar).

        Args:
            J: the frame task's Jacobian (rows, nv).
        """
        nv = J.shape[1]
        out = np.empty((self.dim, nv + 1))
        scale = self._scale
        if scale is None:
            np.matmul(self._sqrt_w, J, out=out[:-1, :-1])
        else:
            np.multiply(J, scale, out=out[:-1, :-1])
        out[-1, :-1] = 0.0
        out[:, -1] = self._mu_column
        return out
