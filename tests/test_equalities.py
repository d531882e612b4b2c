"""Hard equality rows at any level: LinearEquality, JointCoupling (a gripper's mimic joints), TaskEquality.

The rows are equalities of the QP (not heavy weights): they hold to the solver's precision while tasks pull
against them, in one weighted level, at every level of a cascade and with every backend; they are relaxed, and
named, only when they cannot hold with the other hard rows."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from cascade_oracle import cascade as oracle
from models import random_configuration, tiago

from qpik import KinematicState, Level, Problem, Robot
from qpik.constraints import (
    Equality,
    JointCoupling,
    JointPositionLimits,
    LinearEquality,
    TaskEquality,
    VelocityLimits,
)
from qpik.exceptions import InputError, RobotLoadError, UnknownNameError
from qpik.scenarios.arms import PANDA_Q0, example_robot_data_dir
from qpik.tasks import FrameTask, PostureTask

PANDA_URDF = example_robot_data_dir() / "panda_description/urdf/panda.urdf"
DT = 0.01


@pytest.fixture(scope="module")
def gripper():
    """The Panda with its finger joints loaded on their own (finger 2 mimics finger 1)."""
    return Robot.from_urdf(PANDA_URDF, mimic="free")


def _q0(finger1: float = 0.02, finger2: float = 0.02) -> np.ndarray:
    return np.r_[PANDA_Q0, finger1, finger2]


def _pulling(robot):
    """A posture that pulls the fingers apart (finger 1 to 4 cm, finger 2 to 1 cm)."""
    q_ref = _q0(0.04, 0.01)
    return PostureTask(robot, q_ref, weight=1.0)


LAYOUTS = {
    "one level": lambda c, tasks, hard: [Level(tasks=tasks, constraints=[c, *hard])],
    "cascade level 1": lambda c, tasks, hard: [Level(constraints=[c, *hard]), Level(tasks=tasks)],
    "cascade level 2 beside tasks": lambda c, t, hard: [Level(constraints=hard), Level(tasks=t, constraints=[c])],
    "cascade level 3": lambda c, tasks, hard: [
        Level(constraints=hard), Level(tasks=tasks[:1]), Level(tasks=tasks[1:], constraints=[c])
    ],
}  # fmt: skip


def test_a_mimic_joint_loads_free_and_couples(gripper):
    assert [(m.joint, m.leader, m.multiplier) for m in gripper.mimic_joints] == [
        ("panda_finger_joint2", "panda_finger_joint1", 1.0)
    ]
    with pytest.raises(RobotLoadError, match="mimic='free'"):
        Robot.from_urdf(PANDA_URDF)
    coupling = JointCoupling.mimic(gripper)
    assert coupling.names == ("mimic[0]",)
    state = KinematicState(gripper, _q0(0.03, 0.01))
    value = coupling.evaluate(state, DT)
    assert isinstance(value, Equality)
    np.testing.assert_array_equal(value.A[0, 7:], [-1.0, 1.0])  # q2 − q1 = 0
    np.testing.assert_allclose(value.b, [0.02])  # the defect removed in one sample (gain 1)
    with pytest.raises(InputError, match="mimic='free'"):
        JointCoupling.mimic(Robot.from_urdf(PANDA_URDF, locked_joints=["panda_finger_joint2"]))


@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_coupling_holds_exactly_at_any_level_while_tasks_pull_against_it(gripper, layout):
    """300 steps with a posture pulling the fingers apart and the hand chasing random targets: the fingers stay
    coupled to 1e-10 m (the posture alone parts them by 3 cm)."""
    rng = np.random.default_rng(5)
    hand = FrameTask(gripper, "panda_hand", rows="position")
    posture = _pulling(gripper)
    coupling = JointCoupling.mimic(gripper)
    limits = [JointPositionLimits(gripper), VelocityLimits(gripper)]
    problem = Problem(gripper, LAYOUTS[layout](coupling, [hand, posture], limits))
    state = KinematicState(gripper, _q0())
    p0 = state.frame_position(gripper.frame_id("panda_hand"))
    moved = 0.0
    for k in range(300):
        if k % 30 == 0:
            hand.set_target(position=p0 + rng.uniform(-0.15, 0.15, 3))
        result = problem.solve(state, DT)
        assert result.status == "ok", result.message
        state.update(pin.integrate(gripper.model, state.q, result.dq))
        assert abs(state.q[8] - state.q[7]) < 1e-10
        moved = max(moved, abs(state.q[7] - 0.02))
    assert moved > 0.004  # the fingers moved (together, towards the coupled optimum 2.5 cm)


def test_without_the_coupling_the_posture_parts_the_fingers(gripper):
    """The same loop without the coupling: the check above could fail."""
    posture = _pulling(gripper)
    problem = Problem(gripper, [Level(tasks=[posture], constraints=[VelocityLimits(gripper)])])
    state = KinematicState(gripper, _q0())
    for _ in range(50):
        state.update(pin.integrate(gripper.model, state.q, problem.solve(state, DT).dq))
    assert abs(state.q[8] - state.q[7]) > 0.029


@pytest.mark.parametrize("solver", ["daqp", "proxqp", "osqp", "quadprog", "clarabel", "qpsolvers:daqp"])
def test_every_backend_carries_equality_rows(gripper, solver):
    """One level and a cascade, every backend: the coupling holds and Δq agrees with daqp's."""
    state = KinematicState(gripper, _q0(0.021, 0.02))  # a defect of 1 mm: the rows have b ≠ 0
    for levels in (1, 2):
        steps = {}
        for name in ("daqp", solver):
            coupling, posture = JointCoupling.mimic(gripper), _pulling(gripper)
            hand = FrameTask(gripper, "panda_hand", rows="position")
            hand.set_target(position=[0.35, 0.1, 0.5])
            build = LAYOUTS["one level" if levels == 1 else "cascade level 2 beside tasks"]
            problem = Problem(gripper, build(coupling, [hand, posture], [VelocityLimits(gripper)]), solver=name)
            result = problem.solve(state, DT)
            assert result.status == "ok", (name, result.message)
            steps[name] = result.dq
            assert abs((state.q[8] + result.dq[8]) - (state.q[7] + result.dq[7])) < 1e-6
        np.testing.assert_allclose(steps[solver], steps["daqp"], atol=1e-4 if "osqp" in solver else 1e-6)


