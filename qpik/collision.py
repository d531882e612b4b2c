"""Distances between a URDF arm's collision geometry and obstacles (and itself), measured with coal.

:class:`CoalDistanceModel` offers the interface of :class:`qpik.distances.DistanceModel`
(``body_names``, ``obstacles``, ``set_obstacles``, ``evaluate(state, with_rows) -> DistanceSet``), so a
controller that builds velocity dampers from ``scenario.link_distances()`` works unchanged on any arm.

Pairs. Every robot collision body (one ``pin.GeometryObject``, turned into a convex hull once at load by
:func:`convex_collision_model`) is paired with every obstacle; with self-collision on, pairs of robot
bodies are added too: all pairs except bodies on the same joint or on adjacent joints (parent and
child), minus the pairs an SRDF disables.

Conventions (those of :mod:`qpik.geometry`). The distance d [m] is signed (coal's GJK/EPA: negative
inside). The unit normal n points from the obstacle (for a self pair: the second body B) towards the
robot body A, and p_robot = p_obstacle + d·n. The distance row is the envelope-theorem gradient

    ∂d/∂q = nᵀ (J_A(p_A) − J_B(p_B))         (1×nv, [m]/[rad])

where J_X(p) is the Jacobian of the witness point p taken as fixed to body X's joint (J_B = 0 for an
obstacle, whose motion is fed forward through ``obstacle_velocity`` instead). With the world-frame
joint Jacobian columns (v_c, ω_c) of ``data.J`` the row is nᵀv_c + (p × n)ᵀω_c over the columns that
move the body, computed for all pairs with two matrix products.

Damper rows. A pair's damper row is its distance row, except for a body paired with an obstacle that has flat
faces (a half-space, a box, a capsule's or cylinder's side: ``Obstacle.flat``): such a pair holds rows at the
body's ``contact_points`` lowest support points along n (:mod:`qpik.support`), so that a body resting on a face
does not switch its one witness vertex from step to step (``damper_terms``, ``row_names``; the DistanceSet keeps
one witness per pair).

Broad phase of the damper rows (``damper_terms``, but for the direct path of a few spheres). Every body and
obstacle has a bounding capsule (:mod:`qpik.broadphase`); one compiled pass gives every pair a lower bound of
its distance, and only the pairs whose bound is below the dampers' influence distance d_infl are measured by
coal (the pairs of a GeometryData of their own are active only then) and given rows; the others keep d = +inf
and a zero row, so the row count stays fixed and a thousand far pairs cost next to nothing.

Broadphase of the DistanceSet (``evaluate``). Each body and obstacle has a bounding sphere; a pair whose spheres
are farther apart than ``activation_distance`` is not measured when rows are asked for: it reports the
bounding-sphere gap (a lower bound of d, larger than the activation distance) along the line of centres, with a
zero row, so that the pair set keeps a fixed size and order. ``with_rows=False`` (the metrics) measures every
pair exactly.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import logging
import os
from collections.abc import Sequence
from typing import Any, cast

import coal
import numpy as np
import pinocchio as pin

from qpik.broadphase import CAPSULE, HALF_SPACE, WORLD, XY_CAPSULE, Capsules, fit_capsule
from qpik.distances import DistanceSet, obstacle_velocity3
from qpik.exceptions import InputError, RobotLoadError, UnknownNameError
from qpik.geometry import Circle, HalfSpace, Obstacle, Shape3D, Sphere
from qpik.kernels import distance as _dk
from qpik.robot import Robot
from qpik.self_pairs import PairSpec, SelfPairs, body_names, self_pairs, srdf_disabled
from qpik.state import KinematicState
from qpik.support import CONTACT_POINTS, RowLayout, SupportPoints, geometry_support_points
from qpik.vecmath import cross_rows

__all__ = [
    "CoalDistanceModel",
    "coal_distance_factory",
    "convex_collision_model",
    "load_arm",
    "self_collision_pairs",
    "srdf_disabled_pairs",
]

log = logging.getLogger(__name__)

#: default activation distance of the broadphase [m]
ACTIVATION_DISTANCE = 0.3
#: largest number of pairs measured by the direct sphere path (every pair by coal, no bounding spheres)
SPHERE_PATH_PAIRS = 64
_CIRCLE_LENGTH = 100.0  # a planar circle is an infinite z-cylinder: a cylinder this long [m]
_IDENTITY = np.eye(3)
_IDENTITY.setflags(write=False)


# --------------------------------------------------------------------------- robot geometry
def convex_collision_model(geometry_model: pin.GeometryModel) -> pin.GeometryModel:
    """A copy of ``geometry_model`` whose meshes (BVH models) are replaced by their convex hulls.

    Primitive shapes (boxes, spheres, cylinders, capsules) are kept. Distances on convex hulls cost a
    few hundred nanoseconds per pair (GJK), against several microseconds on triangle meshes.

    Args:
        geometry_model: a Pinocchio collision model (left unchanged).

    Raises:
        RobotLoadError: a mesh whose convex hull cannot be built.
    """
    out = pin.GeometryModel()
    for obj in geometry_model.geometryObjects:
        obj = obj.copy()
        geom = obj.geometry
        if isinstance(geom, coal.BVHModelBase):
            try:
                geom.buildConvexHull(False, "Qt")
            except (RuntimeError, ValueError) as err:
                raise RobotLoadError(f"cannot build the convex hull of collision mesh {obj.name!r}: {err}") from None
            obj.geometry = geom.convex
        out.addGeometryObject(obj)
    return out


def load_arm(
    urdf: str | os.PathLike,
    package_dirs: Sequence[str | os.PathLike] = (),
    locked_joints: Sequence[str] = (),
    q_reference: np.ndarray | None = None,
    convex: bool = True,
    root_joint: str | None = None,
    mimic: str = "refuse",
) -> Robot:
    """Load a URDF arm with its collision geometry (convex hulls by default), ready for coal distances.

    Args:
        urdf: the URDF file.
        package_dirs: folders that hold the packages of ``package://`` mesh URIs.
        locked_joints: joints fixed at ``q_reference`` (e.g. a gripper's fingers).
        q_reference: configuration (of the full model) where locked joints are fixed (default neutral).
        convex: replace meshes by their convex hulls (built once, here).
        root_joint: None or "fixed" (bolted down), "planar" (a mobile base) or "floating" (a free flyer);
            see :meth:`qpik.robot.Robot.from_urdf`.
        mimic: "refuse" (default) or "free" (movable ``<mimic>`` joints load on their own, for
            ``qpik.constraints.JointCoupling.mimic(robot)`` to tie).

    Raises:
        RobotLoadError: missing files, or a URDF without collision geometry.
    """
    robot = Robot.from_urdf(urdf, package_dirs, True, locked_joints, q_reference, root_joint, mimic)
    if robot.collision_model is None or robot.collision_model.ngeoms == 0:
        raise RobotLoadError(f"URDF {urdf} has no collision geometry")
    if convex:
        robot = dataclasses.replace(robot, collision_model=convex_collision_model(robot.collision_model))
    return robot


def _link_name(model: pin.Model, obj: pin.GeometryObject) -> str:
    return model.frames[obj.parentFrame].name


def srdf_disabled_pairs(srdf: str | os.PathLike) -> set[frozenset[str]]:
    """The link pairs an SRDF's ``<disable_collisions>`` entries name (with their reasons:
    :func:`qpik.self_pairs.srdf_disabled`).

    Args:
        srdf: the SRDF file.

    Raises:
        RobotLoadError: missing or unreadable file.
    """
    return set(srdf_disabled(srdf))


def self_collision_pairs(
    robot: Robot,
    srdf: str | os.PathLike | None = None,
    exclude: Sequence[PairSpec] = (),
    include: Sequence[PairSpec] = (),
) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j, of robot collision geometries that are checked (:func:`qpik.self_pairs.self_pairs`, which
    also says why each other pair is left out: rigid, adjacent, the SRDF's reason, excluded).

    Args:
        robot: a robot with collision geometry.
        srdf: an SRDF whose ``<disable_collisions>`` pairs are left out (None: none read).
        exclude: bodies or pairs to leave out.
        include: bodies or pairs to check even where the adjacency or the SRDF would leave them out.
    """
    return list(self_pairs(robot, srdf, include, exclude).checked)


