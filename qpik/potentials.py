"""Objective functions of GPM and EJM, with their gradients and second derivatives.

GPM (paper eqs. 2.3–2.5, Khatib 1986): each control point j at distance ρ_j [m] from the obstacle
surface carries the repulsive potential

    U_j = ½ η (1/ρ_j − 1/ρ0)²   if ρ_j ≤ ρ0,   else 0                         [η·m⁻²]

whose force in joint space is F_j = −∂U_j/∂θ = η (1/ρ_j − 1/ρ0) (1/ρ_j²) ∇ρ_j, with ∇ρ_j = n_jᵀ J_{p_j}
the distance row of :mod:`qpik.distances`; z = Σ_j F_j (eq. 2.4).

EJM (paper §3, Baillieul 1985): the objective g(θ) = Σ_j 1/d_j over robot/obstacle pairs (the paper's
pairs are the control points J3 and J4 and the circle), minimised, with

    ∇g  = −Σ_j (1/d_j²) ∇d_j
    ∇²g = Σ_j [ (2/d_j³) ∇d_j ∇d_jᵀ − (1/d_j²) ∇²d_j ]
    ∇²d = J_pᵀ H_p J_p + Σ_i n_i ∂²p_i/∂θ²        (H_p: curvature of the distance at p)

For a circle (an infinite z-cylinder) H_p = (I_xy − n nᵀ)/‖p − C‖_xy, for a sphere (I − n nᵀ)/‖p − C‖.
The point Hessians ∂²p/∂θ² come from Pinocchio's kinematic Hessians (:func:`joint_kinematic_hessian`,
with the reshape the Pinocchio 4.1 binding needs) or, for a planar chain, from the closed form of
:class:`PlanarChain`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from qpik.distances import DistanceSet
from qpik.exceptions import InputError
from qpik.geometry import Circle, Obstacle, Sphere
from qpik.robot import BodyPoint, Robot, Segment
from qpik.state import KinematicState, skew

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_XY = np.diag([1.0, 1.0, 0.0])
_LEVI_CIVITA = np.zeros((3, 3, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _LEVI_CIVITA[_i, _j, _k], _LEVI_CIVITA[_i, _k, _j] = 1.0, -1.0


# ============================================================================ GPM: Khatib's potential
def _check_influence(eta: float, rho0: float) -> None:
    if not (np.isfinite(eta) and eta > 0):
        raise InputError(f"eta (η) must be a positive number, got {eta}")
    if not (np.isfinite(rho0) and rho0 > 0):
        raise InputError(f"rho0 (ρ0) must be a positive distance [m], got {rho0}")


def repulsive_potential(rho: np.ndarray, eta: float, rho0: float, rho_floor: float = 1e-3) -> np.ndarray:
    """Khatib's repulsive potential U (eq. 2.3) per distance.

    Args:
        rho: distances to the obstacle surface (P,) [m].
        eta: scaling factor η > 0.
        rho0: distance of influence ρ0 [m].
        rho_floor: distances below it (a point inside the obstacle, where U is undefined) are taken as
            ``rho_floor`` [m], so that U stays finite.

    Returns:
        U (P,) [η·m⁻²]; 0 where ρ > ρ0.
    """
    _check_influence(eta, rho0)
    rho = np.maximum(np.asarray(rho, dtype=float), rho_floor)
    return np.where(rho <= rho0, 0.5 * eta * (1.0 / rho - 1.0 / rho0) ** 2, 0.0)


def repulsive_gain(rho: np.ndarray, eta: float, rho0: float, rho_floor: float = 1e-3) -> np.ndarray:
    """w = η (1/ρ − 1/ρ0)/ρ² (0 beyond ρ0), so that F_j = −∂U_j/∂θ = w_j ∇ρ_j (eq. 2.5).

    Units: [η·m⁻³]; ``rho_floor`` as in :func:`repulsive_potential`.
    """
    rho = np.maximum(np.asarray(rho, dtype=float), rho_floor)
    return np.where(rho <= rho0, eta * (1.0 / rho - 1.0 / rho0) / (rho * rho), 0.0)


@dataclass(frozen=True)
class RepulsiveField:
    """Khatib's field at one configuration.

    Attributes:
        U: potential per pair (P,) [η·m⁻²].
        forces: F_j = −∂U_j/∂θ per pair (P, nv).
        z: Σ_j F_j (nv,), the paper's z of eq. 2.4.
    """

    U: np.ndarray
    forces: np.ndarray
    z: np.ndarray

    @property
    def total(self) -> float:
        """Σ_j U_j."""
        return float(self.U.sum())


def repulsive_field(distances: DistanceSet, eta: float, rho0: float, rho_floor: float = 1e-3) -> RepulsiveField:
    """U_j, F_j and z = Σ F_j (eqs. 2.3–2.5) from the pairs of a DistanceSet evaluated with rows."""
    rho = distances.d
    U = repulsive_potential(rho, eta, rho0, rho_floor)
    w = repulsive_gain(rho, eta, rho0, rho_floor)
    forces = w[:, None] * distances.rows
    return RepulsiveField(U=U, forces=forces, z=forces.sum(axis=0))


def repulsive_hessian(rho: np.ndarray, grad: np.ndarray, hess: np.ndarray, eta: float, rho0: float) -> np.ndarray:
    """∇²U = Σ_j [U_j''(ρ) ∇ρ_j ∇ρ_jᵀ + U_j'(ρ) ∇²ρ_j] (nv×nv), for Newton-type uses of the potential.

    Args:
        rho: distances (P,) [m]; grad: ∇ρ_j (P, nv); hess: ∇²ρ_j (P, nv, nv).
        U'(ρ) = −η (1/ρ − 1/ρ0)/ρ²;  U''(ρ) = η (3/ρ − 2/ρ0)/ρ³ (zero beyond ρ0).
    """
    rho = np.asarray(rho, dtype=float)
    inside = rho <= rho0
    d1 = np.where(inside, -eta * (1.0 / rho - 1.0 / rho0) / rho**2, 0.0)
    d2 = np.where(inside, eta * (3.0 / rho - 2.0 / rho0) / rho**3, 0.0)
    return np.einsum("j,ja,jb->ab", d2, grad, grad) + np.einsum("j,jab->ab", d1, hess)


# ============================================================================ EJM: g = Σ 1/d
@dataclass(frozen=True)
class InverseDistance:
    """The EJM objective g = Σ_j 1/d_j at one configuration.

    Attributes:
        g: the objective [m⁻¹].
        grad: ∇g (nv,) [m⁻¹/rad].
        hess: ∇²g (nv, nv), or None when not asked for.
    """

    g: float
    grad: np.ndarray
    hess: np.ndarray | None = None


def inverse_distance(d: np.ndarray, rows: np.ndarray, d_hess: np.ndarray | None = None) -> InverseDistance:
    """g = Σ 1/d_j, ∇g = −Σ ∇d_j/d_j², and ∇²g when the distance Hessians ``d_hess`` are given.

    Args:
        d: distances (P,) [m], all positive (g is undefined at or inside the obstacle).
        rows: ∇d_j (P, nv).
        d_hess: ∇²d_j (P, nv, nv), optional.
    """
    inv = 1.0 / d
    inv2 = inv * inv
    grad = -(inv2 @ rows)
    hess = None
    if d_hess is not None:
        hess = (2.0 * inv2 * inv * rows.T) @ rows - np.einsum("j,jab->ab", inv2, d_hess)
    return InverseDistance(g=float(inv.sum()), grad=grad, hess=hess)


def distance_curvature(obstacle: Obstacle, normal: np.ndarray, d: float) -> np.ndarray | None:
    """H_p = ∂²d/∂p² (3×3) of the distance from a point to ``obstacle``; None when not known in closed form.

    Circle (z-cylinder): (I_xy − n nᵀ)/‖p − C‖_xy; sphere: (I − n nᵀ)/‖p − C‖, with ‖p − C‖ = d + radius.
    """
    if isinstance(obstacle, Circle):
        return (_XY - np.outer(normal, normal)) / (d + obstacle.radius)
    if isinstance(obstacle, Sphere):
        return (np.eye(3) - np.outer(normal, normal)) / (d + obstacle.radius)
    return None


def point_distance_hessian(J_p: np.ndarray, dJ_p: np.ndarray, normal: np.ndarray, H_p: np.ndarray) -> np.ndarray:
    """∇²d = J_pᵀ H_p J_p + Σ_i n_i ∂²p_i/∂θ² (nv×nv) for a point p fixed to the robot.

    Args:
        J_p: point Jacobian (3, nv); dJ_p: its derivative (3, nv, nv) with dJ_p[:, :, k] = ∂J_p/∂θ_k;
        normal: unit normal n (3,); H_p: distance curvature (3, 3).
    """
    return J_p.T @ H_p @ J_p + np.tensordot(normal, dJ_p, axes=1)


def joint_kinematic_hessian(state: KinematicState, joint: int, computed: bool = True) -> np.ndarray:
    """∂J/∂θ_k (6, nv, nv) of joint ``joint``'s LOCAL_WORLD_ALIGNED Jacobian: H[:, :, k] = ∂J/∂θ_k.

    Pinocchio 4.1's binding returns the tensor with its memory laid out column-major but strided as
    row-major; re-reading it as ``reshape(-1).reshape((6, nv, nv), order='F')`` gives the right values
    (checked against finite differences in the tests).

    Args:
        state: the kinematic state (its joint Jacobians must be computed, as ``update`` does).
        joint: Pinocchio joint index.
        computed: False to run ``computeJointKinematicHessians`` first.
    """
    model, data = state.model, state.data
    if not computed:
        pin.computeJointKinematicHessians(model, data, state.q)
    H = pin.getJointKinematicHessian(model, data, joint, _LWA)
    return np.asarray(H).reshape(-1).reshape((6, model.nv, model.nv), order="F")


def point_jacobian_derivative(state: KinematicState, joint: int, p_world: np.ndarray, H: np.ndarray) -> np.ndarray:
    """∂J_p/∂θ_k (3, nv, nv) of a point fixed to ``joint``, from the joint's kinematic Hessian ``H``.

    With J_p = J_v − [r]× J_ω and r = p − o_joint:
    ∂J_p/∂θ_k = ∂J_v/∂θ_k − [∂r/∂θ_k]× J_ω − [r]× ∂J_ω/∂θ_k, where ∂r/∂θ_k = J_ω[:, k] × r.
    """
    J = state.joint_jacobian(joint)
    r = p_world - state.data.oMi[joint].translation
    Jw = J[3:]
    rx = skew(r)
    dr = -rx @ Jw  # (3, nv): column k = ω_k × r
    # [dr_k]× J_ω[:, l] = dr_k × J_ω[:, l], as out[:, l, k]
    cross = np.einsum("ijm,jk,ml->ilk", _LEVI_CIVITA, dr, Jw)
    return H[:3] - cross - np.einsum("ij,jlk->ilk", rx, H[3:])


# ============================================================================ planar closed form
class PlanarChain:
    """Closed-form kinematics of a serial chain of revolute joints whose axes are all ±z.

    Joint k (0-based) has a fixed placement (rotation β_k about z, translation t_k in its parent's
    frame) and turns by s_k θ_k about z (s_k = ±1). World angles and origins:

        φ_k = Σ_{i≤k} (β_i + s_i θ_i),   o_k = o_{k−1} + R(φ_{k−1}) t_k,   p = o_j + R(φ_j) l

    for a point p with local coordinates l in the frame of joint j. Then, for joints k, l ≤ j,

        ∂p/∂θ_k = s_k ẑ × (p − o_k),    ∂²p/∂θ_k∂θ_l = −s_k s_l (p − o_max(k,l))     (xy only)

    and 0 otherwise (THEORY §3's planar point Hessian). The frames come from the one Python copy of the
    planar kinematics, :meth:`qpik.planar.PlanarArm.frames` (``frames_batch``); these methods take the batch
    it gives, so that finite differences cost one vectorised call.
    """

    def __init__(self, beta: np.ndarray, sign: np.ndarray, offsets: np.ndarray):
        self.n = len(beta)
        self.beta = np.asarray(beta, dtype=float)
        self.sign = np.asarray(sign, dtype=float)
        self.offsets = np.asarray(offsets, dtype=float).reshape(self.n, 2)
        k = np.arange(self.n)
        self._maxidx = np.maximum(k[:, None], k[None, :])
        self._ss = -np.outer(self.sign, self.sign)

    @classmethod
    def from_robot(cls, robot: Robot) -> PlanarChain:
        """The chain of ``robot``.

        Raises:
            InputError: the robot is not a serial chain of revolute joints about ±z with placements
                rotated about z only.
        """
        model = robot.model
        n = model.nv
        if model.nq != n or model.njoints != n + 1:
            raise InputError(f"robot {robot.name!r} is not a chain of {n} one-dof joints")
        if list(model.parents)[1:] != list(range(n)):
            raise InputError(f"robot {robot.name!r} is not a serial chain")
        beta = np.zeros(n)
        offsets = np.zeros((n, 2))
        for i in range(1, n + 1):
            M = model.jointPlacements[i]
            R = M.rotation
            if abs(R[2, 2] - 1.0) > 1e-12:
                raise InputError(f"joint {model.names[i]!r} placement is not a rotation about z")
            beta[i - 1] = np.arctan2(R[1, 0], R[0, 0])
            offsets[i - 1] = M.translation[:2]
        state = KinematicState(robot, pin.neutral(model))
        sign = np.zeros(n)
        for i in range(1, n + 1):
            J = state.joint_jacobian(i)
            w = J[3:, i - 1]
            if not (np.allclose(w[:2], 0.0, atol=1e-12) and abs(abs(w[2]) - 1.0) < 1e-12):
                raise InputError(f"joint {model.names[i]!r} is not a revolute joint about ±z")
            sign[i - 1] = np.sign(w[2])
        return cls(beta, sign, offsets)

    @staticmethod
    def points(cs: np.ndarray, o: np.ndarray, joints: np.ndarray, local: np.ndarray) -> np.ndarray:
        """World xy of points (P,) fixed to chain joints ``joints`` (0-based) at ``local`` (P, 2): (B, P, 2)."""
        c, s = cs[:, joints, 0], cs[:, joints, 1]
        lx, ly = local[:, 0], local[:, 1]
        return o[:, joints] + np.stack([c * lx - s * ly, s * lx + c * ly], axis=2)

    def jacobians(self, p: np.ndarray, o: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Point Jacobians (B, P, 2, n) and D = p − o_k (B, P, n, 2); ``mask`` (P, n) marks k ≤ j."""
        D = p[:, :, None, :] - o[:, None, :, :]
        sm = self.sign * mask
        J = np.stack([-D[..., 1] * sm, D[..., 0] * sm], axis=2)
        return J, D

    def hessians(self, D: np.ndarray, mask2: np.ndarray) -> np.ndarray:
        """∂²p/∂θ_k∂θ_l (B, P, 2, n, n); ``mask2`` (P, n, n) marks k, l ≤ j."""
        Dm = D[:, :, self._maxidx, :]  # (B, P, n, n, 2)
        return np.moveaxis(Dm * (self._ss * mask2)[None, :, :, :, None], 4, 2)

    @staticmethod
    def masks(joints: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Ancestor masks (P, n) and (P, n, n) for points fixed to chain joints ``joints`` (0-based)."""
        mask = (np.arange(n)[None, :] <= np.asarray(joints)[:, None]).astype(float)
        return mask, mask[:, :, None] * mask[:, None, :]


def planar_points(robot: Robot, points: Sequence[BodyPoint]) -> tuple[np.ndarray, np.ndarray]:
    """(joints 0-based (P,), local xy (P, 2)) of body points on a planar chain."""
    return np.array([p.joint - 1 for p in points], dtype=int), np.array([p.local[:2] for p in points]).reshape(-1, 2)


def planar_segments(segments: Sequence[Segment]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(joints 0-based (K,), a (K, 2), b (K, 2)) of link segments on a planar chain."""
    joints = np.array([s.joint - 1 for s in segments], dtype=int)
    return (
        joints,
        np.array([s.a[:2] for s in segments]).reshape(-1, 2),
        np.array([s.b[:2] for s in segments]).reshape(-1, 2),
    )


def default_control_points(robot: Robot) -> tuple[BodyPoint, ...]:
    """The default control points of any arm: the origins of the joints in the second half of the chain
    (the paper's J3 and J4 on its 4-joint arm), leaving out origins that no joint moves."""
    model = robot.model
    joints = list(range(1, model.njoints))
    tail = joints[len(joints) // 2 :]
    mask = robot.support_mask
    points = []
    for j in tail:
        # the origin of joint j moves when a joint above it (not j itself, which turns about its origin) moves it
        parent = model.parents[j]
        if parent > 0 and mask[parent].any():
            points.append(BodyPoint(model.names[j], j, np.zeros(3)))
    return tuple(points)


def select_control_points(
    robot: Robot, default: Sequence[BodyPoint | str], frames: Sequence[str]
) -> tuple[BodyPoint, ...]:
    """The control points: the origins of ``frames`` when given, else ``default`` (body points, or frame
    names for their origins), else :func:`default_control_points`.

    Raises:
        FrameNotFound: a frame name the robot does not have (with the closest name suggested).
        InputError: no control point at all (the message names the robot's joints).
    """
    points = tuple(robot.body_point(f) if isinstance(f, str) else f for f in (frames or default))
    if not points:
        points = default_control_points(robot)
    if not points:
        raise InputError(
            f"no control points on robot {robot.name!r}: name frames with control_points=..., e.g. "
            + ",".join(robot.joint_names[-2:])
        )
    return points
