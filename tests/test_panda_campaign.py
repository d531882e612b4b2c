"""The Panda campaign's problems and the reach bound it reports (qpik.studies.campaign.panda)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qpik.collision import CoalDistanceModel
from qpik.exceptions import InputError
from qpik.runs import PreparedRun, build_controller, execute
from qpik.scenarios.arms import PANDA_Q0
from qpik.state import KinematicState
from qpik.studies.campaign.panda import SETTINGS, draw, hand_on_path_clearance, problem_scenario

RIGID = ("panda_link7", "panda_hand", "panda_leftfinger", "panda_rightfinger")


@pytest.fixture(scope="module")
def problem():
    return draw(7, 9)


def _rigid_clearance(scene, q: np.ndarray) -> float:
    """The coal model's smallest sphere distance over the bodies rigid with the hand, at q [m]."""
    model = CoalDistanceModel(scene.robot, scene.obstacles)
    d = model.evaluate(KinematicState(scene.robot, q), with_rows=False).d
    return min(d[i] for i, name in enumerate(model.names) if name.split("/")[0].startswith(RIGID))


def test_a_problem_is_drawn_the_same_way_twice(problem):
    assert draw(7, 9) == problem
    assert draw(8, 9) != problem


def test_the_hand_on_the_path_is_measured_as_the_controllers_measure_it(problem):
    scene = problem_scenario(problem)
    clearance = hand_on_path_clearance(problem)
    assert clearance.shape == (scene.path.samples + 1,)
    # sample 0 is the hand at q0: the same bodies, the same placement
    assert clearance[0] == pytest.approx(_rigid_clearance(scene, np.array(PANDA_Q0)), abs=1e-9)
    # elsewhere: where an obstacle-free run tracks the pose (error ≤ 1e-4 m), the same distance
    free = dataclasses.replace(scene, obstacles=())
    traj, _ = execute(PreparedRun(free, build_controller(free, "qp", dict(SETTINGS), None)))
    samples = [k for k in (50, 100, 150, 250) if clearance[k] > 0]  # coal's depths differ below 0
    assert len(samples) >= 3
    for k in samples:
        assert traj.tracking_error[k] < 1e-4
        assert clearance[k] == pytest.approx(_rigid_clearance(scene, traj.q[k]), abs=5e-4)


def test_the_sphere_in_the_way_puts_the_hand_s_body_within_d_s(problem):
    # problem 9: the path's point is farther than d_infl from the sphere while the fingers are within d_s
    scene = problem_scenario(problem)
    clearance = hand_on_path_clearance(problem)
    points = np.array([scene.path.at(float(k))[0] for k in range(len(clearance))])
    far = scene.obstacles[0].segment_distance(points, points).d > SETTINGS["d_infl"]
    assert far.any() and clearance[far].min() < SETTINGS["d_s"] - 2e-3


def test_the_problems_can_leave_the_orientation_free(problem):
    assert problem_scenario(problem).task_type == "pose"
    assert problem_scenario(problem, "position").task_type == "position"
    with pytest.raises(InputError, match="task_type must be 'pose' or 'position'"):
        problem_scenario(problem, "orientation")


def test_the_body_on_the_path_is_measured_for_any_arm_and_frame():
    # the UR5's tool0: its rigid bodies (wrist 3 and what it carries) placed on the path, at sample 0 where the
    # arm starts, are where the coal model measures them at q0
    from qpik.rigid import frame_body_clearance, rigid_bodies
    from qpik.scenarios import load_scenario
    from qpik.studies.campaign.panda import path_body_clearance

    scene = load_scenario("ur5-box")
    clearance = path_body_clearance(scene)
    assert clearance.shape == (scene.path.samples + 1,)
    joint = scene.robot.model.frames[scene.robot.frame_id("tool0")].parentJoint
    names = {n for n, _, _ in rigid_bodies(scene.robot, "tool0")}
    model = CoalDistanceModel(scene.robot, scene.obstacles)
    d = model.evaluate(KinematicState(scene.robot, scene.q0), with_rows=False).d
    bodies = [i for i, g in enumerate(model._geoms) if model._robot_gmodel.geometryObjects[int(g)].parentJoint == joint]
    state = KinematicState(scene.robot, scene.q0)
    pose = state.frame_placement(scene.robot.frame_id("tool0"))
    at_start = frame_body_clearance(scene.robot, "tool0", [pose], list(scene.obstacles))[0]
    assert names and at_start == pytest.approx(min(d[i] for i in bodies), abs=1e-9)
    # the path's first sample is 0.3 mm from the tool at q0 (results.md §5)
    assert clearance[0] == pytest.approx(at_start, abs=5e-4)
    # one list of obstacles per pose: the same distances for obstacles at rest
    one = frame_body_clearance(scene.robot, "tool0", [pose, pose], list(scene.obstacles))
    each = frame_body_clearance(scene.robot, "tool0", [pose, pose], [list(scene.obstacles)] * 2)
    assert np.array_equal(one, each)
    with pytest.raises(InputError, match="obstacle lists for 2 poses"):
        frame_body_clearance(scene.robot, "tool0", [pose, pose], [list(scene.obstacles)])


def test_the_moving_blocker_crosses_the_path_at_its_sample_and_leaves(problem):
    from qpik.geometry import Sphere
    from qpik.studies.campaign.panda import BLOCKER_SPEED, blocker_sphere

    scene = problem_scenario(problem, blocker="moving")
    sphere = scene.obstacles[0]
    velocity = np.asarray(sphere.velocity, dtype=float)
    assert BLOCKER_SPEED[0] <= np.linalg.norm(velocity) <= BLOCKER_SPEED[1] and velocity[2] == 0.0
    # at the crossing sample it is where the static problem has it, moving across the path's tangent there
    at = sphere.moved(velocity * scene.dt * problem.crossing)
    assert np.allclose(at.center3, problem.sphere_center, atol=1e-12)
    position, _ = scene.path.at(float(problem.crossing))
    tangent = scene.path.rate(float(problem.crossing))[0]
    assert abs(velocity @ tangent) < 1e-9 * np.linalg.norm(tangent)
    # one second later it is more than d_infl farther from the path's point than its radius
    later = sphere.moved(velocity * scene.dt * (problem.crossing + 100))
    assert np.linalg.norm(later.center3 - position) > later.radius + SETTINGS["d_infl"]
    assert isinstance(blocker_sphere(problem), Sphere) and not np.any(blocker_sphere(problem).velocity)
    with pytest.raises(InputError, match="blocker must be"):
        problem_scenario(problem, blocker="flying")