def _collision(robot: Robot) -> pin.GeometryModel:
    if robot.collision_model is None:
        raise InputError(f"robot {robot.name!r} was loaded without collision geometry (use qpik.collision.load_arm)")
    return robot.collision_model


# --------------------------------------------------------------------------- obstacles as coal shapes
def obstacle_shape(obstacle: Obstacle) -> tuple[coal.CollisionGeometry, pin.SE3]:
    """The coal shape of an obstacle and its placement in the world.

    Raises:
        InputError: an obstacle type coal cannot measure.
    """
    if isinstance(obstacle, Shape3D):
        shape = obstacle.coal_shape()
    elif isinstance(obstacle, Sphere):
        shape = coal.Sphere(obstacle.radius)
    elif isinstance(obstacle, Circle):
        shape = coal.Cylinder(obstacle.radius, _CIRCLE_LENGTH)
    else:
        raise InputError(f"obstacle {obstacle.name!r} of type {type(obstacle).__name__} has no coal shape")
    return shape, obstacle_placement(obstacle)


def obstacle_placement(obstacle: Obstacle) -> pin.SE3:
    """The placement in the world of an obstacle's coal shape (:func:`obstacle_shape`), translation [m]."""
    if isinstance(obstacle, Shape3D):
        return obstacle.placement()
    if isinstance(obstacle, Circle):
        return pin.SE3(_IDENTITY, obstacle.center3)
    return pin.SE3(_IDENTITY, cast(Any, obstacle).center)


def _unbounded(obstacle: Obstacle) -> bool:
    """The obstacle has no bounding sphere (a half-space): the broadphase measures its exact gap."""
    return isinstance(obstacle, Shape3D) and np.isinf(obstacle.bounding_radius)


def _bounding_center(obstacle: Obstacle) -> np.ndarray:
    """Centre [m] of an obstacle's bounding sphere in the broadphase (zero for a half-space, whose gap is exact)."""
    if _unbounded(obstacle):
        return np.zeros(3)
    if isinstance(obstacle, Shape3D):
        return obstacle.bounding_center
    if isinstance(obstacle, Circle):
        return obstacle.center3
    return cast(Any, obstacle).center


def _sphere_block(center: np.ndarray) -> np.ndarray:
    """B_c = [I₃ | [c]×ᵀ] (3×6) of a sphere centred at ``center`` [m] (:meth:`CoalDistanceModel._place_spheres`)."""
    cx, cy, cz = center.tolist()
    return np.array([[1.0, 0.0, 0.0, 0.0, cz, -cy], [0.0, 1.0, 0.0, -cz, 0.0, cx], [0.0, 0.0, 1.0, cy, -cx, 0.0]])


