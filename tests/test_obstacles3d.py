"""3D obstacles at run time on the Panda: a sphere flying at the arm, and the arm folding onto itself.

- Moving obstacle: a sphere moves at 0.4 m/s straight through the elbow region while the hand holds
  its pose. The simulation moves the sphere every sample and hands it to ``controller.set_obstacles``;
  qp and hqp keep every link at least d_s − 1e-3 m away (the damper feeds the sphere's velocity
  forward), the pseudoinverse baseline is hit.
- Self-collision: the hand's reference follows the hand along the joint-space line from q0 to a
  folding posture where the hand would sink into panda_link1. With self-collision pairs from the SRDF
  the hand stays d_s away from panda_link1; without them the same controller drives it into the link.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpik.collision import CoalDistanceModel, coal_distance_factory
from qpik.constraints.damper import SELF_SAFETY_DISTANCE
from qpik.geometry import Sphere
from qpik.paths import WaypointsPath
from qpik.presets import controller_class
from qpik.presets.qp import QPController
from qpik.scenarios.arms import PANDA_Q0, panda, panda_srdf
from qpik.scenarios.base import Scenario
from qpik.simulation import simulate
from qpik.state import KinematicState

Q0 = np.array(PANDA_Q0)
#: a folding posture: the hand sinks 0.036 m into panda_link1 (its fingers 0.06 m)
Q_FOLD = np.array([0.0, 0.0, 0.0, -3.0, 0.0, 1.0, 0.785])
D_S = 0.02
SPEED = 0.4  # [m/s]


def panda_scene(path, obstacles, task_type="pose", distance_model=None) -> Scenario:
    robot = panda()
    return Scenario(
        name="panda-test",
        description="Panda test scene",
        robot=robot,
        q0=Q0,
        end_effector="panda_hand",
        task_type=task_type,
        path=path,
        obstacles=tuple(obstacles),
        links=tuple(robot.chain_segments("panda_hand")),
        control_points=(),
        tolerance=1.0,
        distance_model=distance_model or coal_distance_factory(),
    )


def frame_position(robot, q, frame):
    state = KinematicState(robot, q)
    return state.frame_position(robot.frame_id(frame))


def obstacle_clearance(scenario, trajectory) -> np.ndarray:
    """Smallest link-to-obstacle distance per sample [m], the obstacles moved as in the run."""
    model = CoalDistanceModel(scenario.robot, scenario.obstacles)
    state = KinematicState(scenario.robot, scenario.q0)
    out = []
    for k, q in enumerate(trajectory.q):
        model.set_obstacles([o.moved(np.asarray(o.velocity) * scenario.dt * k) for o in scenario.obstacles])
        state.update(q)
        out.append(model.evaluate(state, with_rows=False).d.min())
    return np.array(out)


class RecordingQP(QPController):
    """The qp controller, noting the obstacles it is handed."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.received: list[np.ndarray] = []

    def set_obstacles(self, obstacles) -> None:
        self.received.append(np.array(obstacles[0].center))
        super().set_obstacles(obstacles)


@pytest.fixture(scope="module")
def flying_ball() -> Scenario:
    robot = panda()
    hand = frame_position(robot, Q0, "panda_hand")
    elbow = frame_position(robot, Q0, "panda_link4")
    # starts 0.35 m beside the elbow, ends 0.25 m on the other side: its path crosses the elbow and link 3
    ball = Sphere("ball", center=elbow + np.array([0.0, 0.35, 0.0]), radius=0.05, velocity=(0.0, -SPEED, 0.0))
    hold = WaypointsPath([hand, hand + np.array([0.0, 0.0, 1e-4])], samples=150, dt=0.01)
    return panda_scene(hold, [ball])


def test_flying_ball_hits_the_baseline(flying_ball):
    trajectory = simulate(controller_class("pinv")(flying_ball, {}, None), flying_ball)
    assert obstacle_clearance(flying_ball, trajectory).min() < -0.05


