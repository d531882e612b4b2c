"""VelocityDamper: keep robot bodies off obstacles (and off each other) with velocity-damper rows.

Faverjon & Tournassoud 1987; Kanoun, Lamiraux & Wieber 2011 (shared THEORY §4). For every
robot-body × obstacle pair i with d_i < d_infl,

    n_iᵀ J_i Δq ≥ −ξ (d_i − d_s)/(d_infl − d_s) + n_iᵀ v_obs,i dt          (row name damper:BODY/OBSTACLE)

written as −n_iᵀJ_i Δq ≤ ξ (d_i − d_s)/(d_infl − d_s) − n_iᵀ v_obs,i dt; h in [m] per sample. ξ [m]
bounds how far a pair may approach in one sample at d_i = d_infl, so the damper lives in displacement
units and does not change with dt (only the obstacle's feed-forward term scales with dt). With
0 < ξ ≤ d_infl − d_s, d(q ⊕ Δq) ≥ d_s to first order (the one-step invariant). Self pairs (bodies of
the robot, from its collision model and SRDF) get their own safety distance ``d_s_self``.

Bodies. A robot loaded with collision geometry (:func:`qpik.collision.load_arm`) is measured by coal
on that geometry; a robot without it by its link segments (:func:`qpik.distances.link_segments`: joint
to child joint, and to every leaf frame), analytically. Pairs farther than d_infl keep their row with
h = +inf, so the row count stays fixed while the obstacles move (it changes only when obstacles are
added or removed; a problem then lays itself out again).
"""

from __future__ import annotations

import inspect
import logging
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import pinocchio as pin

from qpik.constraints.base import Constraint, Inequality
from qpik.distances import DistanceModel, link_segments, obstacle_velocity3
from qpik.exceptions import InputError, UnknownNameError
from qpik.geometry import Circle, Obstacle, Sphere
from qpik.kernels import distance as _dk
from qpik.vecmath import cross_rows

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState

log = logging.getLogger(__name__)

_EPS = 1e-12
#: from this many rows on, h and G are formed in one compiled pass (a few numpy calls cost less on fewer rows)
_MANY_ROWS = 64
#: default safety distance of self pairs [m] (convex hulls of neighbouring links often sit a few mm apart)
SELF_SAFETY_DISTANCE = 0.005
#: a pair closer than its safety distance by more than this counts as violated (a step from there is
#: "relaxed": recovering) [m]; the damper holds d_s to first order, so sub-millimetre dips are expected
VIOLATION_TOLERANCE = 1e-3


def check_obstacles(obstacles: object, owner: str) -> list[Obstacle]:
    """``obstacles`` as a list of :class:`~qpik.geometry.Obstacle`, with distinct names.

    Args:
        obstacles: what was given as the obstacles.
        owner: who asks, for the message.

    Raises:
        InputError: not a list or tuple of obstacles, or two obstacles with one name.
    """
    if isinstance(obstacles, Obstacle) or not isinstance(obstacles, (list, tuple)):
        raise InputError(
            f"{owner}: obstacles must be a list of qpik.geometry obstacles (Sphere, Circle, Box, ...), "
            f"got {type(obstacles).__name__}"
        )
    out = list(obstacles)
    for o in out:
        if not isinstance(o, Obstacle):
            raise InputError(
                f"{owner}: every obstacle must be a qpik.geometry shape (Sphere, Circle, Box, ...), got {o!r}"
            )
    names = [o.name for o in out]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError(
            f"{owner}: obstacle names must be distinct (their rows are named after them), got {twice} twice"
        )
    return out


