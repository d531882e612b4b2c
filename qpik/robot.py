"""Robot: an immutable description of an arm loaded from URDF into Pinocchio.

A :class:`Robot` holds the ``pin.Model`` (and, when asked for, the collision ``pin.GeometryModel``),
looks frames and joints up by name with helpful errors, and knows the joint limits. It never changes
after construction; everything that depends on a configuration lives in
:class:`qpik.state.KinematicState`.

Points on the robot are described as :class:`BodyPoint` (a point fixed in the frame of one joint) and
link segments as :class:`Segment` (two points fixed in the same joint frame), the primitives that the
analytic distance queries and the control points of GPM and EJM work on.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from qpik.exceptions import FrameNotFound, InputError, RobotLoadError, UnknownNameError
from qpik.validation import real_array


@contextmanager
def captured_stderr() -> Iterator[list[str]]:
    """Capture what C++ libraries (urdfdom) write to file descriptor 2; the lines land in the list."""
    lines: list[str] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(line.strip() for line in tmp.read().decode(errors="replace").splitlines() if line.strip())


def builtin_urdf(name: str) -> Path:
    """Path of a URDF shipped with qpik (``urdf/`` in the source tree, ``qpik/urdf`` once installed)."""
    try:
        path = Path(str(resources.files("qpik.urdf").joinpath(name)))
    except ModuleNotFoundError:  # pragma: no cover - running from a source tree without install
        path = Path(__file__).resolve().parent.parent / "urdf" / name
    if not path.is_file():
        raise RobotLoadError(f"no built-in URDF named {name!r} in {path.parent}")
    return path


#: the root joints a URDF can be loaded with (``Robot.from_urdf(root_joint=...)``) → Pinocchio's joint model
ROOT_JOINTS: dict[str, Callable[[], object]] = {
    "fixed": lambda: None,
    "planar": pin.JointModelPlanar,
    "floating": pin.JointModelFreeFlyer,
}

#: slack on joint limits and on the unit norm of (cos, sin) pairs and quaternions in a configuration
CONFIGURATION_TOLERANCE = 1e-6
#: most joints (fixed ones included) of a URDF that qpik loads; checked on the XML before Pinocchio allocates
MAX_JOINTS = 200


def _check_urdf_structure(path: Path, locked_joints: Sequence[str], mimic: str = "refuse") -> tuple[MimicJoint, ...]:
    """Refuse, before the model is built, a URDF with more than MAX_JOINTS joints or with a mimic joint; return
    the mimic joints that are loaded (``mimic="free"``).

    A movable ``<mimic>`` joint moves with the joint it mimics; Pinocchio's model drops that coupling, so the joint
    would move on its own. Such a URDF loads only when every movable mimic joint is locked (e.g. a gripper's
    finger), or with ``mimic="free"``, which loads it as a joint of its own for a
    :class:`qpik.constraints.JointCoupling` to tie (``JointCoupling.mimic(robot)``). A fixed joint with a
    ``<mimic>`` tag does not move and is accepted. An unparsable file is left to Pinocchio's parser, whose
    message is more precise.

    Raises:
        RobotLoadError: too many joints, or an unlocked mimic joint (named with the joint it mimics).
    """
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError, UnicodeDecodeError):
        return ()
    joints = [j for j in root.iter("joint") if j.get("name") is not None and j.get("type") is not None]
    if len(joints) > MAX_JOINTS:
        raise RobotLoadError(f"URDF {path} has {len(joints)} joints; qpik loads models of at most {MAX_JOINTS} joints")
    locked = set(locked_joints)
    out = []
    for joint in joints:
        tag = joint.find("mimic")
        if tag is None or joint.get("type") == "fixed" or joint.get("name") in locked:
            continue
        if mimic != "free":
            raise RobotLoadError(
                f"URDF {path}: joint {joint.get('name')!r} mimics {tag.get('joint')!r} (<mimic>), which qpik does "
                f"not model (the joint would move on its own); lock it (locked_joints), load it with mimic='free' "
                f"and tie it with qpik.constraints.JointCoupling.mimic(robot), or remove the <mimic> tag"
            )
        try:
            multiplier, offset = float(tag.get("multiplier", 1.0)), float(tag.get("offset", 0.0))
        except ValueError:
            raise RobotLoadError(f"URDF {path}: joint {joint.get('name')!r} has a <mimic> tag with a multiplier or "
                                 "offset that is not a number") from None  # fmt: skip
        out.append(MimicJoint(str(joint.get("name")), str(tag.get("joint")), multiplier, offset))
    return tuple(out)


@dataclass(frozen=True)
class MimicJoint:
    """A URDF ``<mimic>`` relation: q_joint = multiplier · q_leader + offset [rad or m]."""

    joint: str
    leader: str
    multiplier: float = 1.0
    offset: float = 0.0


def _unit_norms_hold(values: list[float], blocks: tuple[tuple[int, int], ...]) -> bool:
    """Every block values[start:stop] has norm 1 to CONFIGURATION_TOLERANCE (its square to twice that)."""
    return all(abs(sum(v * v for v in values[a:b]) - 1.0) <= 2 * CONFIGURATION_TOLERANCE for a, b in blocks)


def joint_kind(shortname: str) -> str:
    """A joint model's kind from Pinocchio's short name: "revolute", "continuous" (q holds cos θ, sin θ),
    "prismatic", "planar" (x, y, cos θ, sin θ), "free" (position and a unit quaternion), "spherical" (a unit
    quaternion), or the short name itself for the others."""
    name = shortname.removeprefix("JointModel")
    if "RUB" in name or "Unbounded" in name:
        return "continuous"
    for prefix, kind in (("Revolute", "revolute"), ("Prismatic", "prismatic"), ("FreeFlyer", "free"),
                         ("Planar", "planar"), ("Spherical", "spherical")):  # fmt: skip
        if name.startswith(prefix):
            return kind
    if len(name) == 2 and name[0] in "RP" and name[1] in "XYZ":
        return "revolute" if name[0] == "R" else "prismatic"
    return shortname


@dataclass(frozen=True)
class JointLimits:
    """One joint's place in q and v and its limits, as qpik applies them.

    Attributes:
        joint: the joint's name.
        kind: the joint's kind (:func:`joint_kind`: "revolute", "continuous", "prismatic", "planar",
            "free", "spherical", ...).
        q: its entries of q (nq of them).
        v: its entries of v and of Δq (nv of them).
        position: per q entry, (lower, upper) [rad or m] where a position limit is checked and applied, None
            where there is none (continuous joints, quaternions, a joint whose URDF gives no finite,
            non-empty limits).
        velocity: per v entry, the velocity limit [rad/s or m/s].
    """

    joint: str
    kind: str
    q: slice
    v: slice
    position: tuple[tuple[float, float] | None, ...]
    velocity: tuple[float, ...]


@dataclass(frozen=True)
class BodyPoint:
    """A point fixed in the frame of joint ``joint`` (Pinocchio joint index), at ``local`` [m]."""

    name: str
    joint: int
    local: np.ndarray


@dataclass(frozen=True)
class Segment:
    """A straight link segment a→b, both ends fixed in the frame of joint ``joint`` [m]."""

    name: str
    joint: int
    a: np.ndarray
    b: np.ndarray


@dataclass(frozen=True)
class Robot:
    """An arm: Pinocchio model, optional collision model, name lookup and limits.

    Attributes:
        model: the kinematic model (never modified after construction).
        name: the robot's name.
        urdf: the URDF file it was loaded from, if any.
        package_dirs: folders searched for ``package://`` URIs.
        collision_model: collision geometry (``None`` unless loaded).
        mimic_joints: the URDF's ``<mimic>`` relations of joints loaded on their own (``mimic="free"``).
    """

    model: pin.Model
    name: str
    urdf: Path | None = None
    package_dirs: tuple[str, ...] = ()
    collision_model: pin.GeometryModel | None = field(default=None, repr=False)
    mimic_joints: tuple[MimicJoint, ...] = ()

    @classmethod
    def from_urdf(
        cls,
        urdf: str | os.PathLike,
        package_dirs: Sequence[str | os.PathLike] = (),
        load_collision: bool = False,
        locked_joints: Sequence[str] = (),
        q_reference: np.ndarray | None = None,
        root_joint: str | None = None,
        mimic: str = "refuse",
    ) -> Robot:
        """Load a URDF.

        Args:
            urdf: path of the URDF file.
            package_dirs: folders where ``package://`` URIs are resolved.
            load_collision: also build the collision geometry model.
            locked_joints: joints to remove (fixed at ``q_reference``, default the neutral configuration).
            q_reference: configuration (of the model with its root joint) at which locked joints are fixed.
            root_joint: how the URDF's root link moves in the world (:data:`ROOT_JOINTS`): None or "fixed"
                (bolted down), "planar" (a mobile base: x, y [m] and the heading, q = (x, y, cos θ, sin θ),
                Δq = (v_x, v_y, ω_z) in the base's axes) or "floating" (a free flyer: q = (p, quaternion
                x y z w), Δq = (v, ω) in the base's axes). The joint is named ``root_joint``.
            mimic: "refuse" (default: a movable ``<mimic>`` joint that is not locked is refused) or "free" (it is
                loaded as a joint of its own, its relation kept in :attr:`mimic_joints`, for
                ``qpik.constraints.JointCoupling.mimic(robot)`` to tie with hard equality rows).

        Raises:
            RobotLoadError: missing or malformed file, a model without movable joints, more than
                MAX_JOINTS joints, or a mimic joint that is not locked (qpik does not model mimic joints).
            UnknownNameError: an unknown ``root_joint``.
        """
        path = Path(urdf)
        if not path.is_file():
            raise RobotLoadError(f"URDF file not found: {path}")
        if root_joint is not None and root_joint not in ROOT_JOINTS:
            raise UnknownNameError("root joint", str(root_joint), ROOT_JOINTS)
        root = ROOT_JOINTS[root_joint]() if root_joint is not None else None
        dirs = tuple(str(Path(d)) for d in package_dirs)
        if mimic not in ("refuse", "free"):
            raise UnknownNameError("mimic option", str(mimic), ("refuse", "free"))
        mimic_joints = _check_urdf_structure(path, locked_joints, mimic)
        try:
            with captured_stderr() as parser_messages:
                model = pin.buildModelFromUrdf(str(path)) if root is None else pin.buildModelFromUrdf(str(path), root)
        except (RuntimeError, ValueError) as err:
            details = [m.removeprefix("Error:").strip() for m in parser_messages] or str(err).strip().splitlines()
            raise RobotLoadError(f"malformed URDF {path}: {details[0] if details else type(err).__name__}") from None
        collision = None
        if load_collision:
            try:
                with captured_stderr() as parser_messages:
                    collision = pin.buildGeomFromUrdf(
                        model, str(path), pin.GeometryType.COLLISION, package_dirs=list(dirs)
                    )
            except (RuntimeError, ValueError) as err:
                details = [*parser_messages, *str(err).strip().splitlines()]
                raise RobotLoadError(f"cannot load collision geometry of {path}: {details[0]}") from None
        if locked_joints:
            ids = []
            for joint in locked_joints:
                if not model.existJointName(joint):
                    raise UnknownNameError("joint", joint, list(model.names)[1:])
                ids.append(model.getJointId(joint))
            q_ref = pin.neutral(model) if q_reference is None else np.asarray(q_reference, dtype=float)
            if collision is not None:
                model, collision = pin.buildReducedModel(model, collision, ids, q_ref)
            else:
                model = pin.buildReducedModel(model, ids, q_ref)
        if model.nv == 0:
            raise RobotLoadError(f"URDF {path} has no movable joint")
        return cls(model=model, name=model.name, urdf=path, package_dirs=dirs, collision_model=collision,
                   mimic_joints=mimic_joints)  # fmt: skip

    def __repr__(self) -> str:
        """A one-line summary (the Pinocchio model is not printed)."""
        collision = "" if self.collision_model is None else f", {self.collision_model.ngeoms} collision bodies"
        source = f", urdf={str(self.urdf)!r}" if self.urdf is not None else ""
        return f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}{collision}{source})"

    # ----------------------------------------------------------------- names
    @property
    def nq(self) -> int:
        """Dimension of the configuration vector."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Dimension of the tangent space (number of joint velocities, columns of a Jacobian)."""
        return self.model.nv

    @property
    def frame_names(self) -> list[str]:
        """All frame names, in model order."""
        return [f.name for f in self.model.frames]

    @property
    def joint_names(self) -> list[str]:
        """Names of the joints, the universe excluded."""
        return list(self.model.names)[1:]

    @cached_property
    def _frame_index(self) -> dict[str, int]:
        """Frame name → index; where a joint and a link share a name, the joint's frame wins
        (then operational frames, fixed joints, bodies, sensors)."""
        rank = {pin.FrameType.JOINT: 0, pin.FrameType.OP_FRAME: 1, pin.FrameType.FIXED_JOINT: 2,
                pin.FrameType.BODY: 3, pin.FrameType.SENSOR: 4}  # fmt: skip
        index: dict[str, int] = {}
        for i, f in enumerate(self.model.frames):
            known = index.get(f.name)
            if known is None or rank.get(f.type, 5) < rank.get(self.model.frames[known].type, 5):
                index[f.name] = i
        return index

    def frame_id(self, name: str) -> int:
        """Index of frame ``name``; raises FrameNotFound listing the frames that exist.

        Args:
            name: the frame's name (a joint, link or operational frame).
        """
        index = self._frame_index.get(name) if isinstance(name, str) else None
        if index is None:
            raise FrameNotFound(str(name), self.frame_names)
        return index

    def joint_id(self, name: str) -> int:
        """Index of joint ``name``; raises UnknownNameError listing the joints that exist.

        Args:
            name: the joint's name.
        """
        if not isinstance(name, str) or not self.model.existJointName(name):
            raise UnknownNameError("joint", str(name), self.joint_names)
        return self.model.getJointId(name)

    @cached_property
    def support_mask(self) -> np.ndarray:
        """(njoints, nv) array: 1 where velocity index v belongs to joint j or one of its ancestors.

        A point fixed to joint j moves only with the joints that support it, so its Jacobian is the
        world-frame joint Jacobian masked by row j of this array.
        """
        model = self.model
        mask = np.zeros((model.njoints, model.nv))
        for j in range(1, model.njoints):
            k = j
            while k > 0:
                start, width = model.joints[k].idx_v, model.joints[k].nv
                mask[j, start : start + width] = 1.0
                k = model.parents[k]
        return mask

    @cached_property
    def vector_joints(self) -> bool:
        """Every joint is a vector-space joint (nq = nv: revolute, prismatic), so that q₁ ⊖ q₀ = q₁ − q₀."""
        model = self.model
        return model.nq == model.nv and all(model.joints[j].nq == model.joints[j].nv for j in range(1, model.njoints))

    @cached_property
    def base_velocity_indices(self) -> np.ndarray:
        """The velocity coordinates of a floating or planar root joint (a mobile or floating base), empty for a
        robot bolted to the world: (v, ω) of a free flyer, (v_x, v_y, ω_z) of a planar root, in the base's axes."""
        model, out = self.model, list[int]()
        for j in range(1, model.njoints):
            kind = model.joints[j].shortname()
            if model.parents[j] == 0 and ("FreeFlyer" in kind or "Planar" in kind):
                start = model.joints[j].idx_v
                out.extend(range(start, start + model.joints[j].nv))
        indices = np.array(out, dtype=np.int64)
        indices.setflags(write=False)
        return indices

    # ----------------------------------------------------------------- limits
    @property
    def q_min(self) -> np.ndarray:
        """Lower joint position limits (nq) [rad or m], Pinocchio's vector as it is.

        Entry by entry of q, so where nq ≠ nv they are not angle limits: a continuous joint's (cos θ, sin θ)
        entries show Pinocchio's box around the unit circle (−1.01), a free-flyer's quaternion likewise;
        such joints have no position limit. :attr:`joint_limits` says, joint by joint, what the limits are.
        """
        return np.array(self.model.lowerPositionLimit)

    @property
    def q_max(self) -> np.ndarray:
        """Upper joint position limits (nq) [rad or m], entry by entry of q (see :attr:`q_min`)."""
        return np.array(self.model.upperPositionLimit)

    @cached_property
    def joint_limits(self) -> tuple[JointLimits, ...]:
        """What every joint's limits are, joint by joint (see :class:`JointLimits`)."""
        model, out = self.model, []
        checked = {index for _, index, _, _ in self._limited_entries}
        for j in range(1, model.njoints):
            joint, name = model.joints[j], model.names[j]
            q, v = slice(joint.idx_q, joint.idx_q + joint.nq), slice(joint.idx_v, joint.idx_v + joint.nv)
            position = tuple(
                (float(model.lowerPositionLimit[i]), float(model.upperPositionLimit[i])) if i in checked else None
                for i in range(q.start, q.stop)
            )
            out.append(
                JointLimits(
                    name, joint_kind(joint.shortname()), q, v, position, tuple(map(float, model.velocityLimit[v]))
                )
            )
        return tuple(out)

    @property
    def v_max(self) -> np.ndarray:
        """Joint velocity limits (nv) [rad/s or m/s]."""
        return np.array(self.model.velocityLimit)

    def check_configuration(
        self, q: Sequence[float] | np.ndarray, what: str = "q", within_limits: bool = True
    ) -> np.ndarray:
        """A validated copy of ``q``: right size, finite real values, a valid point of the configuration space
        and, with ``within_limits``, within the joint limits.

        Limits are checked on the vector-space joints (revolute with limits, prismatic: nq = nv = 1) whose
        limits are finite and not empty (lower < upper), with a slack of CONFIGURATION_TOLERANCE. A
        continuous joint takes a (cos θ, sin θ) pair and a spherical or free joint a quaternion: they must
        be unit to CONFIGURATION_TOLERANCE (a (0, 0) pair, a zero quaternion are refused; nothing is
        normalised). The check runs over precomputed bounds (about 1 µs on a 7-joint arm); the message is
        worked out only when it fails.

        Args:
            q: the configuration (nq) [rad or m].
            what: what q is, for the message ('q0 of scene ...').
            within_limits: also check the joint limits (False: the size, values and unit blocks only).

        Raises:
            InputError: not real numbers, wrong length, a NaN/infinite entry, an entry beyond its joint's
                limits (naming the joint and its limits), or a non-unit (cos, sin) pair or quaternion.
        """
        nq, bounds, blocks = self._configuration_checks
        if q.__class__ is np.ndarray and q.dtype == np.float64 and q.shape == (nq,):
            arr = q.copy()  # the control loop's own array: one copy, no conversion
        else:
            arr = real_array(q, what, f"a list of {nq} numbers").reshape(-1)
            if arr.size != nq:
                raise InputError(f"{what} must have {nq} entries for robot {self.name!r}, got {arr.size}")
        # on Python floats: one numpy reduction costs about 1 µs, this whole check on a 7-joint arm as much
        values = arr.tolist()
        if (
            math.isfinite(sum(values))  # any NaN or inf makes the sum NaN or inf
            and (not within_limits or all(lower <= values[i] <= upper for i, lower, upper in bounds))
            and (not blocks or _unit_norms_hold(values, blocks))
        ):
            return arr
        self._explain_configuration(arr, what, within_limits)
        return arr  # entries so large that their sum overflows, yet finite and within every check

    def _explain_configuration(self, arr: np.ndarray, what: str, within_limits: bool) -> None:
        """Raise the InputError that names the first entry of ``arr`` that fails a check (none: return)."""
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{what} must be finite, got {arr.tolist()}")
        for name, index, lower, upper in self._limited_entries if within_limits else ():
            if not lower - CONFIGURATION_TOLERANCE <= arr[index] <= upper + CONFIGURATION_TOLERANCE:
                raise InputError(
                    f"{what}: joint {name!r} is at {arr[index]:.6g}, outside its limits "
                    f"[{lower:.6g}, {upper:.6g}] (entry {index} of q)"
                )
        for name, start, width, kind in self._unit_blocks:
            block = arr[start : start + width]
            norm = float(np.linalg.norm(block))
            if abs(norm - 1.0) > CONFIGURATION_TOLERANCE:
                shape = (
                    "continuous joints take a (cos θ, sin θ) pair of norm 1"
                    if kind == "continuous"
                    else "it takes a unit quaternion"
                )
                raise InputError(
                    f"{what}: joint {name!r} has {block.tolist()} at entries {start}..{start + width - 1} of q "
                    f"(norm {norm:.6g}); {shape}"
                )

    @cached_property
    def _configuration_checks(self) -> tuple[int, tuple[tuple[int, float, float], ...], tuple[tuple[int, int], ...]]:
        """(nq, bounds, unit blocks): (q index, lower, upper) with CONFIGURATION_TOLERANCE of every entry whose
        limits are checked, and (start, stop) in q of every block that must have unit norm."""
        tol = CONFIGURATION_TOLERANCE
        bounds = tuple((index, lo - tol, hi + tol) for _, index, lo, hi in self._limited_entries)
        return self.model.nq, bounds, tuple((start, start + width) for _, start, width, _ in self._unit_blocks)

    @cached_property
    def _limited_entries(self) -> tuple[tuple[str, int, float, float], ...]:
        """(joint, q index, lower, upper) of the vector-space joints with finite, non-empty limits."""
        model, out = self.model, []
        lo, hi = model.lowerPositionLimit, model.upperPositionLimit
        for j in range(1, model.njoints):
            joint = model.joints[j]
            if joint.nq == joint.nv:
                for i in range(joint.idx_q, joint.idx_q + joint.nq):
                    if np.isfinite(lo[i]) and np.isfinite(hi[i]) and lo[i] < hi[i]:
                        out.append((model.names[j], i, float(lo[i]), float(hi[i])))
        return tuple(out)

    @cached_property
    def _unit_blocks(self) -> tuple[tuple[str, int, int, str], ...]:
        """(joint, first q index, width, kind) of the entries that must have unit norm: a continuous joint's
        (cos, sin) pair, a spherical joint's quaternion, a free joint's quaternion (after its position)."""
        model, out = self.model, []
        for j in range(1, model.njoints):
            joint = model.joints[j]
            if joint.nq == joint.nv:
                continue
            kind = joint.shortname()
            if "RUB" in kind or "Unbounded" in kind:  # RUBX/Y/Z, RevoluteUnboundedUnaligned: (cos, sin)
                out.append((model.names[j], joint.idx_q, 2, "continuous"))
            elif "Spherical" in kind and joint.nq == 4:
                out.append((model.names[j], joint.idx_q, 4, "spherical"))
            elif "FreeFlyer" in kind:
                out.append((model.names[j], joint.idx_q + 3, 4, "free"))
            elif "Planar" in kind:
                out.append((model.names[j], joint.idx_q + 2, 2, "continuous"))
        return tuple(out)

    # ----------------------------------------------------------------- points on the robot
    def _anchors(self, frame: str) -> dict[int, pin.SE3]:
        """Joints in whose frame the origin of ``frame`` is fixed, with its placement there."""
        f = self.model.frames[self.frame_id(frame)]
        anchors = {f.parentJoint: f.placement}
        if f.type == pin.FrameType.JOINT:
            joint = f.parentJoint
            anchors = {
                joint: pin.SE3.Identity(),
                self.model.parents[joint]: self.model.jointPlacements[joint],
            }
        return anchors

    def body_point(self, frame: str, offset: Sequence[float] = (0.0, 0.0, 0.0)) -> BodyPoint:
        """The point at ``offset`` [m] in ``frame``, as a point fixed in the frame's parent joint.

        Args:
            frame: the frame's name.
            offset: the point in the frame's axes (3,) [m].
        """
        f = self.model.frames[self.frame_id(frame)]
        local = f.placement.act(np.asarray(offset, dtype=float))
        name = frame if not np.any(offset) else f"{frame}+{list(offset)}"
        return BodyPoint(name=name, joint=f.parentJoint, local=local)

    def segment(self, frame_a: str, frame_b: str, name: str | None = None) -> Segment:
        """The segment between the origins of two frames fixed to the same body.

        Args:
            frame_a: the frame at one end.
            frame_b: the frame at the other end (on the same body).
            name: the segment's name; default 'FRAME_A-FRAME_B'.

        Raises:
            InputError: the two origins do not move together (no common joint frame).
        """
        anchors_a, anchors_b = self._anchors(frame_a), self._anchors(frame_b)
        common = [j for j in anchors_a if j in anchors_b and j > 0]
        if not common:
            raise InputError(
                f"frames {frame_a!r} and {frame_b!r} are not fixed to one link, so they cannot bound a segment"
            )
        joint = max(common)
        return Segment(
            name=name or f"{frame_a}-{frame_b}",
            joint=joint,
            a=np.array(anchors_a[joint].translation),
            b=np.array(anchors_b[joint].translation),
        )

    def body_name(self, joint: int) -> str:
        """Name of the link moved by joint ``joint`` (its first BODY frame), or the joint's name.

        Args:
            joint: the joint's index.
        """
        for f in self.model.frames:
            if f.type == pin.FrameType.BODY and f.parentJoint == joint:
                return f.name
        return self.model.names[joint]

    def chain_segments(self, end_effector: str) -> list[Segment]:
        """Segments joint→child joint along the chain to ``end_effector`` (the last ends there).

        Joints are taken from the root to the end-effector's parent joint; a segment of zero length
        (coincident joint origins, as in a spherical wrist) is left out.

        Args:
            end_effector: the frame the chain ends at.
        """
        fid = self.frame_id(end_effector)
        joint = self.model.frames[fid].parentJoint
        chain = []
        while joint > 0:
            chain.append(joint)
            joint = self.model.parents[joint]
        chain.reverse()
        segments = []
        for k, j in enumerate(chain):
            start = self.model.names[j]
            end = self.model.names[chain[k + 1]] if k + 1 < len(chain) else end_effector
            seg = self.segment(start, end, name=self.body_name(j))
            if np.linalg.norm(seg.b - seg.a) > 1e-9:
                segments.append(seg)
        return segments