def test_moving_obstacle_is_handed_to_the_controller_and_avoided(flying_ball):
    controller = RecordingQP(flying_ball, {"d_s": D_S}, None)
    trajectory = simulate(controller, flying_ball)
    assert trajectory.completed_steps == flying_ball.samples
    # moved every sample by v·dt, and the controller was told where it is when each step starts (with θ(k − 1):
    # the dampers feed its motion over the step forward), the record pairing θ(k) with where it is at the end
    start = flying_ball.obstacles[0].center
    expected = start + np.outer(np.arange(0, flying_ball.samples), [0.0, -SPEED * flying_ball.dt, 0.0])
    np.testing.assert_allclose(np.array(controller.received), expected, atol=1e-12)
    clearance = obstacle_clearance(flying_ball, trajectory)
    assert clearance.min() >= D_S - 1e-3
    np.testing.assert_allclose(clearance, trajectory.clearance_links, atol=1e-9)
    # the sphere came close (the dampers had work to do) and the hand held its pose meanwhile
    assert clearance.min() < D_S + 5e-3
    assert trajectory.tracking_error.max() < 2e-3


def test_moving_obstacle_is_avoided_by_hqp(flying_ball):
    trajectory = simulate(controller_class("hqp")(flying_ball, {"d_s": D_S}, None), flying_ball)
    assert obstacle_clearance(flying_ball, trajectory).min() >= D_S - 1e-3


def fold_scene(self_collision: bool) -> Scenario:
    """The hand's reference: its positions along q0 → Q_FOLD (a straight line in joint space)."""
    robot = panda()
    points = [frame_position(robot, Q0 + s * (Q_FOLD - Q0), "panda_hand") for s in np.linspace(0.0, 1.0, 30)]
    # a far sphere keeps one obstacle pair in both runs: only the self pairs differ
    far = Sphere("far", center=(0.0, 0.8, 0.5), radius=0.05)
    model = coal_distance_factory(self_collision=self_collision, srdf=panda_srdf())
    return panda_scene(WaypointsPath(points, samples=150, dt=0.01), [far], "position", model)


def hand_to_link1(trajectory) -> np.ndarray:
    """Distance between the hand's collision body and panda_link1's per sample [m]."""
    robot = panda()
    model = CoalDistanceModel(robot, (), bodies=(), self_collision=True, srdf=panda_srdf())
    pair = model.names.index("panda_link1/panda_hand")
    state = KinematicState(robot, Q0)
    out = []
    for q in trajectory.q:
        state.update(q)
        out.append(model.evaluate(state, with_rows=False).d[pair])
    return np.array(out)


def test_folding_posture_makes_the_hand_hit_link1():
    robot = panda()
    model = CoalDistanceModel(robot, (), bodies=(), self_collision=True, srdf=panda_srdf())
    state = KinematicState(robot, Q_FOLD)
    assert model.evaluate(state, with_rows=False).d[model.names.index("panda_link1/panda_hand")] < -0.03


@pytest.mark.parametrize("controller", ["qp", "hqp"])
def test_self_collision_pairs_stop_the_fold(controller):
    scene = fold_scene(self_collision=True)
    params = {"d_s": D_S, "d_s_self": D_S, "d_infl": 0.1, "xi": 0.04}
    trajectory = simulate(controller_class(controller)(scene, params, None), scene)
    assert trajectory.completed_steps == scene.samples
    distance = hand_to_link1(trajectory)
    assert distance.min() >= D_S - 1e-3
    assert distance.min() < D_S + 5e-3  # it was stopped, not just never near
    assert trajectory.clearance_links.min() >= D_S - 1e-3  # every self pair (and the far sphere)
    assert trajectory.tracking_error[-1] > 0.03  # the hand could not reach the folded reference
    # self pairs have their own, smaller safety distance by default (d_s_self = 5 mm): held there instead
    default = simulate(controller_class(controller)(scene, {"d_s": D_S, "d_infl": 0.1, "xi": 0.04}, None), scene)
    held = hand_to_link1(default).min()
    assert SELF_SAFETY_DISTANCE - 1e-3 <= held < D_S - 1e-3


def test_without_self_collision_the_same_fold_collides():
    scene = fold_scene(self_collision=False)
    trajectory = simulate(controller_class("qp")(scene, {"d_s": D_S, "d_infl": 0.1, "xi": 0.04}, None), scene)
    assert hand_to_link1(trajectory).min() < -0.03
    assert trajectory.tracking_error[-1] < 2e-3
