"""Kinematics of the paper's arm: THEORY §5 test vectors and finite-difference checks."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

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
