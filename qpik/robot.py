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

import os
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from qpik.exceptions import FrameNotFound, InputError, RobotLoadError, UnknownNameError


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
    """

    model: pin.Model
    name: str
    urdf: Path | None = None
    package_dirs: tuple[str, ...] = ()
    collision_model: pin.GeometryModel | None = field(default=None, repr=False)

    @classmethod
    def from_urdf(
        cls,
        urdf: str | os.PathLike,
        package_dirs: Sequence[str | os.PathLike] = (),
        load_collision: bool = False,
        locked_joints: Sequence[str] = (),
        q_reference: np.ndarray | None = None,
    ) -> Robot:
        """Load a URDF.

        Args:
            urdf: path of the URDF file.
            package_dirs: folders where ``package://`` URIs are resolved.
            load_collision: also build the collision geometry model.
            locked_joints: joints to remove (fixed at ``q_reference``, default the neutral configuration).
            q_reference: configuration at which locked joints are fixed.

        Raises:
            RobotLoadError: missing or malformed file, or a model without movable joints.
        """
        path = Path(urdf)
        if not path.is_file():
            raise RobotLoadError(f"URDF file not found: {path}")
        dirs = tuple(str(Path(d)) for d in package_dirs)
        try:
            with captured_stderr() as parser_messages:
                model = pin.buildModelFromUrdf(str(path))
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
        return cls(model=model, name=model.name, urdf=path, package_dirs=dirs, collision_model=collision)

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
        """Index of frame ``name``; raises FrameNotFound listing the frames that exist."""
        index = self._frame_index.get(name) if isinstance(name, str) else None
        if index is None:
            raise FrameNotFound(str(name), self.frame_names)
        return index

    def joint_id(self, name: str) -> int:
        """Index of joint ``name``; raises UnknownNameError listing the joints that exist."""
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

    # ----------------------------------------------------------------- limits
    @property
    def q_min(self) -> np.ndarray:
        """Lower joint position limits (nq) [rad or m]."""
        return np.array(self.model.lowerPositionLimit)

    @property
    def q_max(self) -> np.ndarray:
        """Upper joint position limits (nq) [rad or m]."""
        return np.array(self.model.upperPositionLimit)

    @property
    def v_max(self) -> np.ndarray:
        """Joint velocity limits (nv) [rad/s or m/s]."""
        return np.array(self.model.velocityLimit)

    def check_configuration(self, q: Sequence[float] | np.ndarray, what: str = "q") -> np.ndarray:
        """A validated copy of ``q``: right size, finite values.

        Raises:
            InputError: wrong length or a NaN/infinite entry.
        """
        try:
            arr = np.array(q, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(f"{what} must be a list of {self.nq} numbers, got {q!r}") from None
        if arr.size != self.nq:
            raise InputError(f"{what} must have {self.nq} entries for robot {self.name!r}, got {arr.size}")
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{what} must be finite, got {arr.tolist()}")
        return arr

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
        """The point at ``offset`` [m] in ``frame``, as a point fixed in the frame's parent joint."""
        f = self.model.frames[self.frame_id(frame)]
        local = f.placement.act(np.asarray(offset, dtype=float))
        name = frame if not np.any(offset) else f"{frame}+{list(offset)}"
        return BodyPoint(name=name, joint=f.parentJoint, local=local)

    def segment(self, frame_a: str, frame_b: str, name: str | None = None) -> Segment:
        """The segment between the origins of two frames fixed to the same body.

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
        """Name of the link moved by joint ``joint`` (its first BODY frame), or the joint's name."""
        for f in self.model.frames:
            if f.type == pin.FrameType.BODY and f.parentJoint == joint:
                return f.name
        return self.model.names[joint]

    def chain_segments(self, end_effector: str) -> list[Segment]:
        """Segments joint→child joint along the chain to ``end_effector`` (the last ends there).

        Joints are taken from the root to the end-effector's parent joint; a segment of zero length
        (coincident joint origins, as in a spherical wrist) is left out.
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
