"""Kinematics of the paper's arm: THEORY §5 test vectors and finite-difference checks."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpik.exceptions import InputError
from qpik.robot import Robot, builtin_urdf
from qpik.state import KinematicState

P_EXPECTED = np.array([[0, 2], [1, 3.732051], [2.732051, 4.732051], [4.464102, 3.732051], [5.464102, 2]])
J_E_EXPECTED = np.array([[0, -1.732051, -2.732051, -1.732051], [-5.464102, -4.464102, -2.732051, -1]])


def test_forward_kinematics_matches_theory(paper, paper_state):
    names = ["J1", "J2", "J3", "J4", "M_E"]
    got = np.array([paper_state.frame_position(paper.robot.frame_id(n))[:2] for n in names])
    np.testing.assert_allclose(got, P_EXPECTED, atol=1e-6)


def test_tool_tip_is_straight_continuation_of_l4(paper, paper_state):
    m_e = paper_state.frame_position(paper.robot.frame_id("M_E"))
    m_r = paper_state.frame_position(paper.robot.frame_id("M_R"))
    j4 = paper_state.frame_position(paper.robot.frame_id("J4"))
    assert np.linalg.norm(m_r - m_e) == pytest.approx(1.0)
    np.testing.assert_allclose((m_r - m_e), (m_e - j4) / 2.0, atol=1e-12)


def test_end_effector_starts_on_the_path(paper, paper_state):
    start = paper.path.reference(0).position
    np.testing.assert_allclose(paper_state.frame_position(paper.robot.frame_id("M_E")), start, atol=1e-12)


def test_end_effector_jacobian_matches_theory(paper, paper_state):
    J = paper.task().jacobian(paper_state)
    np.testing.assert_allclose(J, J_E_EXPECTED, atol=1e-6)


def _fd_jacobian(f, q, eps=1e-6):
    cols = []
    for i in range(len(q)):
        dq = np.zeros(len(q))
        dq[i] = eps
        cols.append((f(q + dq) - f(q - dq)) / (2 * eps))
    return np.array(cols).T


@pytest.mark.parametrize("frame", ["J2", "J3", "J4", "M_E", "M_R"])
def test_point_jacobians_match_finite_differences(paper, rng, frame):
    robot = paper.robot
    fid = robot.frame_id(frame)
    state = KinematicState(robot)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, robot.nq)
        state.update(q)
        J = state.frame_position_jacobian(fid)

        def position(qq):
            state.update(qq)
            return state.frame_position(fid)

        np.testing.assert_allclose(J, _fd_jacobian(position, q), atol=1e-7)


def test_point_jacobian_of_an_offset_point(paper, rng):
    robot = paper.robot
    point = robot.body_point("J3", offset=(0.3, 1.1, 0.0))
    state = KinematicState(robot)
    q = rng.uniform(-np.pi, np.pi, robot.nq)
    state.update(q)
    J = state.point_jacobian(point.joint, state.point_position(point))

    def position(qq):
        state.update(qq)
        return state.point_position(point)

    np.testing.assert_allclose(J, _fd_jacobian(position, q), atol=1e-7)


def test_frame_jacobian_rotation_rows_match_finite_differences(paper, rng):
    robot = paper.robot
    fid = robot.frame_id("M_E")
    state = KinematicState(robot)
    q = rng.uniform(-np.pi, np.pi, robot.nq)
    state.update(q)
    J = state.frame_jacobian(fid)
    R0 = np.array(state.frame_placement(fid).rotation)

    def rotation_vector(qq):
        state.update(qq)
        return pin.log3(np.array(state.frame_placement(fid).rotation) @ R0.T)

    np.testing.assert_allclose(J[3:], _fd_jacobian(rotation_vector, q), atol=1e-6)


def test_angles_are_clockwise_positive(paper, paper_state):
    # a positive θ1 rotates the arm clockwise about the base: ω_z = −1 for every joint
    J = paper_state.frame_jacobian(paper.robot.frame_id("M_E"))
    np.testing.assert_allclose(J[5], -np.ones(4))


def test_chain_segments_are_the_four_links(paper):
    names = [s.name for s in paper.links]
    assert names == ["link1", "link2", "link3", "link4"]
    for s in paper.links:
        assert np.linalg.norm(s.b - s.a) == pytest.approx(2.0)


def test_textbook_urdf_puts_J1_at_origin():
    robot = Robot.from_urdf(builtin_urdf("planar4_textbook.urdf"))
    state = KinematicState(robot, np.radians([30, 30, 60, 30]))
    np.testing.assert_allclose(state.frame_position(robot.frame_id("J1")), 0.0, atol=1e-12)
    np.testing.assert_allclose(state.frame_position(robot.frame_id("M_E"))[:2], [0, 2 + 2 * np.sqrt(3)], atol=1e-9)


# --------------------------------------------------------------------------- the state checks its q
@pytest.fixture(scope="module")
def paper_robot():
    return Robot.from_urdf(builtin_urdf("planar4.urdf"))


@pytest.fixture(scope="module")
def continuous_arm(tmp_path_factory):
    """planar4 with J1 continuous: q = [cos θ1, sin θ1, θ2, θ3, θ4] (nq 5, nv 4)."""
    from helpers import continuous_urdf

    path = tmp_path_factory.mktemp("urdf") / "continuous.urdf"
    path.write_text(continuous_urdf())
    return Robot.from_urdf(path)


def _one_line(error: pytest.ExceptionInfo) -> str:
    text = str(error.value)
    assert "\n" not in text and "Traceback" not in text and ".hpp" not in text, text
    return text


@pytest.mark.parametrize(
    ("q", "says"),
    [
        ([0.1, 0.2, 0.3], "must have 4 entries for robot"),
        ([0.1, 0.2, 0.3, 0.4, 0.5], "must have 4 entries for robot"),
        ([0.1, float("nan"), 0.3, 0.4], "must be finite"),
        ([0.1, float("inf"), 0.3, 0.4], "must be finite"),
        (np.array([0.1, 0.2, 0.3, 0.4 + 1e-3j]), "must be a list of 4 numbers"),
        ([True, 0.2, 0.3, 0.4], "booleans are not numbers"),
        (["0.1", "0.2", "0.3", "0.4"], "must be a list of 4 numbers"),
        ("abcd", "must be a list of 4 numbers"),
    ],
)
def test_the_state_refuses_what_is_not_a_configuration(paper_robot, q, says):
    for make in (lambda: KinematicState(paper_robot, q), lambda: KinematicState(paper_robot).update(q)):
        with pytest.raises(InputError) as error:
            make()
        assert says in _one_line(error)


@pytest.mark.parametrize("pair", [(0.0, 0.0), (2.0, 0.0), (0.6, 0.6)])
def test_the_state_refuses_a_continuous_joint_pair_that_is_not_unit(continuous_arm, pair):
    q = [*pair, 0.3, 0.4, 0.5]
    with pytest.raises(InputError) as error:
        KinematicState(continuous_arm, q)
    text = _one_line(error)
    assert "joint 'J1'" in text and "(cos θ, sin θ) pair of norm 1" in text and "entries 0..1" in text
    state = KinematicState(continuous_arm, [np.cos(0.3), np.sin(0.3), 0.3, 0.4, 0.5])
    with pytest.raises(InputError, match="joint 'J1'"):
        state.update(q)
    np.testing.assert_allclose(state.q[:2], [np.cos(0.3), np.sin(0.3)])  # the refused q left the state as it was


def test_the_state_takes_what_a_loop_gives_it(paper_robot, continuous_arm):
    """Integers, lists, and a configuration past a joint limit (a measured state may be: the limit
    constraints bring it back) are accepted; so is pin.integrate's output on a continuous joint."""
    KinematicState(paper_robot, [0, 1, 1, 0])
    past = paper_robot.q_max + 0.5
    np.testing.assert_allclose(KinematicState(paper_robot, past).q, past)
    state = KinematicState(continuous_arm, [1.0, 0.0, 0.3, 0.4, 0.5])
    for _ in range(100):
        state.update(pin.integrate(continuous_arm.model, state.q, np.array([0.3, 0.0, 0.0, 0.0])))
    assert abs(np.hypot(*state.q[:2]) - 1.0) < 1e-12
    with pytest.raises(InputError, match="KinematicState takes a qpik Robot"):
        KinematicState(paper_robot.model, [0.1, 0.2, 0.3, 0.4])


