"""Self pairs: which pairs of a robot's collision bodies are checked, and why every other pair is left out.

A pair of bodies A, B (collision geometries of the links L_A, L_B) is left out, with its reason, when

- ``rigid``: no joint that moves lies on the link tree between L_A and L_B (one link, fixed joints, locked
  joints, or joints whose position limits are equal): their distance never changes. The reason names the
  locked or frozen joints;
- ``adjacent``: exactly one moving joint lies between them and every other joint on the way is a fixed joint of
  the URDF (a joint's parent and child links, with what is fixed to them): their geometries meet at that joint
  by design. A link joined through a *locked* joint is not adjacent to what it is not joined to: with Baxter's
  right arm locked, ``right_upper_shoulder`` hangs from the world through ``right_s0``, and stays paired with
  ``left_upper_shoulder`` (adjacency read from the robot's joints alone would call every body on the world
  adjacent to ``left_s0``'s link);
- ``srdf: REASON``: an SRDF's ``<disable_collisions>`` names the two links (REASON is its ``reason``
  attribute: Adjacent, Never, Default, User, ...);
- ``excluded``: ``exclude`` names the pair, or one of its bodies.

``include`` brings back pairs the adjacency or the SRDF left out (a rigid pair's distance never changes: it
stays out); ``exclude`` wins over ``include``. Names are link names, geometry names, or the bodies' names of
the pair listing (a link's name when it has one geometry); a pair is two names.

The link tree is read from the robot's URDF (the joints as the file has them, locked ones included), and
which joints move from the robot's model.
"""

from __future__ import annotations

import functools
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError, RobotLoadError, UnknownNameError

__all__ = ["LeftOutPair", "SelfPairs", "self_pairs", "srdf_disabled"]

#: the kinds of reason a pair is left out for (the first word of ``LeftOutPair.reason``)
REASONS = ("rigid", "adjacent", "srdf", "excluded")

#: a name of a body, or a pair of names
PairSpec = str | tuple[str, str] | list[str]


@dataclass(frozen=True)
class LeftOutPair:
    """A pair of collision bodies that is not checked.

    Attributes:
        a, b: the bodies' names (as in the pair listing).
        reason: why: "rigid (...)", "adjacent (joint J)", "srdf: REASON" or "excluded".
        geometries: the two geometry indices in the robot's collision model.
    """

    a: str
    b: str
    reason: str
    geometries: tuple[int, int]

    @property
    def kind(self) -> str:
        """The reason's kind (:data:`REASONS`)."""
        return self.reason.split(" ")[0].rstrip(":")


@dataclass(frozen=True)
class SelfPairs:
    """The self pairs of a robot: those checked, and those left out with their reasons (module doc).

    Attributes:
        checked: the checked pairs' geometry indices (i < j), in order.
        names: the checked pairs' body names.
        left_out: every other pair of collision bodies, with its reason.
    """

    checked: tuple[tuple[int, int], ...]
    names: tuple[tuple[str, str], ...]
    left_out: tuple[LeftOutPair, ...]

    def counts(self) -> dict[str, int]:
        """How many pairs are checked, and how many are left out for each kind of reason."""
        out = {"checked": len(self.checked)}
        for kind in REASONS:
            out[kind] = sum(p.kind == kind for p in self.left_out)
        return out

    def table(self) -> str:
        """A text listing: the checked pairs, then the pairs left out, each with its reason."""
        lines = [f"{len(self.checked)} self pairs checked:"]
        lines += [f"  {a} / {b}" for a, b in self.names]
        lines.append(f"{len(self.left_out)} left out:")
        lines += [f"  {p.a} / {p.b}: {p.reason}" for p in self.left_out]
        return "\n".join(lines)