class _RoundPairs:
    """Fast, vectorised distances and rows for segments × circles/spheres (same values as DistanceModel).

    Segment end points come from one batched product with the joint placements, distances from
    broadcasting over (obstacles, segments), and the rows nᵀJ_p from the world Jacobian data.J
    (computeJointJacobians): for a point p fixed to body k, nᵀJ_p = [n ; p × n]ᵀ J_world restricted
    to the columns that support body k. With the compiled distance kernel (qpik/_distance_kernel.c) the
    same formulas run in one call over the state's live views of the joint placements and of data.J; the
    numpy path stays as its reference (the tests compare them).
    """

    def __init__(self, model: DistanceModel, pin_model: pin.Model):
        segs = model.segments
        self.joints = [int(s.joint) for s in segs]
        self._joint_key = tuple(self.joints)
        K = len(segs)
        L = np.zeros((K, 4, 2))
        for k, s in enumerate(segs):
            L[k, :3, 0] = s.a
            L[k, 3, 0] = 1.0
            L[k, :3, 1] = np.asarray(s.b) - np.asarray(s.a)
        self._L = L
        nv = pin_model.nv
        support = np.zeros((K, nv))
        for k, j in enumerate(self.joints):
            for i in pin_model.supports[j]:
                if i > 0:
                    jm = pin_model.joints[i]
                    support[k, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        self._support = support
        self.native = _dk is not None
        self._keys: list[tuple] | None = None
        self.set_obstacles(model.obstacles)

    @staticmethod
    def applicable(model) -> bool:
        return type(model) is DistanceModel and all(type(o) in (Circle, Sphere) for o in model.obstacles)

    def set_obstacles(self, obstacles) -> None:
        """Take the obstacles (circles and spheres). The same obstacles, moved (equal
        :attr:`~qpik.geometry.Obstacle.shape_key`, in order), only update their centres and velocities."""
        keys = [o.shape_key for o in obstacles]
        if keys != self._keys:
            self._keys = keys
            self._layout(obstacles)
        self._place(obstacles)

    def _layout(self, obstacles) -> None:
        """What the obstacles' count, kinds and radii fix: radii [m], xy masks, supports, the compiled kernel's
        constants (centres: :meth:`_place`) and output buffers."""
        O = len(obstacles)  # noqa: E741
        K, nv = len(self.joints), self._support.shape[1]
        P = O * K
        self.count = P
        self._r = np.array([o.radius for o in obstacles]).reshape(O, 1)
        self._m = np.array([[1.0, 1.0, 0.0] if type(o) is Circle else [1.0, 1.0, 1.0] for o in obstacles])
        self._m = self._m.reshape(O, 1, 3)
        self._support_all = np.tile(self._support, (O, 1))
        # the compiled kernel's constants: [K, O, per segment (joint, a, u), per obstacle (c, r, m_z)]
        consts = [float(K), float(O)]
        for j, (a, u) in zip(self.joints, ((self._L[k, :3, 0], self._L[k, :3, 1]) for k in range(K)), strict=True):
            consts += [float(j), *a.tolist(), *u.tolist()]
        for o in obstacles:
            consts += [0.0, 0.0, 0.0, float(o.radius), 0.0 if type(o) is Circle else 1.0]
        self._consts = np.array(consts)
        self._const_centers = self._consts[2 + 7 * K :].reshape(O, 5)[:, :3]  # a view: _place writes the c's
        self._shapes = (P, (P, 3), (P, nv))
        self._buffers = (np.empty(P), np.empty((P, 3)), np.empty((P, nv)), np.empty((P, 3)))

    def _place(self, obstacles) -> None:
        """The centres (O, 1, 3) [m], in the kernel's constants too, and the pairs' obstacle velocities (P, 3) [m/s]."""
        O = len(obstacles)  # noqa: E741
        self._c = np.array([o.center3 for o in obstacles]).reshape(O, 1, 3)
        self._const_centers[:] = self._c[:, 0]
        vel = np.array([obstacle_velocity3(o) for o in obstacles]).reshape(O, 3)
        self.velocity = np.repeat(vel, len(self.joints), axis=0)
        self.moving = bool(vel.any())

    def evaluate(self, state: KinematicState, fresh: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(d (P,), normals (P, 3), rows (P, nv)), obstacle-major like DistanceModel.names; with ``fresh`` off,
        the compiled path writes into buffers of its own (valid until the next call).

        With a the segment start, u its direction, c the centre and M = diag(mask) the metric (xy for
        circles), the closest point is p = a + s u with s = clip(−(a − c)ᵀM u / uᵀM u, 0, 1); the
        normal is M(p − c)/‖M(p − c)‖ and the row [n ; p × n]ᵀ J_world on the supporting columns.
        """
        frames = state.joint_frames if self.native else None
        if frames is not None:
            if fresh:
                P, P3, Pn = self._shapes
                d, n, rows, points = np.empty(P), np.empty(P3), np.empty(Pn), np.empty(P3)
            else:
                d, n, rows, points = self._buffers
            _dk.segment_pairs(frames, state.jacobian_columns, self._consts, self._support, d, n, rows, points)
            return d, n, rows
        E = state.joint_transforms(self._joint_key)[:, :3] @ self._L  # (K, 3, 2): [a, u] in world
        a, u = E[:, :, 0], E[:, :, 1]
        mask = self._m  # (O, 1, 3)
        um = u * mask  # (O, K, 3)
        w0 = (a - self._c) * mask  # M(a − c)
        s = (w0 * um).sum(axis=2)
        den = (um * um).sum(axis=2)
        np.maximum(den, _EPS, out=den)
        s /= den
        np.negative(s, out=s)
        np.maximum(s, 0.0, out=s)  # np.clip's wrapper costs ≈4 µs here
        np.minimum(s, 1.0, out=s)
        s = s[:, :, None]
        diff = w0 + s * um  # M(p − c)
        rho = np.sqrt((diff * diff).sum(axis=2))
        n = (diff / np.maximum(rho, _EPS)[:, :, None]).reshape(-1, 3)
        p = (a + s * u).reshape(-1, 3)
        rows = np.concatenate((n, cross_rows(p, n)), axis=1) @ state.data.J  # [n ; p × n]ᵀ J_world
        rows *= self._support_all
        return (rho - self._r).reshape(-1), n, rows


class VelocityDamper(Constraint):
    """Velocity dampers for every robot-body × obstacle pair, and self pairs (module doc; h in [m] per sample).

    Args:
        robot: the robot; its collision geometry is used when it was loaded with it, else its link segments.
        obstacles: the obstacles (a list of :mod:`qpik.geometry` shapes with distinct names).
        d_s: safety distance [m].
        d_infl: influence distance [m] (> d_s); pairs farther away are inactive (h = +inf).
        xi: ξ [m per sample], 0 < ξ ≤ d_infl − d_s (default d_infl − d_s).
        feed_forward: subtract the obstacles' own approach nᵀ v_obs dt [m].
        self_collision: add the robot's self pairs (needs collision geometry): every pair of bodies that are not
            rigid together nor adjacent, minus the SRDF's and ``self_exclude``, plus ``self_include``
            (:func:`qpik.self_pairs.self_pairs`; :attr:`self_pair_report` lists them and why the others are out).
        srdf: an SRDF whose ``disable_collisions`` pairs are left out of the self pairs (None: no SRDF read).
        d_s_self: safety distance of self pairs [m] (default :data:`SELF_SAFETY_DISTANCE`).
        bodies: the robot bodies paired with the obstacles (link or geometry names; default every body that
            moves).
        distances: a distance model to use instead (``evaluate(state) -> DistanceSet``, ``set_obstacles``,
            ``body_names`` or ``names``), e.g. a scenario's own link model.
        name: prefix of the row names.
        self_include: bodies or [body_a, body_b] pairs checked even where the adjacency or the SRDF would leave
            them out.
        self_exclude: bodies or [body_a, body_b] pairs left out of the self pairs.

    Raises:
        InputError: distances out of order, ξ outside (0, d_infl − d_s], a robot with neither collision
            geometry nor link segments, self pairs without collision geometry, or bad obstacles.
        UnknownNameError: a body name that names no link or geometry.
    """

    resizable: ClassVar[bool] = True

    def __init__(
        self,
        robot: Robot,
        obstacles: Sequence[Obstacle] = (),
        d_s: float = 0.02,
        d_infl: float = 0.10,
        xi: float | None = None,
        feed_forward: bool = True,
        self_collision: bool = False,
        srdf: str | None = None,
        d_s_self: float = SELF_SAFETY_DISTANCE,
        bodies: Sequence[str] | None = None,
        distances: Any = None,
        name: str = "damper",
        self_include: Sequence[Any] = (),
        self_exclude: Sequence[Any] = (),
    ):
        for what, v in (("d_s", d_s), ("d_infl", d_infl), ("d_s_self", d_s_self)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"VelocityDamper: {what} must be a finite number of metres, got {v!r}")
        if not (d_s >= 0 and d_infl > d_s and d_infl > d_s_self >= 0):
            raise InputError(
                f"VelocityDamper: need 0 ≤ d_s < d_infl and 0 ≤ d_s_self < d_infl [m], "
                f"got d_s={d_s}, d_s_self={d_s_self}, d_infl={d_infl}"
            )
        xi = d_infl - d_s if xi is None else xi
        if isinstance(xi, bool) or not (0 < xi <= d_infl - d_s + 1e-12):
            raise InputError(
                f"VelocityDamper: xi must be in (0, d_infl - d_s] = (0, {d_infl - d_s:g}] m per sample for the "
                f"damper to hold d_s, got {xi}"
            )
        self.robot = robot
        self.d_s, self.d_infl, self.xi, self.d_s_self = float(d_s), float(d_infl), float(xi), float(d_s_self)
        self.gain = self.xi / (self.d_infl - self.d_s)
        self.feed_forward = bool(feed_forward)
        self.prefix = name
        if distances is None:
            distances = _distance_model(
                robot, check_obstacles(obstacles, "VelocityDamper"), self_collision, srdf, bodies,
                self_include, self_exclude,
            )  # fmt: skip
        elif obstacles:
            distances.set_obstacles(check_obstacles(obstacles, "VelocityDamper"))
        self.distances = distances
        self._fast = _RoundPairs(distances, robot.model) if _RoundPairs.applicable(distances) else None
        #: the distance model gives the damper's terms without a DistanceSet (coal's sphere path)
        self._lean = hasattr(distances, "damper_terms")
        #: the distance model measures only the pairs within a threshold (coal's: ``influence_rows`` uses it)
        self._narrows = _takes(getattr(distances, "damper_terms", None), "activation")
        self._warned_inside = False
        self._warned_fast: set[str] = set()
        self._name_rows(self._distance_pair_names())
        self._speeds = _speeds(self.distances.obstacles)
        #: distances [m] of the last evaluate (for diagnosis)
        self.last_d = np.full(len(self.names), np.inf)
        self._buffers: tuple | None = None  # the level source's h, G and the distance buffers' call it saw
        self._no_rows, self._no_h = np.zeros(0), np.zeros(0)

    def _distance_pair_names(self) -> tuple[str, ...]:
        """The names of the distance model's damper rows: its pairs ("body/obstacle", then the self pairs
        "body/body"), or its ``row_names`` where a pair holds several rows ("body#2/obstacle", qpik.support)."""
        pair_names = getattr(self.distances, "row_names", None) or getattr(self.distances, "names", None)
        if pair_names is None:
            body = tuple(self.distances.body_names)
            pair_names = tuple(f"{b}/{o.name}" for o in self.distances.obstacles for b in body)
        return tuple(pair_names)

    def _name_rows(self, pair_names: tuple[str, ...]) -> None:
        """Row names, per-row safety distances [m] and gains for the pairs ``pair_names``."""
        self.pair_names = pair_names
        self.names = tuple(f"{self.prefix}:{n}" for n in pair_names)
        n_self = len(getattr(self.distances, "self_pairs", ()))
        d_s = np.full(len(self.names), self.d_s)
        if n_self:
            d_s[len(self.names) - n_self :] = self.d_s_self
        self._d_s_rows = d_s
        self._uniform = not n_self or self.d_s_self == self.d_s
        self._gain_rows = self.xi / (self.d_infl - d_s)

    @property
    def self_pair_report(self) -> Any:
        """The self pairs checked and those left out, with their reasons (a :class:`qpik.self_pairs.SelfPairs`; None
        without self-collision)."""
        return getattr(self.distances, "self_pair_report", None)

    @property
    def obstacles(self) -> list[Obstacle]:
        """The obstacles the dampers act on."""
        return list(self.distances.obstacles)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Move the obstacles (same or new set; the row names follow). Accepts a list of shapes with distinct names.

        The same obstacles, moved (same kinds, names and shapes in the same order: equal
        :attr:`~qpik.geometry.Obstacle.shape_key`), keep the rows and their names; the distance model then
        updates only the placements and velocities, which a control loop may do every cycle.

        Args:
            obstacles: the obstacles, moved or replaced (a list of `qpik.geometry` obstacles with distinct
                names).

        Raises:
            InputError: not a list of obstacles, or two with one name.
        """
        self.distances.set_obstacles(check_obstacles(obstacles, "VelocityDamper.set_obstacles"))
        if self._fast is not None:
            if _RoundPairs.applicable(self.distances):
                self._fast.set_obstacles(self.distances.obstacles)
            else:
                self._fast = None
        pair_names = self._distance_pair_names()
        if pair_names != self.pair_names:  # added, removed or renamed obstacles: the rows follow
            self._name_rows(pair_names)
        self._speeds = _speeds(self.distances.obstacles)
        if len(self.last_d) != len(self.names):
            self.last_d = np.full(len(self.names), np.inf)

    def measure(
        self, state: KinematicState, influence_only: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """(d [m], rows nᵀJ [m/rad], normals, obstacle velocities [m/s] or None when all are at rest).

        Args:
            state: the kinematic state.
            influence_only: a coal model measures only the pairs whose bounding spheres are within d_infl (the
                others report a lower bound of d beyond d_infl and a zero row).
        """
        fast = self._fast
        if fast is not None:
            d, n, rows = fast.evaluate(state)
            return d, rows, n, (fast.velocity if fast.moving else None)
        if self._lean:
            if influence_only and self._narrows:
                terms = self.distances.damper_terms(state, self.d_infl, activation=self.d_infl)
            else:
                terms = self.distances.damper_terms(state, self.d_infl)
            if terms is not None:
                return terms
        ds = self.distances.evaluate(state)
        v = ds.obstacle_velocity
        return ds.d, ds.rows, ds.normal, (v if len(v) and np.any(v) else None)

    def influence_rows(self, state: KinematicState, dt: float) -> Inequality:
        """The rows of :meth:`evaluate` with only the pairs that may lie within d_infl measured: the same G and
        h on every active row (the others are inactive either way, with h = +inf); ``last_d`` is left alone.
        A faster variant for the stages of a horizon (qpik.problem.horizon).

        Args:
            state: the kinematic state.
            dt: the sample time [s].
        """
        return self._rows(*self.measure(state, influence_only=True), dt)

    def evaluate(self, state: KinematicState, dt: float) -> Inequality:
        """G = −nᵀJ (P, nv); h = ξ (d − d_s)/(d_infl − d_s) − nᵀ v_obs dt [m], +inf where d ≥ d_infl."""
        d, rows, n, v = self.measure(state)
        self.last_d = d
        if not self._warned_inside:
            self._warn_inside(d)
        return self._rows(d, rows, n, v, dt)

    def level_source(self) -> Any:
        """What a problem's layout calls instead of :meth:`evaluate` (qpik.problem.terms): the same rows, into
        buffers of the damper's own that stay valid until the next call; with a distance model that fills row
        buffers of its own (the broad phase), only the rows it changed are copied. Few rows: :meth:`evaluate`."""
        return self._buffered if len(self.names) >= _MANY_ROWS else self.evaluate

    def _buffered(self, state: KinematicState, dt: float) -> Inequality:
        """:meth:`evaluate` into the damper's buffers (:meth:`level_source`)."""
        d, rows, n, v = self.measure(state)
        self.last_d = d
        if not self._warned_inside:
            self._warn_inside(d)
        R = len(d)
        buf = self._buffers
        if buf is None or buf[0].shape != (R,):
            buf = self._buffers = (np.empty(R), np.zeros(rows.shape), [-1])
        h, G, seen = buf
        touched = None
        distances = self.distances
        if getattr(distances, "buffered", False) and rows is distances._out_rows:
            calls = distances.buffer_calls
            touched = distances.touched_rows() if seen[0] == calls - 1 else None  # G holds the earlier call's rows
            seen[0] = calls
        else:
            seen[0] = -1
        return self._rows(d, rows, n, v, dt, (h, G), touched)

    def _rows(self, d: np.ndarray, rows: np.ndarray, n: np.ndarray, v: np.ndarray | None, dt: float,
              out: tuple | None = None, touched: np.ndarray | None = None) -> Inequality:  # fmt: skip
        """The Inequality of measured pairs (:meth:`evaluate`): h = gain (d − d_s) − nᵀv dt, +inf from d_infl on,
        and G = −rows; into ``out`` = (h, G) when given, and then only the ``touched`` rows of G when given (it
        holds the others already). From :data:`_MANY_ROWS` rows on, compiled in one pass."""
        if out is None and len(d) < _MANY_ROWS:
            h = self.gain * (d - self.d_s) if self._uniform else self._gain_rows * (d - self._d_s_rows)
            h[d >= self.d_infl] = np.inf
            G = -rows
        else:
            h, G = out if out is not None else (np.empty(len(d)), np.empty(rows.shape))
            if touched is not None:
                G[touched] = -rows[touched]
            source, target = (self._no_rows, self._no_h) if touched is not None else (rows, G)
            if _dk is not None and source.flags.c_contiguous:
                _dk.damper_rows(d, source, self._gain_rows, self._d_s_rows, self.d_infl, h, target)
            else:
                np.subtract(d, self._d_s_rows, out=h)
                h *= self._gain_rows
                h[d >= self.d_infl] = np.inf
                if touched is None:
                    np.negative(rows, out=G)
        if v is not None and self.feed_forward:
            h -= dt * np.einsum("ij,ij->i", n, v)  # +inf stays +inf
            self._warn_fast(dt)
        return Inequality(G, h, self.names)

    def state_gain(self) -> np.ndarray:
        """γ per row: h moves with the state as h(q ⊕ p) ≈ h(q) − γ ⊙ (G p), since h = γ (d − d_s) and
        ∂d/∂q = −G (γ = ξ/(d_infl − d_s), the self pairs' with their own d_s) [1] (qpik.problem.horizon)."""
        return self._gain_rows

    def violated(self) -> np.ndarray:
        """Which rows were violated at the last evaluation: the pairs more than :data:`VIOLATION_TOLERANCE`
        inside their safety distance (the damper holds d_s to first order, so a pair may sit a fraction of a
        millimetre below it; a row that a moving obstacle tightens while the pair is outside is not violated)."""
        return self.last_d < self._d_s_rows - VIOLATION_TOLERANCE

    def _warn_inside(self, d: np.ndarray) -> None:
        """Warn once, naming the pairs that start inside their safety distance (the first evaluation)."""
        self._warned_inside = True
        inside = [n for n, di, ds in zip(self.pair_names, d.tolist(), self._d_s_rows.tolist(), strict=True) if di < ds]
        if inside:
            log.warning(
                "%d pair(s) start inside their safety distance (every step recovers until they leave it): %s",
                len(inside),
                ", ".join(inside[:8]) + (" ..." if len(inside) > 8 else ""),
            )

    def _warn_fast(self, dt: float) -> None:
        """Warn once per obstacle that moves farther than d_infl − d_s in one sample (it may tunnel)."""
        margin = self.d_infl - self.d_s
        for name, speed in self._speeds.items():
            if speed * dt > margin and name not in self._warned_fast:
                self._warned_fast.add(name)
                log.warning(
                    "obstacle %r moves %.3g m per sample, more than d_infl − d_s = %.3g m: it can pass through a "
                    "body between two samples (raise d_infl or shorten dt)",
                    name,
                    speed * dt,
                    margin,
                )


def _takes(function: Any, keyword: str) -> bool:
    """``function`` takes the keyword argument ``keyword``."""
    try:
        return keyword in inspect.signature(function).parameters
    except (TypeError, ValueError):
        return False


def _speeds(obstacles: Sequence[Obstacle]) -> dict[str, float]:
    """Each obstacle's speed ‖v‖ [m/s], by name."""
    return {o.name: math.hypot(*obstacle_velocity3(o).tolist()) for o in obstacles}


def _distance_model(
    robot: Robot,
    obstacles: list[Obstacle],
    self_collision: bool,
    srdf: str | None,
    bodies: Sequence[str] | None,
    self_include: Sequence[Any] = (),
    self_exclude: Sequence[Any] = (),
) -> Any:
    """The damper's distance model: coal on the robot's collision geometry, else its link segments.

    Raises:
        UnknownNameError: a body name that names no link (geometry) of the robot.
    """
    if robot.collision_model is not None and robot.collision_model.ngeoms:
        from qpik.collision import CoalDistanceModel  # coal's model only when the robot has geometry

        return CoalDistanceModel(robot, obstacles, bodies=bodies, self_collision=self_collision, srdf=srdf,
                                 self_exclude=self_exclude, self_include=self_include)  # fmt: skip
    if self_collision or self_include or self_exclude:
        raise InputError(
            f"VelocityDamper: self_collision needs the robot's collision geometry; load {robot.name!r} with "
            "qpik.collision.load_arm(urdf, package_dirs)"
        )
    segments = link_segments(robot)
    if bodies is not None:
        known = {seg.name for seg in segments}
        for b in bodies:
            if b not in known:
                raise UnknownNameError("link segment", b, known)
        segments = [seg for seg in segments if seg.name in set(bodies)]
    if not segments:
        raise InputError(
            f"VelocityDamper: robot {robot.name!r} has neither collision geometry nor link segments to measure; "
            "load it with qpik.collision.load_arm(urdf, package_dirs), or pass distances="
        )
    return DistanceModel(segments, obstacles)