def _bounding_gap(obstacle: Any, centers: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower bounds of the distance from spheres to ``obstacle`` and the unit directions obstacle → sphere."""
    if isinstance(obstacle, Shape3D):
        gap = obstacle.bounding_gap(centers, radii)
        if np.isinf(obstacle.bounding_radius):
            return gap, np.tile(cast(Any, obstacle).normal, (len(centers), 1))  # unbounded: a half-space
        center = obstacle.bounding_center
    elif isinstance(obstacle, Circle):
        center = obstacle.center3
        diff = centers - center
        diff[:, 2] = 0.0
        rho = np.linalg.norm(diff, axis=1)
        return rho - radii - obstacle.radius, diff / np.maximum(rho, 1e-12)[:, None]
    else:
        center = obstacle.center
        gap = np.linalg.norm(centers - center, axis=1) - radii - obstacle.radius
    diff = centers - center
    return gap, diff / np.maximum(np.linalg.norm(diff, axis=1), 1e-12)[:, None]


# --------------------------------------------------------------------------- the distance model
class CoalDistanceModel:
    """Robot-body × obstacle pairs (and self-collision pairs), measured by coal on convex geometry.

    Args:
        robot: an arm with a collision model (see :func:`load_arm`).
        obstacles: the obstacles (any type of :mod:`qpik.geometry`).
        bodies: link or geometry names paired with the obstacles (default: every geometry that moves).
        activation_distance: broadphase threshold [m]: pairs whose bounding spheres are farther apart
            are not measured when rows are asked for.
        self_collision: add the self pairs of :func:`qpik.self_pairs.self_pairs` (listed, with the reasons of the
            pairs left out, in :attr:`self_pair_report`).
        srdf: an SRDF whose ``disable_collisions`` pairs are left out of the self pairs (None: no SRDF read).
        self_exclude: bodies or [body_a, body_b] pairs left out of the self pairs.
        gjk_tolerance: coal's GJK tolerance [m]; distances are accurate to about this, so their
            finite differences match the rows (the default 1e-6 of coal is too coarse for that).
        contact_points: support points a body holds damper rows for against a flat-faced obstacle
            (:mod:`qpik.support`; 1: the witness point alone).
        self_include: bodies or pairs checked even where the adjacency or the SRDF would leave them out.

    Raises:
        InputError: no collision model, a negative activation distance, contact_points not a positive integer,
            a malformed pair.
        UnknownNameError: a body name that names no link or geometry.
    """

    def __init__(
        self,
        robot: Robot,
        obstacles: Sequence[Obstacle] = (),
        bodies: Sequence[str] | None = None,
        activation_distance: float = ACTIVATION_DISTANCE,
        self_collision: bool = False,
        srdf: str | os.PathLike | None = None,
        self_exclude: Sequence[PairSpec] = (),
        gjk_tolerance: float = 1e-9,
        contact_points: int = CONTACT_POINTS,
        self_include: Sequence[PairSpec] = (),
    ):
        self.robot = robot
        model = robot.model
        self._model = model
        self._robot_gmodel = _collision(robot)
        if not np.isfinite(activation_distance) or activation_distance < 0:
            raise InputError(f"activation_distance must be a non-negative number of metres, got {activation_distance}")
        self.activation_distance = float(activation_distance)
        if isinstance(contact_points, bool) or not isinstance(contact_points, (int, np.integer)) or contact_points < 1:
            raise InputError(f"contact_points must be a positive integer, got {contact_points!r}")
        objs = list(self._robot_gmodel.geometryObjects)
        all_names = body_names(model, self._robot_gmodel)
        if bodies is None:
            obstacle_bodies = [i for i, o in enumerate(objs) if o.parentJoint > 0]
        else:
            obstacle_bodies = []
            links = [_link_name(model, o) for o in objs]
            for name in bodies:
                hits = [i for i, o in enumerate(objs) if o.name == name or links[i] == name or all_names[i] == name]
                if not hits:
                    raise UnknownNameError("collision body", name, sorted(set(links) | {o.name for o in objs}))
                obstacle_bodies.extend(h for h in hits if h not in obstacle_bodies)
        #: the self pairs checked and those left out with their reasons (None without self-collision)
        self.self_pair_report: SelfPairs | None = (
            self_pairs(robot, srdf, self_include, self_exclude) if self_collision else None
        )
        self._self_pairs = list(self.self_pair_report.checked) if self.self_pair_report is not None else []
        self._left_out: tuple | None = None  # the pairs left out by choice, measured on demand (:meth:`left_out`)
        used = list(obstacle_bodies) + sorted({i for p in self._self_pairs for i in p} - set(obstacle_bodies))
        self._geoms = np.array(used, dtype=int)  # robot geometry index of each body
        self.body_names = tuple(all_names[i] for i in used)
        body_of = {g: k for k, g in enumerate(used)}
        self._obstacle_bodies = np.array([body_of[i] for i in obstacle_bodies], dtype=int)
        self._self_a = np.array([body_of[i] for i, _ in self._self_pairs], dtype=int)
        self._self_b = np.array([body_of[j] for _, j in self._self_pairs], dtype=int)

        # bounding spheres in the joint frames, and which columns of J move each body
        joints = np.array([objs[i].parentJoint for i in used], dtype=int)
        self._body_joint = joints
        self._joint_list = np.unique(joints)
        self._joint_ints = [int(j) for j in self._joint_list]
        self._joint_key = tuple(self._joint_ints)
        self._joint_slot = np.searchsorted(self._joint_list, joints)
        centers, radii = [], []
        for i in used:
            geom = objs[i].geometry
            geom.computeLocalAABB()
            centers.append(objs[i].placement.act(np.array(geom.aabb_center)))
            radii.append(float(geom.aabb_radius))
        support = [geometry_support_points(objs[i]) for i in used]
        self._contact = SupportPoints(
            [(objs[i].parentJoint, p, r) for i, (p, r) in zip(used, support, strict=True)], int(contact_points)
        )
        #: each body's bounding capsule (a, b, r) in its joint's frame (the AABB's sphere without support points)
        self._body_capsules = [
            fit_capsule(p, r) if len(p) else (c, c, rad) for (p, r), c, rad in zip(support, centers, radii, strict=True)
        ]
        self._local_centers = np.array(centers).reshape(-1, 3)
        self._local_h = np.concatenate([self._local_centers, np.ones((len(used), 1))], axis=1)[:, :, None]
        self._radii = np.array(radii)
        self._support = np.zeros((model.njoints, model.nv))
        for j in range(1, model.njoints):
            for s in model.supports[j]:
                if s > 0:
                    jm = model.joints[s]
                    self._support[j, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        self.gjk_tolerance = float(gjk_tolerance)
        self.obstacles: list[Obstacle] = []
        self._keys: list[tuple] | None = None
        self.set_obstacles(obstacles)

    # ----------------------------------------------------------------- building
    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Place the obstacles.

        The same obstacles, moved (equal :attr:`~qpik.geometry.Obstacle.shape_key`, in the same order: types,
        names and shapes), keep the geometry model, the pairs and their names; only what their positions and
        velocities fix is updated (:meth:`_place`). Other obstacles (added, removed, renamed, reshaped)
        rebuild everything (:meth:`_build`) first.

        Args:
            obstacles: the obstacles, moved or replaced (a list of `qpik.geometry` obstacles with distinct
                names).
        """
        obstacles = list(obstacles)
        keys = [o.shape_key for o in obstacles]
        self.obstacles = obstacles
        if keys != self._keys:
            self._keys = keys
            self._build()
        self._place()

    def _build(self) -> None:
        """What the obstacles' kinds, names and shapes fix: the geometry model, the pairs and their names, the
        constants of the broadphase and of the sphere path."""
        self._build_geometry()
        self._build_pairs()
        self._prepare_broadphase()
        self._prepare_sphere_path()
        self._prepare_sparse()

    def _place(self) -> None:
        """What the obstacles' positions and velocities fix: the coal placements, the broadphase centres and
        offsets, the sphere path's centres, the pairs' obstacle velocities."""
        for o, g in zip(self.obstacles, self._obstacle_geoms, strict=True):
            self._gmodel.geometryObjects[g].placement = obstacle_placement(o)
        self._place_broadphase()
        if self._sphere_path:
            self._place_spheres()
        self._place_velocities()
        self._capsules_placed = False  # placed when the broad phase next runs (the sphere path needs none)

    def _build_geometry(self) -> None:
        """The geometry model: robot geometries, then one per obstacle; pairs in set order."""
        gm = self._robot_gmodel.copy()
        self._obstacle_geoms = []
        for o in self.obstacles:
            shape, M = obstacle_shape(o)
            self._obstacle_geoms.append(gm.addGeometryObject(pin.GeometryObject(f"obstacle:{o.name}", 0, M, shape)))
        pairs = []
        for og in self._obstacle_geoms:
            for b in self._obstacle_bodies:
                pairs.append((int(self._geoms[b]), og))
        pairs.extend(self._self_pairs)
        for a, b in pairs:
            gm.addCollisionPair(pin.CollisionPair(a, b))
        self._gmodel = gm
        self._gdata = pin.GeometryData(gm)
        for req in self._gdata.distanceRequests:
            req.enable_signed_distance = True
            req.gjk_tolerance = self.gjk_tolerance
        self._results = list(self._gdata.distanceResults)
        self._result_view = _results_view(self._gdata)

    def _build_pairs(self) -> None:
        """Pair names "body/obstacle" (obstacle-major) then "body/body", and each pair's bodies (B: −1 for an
        obstacle)."""
        n_o, n_b = len(self.obstacles), len(self._obstacle_bodies)
        body = [self.body_names[b] for b in self._obstacle_bodies]
        self._pair_parts = [(b, o.name) for o in self.obstacles for b in body] + [
            (self.body_names[a], self.body_names[b]) for a, b in zip(self._self_a, self._self_b, strict=True)
        ]
        self.names = tuple(f"{a}/{b}" for a, b in self._pair_parts)
        self._pair_a = np.concatenate([np.tile(self._obstacle_bodies, n_o), self._self_a]).astype(int)
        self._pair_b = np.concatenate([np.full(n_o * n_b, -1), self._self_b]).astype(int)
        self._n_obstacle_pairs = n_o * n_b
        self._pair_a.setflags(write=False)
        self._build_rows()

    def _build_rows(self) -> None:
        """The damper rows (:class:`~qpik.support.RowLayout`): K per body × flat-obstacle pair whose body has two
        support points or more (:mod:`qpik.support`), one per other pair."""
        K, n_b = self._contact.count, len(self._obstacle_bodies)
        multi: list[int] = []
        if K > 1:
            several = self._contact.sizes[self._obstacle_bodies] > 1
            for k, o in enumerate(self.obstacles):
                if o.flat:
                    multi.extend((k * n_b + np.flatnonzero(several)).tolist())
        self._layout = RowLayout(self._pair_parts, np.array(multi, dtype=int), K)
        self.row_names = self._layout.names

    def _place_velocities(self) -> None:
        """Each pair's obstacle velocity (P, 3) [m/s], zero for self pairs (read-only: DistanceSets share it)."""
        n_b = len(self._obstacle_bodies)
        velocity = np.zeros((len(self.names), 3))
        for k, o in enumerate(self.obstacles):
            velocity[k * n_b : (k + 1) * n_b] = obstacle_velocity3(o)
        velocity.setflags(write=False)
        self._velocity = velocity
        self._moving = bool(velocity.any())

    def _prepare_sparse(self) -> None:
        """The damper rows' path (:meth:`damper_terms`): the bounding capsules of every body and obstacle and the
        pairs between them (:mod:`qpik.broadphase`), a GeometryData of its own whose pairs are active only while
        their capsules are within the cut-off, and the row buffers (valid until the next call)."""
        B, O = len(self.body_names), len(self.obstacles)  # noqa: E741
        n_b = len(self._obstacle_bodies)
        pairs = [(int(self._obstacle_bodies[i]), B + k) for k in range(O) for i in range(n_b)]
        pairs += [(int(a), int(b)) for a, b in zip(self._self_a, self._self_b, strict=True)]
        self._capsules = Capsules(B + O, np.array(pairs, dtype=float).reshape(-1, 2))
        for k, (a, b, r) in enumerate(self._body_capsules):
            self._capsules.set(k, CAPSULE, int(self._body_joint[k]), a, b, r)
        self._obstacle_capsules = [_local_capsule(o) for o in self.obstacles]
        gdata = pin.GeometryData(self._gmodel)
        for req in gdata.distanceRequests:
            req.enable_signed_distance = True
            req.gjk_tolerance = self.gjk_tolerance
        gdata.deactivateAllCollisionPairs()
        self._sparse_gdata = gdata
        self._sparse_results = list(gdata.distanceResults)
        self._sparse_view = _results_view(gdata)
        self._sparse_on = np.zeros(len(self.names), dtype=bool)
        self._last_active = b""  # the active pairs' bytes (an unchanged set is recognised at once)
        R, nv = len(self.row_names), self._model.nv
        self._out_d, self._out_rows, self._out_normal = np.full(R, np.inf), np.zeros((R, nv)), np.zeros((R, 3))
        self._out_normal[:, 2] = 1.0
        self._written = self._cleared = np.zeros(0, dtype=int)
        #: how many times :meth:`damper_terms` filled the row buffers (their arrays change at each)
        self.buffer_calls = 0
        self._joint_a = self._body_joint[self._pair_a].astype(float)  # each pair's joints (−1: an obstacle)
        self._joint_b = np.where(self._pair_b >= 0, self._body_joint[np.maximum(self._pair_b, 0)], -1).astype(float)

    @property
    def capsules(self) -> Capsules:
        """The broad phase's bounding capsules and pairs (:mod:`qpik.broadphase`), at the obstacles' poses."""
        if not self._capsules_placed:
            self._place_capsules()
        return self._capsules

    def _place_capsules(self) -> None:
        """The obstacles' capsules in the world, and each damper row's obstacle velocity [m/s]."""
        B = len(self.body_names)
        for k, (o, local) in enumerate(zip(self.obstacles, self._obstacle_capsules, strict=True)):
            kind, a, b, r = _world_capsule(o, local)
            self._capsules.set(B + k, kind, WORLD, a, b, r)
        velocity = self._velocity[self._layout.pair]
        velocity.setflags(write=False)
        self._row_velocity = velocity
        self._capsules_placed = True

    def joint_extents(self) -> dict[int, float]:
        """Joint → largest distance from the joint's origin to the bounding spheres of its measured bodies [m]."""
        out: dict[int, float] = {}
        reach = np.linalg.norm(self._local_centers, axis=1) + self._radii
        for joint, r in zip(self._body_joint.tolist(), reach.tolist(), strict=True):
            out[joint] = max(out.get(joint, 0.0), r)
        return out

    @property
    def pair_count(self) -> int:
        """Number of pairs (obstacle pairs first, then self pairs)."""
        return len(self.names)

    @property
    def self_pairs(self) -> tuple[str, ...]:
        """Names of the self-collision pairs."""
        return self.names[self._n_obstacle_pairs :]

    def left_out(self, state: KinematicState) -> tuple[tuple[str, ...], np.ndarray, tuple[str, ...]]:
        """The self pairs left out but not rigid (adjacent, by the SRDF, excluded), measured by coal at ``state``:
        (names "a/b", distances [m], reasons); empty without self-collision. A rigid pair's distance never changes,
        so it is not measured (:attr:`self_pair_report` lists it)."""
        report = self.self_pair_report
        if report is None:
            return (), np.zeros(0), ()
        if self._left_out is None:
            chosen = [p for p in report.left_out if p.kind != "rigid"]
            gmodel = self._robot_gmodel.copy()
            for p in chosen:
                gmodel.addCollisionPair(pin.CollisionPair(*p.geometries))
            gdata = pin.GeometryData(gmodel)
            for req in gdata.distanceRequests:
                req.enable_signed_distance = True
                req.gjk_tolerance = self.gjk_tolerance
            names = tuple(f"{p.a}/{p.b}" for p in chosen)
            self._left_out = (gmodel, gdata, names, tuple(p.reason for p in chosen))
        gmodel, gdata, names, reasons = self._left_out
        if not names:
            return names, np.zeros(0), reasons
        pin.updateGeometryPlacements(self._model, state.data, gmodel, gdata)
        pin.computeDistances(gmodel, gdata)
        return names, np.array([r.min_distance for r in gdata.distanceResults]), reasons

    def pairs_within(self, state: KinematicState, distance: float) -> list[str]:
        """Names of the self pairs closer than ``distance`` [m] at ``state`` (every self pair measured exactly):
        e.g. the pairs that start inside a self-collision safety distance, to warn about once.

        Args:
            distance: the distance [m] below which a self pair is listed.

        Raises:
            InputError: a distance that is not a finite number.
        """
        if isinstance(distance, bool) or not isinstance(distance, (int, float)) or not np.isfinite(distance):
            raise InputError(f"pairs_within: distance must be a finite number of metres, got {distance!r}")
        if not len(self._self_a):
            return []
        d = self.evaluate(state, with_rows=False).d[self._n_obstacle_pairs :]
        return [name for name, value in zip(self.self_pairs, d.tolist(), strict=True) if value < distance]

    # ----------------------------------------------------------------- evaluation
    def _prepare_broadphase(self) -> None:
        """Per-pair constants of the bounding-sphere test that the obstacles' kinds and shapes fix: the radii [m],
        the planar masks, which pairs are on half-spaces and their normals (centres: :meth:`_place_broadphase`)."""
        n_b, P = len(self._obstacle_bodies), len(self.names)
        self._cb = np.zeros((P, 3))  # centre of the other sphere (obstacles: _place_broadphase; self pairs: per call)
        self._rb = np.zeros(P)
        self._mask = np.ones((P, 3))
        o: Any
        self._half_obstacles = [k for k, o in enumerate(self.obstacles) if _unbounded(o)]
        for k, o in enumerate(self.obstacles):
            s = slice(k * n_b, (k + 1) * n_b)
            if _unbounded(o):
                continue  # a half-space: its gap is exact (rb = 0)
            if isinstance(o, Circle):
                self._rb[s] = o.radius
                self._mask[s, 2] = 0.0
            elif isinstance(o, Shape3D):
                self._rb[s] = o.bounding_radius
            else:
                self._rb[s] = o.radius
        self._rb[self._n_obstacle_pairs :] = self._radii[self._self_b]
        self._ra = self._radii[self._pair_a]
        self._rab = self._ra + self._rb
        self._planar = bool(np.any(self._mask != 1.0))
        halves: list[Any] = [self.obstacles[k] for k in self._half_obstacles]
        self._half = np.array([i for k in self._half_obstacles for i in range(k * n_b, (k + 1) * n_b)], dtype=np.int64)
        self._half_n = np.array([o.normal for o in halves for _ in range(n_b)]).reshape(-1, 3)
        self._half_off = np.zeros(0)  # their offsets: _place_broadphase
        self._support_a = self._support[self._body_joint[self._pair_a]]
        self._self_rows = np.flatnonzero(self._pair_b >= 0)
        self._support_b = self._support[self._body_joint[self._pair_b[self._self_rows]]]

    def _place_broadphase(self) -> None:
        """The obstacles' bounding-sphere centres (in ``_cb``) and the half-spaces' offsets per pair [m]."""
        n_b = len(self._obstacle_bodies)
        for k, o in enumerate(self.obstacles):
            self._cb[k * n_b : (k + 1) * n_b] = _bounding_center(o)
        if self._half_obstacles:
            self._half_off = np.repeat([cast(Any, self.obstacles[k]).offset for k in self._half_obstacles], n_b)

    def _prepare_sphere_path(self) -> None:
        """Whether the direct path applies (every obstacle a sphere, no self pairs, at most SPHERE_PATH_PAIRS
        pairs) and its radii (centres: :meth:`_place_spheres`).

        For a sphere of centre c and radius r outside of which lies the robot body's nearest point p
        (d > −r), p = c + (r + d) n, so n = (p − c)/(r + d) and p × n = c × n: a pair's row is
        n ᵀ B_c J_world with B_c = [I₃ | [c]×ᵀ] (3×6), so B_c J_world (3×nv) is formed once per sphere.
        """
        spheres = [isinstance(o, Sphere) and not isinstance(o, Shape3D) for o in self.obstacles]
        P = len(self.names)
        self._sphere_path = bool(self.obstacles and all(spheres) and not len(self._self_a) and P <= SPHERE_PATH_PAIRS)
        if not self._sphere_path:
            return
        n_b = len(self._obstacle_bodies)
        self._sp_r = np.repeat(np.array([cast(Any, o).radius for o in self.obstacles], dtype=np.float64), n_b)
        self._sp_r_col = self._sp_r[:, None].copy()
        self._sp_inside = 1e-9 - float(self._sp_r.min())  # d ≤ this: a centre may be inside a body

    def _place_spheres(self) -> None:
        """The sphere path's centres [m]: each sphere's pairs (a slice) with its block B_c, and either the one
        sphere (centre, radius, B_c) or the centres repeated per pair (P, 3)."""
        n_b = len(self._obstacle_bodies)
        centers = [np.array(cast(Any, o).center, dtype=np.float64) for o in self.obstacles]
        self._sp_blocks = [(slice(k * n_b, (k + 1) * n_b), _sphere_block(c)) for k, c in enumerate(centers)]
        if len(centers) == 1:
            self._sp_single: tuple | None = (centers[0], float(self._sp_r[0]), self._sp_blocks[0][1])
        else:
            self._sp_single = None
            self._sp_c = np.repeat(np.array(centers), n_b, axis=0)

    def _world_centers(self, state: KinematicState) -> np.ndarray:
        """The bodies' bounding-sphere centres in the world (B, 3) [m]."""
        frames = state.joint_frames  # (njoints, 12): R column-major, then t
        if frames is not None:
            F = frames[self._body_joint]
            return np.einsum("bij,bi->bj", F[:, :9].reshape(-1, 3, 3), self._local_centers) + F[:, 9:]
        H = state.joint_transforms(self._joint_key)[self._joint_slot]
        return np.matmul(H[:, :3], self._local_h)[:, :, 0]

    def _gaps(self, centers: np.ndarray, directions: bool = True) -> tuple[np.ndarray, Any, np.ndarray]:
        """Bounding-sphere gaps (P,), unit directions other → body (P, 3) (None unless asked), body centres."""
        ca = centers[self._pair_a]
        cb = self._cb
        if len(self._self_b):
            cb[self._n_obstacle_pairs :] = centers[self._self_b]
        diff = ca - cb
        if self._planar:
            diff *= self._mask
        rho = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        gap = rho - self._rab
        direction: Any = diff / rho[:, None] if directions else None
        if len(self._half):
            h = self._half
            gap[h] = np.einsum("ij,ij->i", ca[h], self._half_n) - self._half_off - self._ra[h]
            if directions:
                direction[h] = self._half_n
        return gap, direction, ca

    def evaluate(self, state: KinematicState, with_rows: bool = True, activation: float | None = None) -> DistanceSet:
        """Distances, witness points, normals and (with ``with_rows``) the rows nᵀJ of every pair.

        Args:
            state: the kinematic state (its ``update`` ran FK and the joint Jacobians).
            with_rows: compute the distance rows and use the broadphase; False measures every pair
                exactly and leaves ``rows`` empty (P, 0).
            activation: the broadphase threshold of this call [m], at most ``activation_distance`` (default:
                that), e.g. a damper's d_infl where the pairs beyond it do not matter.
        """
        model, data = self._model, state.data
        nv = model.nv
        P = len(self.names)
        if P == 0:
            empty = np.zeros((0, 3))
            return DistanceSet((), np.zeros(0), empty, empty, empty, np.zeros((0, nv)), empty, np.zeros(0, int))
        if with_rows and self._sphere_path:
            ds = self._evaluate_spheres(state)
            if ds is not None:
                return ds
        centers: Any = None
        far: Any
        active: Any
        if with_rows:
            threshold = self.activation_distance if activation is None else min(activation, self.activation_distance)
            centers = self._world_centers(state)
            gap, _, _ = self._gaps(centers, directions=False)
            any_far = gap.max() > threshold
            far = gap > threshold if any_far else None
        else:
            far, any_far = np.zeros(P, dtype=bool), False
        if any_far:
            # far pairs keep the bounding-sphere gap, along the line of centres
            gap, normal, ca = self._gaps(centers)
            active = np.flatnonzero(~far)
            d = gap
            p_robot = ca - self._ra[:, None] * normal
        else:
            active = None
        n_active = P if active is None else len(active)
        if n_active:
            gmodel, gdata = self._gmodel, self._gdata
            pin.updateGeometryPlacements(model, data, gmodel, gdata)
            if 6 * n_active >= P:  # one call for every pair costs less than the per-pair calls
                pin.computeDistances(gmodel, gdata)
                results = self._results if active is None else [self._results[k] for k in active.tolist()]
            else:
                results = []
                compute = pin.computeDistance
                for k in active.tolist():
                    compute(gmodel, gdata, k)
                    results.append(self._results[k])
            # coal's normal points from body 1 (robot body A) to body 2; ours points towards A
            dist, n, points = self._read(results, active)
            norm = np.sqrt(np.einsum("ij,ij->i", n, n))
            if active is None:
                d, p_robot = dist, points
                if norm.min() > 1e-9:
                    n /= -norm[:, None]
                    normal = n
                else:  # a zero normal (touching): the line of centres
                    _, normal, _ = self._gaps(self._world_centers(state) if centers is None else centers)
                    ok = norm > 1e-9
                    normal[ok] = n[ok] / -norm[ok, None]
            else:
                d[active] = dist
                p_robot[active] = points
                ok = norm > 1e-9
                normal[active[ok]] = n[ok] / -norm[ok, None]
        p_obstacle = p_robot - d[:, None] * normal
        if not with_rows:
            rows = np.zeros((P, 0))
        elif not n_active:
            rows = np.zeros((P, nv))
        else:
            # rows nᵀv_c + (p × n)ᵀω_c = [n ; p × n]ᵀ J_world, masked by the columns that move the body
            J = data.J
            if active is None:
                rows = np.concatenate((normal, cross_rows(p_robot, normal)), axis=1) @ J
                rows *= self._support_a
            else:
                rows = np.zeros((P, nv))
                n = normal[active]
                N6 = np.concatenate((n, cross_rows(p_robot[active], n)), axis=1)
                rows[active] = (N6 @ J) * self._support_a[active]
            if len(self._self_rows):
                s = self._self_rows
                N6 = np.concatenate((normal[s], cross_rows(p_obstacle[s], normal[s])), axis=1)
                rows[s] -= (N6 @ J) * self._support_b
                if any_far:
                    rows[s[far[s]]] = 0.0
        return DistanceSet(self.names, d, p_robot, p_obstacle, normal, rows, self._velocity, self._pair_a)

    def _read(self, results: list, pairs: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distances, coal's normals, witness points on body 1) of ``results``, the results of ``pairs`` (None:
        every pair): from the view of coal's results when there is one, else attribute by attribute."""
        view = self._result_view
        if view is not None:
            rows = view if pairs is None else view[pairs]
            return rows[:, 0].copy(), rows[:, 1:4].copy(), rows[:, 4:7].copy()
        return (np.array([r.min_distance for r in results]), np.array([r.normal for r in results]),
                np.array([r.getNearestPoint1() for r in results]))  # fmt: skip

    def _evaluate_spheres(self, state: KinematicState) -> DistanceSet | None:
        """The direct path for sphere obstacles (``_prepare_sphere_path``); None when a sphere's centre
        is inside a body (then the normal is not (p − c)/(r + d) and the general path reads it).

        Every pair is measured (one coal call); pairs farther than the activation distance get a zero
        row, as the broadphase gives them. Only two values are read per pair: the distance and the
        witness point on the robot.
        """
        terms = self._sphere_terms(state)
        if terms is None:
            return None
        d, p_robot, normal, rows = terms
        single = self._sp_single
        if single is not None:
            c, radius, _ = single
            p_obstacle = normal * radius
            p_obstacle += c
        else:
            p_obstacle = normal * self._sp_r_col
            p_obstacle += self._sp_c
        return DistanceSet(self.names, d, p_robot, p_obstacle, normal, rows, self._velocity, self._pair_a)

    def damper_terms(self, state: KinematicState, cutoff: float = np.inf, activation: float | None = None) -> tuple:
        """(d [m], rows nᵀJ [m/rad], normals, obstacle velocities [m/s] or None at rest) of every damper row
        (:attr:`row_names`): a pair's distance row, or, for a body × flat-obstacle pair, its support points' heights
        above the contact plane and their rows (module doc).

        Apart from a few spheres (the direct sphere path), only the pairs whose bounding capsules are closer than
        ``cutoff`` are measured (:mod:`qpik.broadphase`); the others have d = +inf and a zero row.

        Args:
            state: the kinematic state (its ``update`` ran FK and the joint Jacobians).
            cutoff: the dampers' influence distance [m]: the pairs beyond it get no row.
            activation: accepted for the callers of the earlier broadphase threshold; the broad phase measures the
                pairs within ``cutoff`` whatever it says.
        """
        if self._sphere_path and len(self.names):
            terms = self._sphere_terms(state)
            if terms is not None:
                d, _, normal, rows = terms
                return d, rows, normal, (self._velocity if self._moving else None)
        return self._sparse_terms(state, cutoff)

    @property
    def buffered(self) -> bool:
        """:meth:`damper_terms` fills row buffers of its own (the broad phase: every pair set but a few spheres)."""
        return not self._sphere_path

    def _sparse_terms(self, state: KinematicState, cutoff: float) -> tuple:
        """:meth:`damper_terms` on the broad phase: the pairs whose capsules are within ``cutoff`` are measured by
        coal, and those closer than ``cutoff`` get rows; the others keep d = +inf and a zero row (the buffers are
        reused: valid until the next call)."""
        capsules = self.capsules
        frames = _joint_frames(state)
        moving = self._row_velocity if self._moving else None
        cand = capsules.near(frames, cutoff)
        self._activate(cand)
        clear, self._written = self._written, cand[:0]
        self.buffer_calls += 1
        self._cleared = clear
        if len(cand):
            d, n, p, pairs = self._narrow(state, cand, cutoff)
        if not len(cand) or not len(pairs):
            pair_rows(state, self._support, cand[:0], cand[:0], np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)),
                      cand[:0], clear, False, self._out_d, self._out_normal, self._out_rows)  # fmt: skip
            return self._out_d, self._out_rows, self._out_normal, moving
        layout = self._layout
        at = layout.first[pairs]
        if pair_rows(state, self._support, self._joint_a[pairs], self._joint_b[pairs], d, n, p, at, clear, True,
                     self._out_d, self._out_normal, self._out_rows):  # fmt: skip
            self._direct_zero_normals(state, pairs, n)  # touching with no direction: the bounding spheres' line
            pair_rows(state, self._support, self._joint_a[pairs], self._joint_b[pairs], d, n, p, at, at[:0], False,
                      self._out_d, self._out_normal, self._out_rows)  # fmt: skip
        written = [at]
        near = np.flatnonzero(layout.is_multi[pairs])
        if len(near):
            multi = pairs[near]
            p_obstacle = p[near] - d[near, None] * n[near]
            heights, points = self._contact.select(frames, self._pair_a[multi], n[near], p_obstacle, cutoff)
            K = layout.count
            many = layout.rows_of(multi)
            pair_rows(state, self._support, np.repeat(self._joint_a[multi], K), np.full(len(many), -1.0),
                      heights.reshape(-1), np.repeat(n[near], K, axis=0), points.reshape(-1, 3), many, many[:0],
                      False, self._out_d, self._out_normal, self._out_rows)  # fmt: skip
            written.append(many)
        self._written = np.concatenate(written) if len(written) > 1 else at
        return self._out_d, self._out_rows, self._out_normal, moving

    def touched_rows(self) -> np.ndarray:
        """The damper rows the last :meth:`damper_terms` on the broad phase changed in its buffers (those it reset and
        those it wrote): a caller that keeps a copy of the rows updates only these, when it saw every call
        (:attr:`buffer_calls` counts them)."""
        return np.concatenate((self._cleared, self._written))

    def _direct_zero_normals(self, state: KinematicState, pairs: np.ndarray, n: np.ndarray) -> None:
        """Give the pairs whose coal normal is zero (touching) the line of their bounding spheres' centres."""
        zero = np.einsum("ij,ij->i", n, n) < 0.5  # the others were made unit
        _, centre_normal, _ = self._gaps(self._world_centers(state))
        n[zero] = centre_normal[pairs[zero]]

    def _activate(self, pairs: np.ndarray) -> None:
        """Make ``pairs`` the active pairs of the damper rows' GeometryData (a call per pair that changes)."""
        key = pairs.tobytes()
        if key == self._last_active:
            return
        self._last_active = key
        on = self._sparse_on
        want = np.zeros(len(on), dtype=bool)
        want[pairs] = True
        change = np.flatnonzero(want != on)
        if len(change):
            gdata = self._sparse_gdata
            for k in change.tolist():
                if want[k]:
                    gdata.activateCollisionPair(k)
                else:
                    gdata.deactivateCollisionPair(k)
            on[change] = want[change]

    def _narrow(self, state: KinematicState, cand: np.ndarray, cutoff: float) -> tuple:
        """Coal on the active pairs ``cand``: (d (K,) [m], coal's normals (K, 3) (body A → the other, not unit),
        witness points on A (K, 3) [m], the pairs) of those closer than ``cutoff`` (K of them), read from the view
        of coal's results when there is one (:func:`_results_view`)."""
        gdata = self._sparse_gdata
        pin.updateGeometryPlacements(self._model, state.data, self._gmodel, gdata)
        pin.computeDistances(self._gmodel, gdata)
        view = self._sparse_view
        if view is not None:
            rows = view[cand]
            if rows[:, 0].max() >= cutoff:
                close = rows[:, 0] < cutoff
                rows, cand = rows[close], cand[close]
            contiguous = np.ascontiguousarray
            return contiguous(rows[:, 0]), contiguous(rows[:, 1:4]), contiguous(rows[:, 4:7]), cand
        chosen = [self._sparse_results[k] for k in cand.tolist()]
        d = [r.min_distance for r in chosen]
        if max(d) >= cutoff:
            close = [i for i, v in enumerate(d) if v < cutoff]
            cand, d, chosen = cand[close], [d[i] for i in close], [chosen[i] for i in close]
        n = np.array([r.normal for r in chosen]).reshape(-1, 3)
        p = np.array([r.getNearestPoint1() for r in chosen]).reshape(-1, 3)
        return np.array(d), n, p, cand

    def _sphere_terms(self, state: KinematicState) -> tuple | None:
        """(d, witness points on the robot, normals, rows) of every pair on the direct sphere path (module
        doc of :meth:`_evaluate_spheres`), or None when a sphere's centre is inside a body."""
        model, data = self._model, state.data
        pin.updateGeometryPlacements(model, data, self._gmodel, self._gdata)
        pin.computeDistances(self._gmodel, self._gdata)
        view = self._result_view
        if view is not None:  # every pair's distance and witness point in one read of coal's results
            d = view[:, 0].copy()
            if d.min() <= self._sp_inside:
                return None
            p_robot = view[:, 4:7].copy()
            top = float(d.max())
        else:
            results = self._results
            dist = [r.min_distance for r in results]
            if min(dist) <= self._sp_inside:  # python's min/max on a short list cost less than numpy's
                return None
            d = np.array(dist)
            p_robot = np.array([r.getNearestPoint1() for r in results])
            top = max(dist)
        J = data.J
        single = self._sp_single
        if single is not None:  # one sphere: scalars and (3,) vectors broadcast at less cost
            c, radius, B = single
            normal = p_robot - c
            normal /= (d + radius)[:, None]  # ‖p − c‖ = r + d
            rows = normal @ (B @ J)
        else:
            normal = p_robot - self._sp_c
            normal /= (d + self._sp_r)[:, None]
            rows = np.empty((len(d), model.nv))
            for s, B_c in self._sp_blocks:
                rows[s] = normal[s] @ (B_c @ J)
        rows *= self._support_a
        if top > self.activation_distance:
            rows[d > self.activation_distance] = 0.0
        return d, p_robot, normal, rows

    def active_pairs(self, state: KinematicState) -> np.ndarray:
        """Indices of the pairs the broadphase keeps at ``state`` (the kinematics must be up to date)."""
        gap, _, _ = self._gaps(self._world_centers(state), directions=False)
        return np.flatnonzero(gap <= self.activation_distance)


