"""AccelerationLimits: the joints' accelerations bounded, |q̈| ≤ q̈_max, a constraint with memory of the previous step.

With v_prev = Δq_prev / dt_prev the velocity of the previous sample (the difference of the last two configurations
the constraint saw, or the step given to :meth:`AccelerationLimits.set_previous_step`), a step Δq of this sample
gives the acceleration (Δq/dt − v_prev)/dt, so |q̈| ≤ q̈_max is the box

    (v_prev − q̈_max dt) dt ≤ Δq ≤ (v_prev + q̈_max dt) dt          [rad, per coordinate]

and, for a joint with position limits, the velocity from which it can still stop before them (the braking
distance of Flacco et al. 2015 and Del Prete 2018, written for samples): with d = q_max − q, a velocity v with
v dt + v²/(2 q̈_max) ≤ d leaves room for this step and for braking after it, and the next sample's v − q̈_max dt
meets the same bound at d − v dt, so a run that starts inside keeps it:

    Δq/dt ≤ −q̈_max dt + √((q̈_max dt)² + 2 q̈_max (q_max − q))      (and its mirror towards q_min).

The rows are a box (``NAME:JOINT``, [rad]) on the coordinates that have an acceleration limit (the others
free). A box that excludes Δq = 0 is normal here (a moving joint cannot stop at once: ``Constraint.moving``),
so its sides are not reported as violated; where braking is already out of reach, the acceleration bound wins
(the box stays non-empty: the hardest braking the limit allows). Softened, like the position limits, only in
a relaxation's last step.

Memory: at each evaluation the constraint compares q with the configuration it saw last; a new q shifts the
memory (previous ← last, last ← q), so a loop that integrates each step and solves once per cycle needs no
call. Several evaluations at one q (a relaxation, a second solve of a path task) read the same memory.
:meth:`reset` forgets it (the robot at rest).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, ClassVar

import numpy as np
import pinocchio as pin

from qpik.constraints.base import Bounds, Constraint, velocity_names
from qpik.constraints.velocity_limits import _check_limit, _joint_rows
from qpik.exceptions import InputError

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState

#: the Franka Panda's published joint acceleration limits q̈_max [rad/s²] (Franka Control Interface, joints 1–7)
PANDA_ACCELERATION_LIMITS = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)


class AccelerationLimits(Constraint):
    """|(Δq/dt − v_prev)/dt| ≤ q̈_max and the braking bound before position limits, a box [rad] (module doc).

    Args:
        robot: the robot.
        limits: q̈_max [rad/s², m/s²]: one number for every velocity coordinate, nv of them (inf: free), or a
            mapping from joint names to one number or one per coordinate of the joint (the others free).
        braking: also bound the velocity by the braking distance to the position limits.
        name: prefix of the row names.

    Raises:
        InputError: a limit that is not positive, of the wrong count, or no limited coordinate at all.
        UnknownNameError: a joint name that names no joint of the robot.
    """

    moving: ClassVar[bool] = True

    def __init__(
        self,
        robot: Robot,
        limits: float | Sequence[float] | np.ndarray | Mapping[str, float | Sequence[float]],
        braking: bool = True,
        name: str = "acceleration_limit",
    ):
        self.robot, self.model = robot, robot.model
        nv = robot.nv
        a = np.full(nv, np.inf)
        if isinstance(limits, Mapping):
            for joint, value in limits.items():
                rows = _joint_rows(robot, joint)
                a[rows] = _check_limit(value, rows.stop - rows.start, joint)
        else:
            a = _check_limit(limits, nv, "every joint")
        limited = np.flatnonzero(np.isfinite(a))
        if not limited.size:
            raise InputError(f"{name}: no joint has a finite acceleration limit")
        self.indices = limited
        self.a_max = a[limited]
        self.names = velocity_names(robot, name)
        self.braking = bool(braking)
        # the position limits of the limited coordinates (vector joints with finite limits only)
        joint_of = np.zeros(nv, dtype=int)
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            joint_of[jm.idx_v : jm.idx_v + jm.nv] = j
        lo, hi = robot.q_min, robot.q_max
        self._q_index = np.full(limited.size, -1)
        for k, i in enumerate(limited.tolist()):
            jm = self.model.joints[int(joint_of[i])]
            qi = jm.idx_q + i - jm.idx_v
            if jm.nq == jm.nv and abs(lo[qi]) < 1e10 and abs(hi[qi]) < 1e10 and lo[qi] < hi[qi]:
                self._q_index[k] = qi
        self._has_limits = self._q_index >= 0
        self._lo = np.where(self._has_limits, lo[np.maximum(self._q_index, 0)], -np.inf)
        self._hi = np.where(self._has_limits, hi[np.maximum(self._q_index, 0)], np.inf)
        self._lower = np.full(nv, -np.inf)
        self._upper = np.full(nv, np.inf)
        self.reset()

    def reset(self) -> None:
        """Forget the previous steps: the next evaluation starts from rest."""
        self._q_last: np.ndarray | None = None
        self._dq_prev = np.zeros(self.indices.size)
        self._dt_prev = 0.0
        self._dt_last = 0.0

    def set_previous_step(self, dq: Sequence[float] | np.ndarray, dt: float) -> None:
        """Give the previous sample's step Δq_prev (nv) [rad] and its duration [s] (instead of the memory's: e.g. the
        measured motion of a robot that did not follow the command exactly).

        Args:
            dq: the previous step (nv) [rad].
            dt: its duration [s], > 0.

        Raises:
            InputError: a step of the wrong size or not finite, a bad dt.
        """
        step = np.asarray(dq, dtype=float).reshape(-1)
        if step.size != self.robot.nv or not np.all(np.isfinite(step)):
            raise InputError(f"previous step must be {self.robot.nv} finite numbers [rad], got {step.size}")
        if isinstance(dt, bool) or not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InputError(f"previous step duration must be a positive number of seconds, got {dt!r}")
        self._dq_prev = step[self.indices].copy()
        self._dt_prev = float(dt)

    def _remember(self, q: np.ndarray, dt: float) -> None:
        """Shift the memory when q is new (module doc)."""
        last = self._q_last
        if last is not None and np.array_equal(q, last):
            return
        if last is not None:
            self._dq_prev = pin.difference(self.model, last, q)[self.indices]
            self._dt_prev = self._dt_last
        self._q_last = np.array(q)
        self._dt_last = float(dt)

    @property
    def previous_velocity(self) -> np.ndarray:
        """v_prev of the limited coordinates [rad/s] (0 at rest)."""
        return self._dq_prev / self._dt_prev if self._dt_prev > 0 else np.zeros(self.indices.size)

    def bounds(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of Δq on the limited coordinates [rad] (module doc)."""
        self._remember(state.q, dt)
        v = self.previous_velocity
        a = self.a_max
        lower, upper = (v - a * dt) * dt, (v + a * dt) * dt
        if self.braking and self._has_limits.any():
            q = state.q[np.maximum(self._q_index, 0)]
            room_hi = np.where(self._has_limits, np.maximum(self._hi - q, 0.0), np.inf)
            room_lo = np.where(self._has_limits, np.maximum(q - self._lo, 0.0), np.inf)
            ad = a * dt
            brake_hi = dt * (np.sqrt(ad * ad + 2.0 * a * room_hi) - ad)
            brake_lo = -dt * (np.sqrt(ad * ad + 2.0 * a * room_lo) - ad)
            upper = np.maximum(np.minimum(upper, brake_hi), lower)
            lower = np.minimum(np.maximum(lower, brake_lo), upper)
        return lower, upper

    def evaluate(self, state: KinematicState, dt: float) -> Bounds:
        """The box of Δq [rad]: the bounds on the limited coordinates, free elsewhere (module doc)."""
        lower, upper = self.bounds(state, dt)
        self._lower[self.indices] = lower
        self._upper[self.indices] = upper
        return Bounds(self._lower.copy(), self._upper.copy(), self.names)
