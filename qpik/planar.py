"""Closed-form per-sample terms for planar chains, on Python floats (the fast path of gpm and qp).

A planar chain (:class:`qpik.potentials.PlanarChain`: serial revolute joints about ±z, placements
rotated about z only) with an xy point task and circle obstacles (infinite z-cylinders) needs, per
sample, only a handful of numbers: for n joints, joint k (0-based) with world angle φ_k and origin o_k,

    φ_k = Σ_{i≤k} (β_i + s_i θ_i),   o_k = o_{k−1} + R(φ_{k−1}) t_k,   p = o_j + R(φ_j) l

for a point with local xy coordinates l on joint j, and the point's Jacobian column k ≤ j is
s_k ẑ × (p − o_k). For a robot point p with unit normal n (from the obstacle, in the xy-plane) the
distance row nᵀJ_p (the damper's and Khatib's ∇ρ, paper eq. 2.5) is therefore

    (nᵀJ_p)_k = s_k [(p − o_k)_x n_y − (p − o_k)_y n_x]   for k ≤ j,   0 otherwise.

On arms of a few joints these loops over Python floats cost less than the fixed overhead of the
numpy calls that the general path (Pinocchio data, vectorised over pairs) makes on arrays of four
rows. The values are the general path's up to rounding (the tests compare Δq to 1e-10).

Classes:

- :class:`PlanarArm`: the chain's constants and the joint frames at q (lists of floats).
- :class:`PlanarQP`: H, g, the box and the damper rows of a problem's weighted level (and J, e for the
  cascade's levels), as a :class:`PlanarTerms`.
- :class:`PlanarGPM`: J_E, δx, Khatib's z and ΣU of :class:`qpik.controllers.GradientProjection`.
- :class:`PlanarFused`: the fused evaluator a :class:`qpik.problem.Problem` picks for these terms.

The same per-sample computations exist twice: here in Python, and compiled in
``qpik/_planar_kernel.c`` (built at install when a C compiler is present; :data:`NATIVE_KERNEL` tells).
The evaluators use the compiled kernel when it is built (``native=None``, the default) and this
module's Python otherwise; ``native=False`` forces the Python, which the tests compare the kernel
with (to rounding, 1e-12).

Both raise :class:`~qpik.exceptions.InputError` (saying why) when the scenario is not planar in
that sense; :func:`select_planar` turns that into the ``kinematics`` choice ("auto", "planar",
"pinocchio").
"""

from __future__ import annotations

import cmath
import logging
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from qpik.constraints import JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.exceptions import InputError, UnknownNameError
from qpik.geometry import Circle
from qpik.kernels import planar as _kernel
from qpik.potentials import PlanarChain
from qpik.robot import BodyPoint, Robot
from qpik.tasks import FrameTask, PathTask, PostureTask

log = logging.getLogger(__name__)

#: the ``kinematics`` parameter of gpm and qp
KINEMATICS = ("auto", "planar", "pinocchio")

#: True when the compiled planar kernel is built and current (qpik.kernels)
NATIVE_KERNEL = _kernel is not None
_EPS = 1e-12
_INF = math.inf


def _use_native(native: bool | None) -> bool:
    """Whether an evaluator runs the compiled kernel (``native``: None = when built)."""
    if native is None:
        return NATIVE_KERNEL
    if native and not NATIVE_KERNEL:
        raise InputError("the compiled planar kernel (qpik._planar_kernel) is not built: reinstall qpik with gcc")
    return bool(native)


def check_kinematics(value: str) -> None:
    """Raise UnknownNameError unless ``value`` is one of KINEMATICS."""
    if value not in KINEMATICS:
        raise UnknownNameError("kinematics", value, KINEMATICS)