def pair_rows(
    state: KinematicState,
    support: np.ndarray,
    joint_a: np.ndarray,
    joint_b: np.ndarray,
    d: np.ndarray,
    normal: np.ndarray,
    p: np.ndarray,
    at: np.ndarray,
    clear: np.ndarray,
    normalise: bool,
    d_out: np.ndarray,
    n_out: np.ndarray,
    rows_out: np.ndarray,
) -> int:
    """Write the damper rows of measured pairs into the row buffers (compiled: ``_distance_kernel.pair_rows``).

    Rows ``clear`` are reset first (d = +inf, zero row). Pair k (bodies on joints joint_a[k] and joint_b[k], −1 for
    an obstacle; distance d[k] [m], unit normal n towards body A, witness point p on A [m]) gets the row
    nᵀ(J_A(p) − J_B(p − d n)) = [n ; p × n]ᵀ J (sup_A − sup_B), since (p − d n) × n = p × n, at row at[k], with its
    d and n. With ``normalise``, ``normal`` holds coal's normals (A → the other), made unit towards A in place; a
    zero one is left unwritten and counted.

    Returns:
        the number of zero normals (0 without ``normalise``).
    """
    if _dk is not None:
        as_float = np.asarray
        return _dk.pair_rows(state.jacobian_columns, support, as_float(joint_a, dtype=float),
                             as_float(joint_b, dtype=float), as_float(d, dtype=float), normal, p,
                             as_float(at, dtype=float), as_float(clear, dtype=float), normalise, d_out, n_out,
                             rows_out)  # fmt: skip
    clear, at = np.asarray(clear, dtype=int), np.asarray(at, dtype=int)
    rows_out[clear] = 0.0
    d_out[clear] = np.inf
    ok = np.ones(len(d), dtype=bool)
    if normalise:
        norm = np.sqrt(np.einsum("ij,ij->i", normal, normal))
        ok = norm > 1e-9
        normal[ok] /= -norm[ok, None]
    ja, jb = np.asarray(joint_a, dtype=int)[ok], np.asarray(joint_b, dtype=int)[ok]
    n = normal[ok]
    weight = support[ja] - np.where(jb[:, None] >= 0, support[np.maximum(jb, 0)], 0.0)
    rows = (np.concatenate((n, cross_rows(p[ok], n)), axis=1) @ state.data.J) * weight
    rows_out[at[ok]] = rows
    d_out[at[ok]] = d[ok]
    n_out[at[ok]] = n
    return int((~ok).sum())


