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
