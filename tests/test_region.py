"""FrameRegion: a frame kept inside a box or a cone, as barrier rows in metres per sample; Pink's position-barrier
checks (rows per finite side, the barrier's sign inside and outside) and the region held over thousands of random
steps while the targets lie outside it."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from models import panda, random_configuration, tiago

from qpik import KinematicState, Level, Problem
from qpik.constraints import FrameRegion, JointPositionLimits, RegionBox, RegionCone, VelocityLimits
from qpik.exceptions import InputError
from qpik.scenarios.arms import PANDA_Q0
from qpik.tasks import FrameTask, PostureTask

DT = 0.01
BOX = RegionBox(lower=[0.2, -0.25, 0.3], upper=[0.6, 0.25, np.inf])
CONE = RegionCone(apex=[0.0, 0.0, 0.333], axis=[1.0, 0.0, 0.6], half_angle=0.5)


def _start_inside(robot):
    return KinematicState(robot, np.array(PANDA_Q0))  # panda_hand at (0.307, 0, 0.590)


def test_rows_per_finite_side_and_the_barrier_sign():
    robot = panda()
    state = _start_inside(robot)
    box = FrameRegion(robot, "panda_hand", BOX)
    assert box.names == tuple(f"region:panda_hand:{a}" for a in ("x_min", "y_min", "z_min", "x_max", "y_max"))
    h, _ = box.distances(state)
    assert np.all(h > 0)  # inside
    np.testing.assert_allclose(h, [0.307 - 0.2, 0.25, 0.590 - 0.3, 0.6 - 0.307, 0.25], atol=1e-3)
    outside = FrameRegion(robot, "panda_hand", RegionBox([0.4, -1, -1], [1, 1, 1]))
    assert outside.distances(state)[0][0] < 0
    cone = FrameRegion(robot, "panda_hand", CONE)
    assert cone.names == ("region:panda_hand:cone",) and cone.distances(state)[0][0] > 0


@pytest.mark.parametrize(
    ("region", "on"), [(BOX, "panda"), (CONE, "panda"), (BOX, "tiago")], ids=["box", "cone", "tiago"]
)
def test_the_rows_are_the_barrier_rate(region, on):
    """−G = ∇hᵀ J_p by central differences of h along each Δq coordinate (TIAGo: a planar base too)."""
    for robot, frame in [(panda(), "panda_hand")] if on == "panda" else [(tiago(), "arm_tool_link")]:
        rng = np.random.default_rng(2)
        q = random_configuration(robot, rng)
        barrier = FrameRegion(robot, frame, region)
        G = barrier.evaluate(KinematicState(robot, q), DT).G
        for i in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[i] = 1e-6
            plus = barrier.distances(KinematicState(robot, pin.integrate(robot.model, q, dq)))[0]
            minus = barrier.distances(KinematicState(robot, pin.integrate(robot.model, q, -dq)))[0]
            np.testing.assert_allclose(-G[:, i], (plus - minus) / 2e-6, atol=1e-6)


@pytest.mark.parametrize("region", [BOX, CONE], ids=["box", "cone"])
@pytest.mark.parametrize("levels", [1, 2])
def test_the_hand_stays_inside_over_random_steps(region, levels):
    """2000 steps, the hand's target jumping to random points of a larger box (most of them outside the region), at
    the Panda's full joint speeds: the rows hold the margin to first order, and the second-order residue of a step
    (up to 3 mm here) stays within a 5 mm margin, so the hand never leaves the region; it does reach the faces;
    without the barrier it leaves (the check could fail)."""
    robot = panda()
    worst = {}
    for with_barrier in (True, False):
        rng = np.random.default_rng(4)
        hand = FrameTask(robot, "panda_hand", rows="position")
        barrier = FrameRegion(robot, "panda_hand", region, gain=0.5, margin=0.005)
        hard = [JointPositionLimits(robot), VelocityLimits(robot)] + ([barrier] if with_barrier else [])
        posture = PostureTask(robot, np.array(PANDA_Q0), weight=1e-3)
        problem = (
            Problem(robot, [Level(tasks=[hand, posture], constraints=hard)])
            if levels == 1
            else Problem(robot, [Level(constraints=hard), Level(tasks=[hand]), Level(tasks=[posture])])
        )
        state = _start_inside(robot)
        low = np.inf
        for k in range(2000):
            if k % 40 == 0:
                hand.set_target(position=rng.uniform([0.0, -0.5, 0.1], [0.8, 0.5, 0.9]))
            result = problem.solve(state, DT)
            assert result.status in ("ok", "relaxed"), result.message  # relaxed: recovering a sub-mm overshoot
            state.update(pin.integrate(robot.model, state.q, result.dq))
            low = min(low, float(barrier.distances(state)[0].min()) + barrier.margin)  # inside the region itself
        worst[with_barrier] = low
    assert 0.0 <= worst[True] < 0.01 and worst[False] < -0.05, worst


def test_a_frame_outside_is_brought_back_and_named():
    robot = panda()
    state = _start_inside(robot)
    barrier = FrameRegion(robot, "panda_hand", RegionBox([0.35, -1, -1], [1, 1, 1]), gain=0.5)  # 4.3 cm outside
    problem = Problem(
        robot, [Level(tasks=[PostureTask(robot, np.array(PANDA_Q0), weight=1e-3)], constraints=[barrier])]
    )
    result = problem.solve(state, DT)
    assert result.status == "relaxed" and result.conflicts == ("region:panda_hand:x_min",)
    h0 = barrier.distances(state)[0][0]
    state.update(pin.integrate(robot.model, state.q, result.dq))
    assert barrier.distances(state)[0][0] == pytest.approx(0.5 * h0, abs=1e-3)  # half the way back in one step


def test_regions_are_checked():
    robot = panda()
    with pytest.raises(InputError, match="lower ≤ upper"):
        FrameRegion(robot, "panda_hand", RegionBox([1, 0, 0], [0, 1, 1]))
    with pytest.raises(InputError, match="no finite side"):
        FrameRegion(robot, "panda_hand", RegionBox([-np.inf] * 3, [np.inf] * 3))
    with pytest.raises(InputError, match="half angle"):
        FrameRegion(robot, "panda_hand", RegionCone([0, 0, 0], [0, 0, 1], 2.0))
    with pytest.raises(InputError, match="axis must not be zero"):
        FrameRegion(robot, "panda_hand", RegionCone([0, 0, 0], [0, 0, 0], 0.5))
    with pytest.raises(InputError, match=r"gain γ must be in \(0, 1\]"):
        FrameRegion(robot, "panda_hand", BOX, gain=1.5)
    with pytest.raises(InputError, match="RegionBox or a RegionCone"):
        FrameRegion(robot, "panda_hand", (0, 1))  # type: ignore[arg-type]