def _local_capsule(obstacle: Obstacle) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The bounding capsule (a, b, r) [m] of an obstacle's coal shape in its own frame (None: it is measured from
    its fields each time: a sphere, a circle, a half-space)."""
    if isinstance(obstacle, HalfSpace) or not isinstance(obstacle, Shape3D):
        return None
    shape, _ = obstacle_shape(obstacle)
    points, radii = geometry_support_points(pin.GeometryObject("obstacle", 0, pin.SE3.Identity(), shape))
    if not len(points):
        shape.computeLocalAABB()
        c = np.array(shape.aabb_center)
        return c, c, float(shape.aabb_radius)
    return fit_capsule(points, radii)


def _world_capsule(obstacle: Obstacle, local) -> tuple[int, np.ndarray, np.ndarray, float]:
    """(kind, a, b, r) of an obstacle's bounding capsule in the world (qpik.broadphase)."""
    if isinstance(obstacle, HalfSpace):
        return HALF_SPACE, np.asarray(obstacle.normal, dtype=float), np.array([obstacle.offset, 0.0, 0.0]), 0.0
    if isinstance(obstacle, Circle):
        return XY_CAPSULE, obstacle.center3, obstacle.center3, float(obstacle.radius)
    if local is None:  # a sphere
        c = np.asarray(cast(Any, obstacle).center, dtype=float)
        return CAPSULE, c, c, float(cast(Any, obstacle).radius)
    M = obstacle_placement(obstacle)
    a, b, r = local
    return CAPSULE, M.act(a), M.act(b), r


