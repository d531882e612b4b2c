"""AccelerationLimits: |q̈| ≤ q̈_max with memory of the previous step, and the braking bound before position limits.

Pink's checks (rows on the limited joints only, a continuous joint gets no braking bound and a consistent box, the
limit has an effect on a reaching task) and the limits held over thousands of random steps on the Panda with its
published acceleration limits."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pinocchio as pin
import pytest
from models import panda, random_configuration, talos, tiago

from qpik import KinematicState, Level, Problem
from qpik.constraints import PANDA_ACCELERATION_LIMITS, AccelerationLimits, JointPositionLimits, VelocityLimits
from qpik.exceptions import InputError, UnknownNameError
from qpik.scenarios.arms import PANDA_Q0
from qpik.tasks import FrameTask, PostureTask

DT = 0.01
A_MAX = np.array(PANDA_ACCELERATION_LIMITS)


def _accelerations(qs: list[np.ndarray], robot, dt: float) -> np.ndarray:
    """(q_{k+1} ⊖ q_k − (q_k ⊖ q_{k−1})) / dt² along a run, the first step from rest."""
    steps = [np.zeros(robot.nv)] + [pin.difference(robot.model, a, b) for a, b in pairwise(qs)]
    return np.array([(b - a) / dt**2 for a, b in pairwise(steps)])


def test_rows_on_the_limited_coordinates_only():
    robot = talos()
    arm = {f"arm_left_{i}_joint": 10.0 for i in range(1, 8)}
    limit = AccelerationLimits(robot, arm)
    assert len(limit.indices) == 7 and "acceleration_limit:arm_left_1_joint" in limit.names
    value = limit.evaluate(KinematicState(robot, random_configuration(robot, np.random.default_rng(0))), DT)
    free = np.setdiff1d(np.arange(robot.nv), limit.indices)
    assert np.isinf(value.lower[free]).all() and np.isinf(value.upper[free]).all()  # the free flyer, the legs
    assert np.isfinite(value.lower[limit.indices]).all() and np.isfinite(value.upper[limit.indices]).all()
    every = AccelerationLimits(panda(), PANDA_ACCELERATION_LIMITS)
    assert len(every.indices) == 7
    with pytest.raises(InputError, match="no joint has a finite acceleration limit"):
        AccelerationLimits(panda(), np.inf)
    with pytest.raises(InputError, match="must be positive"):
        AccelerationLimits(panda(), [1.0] * 6 + [0.0])
    with pytest.raises(InputError, match="needs 1 or 7 values"):
        AccelerationLimits(panda(), [1.0, 2.0])
    with pytest.raises(UnknownNameError):
        AccelerationLimits(panda(), {"elbow": 1.0})


def test_a_continuous_joint_has_no_braking_bound_and_a_consistent_box():
    """Pink's check on TIAGo's continuous wheel: moving at 3 rad/s (more than q̈_max dt allows to stop), the box
    is consistent (lower ≤ upper) and is the acceleration bound around the previous velocity."""
    robot = tiago()
    wheel = "wheel_left_joint"
    limit = AccelerationLimits(robot, {wheel: 14.0})
    dt = 5e-3
    step = np.zeros(robot.nv)
    step[robot.model.joints[robot.joint_id(wheel)].idx_v] = 3.0 * dt
    limit.set_previous_step(step, dt)
    lower, upper = limit.bounds(KinematicState(robot, random_configuration(robot, np.random.default_rng(1))), dt)
    assert lower <= upper
    np.testing.assert_allclose([lower[0], upper[0]], [(3.0 - 14.0 * dt) * dt, (3.0 + 14.0 * dt) * dt])


def test_near_a_position_limit_the_braking_bound_and_the_acceleration_bound_agree():
    """A Panda joint 1 cm from its upper limit and moving towards it: the box keeps the joint able to stop before
    the limit, and where braking is out of reach it decelerates as hard as the limit allows."""
    robot = panda()
    q = np.array(PANDA_Q0)
    q[0] = robot.q_max[0] - 0.01
    limit = AccelerationLimits(robot, PANDA_ACCELERATION_LIMITS)
    state = KinematicState(robot, q)
    for v in (0.1, 0.5, 2.0):  # rad/s towards the limit
        step = np.zeros(robot.nv)
        step[0] = v * DT
        limit.set_previous_step(step, DT)
        lower, upper = limit.bounds(state, DT)
        assert lower[0] <= upper[0]
        brake = -15.0 * DT + np.sqrt((15.0 * DT) ** 2 + 2 * 15.0 * 0.01)  # v dt + v²/(2a) = d
        assert upper[0] <= max(brake * DT, (v - 15.0 * DT) * DT) + 1e-15
        assert lower[0] >= (v - 15.0 * DT) * DT - 1e-15


def test_the_memory_shifts_once_per_new_configuration():
    robot = panda()
    limit = AccelerationLimits(robot, PANDA_ACCELERATION_LIMITS)
    q0 = np.array(PANDA_Q0)
    limit.evaluate(KinematicState(robot, q0), DT)
    np.testing.assert_array_equal(limit.previous_velocity, 0.0)  # from rest
    q1 = q0 + 0.001
    for _ in range(3):  # several evaluations at one q read the same memory
        limit.evaluate(KinematicState(robot, q1), DT)
        np.testing.assert_allclose(limit.previous_velocity, 0.1)
    limit.reset()
    limit.evaluate(KinematicState(robot, q1), DT)
    np.testing.assert_array_equal(limit.previous_velocity, 0.0)
    with pytest.raises(InputError, match="7 finite numbers"):
        limit.set_previous_step(np.zeros(3), DT)
    with pytest.raises(InputError, match="positive number of seconds"):
        limit.set_previous_step(np.zeros(7), 0.0)


@pytest.mark.parametrize("levels", [1, 2])
def test_the_panda_keeps_its_published_acceleration_limits_over_random_steps(levels):
    """2000 steps, the hand's target jumping to a random point every 40 steps (a step input), with the Panda's
    published limits: |q̈| ≤ q̈_max at every step (to 1e-6 relative), and the joints inside their limits; without
    the constraint the same run exceeds them (the check could fail)."""
    robot = panda()
    peaks = {}
    for with_limit in (True, False):
        rng = np.random.default_rng(3)
        hand = FrameTask(robot, "panda_hand", rows="position")
        posture = PostureTask(robot, np.array(PANDA_Q0), weight=1e-3)
        hard = [JointPositionLimits(robot), VelocityLimits(robot)]
        if with_limit:
            hard.append(AccelerationLimits(robot, PANDA_ACCELERATION_LIMITS))
        if levels == 1:
            problem = Problem(robot, [Level(tasks=[hand, posture], constraints=hard)])
        else:
            problem = Problem(robot, [Level(constraints=hard), Level(tasks=[hand]), Level(tasks=[posture])])
        state = KinematicState(robot, np.array(PANDA_Q0))
        p0 = state.frame_position(robot.frame_id("panda_hand"))
        qs = [np.array(state.q)]
        for k in range(2000):
            if k % 40 == 0:
                hand.set_target(position=p0 + rng.uniform([-0.2, -0.3, -0.2], [0.2, 0.3, 0.2]))
            result = problem.solve(state, DT)
            assert result.status == "ok", result.message
            state.update(pin.integrate(robot.model, state.q, result.dq))
            qs.append(np.array(state.q))
        q = np.array(qs)
        assert np.all(q >= robot.q_min - 1e-9) and np.all(q <= robot.q_max + 1e-9)
        peaks[with_limit] = (np.abs(_accelerations(qs, robot, DT)) / A_MAX).max()
    assert peaks[True] <= 1 + 1e-6, peaks
    assert peaks[False] > 2, peaks


def test_the_braking_bound_stops_a_fast_joint_before_its_limit():
    """Joint 4 of the Panda 5 cm below its upper limit, moving towards it at 0.8 rad/s (it can still stop: 0.8² /
    (2 · 12.5) + 0.008 < 0.05 rad), a posture pulling it to 1 mm
    below the limit, no position-limit constraint: with the braking bound it never passes the limit and its
    accelerations stay within q̈_max; without it, it overshoots (the check could fail)."""
    robot = panda()
    top = robot.q_max[3]
    over = {}
    for braking in (True, False):
        q0 = np.array(PANDA_Q0)
        q0[3] = top - 0.05
        target = q0.copy()
        target[3] = top - 0.001
        limit = AccelerationLimits(robot, PANDA_ACCELERATION_LIMITS, braking=braking)
        step = np.zeros(robot.nv)
        step[3] = 0.8 * DT
        limit.evaluate(KinematicState(robot, q0), DT)
        limit.set_previous_step(step, DT)
        problem = Problem(
            robot, [Level(tasks=[PostureTask(robot, target)], constraints=[limit, VelocityLimits(robot)])]
        )
        state = KinematicState(robot, q0)
        qs = [q0 - step, q0]
        for _ in range(100):
            state.update(pin.integrate(robot.model, state.q, problem.solve(state, DT).dq))
            qs.append(np.array(state.q))
        over[braking] = max(q[3] for q in qs) - top
        if braking:
            assert (np.abs(_accelerations(qs, robot, DT)[1:]) / A_MAX).max() <= 1 + 1e-6
    assert over[True] <= 1e-12 and over[False] > 1e-3, over