class PlanarArm:
    """The constants of a planar chain and its joint frames at q, on Python complex numbers.

    A point (x, y) of the plane is the complex number x + iy; a rotation by φ is the product with
    e^{iφ}, so o_k = o_{k−1} + e^{iφ_{k−1}} t_k and p = o_j + e^{iφ_j} l.

    Attributes:
        n: number of joints.
        beta, sign: per joint, the placement's rotation about z [rad] and the axis sign ±1 (lists).
        t: per joint, the placement's translation in the parent frame, as x + iy [m] (list).

    Raises:
        InputError: the robot is not a planar chain (:meth:`PlanarChain.from_robot`).
    """

    def __init__(self, robot: Robot):
        chain = PlanarChain.from_robot(robot)
        self.n = chain.n
        self.beta = chain.beta.tolist()
        self.sign = chain.sign.tolist()
        self.t = [complex(x, y) for x, y in chain.offsets.tolist()]

    def frames(self, q: Sequence[float]) -> tuple[list[complex], list[complex]]:
        """(o_k, e^{iφ_k}) per joint (lists of n complex numbers) at configuration ``q`` [rad].

        The one Python copy of the planar forward kinematics (qpik/_planar_kernel.c ``frames`` is its compiled
        twin): the QP terms, the GPM step and EJM's closed forms all start from it.
        """
        o, w = [], []
        x = 0j
        e = 1.0 + 0j
        phi = 0.0
        rect = cmath.rect
        for b, sg, tk, qk in zip(self.beta, self.sign, self.t, q, strict=True):
            x += e * tk
            phi += b + sg * qk
            e = rect(1.0, phi)
            o.append(x)
            w.append(e)
        return o, w

    def frames_batch(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(cos/sin (B, n, 2), origins (B, n, 2)) of :meth:`frames` for a batch of configurations Q (B, n)."""
        B = len(Q)
        cs, origins = np.empty((B, self.n, 2)), np.empty((B, self.n, 2))
        for b, q in enumerate(np.asarray(Q, dtype=float).tolist()):
            o, w = self.frames(q)
            cs[b] = [(x.real, x.imag) for x in w]
            origins[b] = [(x.real, x.imag) for x in o]
        return cs, origins


def _chain_joint(robot: Robot, joint: int, what: str) -> int:
    """0-based chain index of Pinocchio joint ``joint`` (−1: fixed to the world)."""
    if not 0 <= joint < robot.model.njoints:
        raise InputError(f"{what} is on joint {joint}, which the robot does not have")
    return joint - 1


def _local(local) -> complex:
    v = np.asarray(local, dtype=float).reshape(-1)
    return complex(float(v[0]), float(v[1]))


def _circles(obstacles) -> list[tuple[complex, float, complex]]:
    """(centre, radius, velocity) per obstacle (complex xy); InputError unless every obstacle is a Circle."""
    out = []
    for o in obstacles:
        if type(o) is not Circle:
            raise InputError(f"obstacle {o.name!r} is a {type(o).__name__}, the planar path needs circles")
        v = np.asarray(o.velocity, dtype=float).reshape(-1)
        centre = complex(float(o.center3[0]), float(o.center3[1]))
        out.append((centre, float(o.radius), complex(float(v[0]), float(v[1]))))
    return out


def _xy_task(task, robot: Robot) -> tuple[int, complex]:
    """(chain joint, local xy) of an xy FrameTask's frame origin; InputError otherwise."""
    if not isinstance(task, FrameTask) or list(task.rows) != [0, 1]:
        raise InputError(f"the planar path needs an xy position task (task type position2d), got {task.name!r}")
    f = robot.model.frames[task.frame_id]
    return _chain_joint(robot, int(f.parentJoint), f"frame {f.name!r}"), _local(f.placement.translation)


def _support(joints: Sequence[int], sign: Sequence[float], n: int) -> np.ndarray:
    """(len(joints), n): s_k where joint k supports the row's body (k ≤ j), else 0."""
    out = np.zeros((len(joints), n))
    for r, j in enumerate(joints):
        out[r, : j + 1] = sign[: j + 1]
    return out


class PlanarTerms:
    """The QP terms of one sample of a planar chain (:meth:`PlanarQP.evaluate`), in Δq units.

    One object per evaluator, refilled by every evaluate: its arrays are the evaluator's buffers,
    valid until the next call (copy what must be kept).

    Attributes:
        H: (n, n) Hessian JᵀJ + (λ + w_p) I [m²/rad²].
        g: (n,) gradient −Jᵀe − w_p k_p (q_ref − q).
        G: (m, n) damper rows −nᵀJ_p (obstacle-major; zero rows where inactive) [m/rad].
        h: (m,) damper bounds ξ (d − d_s)/(d_infl − d_s) − dt nᵀv_obs, +inf where d ≥ d_infl [m].
        lower, upper: (n,) the box max(q_min − q, −q̇_max dt), min(q_max − q, q̇_max dt) [rad].
        d: (m,) pair distances [m].
        J: (2, n) xy Jacobian of the task point [m/rad].
        e: (2,) task error x_ref − x [m].
        outside: q lies outside a joint limit by more than 1e-7 rad.
        d_min: the smallest pair distance [m] (+inf without pairs).
    """

    __slots__ = ("G", "H", "J", "d", "d_min", "e", "g", "h", "lower", "outside", "upper")
    G: np.ndarray
    H: np.ndarray
    J: np.ndarray
    d: np.ndarray
    d_min: float
    e: np.ndarray
    g: np.ndarray
    h: np.ndarray
    lower: np.ndarray
    outside: bool
    upper: np.ndarray

    def __init__(self, buffer: np.ndarray, n: int, m: int):
        """Views of ``buffer`` laid out as qpik/_planar_kernel.c's qp_terms writes it."""
        sizes = {"H": n * n, "g": n, "G": m * n, "h": m, "lower": n, "upper": n, "d": m, "J": 2 * n, "e": 2}
        offset = 0
        for name, size in sizes.items():
            setattr(self, name, buffer[offset : offset + size])
            offset += size
        self.H = self.H.reshape(n, n)
        self.G = self.G.reshape(m, n)
        self.J = self.J.reshape(2, n)
        self.outside = False
        self.d_min = _INF

    @staticmethod
    def size(n: int, m: int) -> int:
        """Length of the buffer for n joints and m pairs (the last entry holds ``outside``)."""
        return n * n + 5 * n + m * n + 2 * m + 3


class PlanarQP:
    """H, g, the box and the damper rows of a one-level problem on a planar chain (the terms' own values).

    Per sample (qpik.problem.weighted): H = JᵀJ + (λ + w_p) I, g = −Jᵀe − w_p k_p (q_ref − q) with J
    the xy Jacobian of the task point and e = x_ref − x; the box max(q_min − q, −q̇_max dt) ≤ Δq ≤
    min(q_max − q, q̇_max dt); for every circle × link segment pair the closest point p = a + s u,
    s = clip(−(a − c)·u/‖u‖², 0, 1), d = ‖p − c‖ − r, n = (p − c)/‖p − c‖ and the damper row
    −nᵀJ_p Δq ≤ ξ (d − d_s)/(d_infl − d_s) − dt nᵀv_obs (+inf where d ≥ d_infl).

    In complex notation (D_k = p − o_k), J's column k is s_k i D_k and −nᵀJ_p's entry k is
    s_k Im(n̄ D_k) = s_k [Im(n̄ p) − (n_x o_k,y − n_y o_k,x)]: both are products of a few per-row
    coefficients with [1, o_x, o_y] (one matrix product for the task and all pairs), masked by s_k
    on the supporting joints.

    Args:
        robot: the planar chain.
        frame: the xy frame task (unit weight and gain); its target is read at each evaluation.
        damper: the dampers (link segments × circles), or None.
        joint_limits, velocity_limits: the limit terms, or None.
        damping: λ of the level [per rad²].
        posture: a posture task folded into H and g (scalar weight), or None.
        dt: the sample time [s] (followed by :meth:`refresh`).
        native: run the compiled kernel (None: when it is built; see the module doc).

    Raises:
        InputError: not a planar chain, not an xy task with unit weights, an obstacle that is not a
            circle, a link model that is not analytic segments, joint limits that are not plain
            q_lim − q differences, or a potential term (general path only); ``native=True`` without
            the compiled kernel.
    """

    def __init__(
        self,
        robot: Robot,
        frame: FrameTask,
        damper: VelocityDamper | None = None,
        joint_limits: JointPositionLimits | None = None,
        velocity_limits: VelocityLimits | None = None,
        damping: float = 0.0,
        posture: PostureTask | None = None,
        dt: float = 0.01,
        native: bool | None = None,
    ):
        self.native = _use_native(native)
        self.arm = PlanarArm(robot)
        n = self.arm.n
        self.n = n
        self.ee = _xy_task(frame, robot)
        if np.ndim(frame.weight) != 0 or float(frame.weight) != 1.0 or frame.gain != 1.0:
            raise InputError("the planar path needs a unit weight and gain on the frame task")
        if posture is not None and np.ndim(posture.weight) != 0:
            raise InputError("the planar path needs a scalar posture weight")
        self.segments = []
        if damper is not None:
            distances = damper.distances
            if type(distances).__name__ != "DistanceModel":
                raise InputError("the planar path needs the analytic link distance model")
            if not damper._uniform:
                raise InputError("the planar path needs one safety distance for every pair")
            for seg in distances.segments:
                j = _chain_joint(robot, int(seg.joint), f"segment {seg.name!r}")
                a = _local(seg.a)
                u = _local(seg.b) - a
                uu = u.real * u.real + u.imag * u.imag
                self.segments.append((j, a, u, 1.0 / (uu if uu > _EPS else _EPS)))
        jl, vl = joint_limits, velocity_limits
        if jl is not None and not jl._vector:
            raise InputError("the planar path needs finite joint limits on plain vector joints")
        self.qmin: Any = jl._lo.tolist() if jl is not None else None
        self.qmax: Any = jl._hi.tolist() if jl is not None else None
        self.vmax: Any = vl._v.tolist() if vl is not None else None
        self.damping = float(damping)
        self.posture = posture
        self.damper = damper
        self.dt = float(dt)
        self._ones = [1.0] * n
        self._vdt_for: float | None = None
        self._vdt_list: list[float] = []
        self._posture_key: tuple | None = ()
        self._read_posture()
        self.set_obstacles(damper.distances.obstacles if damper is not None else [])

    def _read_posture(self) -> bool:
        """Take the posture task's target, weight and gain; True when they changed since the last read."""
        p = self.posture
        key = (id(p.q_ref), p.weight, p.gain) if p is not None else None
        if key == self._posture_key:
            return False
        self._posture_key = key
        w = float(p.weight) if p is not None else 0.0
        self.reg = (self.damping + w) * np.eye(self.n)
        self.posture_coef = w * p.gain if p is not None else 0.0
        self.q_ref = np.asarray(p.q_ref, dtype=float).tolist() if p is not None else [0.0] * self.n
        return True

    def refresh(self, dt: float) -> None:
        """Follow what may change between samples: the sample time, the posture target, the obstacles."""
        changed = self._read_posture()
        if dt != self.dt:
            self.dt = float(dt)
            changed = True
        damper = self.damper
        if damper is not None and damper.distances.obstacles is not self._obstacles:
            self.set_obstacles(damper.distances.obstacles)
        elif changed and self.native:
            self._consts = self._pack()

    def set_obstacles(self, obstacles) -> None:
        """Obstacles moved (InputError if one is not a circle)."""
        self._obstacles = obstacles
        self.circles = _circles(obstacles)
        self.moving = any(c[2] != 0 for c in self.circles)
        joints = [self.ee[0], self.ee[0]] + [seg[0] for _ in self.circles for seg in self.segments]
        self._mask = _support(joints, self.arm.sign, self.n)
        m = len(self.circles) * len(self.segments)
        if getattr(self, "m", None) != m or not hasattr(self, "_buffer"):
            self.m = m
            self._buffer = np.zeros(PlanarTerms.size(self.n, m))
            self.terms = PlanarTerms(self._buffer, self.n, m)
        if self.native:
            self._consts = self._pack()

    def _pack(self) -> np.ndarray:
        """The constants in the layout of qpik/_planar_kernel.c's qp_terms (header, joints, segments, circles)."""
        n, damper = self.n, self.damper
        j, lE = self.ee
        inf = [_INF] * n
        gain, d_s, d_infl, ff = (
            (damper.gain, damper.d_s, damper.d_infl, damper.feed_forward) if damper else (0, 0, 1, 0)
        )
        header = [n, len(self.segments), len(self.circles), j, lE.real, lE.imag, gain, d_s]
        header += [d_infl, float(ff and self.moving), self.dt, self.reg[0, 0]]
        header += [self.posture_coef, float(self.qmin is not None), float(self.vmax is not None)]
        vdt = self._vdt() if self.vmax is not None else inf
        qmin, qmax = self.qmin or [-_INF] * n, self.qmax or inf
        out = list(map(float, header))
        arm = self.arm
        for k in range(n):
            out += [arm.beta[k], arm.sign[k], arm.t[k].real, arm.t[k].imag, qmin[k], qmax[k], vdt[k], self.q_ref[k]]
        for sj, a, u, inv_uu in self.segments:
            out += [float(sj), a.real, a.imag, u.real, u.imag, inv_uu]
        for c, r, v in self.circles:
            out += [c.real, c.imag, r, v.real, v.imag]
        return np.array(out)

    def evaluate(self, q_arr: np.ndarray, target: np.ndarray) -> PlanarTerms:
        """The terms at q (:class:`PlanarTerms`, refilled in place); ``target``: x_ref [m] (x and y used)."""
        if self.native:
            t = self.terms
            t.d_min = _kernel.qp_terms(self._consts, q_arr, target, self._buffer)
            t.outside = self._buffer[-1] != 0.0
            return t
        return self._evaluate_python(q_arr, target)

    def _evaluate_python(self, q_arr: np.ndarray, target: np.ndarray) -> PlanarTerms:
        """:meth:`evaluate` on Python complex numbers (the reference of the compiled kernel)."""
        n, m = self.n, self.m
        v: Any  # a joint's speed bound, then an obstacle's velocity
        q = q_arr.tolist()
        arm = self.arm
        o, w = arm.frames(q)
        ox = [x.real for x in o]
        oy = [x.imag for x in o]
        j, lE = self.ee
        p = o[j] + w[j] * lE if j >= 0 else lE
        # coefficients against [1, o_x, o_y]: task rows J_x, J_y, then −nᵀJ_p per pair
        coef = [-p.imag, 0.0, 1.0, p.real, -1.0, 0.0]
        # box: max(q_min − q, −q̇_max dt) ≤ Δq ≤ min(q_max − q, q̇_max dt)
        outside = False
        if self.qmin is not None:
            lo, hi = [], []
            if self.vmax is not None:
                for a, b, v, qk in zip(self.qmin, self.qmax, self._vdt(), q, strict=False):
                    a -= qk
                    b -= qk
                    lo.append(a if a > -v else -v)
                    hi.append(b if b < v else v)
            else:
                for a, b, qk in zip(self.qmin, self.qmax, q, strict=True):
                    lo.append(a - qk)
                    hi.append(b - qk)
            outside = max(lo) > 1e-7 or min(hi) < -1e-7
        elif self.vmax is not None:
            hi = self._vdt()
            lo = [-v for v in hi]
        else:
            lo, hi = [-_INF] * n, [_INF] * n
        # dampers, obstacle-major like DistanceModel.names; a row with h = +inf is inactive, its
        # coefficients are left at 0 (the solvers never read an inactive row)
        damper = self.damper
        gain, d_s, d_infl = (damper.gain, damper.d_s, damper.d_infl) if damper is not None else (0.0, 0.0, 1.0)
        ff = damper is not None and damper.feed_forward and self.moving
        dt = self.dt
        h, ds = [], []
        zero3 = (0.0, 0.0, 0.0)
        for c, r, v in self.circles:
            for sj, aL, uL, inv_uu in self.segments:
                if sj >= 0:
                    rot = w[sj]
                    a = o[sj] + rot * aL
                    u = rot * uL
                else:
                    a, u = aL, uL
                w0 = a - c
                t = -(w0.real * u.real + w0.imag * u.imag) * inv_uu
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                diff = w0 + t * u
                rho = abs(diff)
                d = rho - r
                ds.append(d)
                if d >= d_infl:
                    h.append(_INF)
                    coef += zero3
                    continue
                nrm = diff / (rho if rho > _EPS else _EPS)
                pp = a + t * u
                nx, ny = nrm.real, nrm.imag
                coef += (nx * pp.imag - ny * pp.real, ny, -nx)
                if ff:
                    h.append(gain * (d - d_s) - dt * (nx * v.real + ny * v.imag))
                else:
                    h.append(gain * (d - d_s))
        flat = np.array([*self._ones, *ox, *oy, *coef, p.real - target[0], p.imag - target[1], *lo, *hi, *h, *ds])
        n3 = 3 * n
        o2 = n3 + 3 * (m + 2)
        B = flat[n3:o2].reshape(m + 2, 3) @ flat[:n3].reshape(3, n)
        B *= self._mask
        J = B[:2]
        out = self.terms
        np.matmul(J.T, J, out=out.H)
        out.H += self.reg
        np.matmul(flat[o2 : o2 + 2], J, out=out.g)
        if self.posture_coef:
            pc = self.posture_coef
            out.g -= np.array([pc * (a - b) for a, b in zip(self.q_ref, q, strict=True)])
        o3 = o2 + 2
        out.G[:] = B[2:]
        out.h[:] = flat[o3 + 2 * n : o3 + 2 * n + m]
        out.lower[:] = flat[o3 : o3 + n]
        out.upper[:] = flat[o3 + n : o3 + 2 * n]
        out.d[:] = flat[o3 + 2 * n + m :]
        out.J[:] = J
        np.negative(flat[o2 : o2 + 2], out=out.e)
        out.outside = outside
        self._buffer[-1] = float(outside)
        out.d_min = min(ds) if ds else _INF
        return out

    def _vdt(self) -> list[float]:
        """q̇_max dt per joint [rad] (computed once per dt)."""
        if self._vdt_for != self.dt:
            self._vdt_list = [v * self.dt for v in self.vmax]
            self._vdt_for = self.dt
        return self._vdt_list


class PlanarGPM:
    """J_E, δx, Khatib's z and ΣU of GPM for a planar chain (same values as the general path).

    Per control point j and circle: d_j = ‖p_j − c‖_xy − r, n_j = (p_j − c)/‖p_j − c‖, ρ_j = max(d_j,
    ρ_floor), U_j = ½η(1/ρ_j − 1/ρ0)² and F_j = η (1/ρ_j − 1/ρ0)/ρ_j² n_jᵀJ_{p_j} for ρ_j ≤ ρ0
    (eqs. 2.3–2.5), z = Σ_j F_j. In complex notation (D_k = p − o_k) the entry k of nᵀJ_p is
    −s_k Im(n̄ D_k).

    Args:
        native: run the compiled kernel in :meth:`gpm_step` (None: when it is built; see the module doc).

    Raises:
        InputError: not a planar chain, not an xy task, or an obstacle that is not a circle;
            ``native=True`` without the compiled kernel.
    """

    def __init__(
        self,
        robot: Robot,
        task,
        points: Sequence[BodyPoint],
        obstacles,
        eta: float,
        rho0: float,
        floor: float,
        native: bool | None = None,
    ):
        self.native = _use_native(native)
        self.arm = PlanarArm(robot)
        self.n = self.arm.n
        self.ee = _xy_task(task, robot)
        self.points = [
            (_chain_joint(robot, int(p.joint), f"control point {p.name!r}"), _local(p.local)) for p in points
        ]
        self.eta, self.rho0, self.floor = float(eta), float(rho0), float(floor)
        self.set_obstacles(obstacles)

    def set_obstacles(self, obstacles) -> None:
        """Obstacles moved (InputError if one is not a circle)."""
        self.circles = _circles(obstacles)
        if self.native:
            self._consts = self._pack()
            self._dq = np.zeros(self.n)

    def _pack(self) -> np.ndarray:
        """The constants in the layout of qpik/_planar_kernel.c's gpm_step (header, joints, points, circles)."""
        j, lE = self.ee
        out = [self.n, len(self.points), len(self.circles), j, lE.real, lE.imag, self.eta, self.rho0, self.floor]
        arm = self.arm
        for k in range(self.n):
            out += [arm.beta[k], arm.sign[k], arm.t[k].real, arm.t[k].imag]
        for pj, lp in self.points:
            out += [pj, lp.real, lp.imag]
        for c, r, _ in self.circles:
            out += [c.real, c.imag, r]
        return np.array(out, dtype=float)

    def _field(self, o: list[complex], w: list[complex]) -> tuple[list[float], float]:
        """(ζ, ΣU): Khatib's z with z_k = s_k ζ_k, and the total potential."""
        zeta = [0.0] * self.n
        U = 0.0
        eta, rho0, floor = self.eta, self.rho0, self.floor
        inv0 = 1.0 / rho0
        for c, r, _ in self.circles:
            for pj, lp in self.points:
                p = o[pj] + w[pj] * lp if pj >= 0 else lp
                diff = p - c
                rho = abs(diff)
                d = rho - r
                rf = d if d > floor else floor
                if rf > rho0:
                    continue
                k1 = 1.0 / rf - inv0
                U += 0.5 * eta * k1 * k1
                # w_j n̄ with w_j = η (1/ρ − 1/ρ0)/ρ²; F_j,k = −s_k Im(w_j n̄ D_k)
                cn = (diff / rho).conjugate() if rho > _EPS else 1.0 + 0j
                cn *= eta * k1 / (rf * rf)
                for k in range(pj + 1):
                    zeta[k] -= (cn * (p - o[k])).imag
        return zeta, U

    def evaluate(self, q_arr: np.ndarray, target: np.ndarray) -> tuple[list, list, list, list[float], float]:
        """(J row x, J row y, δx, z, ΣU) as lists of floats (J rows and z of length n) at q."""
        n = self.n
        sign = self.arm.sign
        o, w = self.arm.frames(q_arr.tolist())
        j, lE = self.ee
        p = o[j] + w[j] * lE if j >= 0 else lE
        J0 = [-sign[k] * (p - o[k]).imag for k in range(j + 1)] + [0.0] * (n - j - 1)
        J1 = [sign[k] * (p - o[k]).real for k in range(j + 1)] + [0.0] * (n - j - 1)
        zeta, U = self._field(o, w)
        z = [s * v for s, v in zip(sign, zeta, strict=True)]
        return J0, J1, [float(target[0]) - p.real, float(target[1]) - p.imag], z, U

    def gpm_step(self, q_arr: np.ndarray, target: np.ndarray, scale: float = 1.0):
        """GPM's δθ = Jᵀ(J Jᵀ)⁻¹(δx − J z) + z (damping 0) in one pass over the chain, on floats.

        With D_k = p_E − o_k for k ≤ j_E (0 beyond), J's columns are s_k(−D_k,y, D_k,x), so J Jᵀ =
        [[a, b], [b, d]] with a = Σ D_y², b = −Σ D_x D_y, d = Σ D_x²; writing z_k = s_k ζ_k, J z =
        (−Σ D_y ζ, Σ D_x ζ) and δθ_k = s_k (D_x c₁ − D_y c₀ + ζ_k) with (c₀, c₁) = (J Jᵀ)⁻¹(δx − J z).

        Args:
            q_arr: configuration (n,) [rad].
            target: x_ref (its x and y) [m].
            scale: factor of z (dt in the rate form, else 1).

        The per-sample loops zip lists of n entries each (``strict=False``: the lengths hold by
        construction, and the strict check costs a measurable fraction of the step).

        Returns:
            (δθ (n,) array or None when det(J Jᵀ) = 0, det(J Jᵀ), λ_min(J Jᵀ), ΣU, ‖z‖, whether the
            sum of δθ is finite).
        """
        if self.native:
            det, lam, U, zn, finite = _kernel.gpm_step(self._consts, q_arr, target, scale, self._dq)
            return (self._dq.copy() if det != 0.0 else None), det, lam, U, zn, finite
        n = self.n
        arm = self.arm
        o, w = arm.frames(q_arr.tolist())
        j, lE = self.ee
        p = o[j] + w[j] * lE if j >= 0 else lE
        # per joint: A0 = Σ w_j n̄_j and A1 = Σ w_j n̄_j p_j over the points fixed to it, so that
        # ζ_k = −Σ_{points on joints ≥ k} Im(w_j n̄_j (p_j − o_k)) = Im(S0_k o_k) − Im(S1_k) (suffix sums)
        A0 = [0j] * n
        A1 = [0j] * n
        U = 0.0
        eta, rho0, floor = self.eta, self.rho0, self.floor
        inv0 = 1.0 / rho0
        for c, r, _ in self.circles:
            for pj, lp in self.points:
                pp = lp if pj < 0 else (o[pj] + w[pj] * lp if lp else o[pj])  # J3, J4: joint origins
                diff = pp - c
                rho = abs(diff)
                d = rho - r
                rf = d if d > floor else floor
                if rf > rho0:
                    continue
                k1 = 1.0 / rf - inv0
                U += 0.5 * eta * k1 * k1
                if pj < 0:
                    continue
                cn = (diff / rho).conjugate() if rho > _EPS else 1.0 + 0j
                cn *= eta * k1 / (rf * rf)
                A0[pj] += cn
                A1[pj] += cn * pp
        zeta = [0.0] * n
        s0 = s1 = 0j
        a = b = d = zz = 0.0
        jz = 0j  # Σ D_k ζ_k: J z = (−Im, Re)
        for k in range(n - 1, -1, -1):
            s0 += A0[k]
            s1 += A1[k]
            ok = o[k]
            v = scale * ((s0 * ok).imag - s1.imag)
            zeta[k] = v
            zz += v * v
            if k <= j:
                Dk = p - ok
                o[k] = Dk  # o now holds D_k = p_E − o_k (0 beyond the task joint)
                x, y = Dk.real, Dk.imag
                a += y * y
                b -= x * y
                d += x * x
                jz += Dk * v
            else:
                o[k] = 0j
        det = a * d - b * b
        lam = 0.5 * (a + d - math.hypot(a - d, 2.0 * b))
        if det == 0.0:
            return None, det, lam, U, math.sqrt(zz), False
        r0 = float(target[0]) - p.real + jz.imag
        r1 = float(target[1]) - p.imag - jz.real
        cc = complex((a * r1 - b * r0) / det, (d * r0 - b * r1) / det)  # c₁ + i c₀
        dq = [sg * ((Dk * cc).real + v) for sg, Dk, v in zip(arm.sign, o, zeta, strict=False)]
        total = sum(dq)
        return np.array(dq), det, lam, U, math.sqrt(zz), math.isfinite(total)


def select_planar(kinematics: str, build: Callable[[], object], what: str):
    """The planar evaluator ``build()`` for ``kinematics`` "auto" or "planar", None for "pinocchio".

    With "auto" a scenario the planar path does not cover gives None (the general path); with
    "planar" it raises.

    Raises:
        InputError: ``kinematics="planar"`` and the planar path does not apply (the message says why).
    """
    check_kinematics(kinematics)
    if kinematics == "pinocchio":
        return None
    try:
        return build()
    except InputError as err:
        if kinematics == "planar":
            raise InputError(f"kinematics='planar' does not apply to {what}: {err}") from None
        log.debug("%s: general path (%s)", what, err)
        return None


class PlanarFused:
    """The planar chain's fused evaluator of a :class:`qpik.problem.Problem`'s terms (one pass per solve).

    It applies when the problem holds one xy FrameTask (``position2d``, unit weight and gain; or a PathTask on
    such a frame task, whose rows qpik.problem.aux builds from the frame task's J and e), at most
    one PostureTask with a scalar weight, at most one VelocityDamper on link segments and circles, at
    most one JointPositionLimits and one VelocityLimits, and nothing else, on a planar chain. It then
    gives those terms' values from :class:`PlanarQP` (compiled when the kernel is built): the task's
    (J, e), the dampers' (G, h), the box and, for a one-level problem, H and g. The values are the
    terms' own up to rounding (the tests compare them to 1e-10).
    """

    def __init__(self, qp: PlanarQP, frame: FrameTask, damper: Any, box_terms: tuple) -> None:
        self.qp, self.frame, self.damper = qp, frame, damper
        self.terms: Any = None  # the PlanarTerms of the last evaluate
        self.postured = False
        self._first = True
        self.sources: dict = {id(frame): self._task}
        if damper is not None:
            self.sources[id(damper)] = self._damper
        if box_terms:
            self.sources[tuple(sorted(id(c) for c in box_terms))] = self._box

    @classmethod
    def build(cls, problem, state, dt: float, required: bool = False) -> PlanarFused | None:
        """The evaluator for ``problem``, or None where it does not apply (logged at debug level).

        Raises:
            InputError: ``required`` and the evaluator does not apply (the message says why).
        """
        try:
            return cls._build(problem, dt)
        except InputError as err:
            if required:
                raise InputError(f"kinematics='planar' does not apply: {err}") from None
            log.debug("problem: general path (%s)", err)
            return None

    @classmethod
    def _build(cls, problem, dt: float) -> PlanarFused:
        tasks = [t for level in problem.levels for t in level.tasks]
        constraints = [c for level in problem.levels for c in level.constraints]
        # a path task's rows are its frame task's, with the progress column (qpik.problem.aux)
        frames = [t for t in tasks if type(t) is FrameTask] + [t.frame_task for t in tasks if type(t) is PathTask]
        postures = [t for t in tasks if type(t) is PostureTask]
        dampers = [c for c in constraints if type(c) is VelocityDamper]
        jls = [c for c in constraints if type(c) is JointPositionLimits]
        vls = [c for c in constraints if type(c) is VelocityLimits]
        if len(frames) != 1 or len(postures) > 1 or len(tasks) != len(frames) + len(postures):
            others = [t.name for t in tasks if type(t) not in (FrameTask, PathTask, PostureTask)]
            raise InputError(
                "the planar path covers one frame task and at most one posture"
                + (f", not {', '.join(others)} (e.g. a potential term)" if others else "")
            )
        if len(dampers) > 1 or len(jls) > 1 or len(vls) > 1 or len(constraints) != len(dampers) + len(jls) + len(vls):
            raise InputError("the planar path covers one damper and the joint and velocity limits only")
        if any(getattr(x, "lm_damping", 0.0) for x in (*tasks, *problem.levels)):
            raise InputError("the planar path has no error-scaled (lm_damping) damping")
        if any(getattr(t, "jacobian_kind", "world") != "world" for t in frames):
            raise InputError("the planar path covers a frame task with jacobian='world' only")
        levels_of = {id(x): k for k, level in enumerate(problem.levels) for x in (*level.tasks, *level.constraints)}
        # in a cascade the posture is a level of its own, evaluated by the task
        posture = postures[0] if postures and len(problem.levels) == 1 else None
        box_terms = (*jls, *vls)
        if len({levels_of[id(c)] for c in box_terms}) > 1:
            box_terms = ()  # limits at different levels: each its own box
        qp = PlanarQP(problem.robot, frames[0], dampers[0] if dampers else None, jls[0] if jls else None,
                      vls[0] if vls else None, problem.damping, posture, dt)  # fmt: skip
        out = cls(qp, frames[0], dampers[0] if dampers else None, box_terms)
        out.postured = posture is not None
        return out

    def evaluate(self, state: Any, dt: float) -> Any:
        """Every covered term at ``state`` (call once per solve, before reading the sources)."""
        qp = self.qp
        qp.refresh(dt)
        target = self.frame.target_position
        if target is None:
            raise self.frame._missing()
        t = qp.evaluate(state.q, target)
        damper = self.damper
        if damper is not None:
            damper.last_d = t.d
            if self._first:
                damper._warn_inside(t.d)
        self._first = False
        self.terms = t
        return t

    def _task(self, state) -> tuple[np.ndarray, np.ndarray]:
        return self.terms.J, self.terms.e

    def _damper(self, state, dt: float) -> PlanarTerms:
        return self.terms

    def _box(self, state, dt: float) -> tuple[np.ndarray, np.ndarray, bool]:
        t = self.terms
        return t.lower, t.upper, t.outside

    def weighted(self, terms, damping: float):
        """The (H, g, G, h, lower, upper, outside) function of a one-level problem, or None when the level's
        objective is not the fused one (a posture the evaluator does not fold)."""
        if not self.postured and any(type(t) is PostureTask for t in terms.level.tasks):
            return None

        def rows(state, dt: float):
            t = self.evaluate(state, dt)
            return t.H, t.g, t.G, t.h, t.lower, t.upper, t.outside

        return rows
