"""The coal distance model: convex hulls, distance rows against finite differences, witness-point
conventions for every obstacle type, broadphase, self-collision pairs from the SRDF."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from qpik.collision import (
    CoalDistanceModel,
    convex_collision_model,
    obstacle_shape,
    self_collision_pairs,
    srdf_disabled_pairs,
)
from qpik.exceptions import InputError, RobotLoadError, UnknownNameError
from qpik.geometry import Box, Capsule, Circle, Cylinder, HalfSpace, Sphere
from qpik.robot import Robot, builtin_urdf
from qpik.scenarios.arms import PANDA_Q0, panda, panda_srdf, ur5
from qpik.state import KinematicState

Q0 = np.array(PANDA_Q0)
HAND = np.array([0.30702, 0.0, 0.59027])  # panda_hand at Q0


def obstacles_near_hand():
    """One obstacle of each type, a few centimetres from the hand at Q0."""
    return [
        Sphere("sphere", center=HAND + np.array([0.0, 0.18, -0.05]), radius=0.05),
        Box("box", center=HAND + np.array([0.17, 0.0, -0.05]), size=[0.08, 0.2, 0.1], rpy=[0.1, 0.2, 0.3]),
        Capsule("capsule", center=HAND + np.array([0.0, -0.2, -0.05]), axis=[1, 0, 0.3], length=0.2, radius=0.03),
        Cylinder("cylinder", center=HAND + np.array([-0.1, 0.0, -0.3]), axis=[0, 1, 0], length=0.3, radius=0.05),
        HalfSpace("floor", normal=[0, 0, 1], offset=0.3),
        Circle("column", center=[0.7, 0.3], radius=0.05),
    ]


def finite_difference(model, state, q, eps=1e-6):
    """Central differences of the exact distances (with_rows=False) along each joint."""
    nv = state.model.nv
    out = np.zeros((len(model.names), nv))
    for i in range(nv):
        dq = np.zeros(nv)
        dq[i] = eps
        state.update(pin.integrate(state.model, q, dq))
        plus = model.evaluate(state, with_rows=False).d
        state.update(pin.integrate(state.model, q, -dq))
        minus = model.evaluate(state, with_rows=False).d
        out[:, i] = (plus - minus) / (2 * eps)
    state.update(q)
    return out


def test_collision_meshes_become_convex_hulls():
    robot = panda()
    kinds = {type(o.geometry).__name__ for o in robot.collision_model.geometryObjects}
    assert not any("BVH" in k for k in kinds), kinds
    assert robot.nv == 7 and robot.collision_model.ngeoms == 17
    # the hull contains the mesh: distances to the hull are never larger than to the mesh
    urdf = robot.urdf
    mesh_robot = Robot.from_urdf(urdf, robot.package_dirs, True, ("panda_finger_joint1", "panda_finger_joint2"))
    hull = CoalDistanceModel(robot, [Sphere("s", center=[0.45, 0.1, 0.4], radius=0.05)])
    state = KinematicState(robot, Q0)
    d_hull = hull.evaluate(state, with_rows=False).d
    gm = mesh_robot.collision_model.copy()
    sid = gm.addGeometryObject(
        pin.GeometryObject("s", 0, pin.SE3(np.eye(3), np.array([0.45, 0.1, 0.4])), coal.Sphere(0.05))
    )
    for i in range(1, 17):
        gm.addCollisionPair(pin.CollisionPair(i, sid))
    gd = pin.GeometryData(gm)
    pin.computeDistances(mesh_robot.model, mesh_robot.model.createData(), gm, gd, Q0)
    d_mesh = np.array([r.min_distance for r in gd.distanceResults])
    assert np.all(d_hull <= d_mesh + 1e-9)
    assert np.all(d_mesh - d_hull < 0.03)  # and the hulls are tight (a few cm at most)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rows_match_finite_differences_of_coal_distances(seed):
    robot = panda()
    rng = np.random.default_rng(seed)
    q = np.clip(Q0 + rng.normal(0.0, 0.3, 7), robot.q_min, robot.q_max)
    model = CoalDistanceModel(
        robot, obstacles_near_hand(), activation_distance=10.0, self_collision=True, srdf=panda_srdf()
    )
    state = KinematicState(robot, q)
    ds = model.evaluate(state)
    fd = finite_difference(model, state, q, eps=1e-4)
    # separated pairs (GJK): polytopes exact to ~1e-9, curved shapes to ~1e-5 over eps = 1e-4;
    # penetrating pairs come from EPA, whose depth is only accurate to its tolerance (1e-3 by default)
    err = np.abs(fd - ds.rows).max(axis=1)[ds.d > 0]
    assert np.median(err) < 1e-6
    assert err.max() < 2e-4
    assert len(model.self_pairs) > 0 and np.abs(ds.rows[-len(model.self_pairs) :]).max() > 0.01


def test_rows_are_consistent_with_the_point_jacobian():
    robot = panda()
    model = CoalDistanceModel(robot, obstacles_near_hand()[:1], activation_distance=10.0)
    state = KinematicState(robot, Q0)
    ds = model.evaluate(state)
    for k in range(len(ds)):
        joint = robot.collision_model.geometryObjects[int(model._geoms[ds.body_index[k]])].parentJoint
        expected = ds.normal[k] @ state.point_jacobian(joint, ds.p_robot[k])
        np.testing.assert_allclose(ds.rows[k], expected, atol=1e-12)


@pytest.mark.parametrize("index", range(6))
def test_witness_conventions_for_every_obstacle_type(index):
    robot = panda()
    obstacle = obstacles_near_hand()[index]
    model = CoalDistanceModel(robot, [obstacle], activation_distance=10.0)
    state = KinematicState(robot, Q0)
    ds = model.evaluate(state)
    np.testing.assert_allclose(np.linalg.norm(ds.normal, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(ds.p_robot - ds.p_obstacle, ds.d[:, None] * ds.normal, atol=1e-7)
    # the normal points from the obstacle to the robot: moving the robot point along n increases d
    shape, M = obstacle_shape(obstacle)
    for k in np.flatnonzero(ds.d > 1e-3):
        probe = coal.Sphere(1e-4)
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        further = pin.SE3(np.eye(3), ds.p_obstacle[k] + (ds.d[k] + 0.01) * ds.normal[k])
        coal.distance(shape, M, probe, further, req, res)
        assert res.min_distance == pytest.approx(ds.d[k] + 0.01 - 1e-4, abs=1e-6)
    # penetration: move the obstacle onto the hand's witness point; d < 0, same conventions
    k = int(np.argmin(ds.d))
    push = (ds.d[k] + 0.01) * ds.normal[k]
    inside = CoalDistanceModel(robot, [obstacle.moved(push)], activation_distance=10.0).evaluate(state)
    assert inside.d[k] < 0
    np.testing.assert_allclose(inside.p_robot - inside.p_obstacle, inside.d[:, None] * inside.normal, atol=1e-7)


def test_half_space_distance_is_the_height_of_the_lowest_point():
    robot = panda()
    model = CoalDistanceModel(robot, [HalfSpace("floor", normal=[0, 0, 1], offset=0.3)])
    ds = model.evaluate(KinematicState(robot, Q0), with_rows=False)
    np.testing.assert_allclose(ds.d, ds.p_robot[:, 2] - 0.3, atol=1e-9)
    np.testing.assert_allclose(ds.normal, np.tile([0, 0, 1.0], (len(ds), 1)), atol=1e-9)


def test_broadphase_skips_far_pairs_with_a_lower_bound_and_zero_rows():
    robot = panda()
    far = Sphere("far", center=[2.0, 2.0, 2.0], radius=0.1)
    near = obstacles_near_hand()[0]
    model = CoalDistanceModel(robot, [far, near], activation_distance=0.1)
    state = KinematicState(robot, Q0)
    ds = model.evaluate(state)
    exact = model.evaluate(state, with_rows=False)
    n = len(model.body_names)
    assert np.all(ds.rows[:n] == 0) and np.all(ds.d[:n] > 0.1)
    assert np.all(ds.d <= exact.d + 1e-9)  # far pairs report a lower bound
    active = model.active_pairs(state)
    assert len(active) > 0 and np.all(active >= n)
    np.testing.assert_allclose(ds.d[active], exact.d[active], atol=1e-9)
    assert exact.rows.shape == (len(exact), 0)


def test_set_obstacles_moves_and_rebuilds():
    robot = panda()
    sphere = obstacles_near_hand()[0]
    model = CoalDistanceModel(robot, [sphere])
    state = KinematicState(robot, Q0)
    before = model.evaluate(state, with_rows=False)
    model.set_obstacles([sphere.moved([0.0, 0.05, 0.0])])
    moved = model.evaluate(state, with_rows=False)
    assert moved.names == before.names and moved.min() > before.min() + 0.03
    model.set_obstacles([sphere, Box("box", center=[0.6, 0, 0.2], size=[0.1, 0.1, 0.1], velocity=[0, 0, 0.1])])
    both = model.evaluate(state)
    assert len(both) == 2 * len(model.body_names)
    np.testing.assert_allclose(both.obstacle_velocity[-1], [0, 0, 0.1])
    model.set_obstacles([])
    assert len(model.evaluate(state)) == 0


def test_self_collision_pairs_follow_the_srdf_and_skip_adjacent_links():
    robot = panda()
    pairs = self_collision_pairs(robot, panda_srdf())
    model, objs = robot.model, robot.collision_model.geometryObjects
    disabled = srdf_disabled_pairs(panda_srdf())
    assert frozenset(("panda_link0", "panda_link1")) in disabled
    names = set()
    for i, j in pairs:
        a, b = objs[i], objs[j]
        la, lb = model.frames[a.parentFrame].name, model.frames[b.parentFrame].name
        assert frozenset((la, lb)) not in disabled
        assert a.parentJoint != b.parentJoint
        assert model.parents[a.parentJoint] != b.parentJoint and model.parents[b.parentJoint] != a.parentJoint
        names.add((la, lb))
    assert ("panda_link1", "panda_hand") in names and ("panda_link2", "panda_link5") in names
    assert len(self_collision_pairs(robot)) > len(pairs)  # without the SRDF, more pairs
    assert len(self_collision_pairs(robot, panda_srdf(), [("panda_link1", "panda_hand")])) < len(pairs)


def test_ur5_model_and_bodies():
    robot = ur5()
    model = CoalDistanceModel(robot, [Sphere("s", center=[0.3, 0.3, 0.3], radius=0.05)], bodies=["forearm_link"])
    assert model.body_names == ("forearm_link",)
    assert len(model.evaluate(KinematicState(robot, np.zeros(6)))) == 1


def test_bad_input_is_reported():
    with pytest.raises(UnknownNameError, match="panda_link9"):
        CoalDistanceModel(panda(), [], bodies=["panda_link9"])
    with pytest.raises(InputError, match="collision geometry"):
        CoalDistanceModel(Robot.from_urdf(builtin_urdf("planar4.urdf")), [])
    with pytest.raises(InputError, match="activation_distance"):
        CoalDistanceModel(panda(), [], activation_distance=-1.0)
    with pytest.raises(RobotLoadError, match="SRDF file not found"):
        srdf_disabled_pairs("/nonexistent.srdf")


def test_convex_collision_model_keeps_primitives():
    gm = pin.GeometryModel()
    gm.addGeometryObject(pin.GeometryObject("box", 0, pin.SE3.Identity(), coal.Box(0.1, 0.2, 0.3)))
    out = convex_collision_model(gm)
    assert isinstance(out.geometryObjects[0].geometry, coal.Box)


def _general_path(model: CoalDistanceModel, state: KinematicState):
    """The same evaluation through the general (bounding-sphere, per-result) path."""
    model._sphere_path = False
    try:
        return model.evaluate(state)
    finally:
        model._prepare_sphere_path()


@pytest.mark.parametrize("seed", [0, 1])
def test_sphere_path_matches_the_general_path_and_finite_differences(seed):
    robot = panda()
    rng = np.random.default_rng(seed)
    q = np.clip(Q0 + rng.normal(0.0, 0.3, 7), robot.q_min, robot.q_max)
    spheres = [
        Sphere("s1", center=HAND + np.array([0.0, 0.18, -0.05]), radius=0.05),
        Sphere("s2", center=[0.3, -0.3, 0.3], radius=0.08),
    ]
    model = CoalDistanceModel(robot, spheres, activation_distance=10.0)
    assert model._sphere_path
    state = KinematicState(robot, q)
    ds = model.evaluate(state)
    ref = _general_path(model, state)
    assert ds.names == ref.names
    np.testing.assert_allclose(ds.d, ref.d, atol=1e-8)
    # witness points are exact only to ~1e-5 (the distance is flat around them, GJK stops at 1e-9 in d)
    np.testing.assert_allclose(ds.normal, ref.normal, atol=1e-3)
    np.testing.assert_allclose(ds.rows, ref.rows, atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(ds.normal, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(ds.p_robot - ds.p_obstacle, ds.d[:, None] * ds.normal, atol=1e-9)
    radii = np.repeat([0.05, 0.08], len(model.body_names))
    centres = np.repeat([s.center for s in spheres], len(model.body_names), axis=0)
    np.testing.assert_allclose(np.linalg.norm(ds.p_obstacle - centres, axis=1), radii, atol=1e-9)
    fd = finite_difference(model, state, q, eps=1e-4)
    err = np.abs(fd - ds.rows).max(axis=1)[ds.d > 0]
    assert np.median(err) < 1e-5 and err.max() < 2e-4
    for k in range(len(ds)):  # the row is nᵀ J(p) of the robot's witness point
        joint = robot.collision_model.geometryObjects[int(model._geoms[ds.body_index[k]])].parentJoint
        np.testing.assert_allclose(ds.rows[k], ds.normal[k] @ state.point_jacobian(joint, ds.p_robot[k]), atol=1e-12)


def test_sphere_path_far_pairs_moves_and_centre_inside_a_body():
    robot = panda()
    state = KinematicState(robot, Q0)
    sphere = Sphere("s", center=HAND + np.array([0.0, 0.18, -0.05]), radius=0.05)
    model = CoalDistanceModel(robot, [sphere], activation_distance=0.1)
    ds = model.evaluate(state)
    far = ds.d > 0.1
    assert far.any() and (~far).any()
    assert np.all(ds.rows[far] == 0) and np.abs(ds.rows[~far]).max() > 0.01
    # a moved sphere: the path's constants follow set_obstacles
    model.set_obstacles([sphere.moved([0.0, 0.05, 0.0])])
    moved = model.evaluate(state)
    np.testing.assert_allclose(moved.d, model.evaluate(state, with_rows=False).d, atol=1e-8)
    # centre inside the hand: the normal is no longer (p − c)/(r + d); the general path answers
    inside = CoalDistanceModel(robot, [Sphere("in", center=HAND, radius=0.02)], activation_distance=10.0)
    ds_in = inside.evaluate(state)
    ref = _general_path(inside, state)
    assert ds_in.d.min() < -0.02
    np.testing.assert_allclose(ds_in.d, ref.d, atol=1e-8)
    np.testing.assert_allclose(ds_in.normal, ref.normal, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(ds_in.normal, axis=1), 1.0, atol=1e-9)
    # self pairs or other shapes keep the general path
    assert not CoalDistanceModel(robot, [sphere], self_collision=True)._sphere_path
    assert not CoalDistanceModel(robot, obstacles_near_hand())._sphere_path


def test_the_view_of_coal_results_reads_what_their_attributes_give():
    """CoalDistanceModel reads every pair's distance, normal and witness points through one view of coal's
    results (qpik.collision._results_view); after an evaluation it holds what the bindings return."""
    from qpik.runs import prepare_run
    from qpik.state import KinematicState

    for scene in ("panda-sphere", "peer-panda-sphere"):
        run = prepare_run(scene, "qp", None, {})
        model = run.controller.damper.distances
        assert model._result_view is not None
        state = KinematicState(run.scenario.robot, run.scenario.q0 + 0.1)
        model.evaluate(state, with_rows=False)
        for i, r in enumerate(model._gdata.distanceResults):
            expected = [r.min_distance, *r.normal, *r.getNearestPoint1(), *r.getNearestPoint2()]
            assert np.array_equal(model._result_view[i], np.array(expected), equal_nan=True)
