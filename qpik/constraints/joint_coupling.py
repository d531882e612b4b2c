"""JointCoupling: joints that move together, Σ_j r_j q_j = offset, as hard equality rows (a gripper's mimic
joints, a differential, a parallel linkage's coupled axes).

One row per relation; each relation is a :class:`qpik.constraints.LinearEquality` on one-coordinate joints
(revolute, prismatic or continuous: q_j is the joint's angle or position, measured from the neutral
configuration). :meth:`JointCoupling.mimic` builds the relations of a URDF's ``<mimic>`` tags,
q_follower = multiplier · q_leader + offset, for a robot loaded with ``mimic="free"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from qpik.constraints.linear_equality import LinearEquality
from qpik.exceptions import InputError

if TYPE_CHECKING:
    from qpik.robot import Robot


class JointCoupling(LinearEquality):
    """Σ_j r_j q_j = offset for each relation (module doc); rows ``NAME[i]`` [rad or m].

    Args:
        robot: the robot.
        joints: the joints of one relation, or a list of relations (each a list of joint names).
        ratios: r_j of each joint (one list per relation), e.g. [1, −1] for q_a = q_b.
        offset: the right-hand side of each relation (one number, or one per relation) [rad or m].
        gain: fraction of a defect removed per sample, 0 < gain ≤ 1.
        name: prefix of the row names.

    Raises:
        UnknownNameError: a joint that the robot does not have.
        InputError: a joint with more than one coordinate, ratios that do not match the joints, or a relation
            that names a joint twice or has no non-zero ratio.
    """

    def __init__(
        self,
        robot: Robot,
        joints: Sequence[str] | Sequence[Sequence[str]],
        ratios: Sequence[float] | Sequence[Sequence[float]],
        offset: float | Sequence[float] = 0.0,
        gain: float = 1.0,
        name: str = "coupling",
    ):
        relations = _nested(joints, str)
        weights = _nested(ratios, (int, float, np.number))
        if not relations or len(weights) != len(relations):
            raise InputError(f"{name}: give one list of ratios per relation ({len(relations)}), got {len(weights)}")
        A = np.zeros((len(relations), robot.nv))
        for i, (names, r) in enumerate(zip(relations, weights, strict=True)):
            if len(names) != len(r) or len(set(names)) != len(names):
                raise InputError(f"{name}: relation {i} needs one ratio per distinct joint, got {names} and {r}")
            for joint, ratio in zip(names, r, strict=True):
                jm = robot.model.joints[robot.joint_id(joint)]
                if jm.nv != 1:
                    raise InputError(f"{name}: joint {joint!r} has {jm.nv} velocity coordinates; a coupling takes "
                                     "joints of one (revolute, prismatic, continuous)")  # fmt: skip
                A[i, jm.idx_v] = float(ratio)
            if not A[i].any():
                raise InputError(f"{name}: relation {i} has no non-zero ratio")
        b = np.broadcast_to(np.asarray(offset, dtype=float), (len(relations),)) if np.ndim(offset) == 0 else offset
        super().__init__(robot, A, np.asarray(b, dtype=float), gain=gain, name=name)
        #: the relations, as (joints, ratios)
        self.relations = tuple((tuple(n), tuple(float(x) for x in r)) for n, r in zip(relations, weights, strict=True))

    @classmethod
    def mimic(cls, robot: Robot, gain: float = 1.0, name: str = "mimic") -> JointCoupling:
        """The URDF's ``<mimic>`` relations of ``robot`` (loaded with ``mimic="free"``), one row per mimic joint:
        q_joint − multiplier · q_leader = offset.

        Args:
            robot: the robot, loaded with ``mimic="free"``.
            gain: fraction of a defect removed per sample, 0 < gain ≤ 1.
            name: prefix of the row names.

        Raises:
            InputError: the robot has no mimic joint loaded on its own.
        """
        relations = [m for m in robot.mimic_joints if robot.model.existJointName(m.joint)]
        if not relations:
            raise InputError(
                f"robot {robot.name!r} has no mimic joint of its own: load it with mimic='free' "
                "(Robot.from_urdf or load_arm) to couple its <mimic> joints"
            )
        return cls(
            robot,
            [[m.joint, m.leader] for m in relations],
            [[1.0, -m.multiplier] for m in relations],
            [m.offset for m in relations],
            gain=gain,
            name=name,
        )


def _nested(values: Sequence, leaf: type | tuple[type, ...]) -> list[list[Any]]:
    """``values`` as a list of relations: one relation (a flat list of leaves) or a list of them."""
    items = list(values)
    if items and isinstance(items[0], leaf):
        return [items]
    return [list(v) for v in items]