def _joint_frames(state: KinematicState) -> np.ndarray:
    """The joint placements (njoints, 12), R column-major then t: the state's live view, or a copy of them."""
    frames = state.joint_frames
    if frames is None:
        frames = np.array([np.concatenate([M.rotation.T.reshape(-1), M.translation]) for M in state.data.oMi])
    return frames


#: the fields of one coal.DistanceResult that :func:`_results_view` reads, in doubles from its min_distance:
#: min_distance, normal (3), nearest_points[0] (3), nearest_points[1] (3)
_RESULT_FIELDS = 10


def _results_view(gdata: pin.GeometryData) -> np.ndarray | None:
    """A read-only (P, fields) array over the memory of ``gdata``'s distance results (one row per pair: its
    min_distance, the normal and the two witness points), or None.

    coal keeps a DistanceResult as its min_distance followed by the normal and the nearest points (doubles),
    and Pinocchio keeps them in one vector; the normal's array is a live view into that memory, so one array
    over it reads every pair's result without three binding calls per pair (≈1.5 µs each). The layout is
    checked on distances computed between three spheres of a model of their own (:func:`_result_layout`),
    and on ``gdata`` by the addresses of its results and the values they hold (``gdata`` itself is not
    computed on: coal starts its searches from the shapes' previous ones). Where either does not hold, None
    (the caller reads the attributes one by one). The view is valid while ``gdata`` lives (the model keeps both
    and replaces them together).
    """
    if _result_layout() is None:
        return None
    view = _view_over(gdata.distanceResults)
    if view is None or view.strides[0] != _result_layout():
        return None
    view.setflags(write=False)
    return view


