"""Khatib's potential, the EJM objective and their derivatives (THEORY §5 vectors, finite differences)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpik.distances import DistanceModel
from qpik.exceptions import InputError
from qpik.geometry import Circle, Sphere
from qpik.planar import PlanarArm
from qpik.potentials import (
    PlanarChain,
    distance_curvature,
    inverse_distance,
    joint_kinematic_hessian,
    point_distance_hessian,
    point_jacobian_derivative,
    repulsive_field,
    repulsive_hessian,
    repulsive_potential,
    select_control_points,
)
from qpik.robot import Robot
from qpik.scenarios import load_scenario
from qpik.scenarios.arms import panda
from qpik.state import KinematicState

ARM3D_URDF = """<?xml version="1.0"?>
<robot name="arm5">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="2"/></joint>
  <link name="l1"/>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.1" rpy="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="2"/></joint>
  <link name="l2"/>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0 0" rpy="0 0.2 0.1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="2"/></joint>
  <link name="l3"/>
  <joint name="j4" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0.35 0 0"/><axis xyz="1 0 0"/><limit lower="-3" upper="3" effort="1" velocity="2"/></joint>
  <link name="l4"/>
  <joint name="j5" type="revolute"><parent link="l4"/><child link="l5"/>
    <origin xyz="0.1 0 0"/><axis xyz="0 0.6 0.8"/><limit lower="-3" upper="3" effort="1" velocity="2"/></joint>
  <link name="l5"/>
  <joint name="tip_fixed" type="fixed"><parent link="l5"/><child link="tip"/><origin xyz="0.2 0.05 0"/></joint>
  <link name="tip"/>