def test_the_cascade_with_equalities_equals_the_plain_cascade(gripper):
    """Level by level against the oracle (every level stacked anew, solved by a fresh qpsolvers call): Δq and
    residuals agree along a run."""
    rng = np.random.default_rng(2)
    hand = FrameTask(gripper, "panda_hand", rows="position")
    posture = _pulling(gripper)
    coupling = JointCoupling.mimic(gripper)
    limits = [JointPositionLimits(gripper), VelocityLimits(gripper)]
    for layout in ("cascade level 1", "cascade level 2 beside tasks", "cascade level 3"):
        problem = Problem(gripper, LAYOUTS[layout](coupling, [hand, posture], limits), priority_tolerance=None)
        state = KinematicState(gripper, _q0(0.021, 0.02))
        p0 = state.frame_position(gripper.frame_id("panda_hand"))
        for k in range(40):
            if k % 10 == 0:
                hand.set_target(position=p0 + rng.uniform(-0.1, 0.1, 3))
            result = problem.solve(state, DT)
            expected, residuals = oracle(problem, state, DT)
            np.testing.assert_allclose(result.dq, expected, atol=1e-8, err_msg=layout)
            np.testing.assert_allclose(result.residuals, residuals, atol=1e-8)
            state.update(pin.integrate(gripper.model, state.q, result.dq))


