"""Error-scaled (Levenberg-Marquardt) damping, as an option of a level or of a task: μ‖W^{1/2} k e‖² added to the
damping of ½‖Δq‖², in one level and in a cascade; nothing at the target, bounded steps towards a target out of
reach; the peers' checks (it adds regularisation, gain and weight scale it)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from models import panda

from qpik import KinematicState, Level, Problem
from qpik.exceptions import InputError
from qpik.scenarios.arms import PANDA_Q0
from qpik.tasks import CenterOfMassTask, FrameTask, PostureTask, RelativeFrameTask

DT = 0.01


def _hand(robot, state, offset=(0.0, 0.0, 0.1), **kwargs):
    hand = FrameTask(robot, "panda_hand", **kwargs)
    hand.set_target(state.frame_placement(robot.frame_id("panda_hand")) * pin.SE3(np.eye(3), np.array(offset)))
    return hand


@pytest.mark.parametrize("where", ["level", "task"])
@pytest.mark.parametrize("levels", [1, 2])
def test_the_damping_added_is_mu_times_the_weighted_error(where, levels):
    robot = panda()
    state = KinematicState(robot, np.array(PANDA_Q0))
    mu = 0.3
    hand = _hand(robot, state, weight=[1, 1, 1, 4, 4, 4], gain=0.5, lm_damping=mu if where == "task" else 0.0)
    hand.set_target(rotation=pin.exp3(np.array([0.0, 0.2, 0.0])) @ hand.target_rotation)
    posture = PostureTask(robot, np.array(PANDA_Q0) + 0.1, weight=0.1, gain=0.5)
    level_mu = mu if where == "level" else 0.0

    def build(m):
        if levels == 1:
            return Problem(robot, [Level(tasks=[hand, posture], lm_damping=m)])
        return Problem(robot, [Level(tasks=[hand], lm_damping=m), Level(tasks=[posture])])

    e = hand.error(state)
    scale = float(np.sum(np.array([1, 1, 1, 4, 4, 4]) * (0.5 * e) ** 2))
    with_it = build(level_mu).inspect(state, DT, level=0)
    hand.lm_damping, saved = 0.0, hand.lm_damping
    without = build(0.0).inspect(state, DT, level=0)
    hand.lm_damping = saved
    nv = robot.nv
    expected = (
        mu * scale
        if levels == 2 or where == "task"
        else mu * (scale + 0.1 * 0.25 * float(posture.error(state) @ posture.error(state)))
    )
    np.testing.assert_allclose(with_it.H[:nv, :nv] - without.H[:nv, :nv], expected * np.eye(nv), atol=1e-12)
    np.testing.assert_allclose(with_it.g, without.g, atol=1e-15)


def test_nothing_at_the_target_and_no_slower_convergence():
    """At the target e = 0 adds nothing; towards a reachable target the iterations are those without it."""
    robot = panda()
    for mu in (0.0, 1e-2):
        state = KinematicState(robot, np.array(PANDA_Q0))
        hand = _hand(robot, state, lm_damping=mu)
        problem = Problem(robot, [Level(tasks=[hand])])
        steps = []
        for k in range(40):
            result = problem.solve(state, DT)
            state.update(pin.integrate(robot.model, state.q, result.dq))
            if np.linalg.norm(hand.error(state)) < 1e-9:
                steps.append(k)
                break
        assert steps and steps[0] <= 4, (mu, steps)
        np.testing.assert_allclose(problem.solve(state, DT).dq, 0.0, atol=1e-9)


def test_a_target_out_of_reach_gives_moderate_steps():
    """A hand target 3 m away (out of reach), no velocity limit: the undamped step is large, the error-scaled one
    stays moderate and still goes towards the target (the peers' reason for it)."""
    robot = panda()
    state = KinematicState(robot, np.array(PANDA_Q0))
    size = {}
    for mu in (0.0, 1.0):
        hand = _hand(robot, state, offset=(3.0, 0.0, 0.0), rows="position", lm_damping=mu)
        dq = Problem(robot, [Level(tasks=[hand])]).solve(state, DT).dq
        size[mu] = float(np.abs(dq).max())
        assert float(hand.error(state) @ (hand.jacobian(state) @ dq)) > 0  # towards the target
    assert size[0.0] > 10 * size[1.0], size


def test_lm_damping_is_checked_and_keeps_the_planar_path_off():
    robot = panda()
    with pytest.raises(InputError, match="lm_damping"):
        FrameTask(robot, "panda_hand", lm_damping=-1.0)
    with pytest.raises(InputError, match="lm_damping"):
        Level(tasks=[PostureTask(robot)], lm_damping=float("nan"))
    with pytest.raises(InputError, match="lm_damping"):
        CenterOfMassTask(robot, lm_damping="1")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="lm_damping"):
        RelativeFrameTask(robot, "panda_hand", "panda_link0", lm_damping=True)  # type: ignore[arg-type]
    from qpik import Robot
    from qpik.problem.problem import fused_evaluator
    from qpik.robot import builtin_urdf

    arm = Robot.from_urdf(builtin_urdf("planar4.urdf"))
    state = KinematicState(arm, np.radians([30.0, 30.0, 60.0, 30.0]))
    for tip, level_mu in ((FrameTask(arm, "M_E", rows="position2d", lm_damping=0.1), 0.0),
                          (FrameTask(arm, "M_E", rows="position2d"), 0.1),
                          (FrameTask(arm, "M_E", rows="pose2d", jacobian="jlog"), 0.0)):  # fmt: skip
        tip.set_target_from_state(state)
        problem = Problem(arm, [Level(tasks=[tip], lm_damping=level_mu)])
        with pytest.raises(InputError, match="planar path"):
            fused_evaluator(problem, state, DT, required=True)