</robot>
"""


def arm5_scene(directory, samples: int, ball_offset_y: float):
    """A 5-joint spatial arm (ARM3D_URDF written into ``directory``) with a 3D position task along a small
    circle from its tip (m = 3, r = 2) and a 0.1 m sphere ``ball_offset_y`` beside its elbow."""
    from qpik.paths import CirclePath
    from qpik.scenarios.base import Scenario

    path = directory / "arm5.urdf"
    path.write_text(ARM3D_URDF)
    robot = Robot.from_urdf(path)
    q0 = np.array([0.2, 0.5, -0.6, 0.3, 0.1])
    state = KinematicState(robot, q0)
    tip = state.frame_position(robot.frame_id("tip"))
    elbow = state.data.oMi[3].translation
    return Scenario(
        name="arm5",
        description="test arm",
        robot=robot,
        q0=q0,
        end_effector="tip",
        task_type="position",
        path=CirclePath(center=tip - np.array([0.05, 0, 0]), radius=0.05, arc=1.0, samples=samples),
        obstacles=(Sphere("ball", center=elbow + np.array([0.0, ball_offset_y, 0.0]), radius=0.1),),
        links=tuple(robot.chain_segments("tip")),
        control_points=(robot.body_point("j3"), robot.body_point("j4")),
    )


@pytest.fixture(scope="module")
def arm3d(tmp_path_factory):
    path = tmp_path_factory.mktemp("arm") / "arm5.urdf"
    path.write_text(ARM3D_URDF)
    return Robot.from_urdf(path)


def _fd(f, q, h=1e-6):
    """Central differences of f at q: (..., n) with the last axis the derivative direction."""
    cols = []
    for k in range(len(q)):
        e = np.zeros(len(q))
        e[k] = h
        cols.append((np.asarray(f(q + e)) - np.asarray(f(q - e))) / (2 * h))
    return np.stack(cols, axis=-1)


# ----------------------------------------------------------------------------- THEORY §5 vectors
def test_theory_vectors_distances_and_objective(paper):
    state = KinematicState(paper.robot, paper.q0)
    dset = paper.control_point_distances().evaluate(state)
    np.testing.assert_allclose(dset.d, [1.828427, 1.0], atol=1e-6)
    np.testing.assert_allclose(dset.rows[0], [-3.346065, -1.931852, 0, 0], atol=1e-6)
    np.testing.assert_allclose(dset.rows[1], [-3, -3, -2, 0], atol=1e-6)
    obj = inverse_distance(dset.d, dset.rows)
    assert obj.g == pytest.approx(1.546918, abs=1e-6)
    np.testing.assert_allclose(obj.grad, [4.000873, 3.577854, 2, 0], atol=1e-6)


def test_theory_vectors_khatib(paper):
    state = KinematicState(paper.robot, paper.q0)
    dset = paper.control_point_distances().evaluate(state)
    field = repulsive_field(dset, eta=1.0, rho0=1.5)
    np.testing.assert_allclose(field.U, [0.0, 0.055556], atol=1e-6)
    np.testing.assert_allclose(field.z, [-1, -1, -0.666667, 0], atol=1e-6)


def test_potential_is_zero_beyond_influence_and_checks_input():
    np.testing.assert_allclose(repulsive_potential(np.array([2.0, 1.5, 1.0]), 1.0, 1.5), [0, 0, 0.5 / 9], atol=1e-15)
    with pytest.raises(InputError, match="eta"):
        repulsive_potential(np.array([1.0]), -1.0, 1.5)
    with pytest.raises(InputError, match="rho0"):
        repulsive_potential(np.array([1.0]), 1.0, 0.0)


# ----------------------------------------------------------------------------- finite differences
def _random_clear_configs(scenario, count, seed):
    rng = np.random.default_rng(seed)
    model = scenario.control_point_distances()
    out = []
    while len(out) < count:
        q = scenario.q0 + 0.4 * rng.standard_normal(scenario.robot.nv)
        if model.evaluate(KinematicState(scenario.robot, q), with_rows=False).d.min() > 0.1:
            out.append(q)
    return out


def test_force_is_minus_gradient_of_potential(paper):
    eta, rho0 = 0.7, 2.5
    model = paper.control_point_distances()

    def U(q):
        return repulsive_field(model.evaluate(KinematicState(paper.robot, q)), eta, rho0).total

    for q in _random_clear_configs(paper, 4, 1):
        z = repulsive_field(model.evaluate(KinematicState(paper.robot, q)), eta, rho0).z
        np.testing.assert_allclose(z, -_fd(U, q), rtol=1e-6, atol=1e-8)


def _objective_parts(scenario, q):
    """(d, rows, d_hess) of the control points with analytic point Hessians from Pinocchio."""
    state = KinematicState(scenario.robot, q)
    pin.computeJointKinematicHessians(state.model, state.data, state.q)
    model = scenario.control_point_distances()
    dset = model.evaluate(state)
    hs = []
    for j, point in enumerate(scenario.control_points):
        p = dset.p_robot[j]
        H = joint_kinematic_hessian(state, point.joint)
        dJ = point_jacobian_derivative(state, point.joint, p, H)
        Hp = distance_curvature(scenario.obstacles[0], dset.normal[j], dset.d[j])
        hs.append(point_distance_hessian(state.point_jacobian(point.joint, p), dJ, dset.normal[j], Hp))
    return dset.d, dset.rows, np.array(hs)


def test_inverse_distance_gradient_and_hessian_match_finite_differences(paper):
    for q in _random_clear_configs(paper, 4, 2):
        d, rows, dh = _objective_parts(paper, q)
        obj = inverse_distance(d, rows, dh)
        np.testing.assert_allclose(
            obj.grad, _fd(lambda x: inverse_distance(*_objective_parts(paper, x)[:2]).g, q), rtol=1e-6, atol=1e-8
        )
        fd_hess = _fd(lambda x: inverse_distance(*_objective_parts(paper, x)[:2]).grad, q)
        np.testing.assert_allclose(obj.hess, fd_hess, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(obj.hess, obj.hess.T, atol=1e-12)


def test_repulsive_hessian_is_minus_jacobian_of_z(paper):
    eta, rho0 = 1.0, 3.0
    model = paper.control_point_distances()
    for q in _random_clear_configs(paper, 3, 3):
        d, rows, dh = _objective_parts(paper, q)
        H = repulsive_hessian(d, rows, dh, eta, rho0)
        fd = _fd(lambda x: repulsive_field(model.evaluate(KinematicState(paper.robot, x)), eta, rho0).z, q)
        np.testing.assert_allclose(H, -fd, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("which", ["paper", "arm3d"])
def test_kinematic_hessians_and_point_jacobian_derivative(which, paper, arm3d):
    robot = paper.robot if which == "paper" else arm3d
    rng = np.random.default_rng(4)
    local = np.array([0.1, -0.2, 0.05])
    joint = robot.model.njoints - 1
    for _ in range(3):
        q = rng.uniform(-2, 2, robot.nv)
        state = KinematicState(robot, q)
        H = joint_kinematic_hessian(state, joint, computed=False)

        scratch = KinematicState(robot)

        def J(x, st=scratch):
            st.update(x)
            return st.joint_jacobian(joint).copy()

        np.testing.assert_allclose(H, _fd(J, q), atol=1e-7)
        p = state.data.oMi[joint].act(local)
        dJp = point_jacobian_derivative(state, joint, p, H)

        def Jp(x, st=scratch):
            st.update(x)
            return st.point_jacobian(joint, st.data.oMi[joint].act(local))

        np.testing.assert_allclose(dJp, _fd(Jp, q), atol=1e-7)


def test_distance_curvature_matches_finite_differences():
    rng = np.random.default_rng(5)
    for obstacle in (Circle("c", center=(0.3, -0.2), radius=0.5), Sphere("s", center=(0.1, 0.2, 0.3), radius=0.4)):
        for _ in range(3):
            p = rng.normal(size=3) * 2

            def grad(x, ob=obstacle):
                return ob.segment_distance(x[None], x[None]).normal[0]

            res = obstacle.segment_distance(p[None], p[None])
            H = distance_curvature(obstacle, res.normal[0], res.d[0])
            np.testing.assert_allclose(H, _fd(grad, p), atol=1e-7)


# ----------------------------------------------------------------------------- planar closed form
@pytest.mark.parametrize("name", ["paper", "paper-g2"])
def test_planar_chain_equals_pinocchio(name):
    scenario = load_scenario(name)
    robot = scenario.robot
    chain = PlanarChain.from_robot(robot)
    rng = np.random.default_rng(6)
    Q = rng.uniform(-3, 3, (5, robot.nv))
    joints = np.array([p.joint - 1 for p in scenario.control_points] + [3])
    local = np.array([[0.0, 0.0], [0.0, 0.0], [0.3, 1.7]])
    cs, o = PlanarArm(robot).frames_batch(Q)
    P = chain.points(cs, o, joints, local)
    mask, mask2 = chain.masks(joints, robot.nv)
    J, D = chain.jacobians(P, o, mask)
    H = chain.hessians(D, mask2)
    for b, q in enumerate(Q):
        state = KinematicState(robot, q)
        pin.computeJointKinematicHessians(state.model, state.data, state.q)
        for i, j in enumerate(joints):
            p3 = state.data.oMi[int(j) + 1].act(np.array([*local[i], 0.0]))
            np.testing.assert_allclose(P[b, i], p3[:2], atol=1e-12)
            np.testing.assert_allclose(J[b, i], state.point_jacobian(int(j) + 1, p3)[:2], atol=1e-12)
            dJ = point_jacobian_derivative(state, int(j) + 1, p3, joint_kinematic_hessian(state, int(j) + 1))
            np.testing.assert_allclose(H[b, i], dJ[:2], atol=1e-9)


def test_planar_chain_refuses_a_3d_arm(arm3d):
    with pytest.raises(InputError, match=r"about ±z|rotation about z"):
        PlanarChain.from_robot(arm3d)


def test_select_control_points(paper):
    assert select_control_points(paper.robot, paper.control_points, ()) == paper.control_points
    pts = select_control_points(paper.robot, paper.control_points, ("J2", "M_E"))
    assert [p.name for p in pts] == ["J2", "M_E"]
    state = KinematicState(paper.robot, paper.q0)
    np.testing.assert_allclose(state.point_position(pts[1])[:2], [5.464102, 2.0], atol=1e-6)
    with pytest.raises(InputError, match="J33"):
        select_control_points(paper.robot, paper.control_points, ("J33",))
    # neither frames nor a default: the origins of the joints in the second half of the chain (J3, J4)
    default = select_control_points(paper.robot, (), ())
    assert [(p.name, p.joint, p.local.tolist()) for p in default] == [("J3", 3, [0, 0, 0]), ("J4", 4, [0, 0, 0])]
    assert [(p.name, p.joint) for p in paper.control_points] == [("J3", 3), ("J4", 4)]
    # distances to several obstacles: one pair per point and obstacle
    model = DistanceModel(pts, [paper.obstacles[0], Circle("far", center=(20, 0), radius=1)])
    assert len(model.evaluate(state).d) == 4


def test_default_control_points_of_a_3d_arm():
    """The Panda without control points: the origins of panda_joint4..7 (second half of the chain), each
    moved by the joints above it; GPM built without points uses them."""
    from qpik.controllers import GradientProjection
    from qpik.tasks import FrameTask

    robot = panda()
    points = select_control_points(robot, (), ())
    assert [(p.name, p.joint) for p in points] == [(f"panda_joint{j}", j) for j in (4, 5, 6, 7)]
    state = KinematicState(robot, np.random.default_rng(2).uniform(-1, 1, robot.nq))
    for p in points:
        np.testing.assert_allclose(state.point_position(p), state.joint_placement(p.joint).translation)
        assert np.linalg.norm(state.point_jacobian(p.joint, state.point_position(p))) > 0.1
    sphere = Sphere("s", center=(0.5, 0.0, 0.5), radius=0.05)
    gpm = GradientProjection(robot, FrameTask(robot, "panda_hand", rows="position"), [sphere], avoid="points")
    assert [(p.name, p.joint, p.local.tolist()) for p in gpm.points] == [
        (p.name, p.joint, p.local.tolist()) for p in points
    ]


def test_no_control_point_at_all_names_the_arms_joints():
    """The Panda with only panda_joint7 free has no joint origin that some joint moves: the error says so
    and names the arm's joints."""
    from qpik.scenarios.arms import PANDA_FINGERS, example_robot_data_dir, example_robot_package_dirs

    urdf = example_robot_data_dir() / "panda_description" / "urdf" / "panda.urdf"
    locked = (*PANDA_FINGERS, *(f"panda_joint{j}" for j in range(1, 7)))
    robot = Robot.from_urdf(urdf, example_robot_package_dirs(), locked_joints=locked)
    assert robot.joint_names == ["panda_joint7"]
    with pytest.raises(InputError, match=r"no control points on robot .*panda_joint7"):
        select_control_points(robot, (), ())
    # frames given explicitly still work
    assert [p.name for p in select_control_points(robot, (), ("panda_hand",))] == ["panda_hand"]