def test_equalities_that_cannot_hold_are_relaxed_and_named(gripper):
    """A 2 cm defect under a velocity limit of 2e-5 m per sample: one level relaxes the coupling (the velocity
    box is never softened) and names it; a cascade meets it in the least-squares sense under the levels above."""
    state = KinematicState(gripper, _q0(0.02, 0.0))
    slow = VelocityLimits(gripper, scale=0.01)
    coupling, posture = JointCoupling.mimic(gripper), _pulling(gripper)
    result = Problem(gripper, [Level(tasks=[posture], constraints=[coupling, slow])]).solve(state, DT)
    assert result.status == "relaxed" and result.conflicts == ("mimic[0]",)
    np.testing.assert_allclose(result.dq[7:], [-2e-5, 2e-5], atol=1e-12)  # as far as the box allows
    coupling, posture, slow = JointCoupling.mimic(gripper), _pulling(gripper), VelocityLimits(gripper, scale=0.01)
    result = Problem(gripper, [Level(constraints=[slow]), Level(tasks=[posture], constraints=[coupling])]).solve(
        state, DT
    )
    assert result.status == "ok"
    np.testing.assert_allclose(result.dq[7:], [-2e-5, 2e-5], atol=1e-12)
    assert result.residuals[1] > 0.019  # the coupling's remaining defect is counted at its level


def test_inspect_shows_the_equality_rows(gripper):
    state = KinematicState(gripper, _q0(0.03, 0.01))
    coupling, posture = JointCoupling.mimic(gripper), _pulling(gripper)
    one = Problem(gripper, [Level(tasks=[posture], constraints=[coupling, VelocityLimits(gripper)])])
    qp = one.inspect(state, DT)
    assert qp.row_names == ("mimic[0]",) and qp.lower[0] == qp.upper[0] == pytest.approx(0.02)
    coupling, posture = JointCoupling.mimic(gripper), _pulling(gripper)
    two = Problem(gripper, [Level(constraints=[coupling]), Level(tasks=[posture])])
    assert two.inspect(state, DT, level=1).row_names == ("frozen:mimic[0]",)
    assert two.inspect(state, DT, level=0).row_names == ("mimic[0]",)


def test_a_linear_equality_on_a_robot_with_a_planar_base_matches_finite_differences():
    """A (q ⊖ q_ref) = b on TIAGo (planar root, continuous wheels): the rows' A J⊖ is the derivative of the
    defect along Δq, and a step meets the relation to second order."""
    robot = tiago()
    rng = np.random.default_rng(4)
    A = rng.normal(size=(3, robot.nv))
    q_ref = random_configuration(robot, rng)
    relation = LinearEquality(robot, A, b=[0.01, -0.02, 0.03], q_ref=q_ref)
    q = pin.integrate(robot.model, q_ref, rng.uniform(-0.05, 0.05, robot.nv))  # a small defect, besides b
    state = KinematicState(robot, q)
    value = relation.evaluate(state, DT)
    eps = 1e-6
    for i in range(robot.nv):
        dq = np.zeros(robot.nv)
        dq[i] = eps
        plus = relation.defect(KinematicState(robot, pin.integrate(robot.model, q, dq)))
        minus = relation.defect(KinematicState(robot, pin.integrate(robot.model, q, -dq)))
        np.testing.assert_allclose((plus - minus) / (2 * eps), value.A[:, i], atol=1e-6)
    np.testing.assert_allclose(value.b, -relation.defect(state))
    dq = np.linalg.lstsq(value.A, value.b, rcond=None)[0]
    after = relation.defect(KinematicState(robot, pin.integrate(robot.model, q, dq)))
    assert np.abs(after).max() < 1e-2 * np.abs(relation.defect(state)).max()