@functools.cache
def _result_layout() -> int | None:
    """The byte stride of coal's results in Pinocchio's vector, checked on three spheres' distances (None when
    the view does not read what the attributes give)."""
    gmodel = pin.GeometryModel()
    for i, x in enumerate((0.0, 0.3, 1.1)):
        shape = coal.Sphere(0.05 + 0.01 * i)
        gmodel.addGeometryObject(pin.GeometryObject(f"s{i}", 0, pin.SE3(np.eye(3), np.array([x, 0.1 * i, 0.0])), shape))
    for a, b in ((0, 1), (0, 2), (1, 2)):
        gmodel.addCollisionPair(pin.CollisionPair(a, b))
    model = pin.Model()
    gdata = pin.GeometryData(gmodel)
    pin.updateGeometryPlacements(model, model.createData(), gmodel, gdata)
    pin.computeDistances(gmodel, gdata)
    view = _view_over(gdata.distanceResults)
    if view is None or not np.all(np.isfinite(view)) or len(set(view[:, 0].tolist())) != 3:
        return None
    return int(view.strides[0])


def _view_over(results: Any) -> np.ndarray | None:
    """The (P, _RESULT_FIELDS) view over a vector of coal results, checked against their attributes (None when
    the layout does not hold)."""
    P = len(results)
    if P == 0:
        return None
    try:
        addresses = [results[i].normal.__array_interface__["data"][0] for i in range(P)]
        stride = addresses[1] - addresses[0] if P > 1 else 8 * _RESULT_FIELDS
        if (
            stride % 8
            or stride < 8 * _RESULT_FIELDS
            or any(a != addresses[0] + i * stride for i, a in enumerate(addresses))
        ):
            return None
        memory = (ctypes.c_double * (stride // 8 * (P - 1) + _RESULT_FIELDS)).from_address(addresses[0] - 8)
        flat = np.frombuffer(memoryview(memory).cast("B"), dtype=np.float64)
        view = np.lib.stride_tricks.as_strided(flat, shape=(P, _RESULT_FIELDS), strides=(stride, 8))
    except (AttributeError, KeyError, TypeError, ValueError, IndexError):
        return None
    for i in range(P):
        r = results[i]
        expected = [r.min_distance, *r.normal.tolist(), *r.getNearestPoint1().tolist(), *r.getNearestPoint2().tolist()]
        if not np.array_equal(view[i], np.array(expected), equal_nan=True):  # NaN normals of coinciding shapes
            return None
    return view


def coal_distance_factory(
    bodies: Sequence[str] | None = None,
    activation_distance: float = ACTIVATION_DISTANCE,
    self_collision: bool = False,
    srdf: str | os.PathLike | None = None,
    self_exclude: Sequence[PairSpec] = (),
    contact_points: int = CONTACT_POINTS,
    self_include: Sequence[PairSpec] = (),
):
    """A ``Scenario.distance_model`` factory: scenario → CoalDistanceModel on its robot and obstacles.

    Args:
        bodies: link or geometry names paired with the obstacles (default: every geometry that moves).
        activation_distance: the DistanceSet's broadphase threshold [m].
        self_collision: add the robot's self pairs.
        srdf: an SRDF whose ``disable_collisions`` pairs are left out (None: none read).
        self_exclude: bodies or pairs left out of the self pairs.
        contact_points: support points held against a flat-faced obstacle.
        self_include: bodies or pairs checked even where the adjacency or the SRDF would leave them out.
    """
    bodies = None if bodies is None else tuple(bodies)
    self_exclude = tuple(p if isinstance(p, str) else cast("tuple[str, str]", tuple(p)) for p in self_exclude)
    self_include = tuple(p if isinstance(p, str) else cast("tuple[str, str]", tuple(p)) for p in self_include)

    def factory(scenario) -> CoalDistanceModel:
        return CoalDistanceModel(
            scenario.robot, scenario.obstacles, bodies, activation_distance, self_collision, srdf, self_exclude,
            contact_points=contact_points, self_include=self_include,
        )  # fmt: skip

    factory.settings = {  # type: ignore[attr-defined]
        "bodies": bodies,
        "activation_distance": activation_distance,
        "self_collision": self_collision,
        "srdf": None if srdf is None else str(srdf),
        "contact_points": contact_points,
        "self_include": self_include,
        "self_exclude": self_exclude,
    }
    return factory
