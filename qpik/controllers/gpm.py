"""The Gradient Projection Method with Khatib's repulsive potential (paper §2: eqs. 2.1–2.5).

Per sample k, from θ = θ(k−1):

    δx = x_ref(k) − f_E(θ)                    closed loop (imposed minus achieved), the scenario's task
    J⁺ = Jᵀ (J Jᵀ)⁻¹,   P = I − J⁺ J          (eq. 2.1)
    z  = Σ_j F_j,  F_j = −∂U_j/∂θ = η (1/ρ_j − 1/ρ0)(1/ρ_j²) ∇ρ_j   for ρ_j ≤ ρ0   (eqs. 2.3–2.5)
    δθ = J⁺ δx + P z,   θ(k) = θ ⊕ δθ

Where the potential acts (``avoid``):

- ``"points"`` (the paper's): the fixed control points, the scenario's (J3 and J4 on ``paper``) or the
  origins of the frames named in ``control_points``; ρ_j is their distance to each obstacle's surface.
- ``"links"`` (the 3D form, Maciejewski & Klein 1985): the closest point of every robot body to every
  obstacle (:mod:`qpik.closest_points`: link segments, or collision bodies by coal), with ∇ρ_j the row
  n_jᵀJ(p_j) at the moving witness point; every pair within ρ0 contributes its force.
- ``"auto"`` (default): "points" when control points are named (the ``points`` argument or the
  ``control_points`` parameter), else "links".

With a safety distance ``d_s`` (off by default, the paper's method), a step that would bring a pair
closer than d_s (d_s_self for self pairs) goes through the safety filter of :mod:`qpik.controllers.safety`
(the closest step in the task's metric that keeps every pair): the hand's own bodies, which the null
space cannot move, leave the path instead of entering the obstacle.

Choices where the paper is silent:

- ``damping`` λ > 0 uses damped least squares J^# = Jᵀ(JJᵀ + λ²I)⁻¹ for the task term, while the
  projector stays exact, P = I − V_r V_rᵀ from the SVD of J (I − J^#J would not be idempotent).
- z acts once per sample, so the avoidance per unit of path depends on Δα (the number of samples).
  ``rate_form=True`` applies P z dt instead (η is then a rate [1/s]): runs that keep the duration
  samples·dt fixed then apply the same avoidance whatever Δα.
- Defaults η = 0.2, ρ0 = 1.5 m: on ``paper`` they complete 360° with a link clearance of 0.43 m and a
  tracking error below 1.5 mm. The parameter study (experiments/gpm_ejm_study.py) finds every η ≤ 0.2
  with ρ0 ∈ [1, 3] m successful; η ≥ 0.5 with ρ0 ≥ 1.5 m fails at sample 1, where the first
  self-motion is so large that its second-order effect moves M_E by more than the 5 mm tolerance.

Per sample, ``StepResult.info`` records σ_min(J_E), ΣU and ‖z‖.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpik.closest_points import ClosestPoints, PairDistances, link_distance_model
from qpik.constraints import check_obstacles
from qpik.constraints.damper import SELF_SAFETY_DISTANCE
from qpik.controllers.base import build_params
from qpik.controllers.safety import SafetyFilter, check_safety
from qpik.controllers.step_limit import StepLimit
from qpik.distances import DistanceModel
from qpik.exceptions import InputError, UnknownNameError
from qpik.geometry import Obstacle
from qpik.planar import PlanarGPM, check_kinematics, select_planar
from qpik.potentials import select_control_points
from qpik.result import StepResult
from qpik.robot import BodyPoint, Robot
from qpik.state import KinematicState
from qpik.tasks.frame import FrameTask
from qpik.vecmath import all_finite, solve_small_spd

#: where the potential acts: the links' closest points, the fixed control points, or "auto" (see the module doc)
AVOID = ("auto", "links", "points")


def resolve_avoid(avoid: str, named_points: bool) -> str:
    """ "links" or "points" for ``avoid`` ("auto": "points" when control points are named, else "links").

    Raises:
        UnknownNameError: not one of AVOID.
    """
    if avoid not in AVOID:
        raise UnknownNameError("avoid", avoid, AVOID)
    if avoid == "auto":
        return "points" if named_points else "links"
    return avoid


@dataclass(frozen=True)
class GPMParams:
    """Parameters of GPM.

    Attributes:
        eta: η, the scaling factor of the repulsive potential (eq. 2.3) [m²·rad] per sample.
        rho0: ρ0, the distance of influence [m].
        damping: λ of damped least squares for the task term [m] (0: the paper's J⁺).
        rate_form: apply P z dt (z a joint velocity) instead of P z per sample.
        avoid: where the potential acts: "links" (every body's closest point to each obstacle), "points"
            (the fixed control points: the paper's) or "auto" (points when some are named, else links).
        control_points: frames whose origins are the control points (empty: the scenario's).
        rho_floor: distances below it are taken as it in U and F (a point inside the obstacle) [m].
        rank_tol: singular values of J below rank_tol·σ_max count as zero in the exact projector.
        kinematics: "auto" (the closed-form planar path of :mod:`qpik.planar` when it applies: a planar
            chain, an xy task, circles), "planar" (required) or "pinocchio" (always the general path).
            Both give the same δθ up to rounding. The planar path covers the points form without d_s.
        d_s: safety distance [m] of the safety filter (module doc); None: off (the paper's method).
        d_s_self: safety distance of the distance model's self pairs [m] (with d_s).
        limit_step: scale a step beyond the URDF velocity limits down to them (status "limited"); off, it
            is kept and flagged "over_velocity" (the paper's scenes run the faithful method).
    """

    eta: float = 0.2
    rho0: float = 1.5
    damping: float = 0.0
    rate_form: bool = False
    avoid: str = "auto"
    control_points: tuple[str, ...] = ()
    rho_floor: float = 1e-3
    rank_tol: float = 1e-10
    kinematics: str = "auto"
    d_s: float | None = None
    d_s_self: float = SELF_SAFETY_DISTANCE
    limit_step: bool = True

    def validate(self) -> None:
        check_kinematics(self.kinematics)
        resolve_avoid(self.avoid, False)
        check_safety(self.d_s, self.d_s_self, "GradientProjection")
        if not self.eta > 0:
            raise InputError(f"eta (η) must be > 0, got {self.eta}")
        if not self.rho0 > 0:
            raise InputError(f"rho0 (ρ0) must be a positive distance [m], got {self.rho0}")
        if self.damping < 0:
            raise InputError(f"damping (λ) must be ≥ 0, got {self.damping}")
        if not self.rho_floor > 0:
            raise InputError(f"rho_floor must be > 0 [m], got {self.rho_floor}")
        if not 0 < self.rank_tol < 1:
            raise InputError(f"rank_tol must be in (0, 1), got {self.rank_tol}")


def exact_projector(J: np.ndarray, rank_tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, singular values, V) of J: P = I − V_r V_rᵀ projects onto the null space of J exactly.

    The rank r counts singular values above rank_tol·σ_max, so P stays idempotent and J P = 0 even
    at a kinematic singularity.
    """
    _, s, Vt = np.linalg.svd(J)
    rank = int(np.count_nonzero(s > rank_tol * (s[0] if s.size else 0.0)))
    Vr = Vt[:rank]
    return np.eye(J.shape[1]) - Vr.T @ Vr, s, Vt


def _sigma_min(JJt: np.ndarray) -> float:
    """σ_min(J) from J Jᵀ (closed form for 2×2)."""
    if JJt.shape == (2, 2):
        (a, b), (_, d) = JJt.tolist()
        lam = 0.5 * (a + d - math.hypot(a - d, 2.0 * b))
    else:
        lam = float(np.linalg.eigvalsh(JJt)[0])
    return math.sqrt(max(lam, 0.0))


def _check_objective(objective: Any, robot: Robot) -> Any:
    """The null-space objective (None, or a task of nv rows whose Jacobian is the identity).

    Raises:
        InputError: not such a task.
    """
    if objective is None:
        return None
    for attr in ("dim", "name", "error", "jacobian"):
        if not hasattr(objective, attr):
            raise InputError(
                f"GradientProjection objective must be a task (dim, name, error, jacobian), got {objective!r}"
            )
    J = np.asarray(objective.jacobian(KinematicState(robot)))
    if objective.dim != robot.nv or not np.array_equal(J, np.eye(robot.nv)):
        raise InputError(
            f"GradientProjection objective {objective.name!r} must be a joint-space step ({robot.nv} rows, J = I), "
            f"got {objective.dim} rows (e.g. ManipulabilityTask, DistancePotentialTask, PostureTask(base=True))"
        )
    return objective


class GradientProjection:
    """δθ = J⁺ δx + (I − J⁺J) Σ_j F_j (eqs. 2.1–2.5; see the module docstring), for any task.

    Args:
        robot: the robot.
        task: the task (its target set by the caller); m = task.dim < nv.
        obstacles: the obstacles the bodies (or control points) are repelled from.
        points: the control points of ``avoid="points"`` (BodyPoint, or frame names; default: the
            ``control_points`` parameter, else :func:`qpik.potentials.default_control_points`).
        distances: the link model of ``avoid="links"`` and of the safety filter (the interface of
            :class:`qpik.distances.DistanceModel`, e.g. a scenario's ``link_distances()``; default
            :func:`qpik.closest_points.link_distance_model`: coal on the collision bodies, else the link
            segments). Given with ``obstacles``, it is set to them.
        objective: a joint-space objective projected into the null space beside Khatib's forces: a task with
            J = I whose error is a step Δq₀ per sample [rad] (e.g. :class:`qpik.tasks.ManipulabilityTask`,
            a :class:`qpik.tasks.PostureTask` with its base); δθ = J⁺ δx + P (z + Δq₀).
        **params: :class:`GPMParams` by name.

    Raises:
        InputError: not a redundant arm, bad parameters, no control point, an objective whose Jacobian is not
            the identity.
    """

    name = "gpm"

    def __init__(
        self,
        robot: Robot,
        task: FrameTask,
        obstacles: Sequence[Obstacle] = (),
        points: Sequence[BodyPoint | str] = (),
        distances: Any = None,
        objective: Any = None,
        **params: Any,
    ):
        self.robot, self.task = robot, task
        self.objective = _check_objective(objective, robot)
        self.params = p = build_params(GPMParams, params, "GradientProjection")
        m, n = task.dim, robot.nv
        if n <= m:
            raise InputError(f"GPM needs a redundant arm (n > m): {n} joints for {m} task rows")
        obstacles = check_obstacles(list(obstacles), "GradientProjection")
        #: "links" or "points": where the potential acts
        self.avoid = resolve_avoid(p.avoid, bool(points) or bool(p.control_points))
        #: the links' closest points (avoid="links", and the safety filter), or None
        self.links: ClosestPoints | None = None
        if self.avoid == "links" or p.d_s is not None:
            if distances is None:
                distances = link_distance_model(robot, obstacles)
            elif obstacles:
                distances.set_obstacles(obstacles)
            reach = max(p.rho0 if self.avoid == "links" else 0.0, p.d_s or 0.0)
            self.links = ClosestPoints(robot, distances, reach)
        #: the distance model the potential reads (control points, or the link model)
        self.distances: Any
        self._potential: ClosestPoints | None
        if self.avoid == "points":
            self.points = select_control_points(robot, points, p.control_points)
            self.distances = DistanceModel(self.points, obstacles)
            self._potential = ClosestPoints(robot, self.distances, math.inf)
        else:
            self.points = ()
            self.distances = self.links.model if self.links is not None else None
            self._potential = self.links
        self.safety = SafetyFilter(p.d_s, p.d_s_self) if p.d_s is not None else None
        if self.safety is not None and self.links is not None:
            self.safety.prepare(self.links.obstacle_pairs, self.links.pair_count, n)
        self._pairs: PairDistances | None = None
        self.limit = StepLimit(robot, p.limit_step)
        self._planar: Any = None
        if self.avoid == "points" and self.safety is None and self.objective is None:
            self._planar = select_planar(
                p.kinematics,
                lambda: PlanarGPM(robot, task, self.points, obstacles, p.eta, p.rho0, p.rho_floor),
                "gpm",
            )
        elif p.kinematics == "planar":
            raise InputError("kinematics='planar' does not apply to gpm: it covers avoid=points without d_s")

    def reset(self, state: KinematicState) -> None:
        """Before the first step: the planar path reads only q, so the state may defer Pinocchio's work."""
        if self._planar is not None:
            state.lazy = True  # the planar step reads only q: Pinocchio runs when someone reads its data

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Obstacles moved.

        Args:
            obstacles: the obstacles, moved or replaced (a list of `qpik.geometry` obstacles with distinct
                names).
        """
        obstacles = check_obstacles(list(obstacles), "GradientProjection.set_obstacles")
        for pairs in {id(x): x for x in (self._potential, self.links) if x is not None}.values():
            pairs.set_obstacles(obstacles)
        if self._planar is not None:
            try:
                self._planar.set_obstacles(obstacles)
            except InputError:
                self._planar = None

    def null_space_vector(self, state: KinematicState) -> tuple[np.ndarray, float]:
        """(z, ΣU) at ``state``: the sum of the repulsive forces (eq. 2.4) and the total potential.

        The pairs are those of :attr:`avoid` (control points or the links' closest points), measured by
        :class:`qpik.closest_points.ClosestPoints`; the field is summed on floats over the pairs within ρ0.
        """
        pairs = self._potential.evaluate(state) if self._potential is not None else None
        self._pairs = pairs if self._potential is self.links else None
        if pairs is None:
            return np.zeros(self.robot.nv), 0.0
        return self._field(pairs.obstacle_d, pairs.obstacle_rows)

    def _field(self, d: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, float]:
        """(z, ΣU) of Khatib's field (eqs. 2.3–2.5) over the pairs (d [m], rows ∇d [m/rad]) within ρ0."""
        p = self.params
        eta, rho0, floor = p.eta, p.rho0, p.rho_floor
        inv0 = 1.0 / rho0
        near, weights, U = [], [], 0.0
        for j, di in enumerate(d.tolist()):
            rho = di if di > floor else floor
            if rho > rho0:
                continue
            k = 1.0 / rho - inv0
            U += 0.5 * eta * k * k
            near.append(j)
            weights.append(eta * k / (rho * rho))
        if not near:
            return np.zeros(self.robot.nv), U
        return np.dot(weights, rows[near]), U

    def solve(self, state: KinematicState, dt: float) -> StepResult:
        """One step towards the task's target (z scaled by dt in the rate form)."""
        return self.limit.apply(self._solve(state, dt), dt)

    def _solve(self, state: KinematicState, dt: float) -> StepResult:
        p = self.params
        scale = dt if p.rate_form else 1.0
        if self._planar is not None:
            target = self.task.target_position
            if target is None:
                raise self.task._missing()
            if not all_finite(target):
                return StepResult(
                    np.zeros(self.robot.nv), "failed", message=f"task {self.task.name!r}: non-finite target"
                )
            if p.damping == 0.0:
                return self._step_planar(state, target, scale)
            J0, J1, dx, z, U = self._planar.evaluate(state.q, target)
            J = np.array([J0, J1])
            dx, z = np.array(dx), np.array(z)
        else:
            J = self.task.jacobian(state)
            dx = self.task.error(state)
            if not all_finite(dx):
                return StepResult(
                    np.zeros(self.robot.nv), "failed", message=f"task {self.task.name!r}: non-finite error"
                )
            z, U = self.null_space_vector(state)
        extra = self.objective.error(state) if self.objective is not None else None
        result = self._step(J, dx, z, U, scale, extra)
        if self.safety is None or result.status != "ok":
            return result
        return self._filtered(state, result, J, dt)

    def _filtered(self, state: KinematicState, result: StepResult, J: np.ndarray, dt: float) -> StepResult:
        """The step through the safety filter (:mod:`qpik.controllers.safety`); ``info["held_pairs"]`` counts
        the pairs it holds on their safety distance (0: the method's own step)."""
        pairs = self._pairs if self._pairs is not None else self.links.evaluate(state)  # type: ignore[union-attr]
        dq, status, held = self.safety.apply(  # type: ignore[union-attr]
            pairs.d, pairs.rows, pairs.obstacle_pairs, result.dq, J, self.limit.box(dt)
        )
        message = "the safety distances conflict: some softened" if status == "relaxed" else ""
        return StepResult(dq, status, 1, info={**result.info, "held_pairs": float(held)}, message=message)

    def _step_planar(self, state: KinematicState, target: np.ndarray, scale: float) -> StepResult:
        """:meth:`_step` with damping = 0 for an xy task, on floats (:meth:`qpik.planar.PlanarGPM.gpm_step`)."""
        dq, _det, lam, U, zn, finite = self._planar.gpm_step(state.q, target, scale)
        if dq is None:
            return StepResult(
                np.zeros(self.robot.nv), "singular", message="J Jᵀ is singular (set damping > 0)", info={"U": U}
            )
        if not (finite or bool(np.all(np.isfinite(dq)))):
            return StepResult(np.zeros(self.robot.nv), "singular", message="J Jᵀ is numerically singular")
        return StepResult(dq, "ok", 1, info={"sigma_min_JE": math.sqrt(max(lam, 0.0)), "U": U, "z_norm": zn})

    def _step(
        self, J: np.ndarray, dx: np.ndarray, z: np.ndarray, U: float, scale: float, extra: np.ndarray | None = None
    ) -> StepResult:
        """δθ = J⁺ δx + P z from the task Jacobian J, the task error δx and Khatib's z (times ``scale``), plus the
        objective's step ``extra`` [rad] in the null space."""
        p = self.params
        z = z * scale
        if extra is not None:
            z = z + extra
        if p.damping == 0.0:
            JJt = J @ J.T
            # J⁺ z is the task-space part of z; P z = z − J⁺(J z) without forming P: δθ = Jᵀ y + z, J Jᵀ y = δx − J z
            y = solve_small_spd(JJt, dx - J @ z)
            if y is None:
                return StepResult(
                    np.zeros(self.robot.nv), "singular", message="J Jᵀ is singular (set damping > 0)", info={"U": U}
                )
            dq = J.T @ y + z
            if not all_finite(dq):
                return StepResult(np.zeros(self.robot.nv), "singular", message="J Jᵀ is numerically singular")
            sigma = _sigma_min(JJt)
        else:
            Uj, s, Vt = np.linalg.svd(J)
            rank = int(np.count_nonzero(s > p.rank_tol * s[0]))
            Vr = Vt[:rank]
            Jd = Vt[: s.size].T @ ((s / (s * s + p.damping**2))[:, None] * Uj.T)
            dq = Jd @ dx + (z - Vr.T @ (Vr @ z))
            sigma = float(s[-1]) if s.size else 0.0
        return StepResult(dq, "ok", 1, info={"sigma_min_JE": sigma, "U": U, "z_norm": math.sqrt(float(z @ z))})