def test_a_task_held_exactly_as_an_equality(gripper):
    """TaskEquality: the hand's position held as hard rows while a posture pulls every joint: the hand stays
    (to second order per sample), where the same task as a weighted objective drifts."""
    state = KinematicState(gripper, _q0())
    drift = {}
    for hard in (True, False):
        hand = FrameTask(gripper, "panda_hand", rows="position")
        hand.set_target_from_state(state)
        posture = PostureTask(gripper, np.r_[0.5, 0.0, 0.5, -2.0, 0.5, 2.0, 0.0, 0.02, 0.02], weight=10.0)
        level = (
            Level(tasks=[posture], constraints=[TaskEquality(hand), VelocityLimits(gripper)])
            if hard
            else Level(tasks=[hand, posture], constraints=[VelocityLimits(gripper)])
        )
        problem, s = Problem(gripper, [level]), KinematicState(gripper, state.q)
        for _ in range(100):
            s.update(pin.integrate(gripper.model, s.q, problem.solve(s, DT).dq))
        drift[hard] = float(np.linalg.norm(hand.error(s)))
    assert drift[True] < 1e-5 and drift[False] > 1e-3, drift


def test_equalities_are_checked(gripper):
    with pytest.raises(InputError, match=r"A must have shape \(m, 9\)"):
        LinearEquality(gripper, np.ones((1, 3)))
    with pytest.raises(InputError, match="b must have 2 entries"):
        LinearEquality(gripper, np.ones((2, 9)), b=[1.0])
    with pytest.raises(InputError, match="finite"):
        LinearEquality(gripper, np.full((1, 9), np.nan))
    with pytest.raises(InputError, match=r"gain must be in \(0, 1\]"):
        LinearEquality(gripper, np.ones((1, 9)), gain=0.0)
    with pytest.raises(UnknownNameError, match="unknown joint 'finger'"):
        JointCoupling(gripper, ["finger", "panda_finger_joint1"], [1.0, -1.0])
    with pytest.raises(InputError, match="one ratio per distinct joint"):
        JointCoupling(gripper, ["panda_finger_joint1", "panda_finger_joint1"], [1.0, -1.0])
    with pytest.raises(InputError, match="3 velocity coordinates"):
        JointCoupling(tiago(), ["root_joint", "arm_1_joint"], [1.0, -1.0])
    with pytest.raises(InputError, match="needs a task"):
        TaskEquality(object())  # type: ignore[arg-type]
    bad = JointCoupling(gripper, [["panda_joint1", "panda_joint2"]], [[1.0, -1.0]])
    bad.names = ("a", "b")  # two names for one row
    with pytest.raises(InputError, match="one name per row"):
        Problem(gripper, [Level(constraints=[bad])]).solve(KinematicState(gripper, _q0()), DT)


def test_an_equality_beside_a_task_with_its_own_variables():
    """Over x = [Δq; progress] (a PathTask) the equality rows are padded: J3 = J4 holds along the path."""
    from qpik.paths import CirclePath
    from qpik.robot import builtin_urdf
    from qpik.tasks import PathTask

    arm = Robot.from_urdf(builtin_urdf("planar4.urdf"))
    path = CirclePath(center=(2 * np.sqrt(3), 2.0, 0.0), radius=2.0, samples=30, arc=np.pi / 6)
    for cascade in (False, True):
        follow = PathTask(arm, "M_E", path, rows="position2d")
        coupling = JointCoupling(arm, ["J3", "J4"], [1.0, -1.0], offset=np.radians(30.0))
        hard = [coupling, VelocityLimits(arm)]
        levels = (
            [Level(constraints=hard), Level(tasks=[follow])] if cascade else [Level(tasks=[follow], constraints=hard)]
        )
        problem = Problem(arm, levels)
        s = KinematicState(arm, np.radians([30.0, 30.0, 60.0, 30.0]))
        for _ in range(30):
            result = follow.step(problem, s, 0.01)
            follow.advance(result)
            s.update(pin.integrate(arm.model, s.q, result.dq))
            assert abs(s.q[2] - s.q[3] - np.radians(30.0)) < 1e-10
        assert np.linalg.norm(follow.frame_task.error(s)) < 0.05