def srdf_disabled(srdf: str | os.PathLike) -> dict[frozenset[str], str]:
    """The link pairs an SRDF's ``<disable_collisions>`` entries name, with their ``reason`` ('' without one).

    Args:
        srdf: the SRDF file.

    Raises:
        RobotLoadError: missing or unreadable file.
    """
    path = Path(srdf)
    if not path.is_file():
        raise RobotLoadError(f"SRDF file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise RobotLoadError(f"malformed SRDF {path}: {err}") from None
    return {
        frozenset((e.get("link1", ""), e.get("link2", ""))): e.get("reason", "")
        for e in root.iter("disable_collisions")
    }


def body_names(model: pin.Model, gmodel: pin.GeometryModel) -> list[str]:
    """Each geometry's body name: its link's name when the link has a single geometry, else the geometry's."""
    links = [model.frames[o.parentFrame].name for o in gmodel.geometryObjects]
    return [links[i] if links.count(links[i]) == 1 else o.name for i, o in enumerate(gmodel.geometryObjects)]


def self_pairs(
    robot,
    srdf: str | os.PathLike | None = None,
    include: Sequence[PairSpec] = (),
    exclude: Sequence[PairSpec] = (),
) -> SelfPairs:
    """Which pairs of ``robot``'s collision bodies are checked, and why the others are left out (module doc).

    Args:
        robot: a robot with collision geometry (:func:`qpik.collision.load_arm`).
        srdf: an SRDF whose ``<disable_collisions>`` pairs are left out (None: no SRDF is read).
        include: bodies or pairs to check even where the adjacency or the SRDF would leave them out.
        exclude: bodies or pairs to leave out.

    Raises:
        InputError: no collision geometry, a malformed pair.
        UnknownNameError: a name that names no body, link or geometry.
        RobotLoadError: an unreadable SRDF.
    """
    gmodel = robot.collision_model
    if gmodel is None:
        raise InputError(f"robot {robot.name!r} was loaded without collision geometry (use qpik.collision.load_arm)")
    model = robot.model
    objs = list(gmodel.geometryObjects)
    names = body_names(model, gmodel)
    links = [model.frames[o.parentFrame].name for o in objs]
    tree = _LinkTree(robot)
    disabled = srdf_disabled(srdf) if srdf is not None else {}
    included = _matcher(include, names, links, objs, "include")
    excluded = _matcher(exclude, names, links, objs, "exclude")
    checked, checked_names, left_out = [], [], []
    for i in range(len(objs)):
        for j in range(i + 1, len(objs)):
            reason = tree.reason(links[i], links[j])
            if reason is None or reason.startswith("adjacent"):
                srdf_reason = disabled.get(frozenset((links[i], links[j])))
                if reason is None and srdf_reason is not None:
                    reason = f"srdf: {srdf_reason or 'disabled'}"
                if reason is not None and included(i, j):
                    reason = None
            if reason is None and excluded(i, j):
                reason = "excluded"
            if reason is None:
                checked.append((i, j))
                checked_names.append((names[i], names[j]))
            else:
                left_out.append(LeftOutPair(names[i], names[j], reason, (i, j)))
    return SelfPairs(tuple(checked), tuple(checked_names), tuple(left_out))


def _matcher(specs: Sequence[PairSpec], names: list[str], links: list[str], objs: list, what: str):
    """A test (i, j) → whether ``specs`` (bodies or pairs of names) name the pair of geometries i, j."""
    known = sorted(set(names) | set(links) | {o.name for o in objs})

    def geometries(name: object) -> set[int]:
        if not isinstance(name, str):
            raise InputError(f"self-collision {what}: a body name must be a string, got {name!r}")
        hits = {k for k, o in enumerate(objs) if name in (names[k], links[k], o.name)}
        if not hits:
            raise UnknownNameError("collision body", name, known)
        return hits

    bodies: set[int] = set()
    pairs: list[tuple[set[int], set[int]]] = []
    for spec in specs:
        if isinstance(spec, str):
            bodies |= geometries(spec)
        elif isinstance(spec, (tuple, list)) and len(spec) == 2:
            pairs.append((geometries(spec[0]), geometries(spec[1])))
        else:
            raise InputError(f"self-collision {what}: expected body names or [body_a, body_b] pairs, got {spec!r}")

    def matches(i: int, j: int) -> bool:
        if i in bodies or j in bodies:
            return True
        return any((i in a and j in b) or (j in a and i in b) for a, b in pairs)

    return matches


class _LinkTree:
    """The robot's links as the URDF joins them, and which of those joints move (module doc)."""

    def __init__(self, robot):
        model = robot.model
        full = _urdf_model(str(robot.urdf)) if robot.urdf is not None else model
        frames = full.frames
        self._parent: dict[str, tuple[str, str] | None] = {}  # link → (joint joining it to its parent, parent link)
        for f in frames:
            if f.type != pin.FrameType.BODY:
                continue
            joint = frames[f.parentFrame]
            parent = frames[joint.parentFrame]
            root = joint.parentFrame == f.parentFrame or joint.name == "universe" or parent.type != pin.FrameType.BODY
            self._parent[f.name] = None if root else (joint.name, parent.name)
        moving = _moving_joints(model)
        self._reasons: dict[tuple[str, str], str | None] = {}
        self._kind: dict[str, str] = {}
        for f in frames:
            if f.type == pin.FrameType.FIXED_JOINT:
                self._kind[f.name] = "fixed"
            elif f.type == pin.FrameType.JOINT:
                if not model.existJointName(f.name):
                    self._kind[f.name] = "locked"
                else:
                    self._kind[f.name] = "moving" if moving[model.getJointId(f.name)] else "frozen"

    def _chain(self, link: str) -> list[tuple[str, str]]:
        """(joint above the link, the link) from ``link`` up to the root."""
        out, seen = [], set()
        current: str | None = link
        while current is not None and current not in seen:
            seen.add(current)
            up = self._parent.get(current)
            out.append(("" if up is None else up[0], current))
            current = None if up is None else up[1]
        return out

    def reason(self, a: str, b: str) -> str | None:
        """Why the links a and b are not checked by their structure ("rigid (...)", "adjacent (joint J)"), or None.

        The joints between them are those above each link on its way up to their lowest common ancestor."""
        key = (a, b)
        if key not in self._reasons:
            self._reasons[key] = self._reason(a, b)
        return self._reasons[key]

    def _reason(self, a: str, b: str) -> str | None:
        if a == b:
            return "rigid (one link)"
        up_a, up_b = self._chain(a), self._chain(b)
        above_b = {link for _, link in up_b}
        common = next((link for _, link in up_a if link in above_b), None)
        joints = []
        for chain in (up_a, up_b):
            for joint, link in chain:
                if link == common:
                    break
                if joint:
                    joints.append(joint)
        kinds = [self._kind.get(j, "fixed") for j in joints]
        moving = [j for j, k in zip(joints, kinds, strict=True) if k == "moving"]
        if not moving:
            still = [j for j, k in zip(joints, kinds, strict=True) if k in ("locked", "frozen")]
            return f"rigid ({'locked or frozen joints ' + ', '.join(still) if still else 'fixed joints'})"
        if len(moving) == 1 and all(k in ("moving", "fixed") for k in kinds):
            return f"adjacent (joint {moving[0]})"
        return None


@functools.lru_cache(maxsize=16)
def _urdf_model(urdf: str) -> pin.Model:
    """The URDF's full kinematic model (every joint, the locked ones included), parsed once per file."""
    return pin.buildModelFromUrdf(urdf)


def _moving_joints(model: pin.Model) -> list[bool]:
    """Per joint: it can move (some velocity, and not every position entry pinned by equal limits)."""
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    out = [False]
    for j in range(1, model.njoints):
        joint = model.joints[j]
        entries = slice(joint.idx_q, joint.idx_q + joint.nq)
        pinned = joint.nq == joint.nv and bool(np.all(hi[entries] - lo[entries] <= 1e-12))
        out.append(joint.nv > 0 and not pinned)
    return out