def test_a_posture_target_is_checked_the_same_way(continuous_arm):
    from qpik.tasks import PostureTask

    task = PostureTask(continuous_arm)
    with pytest.raises(InputError) as error:
        task.set_target([0.0, 0.0, 0.3, 0.4, 0.5])
    assert "task 'posture': target: joint 'J1'" in _one_line(error)
    with pytest.raises(InputError, match="must be finite"):
        task.set_target([1.0, 0.0, 0.3, float("nan"), 0.5])


def test_joint_limits_say_what_the_limits_of_a_continuous_joint_are(continuous_arm, paper_robot):
    """q_min shows Pinocchio's ±1.01 box on (cos, sin); joint_limits says J1 has no position limit."""
    assert continuous_arm.q_min[:2].tolist() == [-1.01, -1.01]
    first, *rest = continuous_arm.joint_limits
    assert (first.joint, first.kind, first.q, first.v, first.position) == (
        "J1",
        "continuous",
        slice(0, 2),
        slice(0, 1),
        (None, None),
    )
    assert [limit.kind for limit in rest] == ["revolute"] * 3
    assert rest[0].position == ((continuous_arm.q_min[2], continuous_arm.q_max[2]),) and rest[0].v == slice(1, 2)
    assert [limit.velocity for limit in paper_robot.joint_limits] == [(v,) for v in paper_robot.v_max]
