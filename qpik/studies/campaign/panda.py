"""The Panda campaign's random problems: seeded circle targets with a sphere near the path.

Each problem i (generator ``numpy.random.default_rng([seed, i])``) is a panda-sphere-like scene: the
Panda (fingers locked, 7 DoF) starts at q0 = [0, −0.785, 0, −2.356, 0, 1.571, 0.785] and holds the
hand's orientation (pose task on panda_hand) along a horizontal circle through the hand's start,
radius r ~ U(0.05, 0.12) m, start angle ~ U(0, 2π), either direction, 300 samples of dt = 0.01 s
(one full turn). A sphere of radius ρ ~ U(0.03, 0.06) m is placed near a path sample k* ~ U(60, 240):
its surface is s ~ U(−0.02, 0.04) m from that sample (s < 0: the path enters it), in a uniformly
random direction. A draw is redrawn when the arm at q0 is closer than 0.05 m to the sphere. Distances
are coal's on the convex hulls, self-collision pairs from the SRDF on (as in panda-sphere).
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from qpik.collision import CoalDistanceModel, coal_distance_factory, obstacle_shape
from qpik.exceptions import InputError
from qpik.geometry import Sphere
from qpik.paths import CirclePath
from qpik.scenarios.arms import PANDA_Q0, PAPER_METHODS_3D, panda, panda_srdf
from qpik.scenarios.base import Scenario
from qpik.state import KinematicState

#: the scene's controller settings, given to every controller that has them
SETTINGS = {"d_s": 0.02, "d_infl": 0.10, "xi": 0.04}
#: tracking error allowed for success [m] (the path may cross the sphere, so the hand must leave it)
TOLERANCE = 0.12
#: samples per problem (one full turn, dt = 0.01 s)
SAMPLES = 300
#: smallest distance [m] of the arm at q0 to the sphere; closer draws are redrawn
START_CLEARANCE = 0.05


@dataclass(frozen=True)
class Problem:
    """One seeded problem: the circle and the sphere (metres, radians)."""

    index: int
    center: tuple[float, float, float]
    radius: float
    start_angle: float
    arc: float
    sphere_center: tuple[float, float, float]
    sphere_radius: float
    draws: int


def hand_start() -> np.ndarray:
    """The Panda hand's position at q0 [m]."""
    robot = panda()
    return KinematicState(robot, np.array(PANDA_Q0)).frame_position(robot.frame_id("panda_hand"))


def problem_scenario(problem: Problem, task_type: str = "pose") -> Scenario:
    """The problem as a scenario (raises InputError when the path leaves the arm's reach).

    ``task_type`` "pose" (the campaign's: the hand holds its orientation) or "position" (the orientation free).
    """
    if task_type not in ("pose", "position"):
        raise InputError(f"Panda campaign: task_type must be 'pose' or 'position', got {task_type!r}")
    robot = panda()
    path = CirclePath(
        center=np.array(problem.center),
        radius=problem.radius,
        start_angle=problem.start_angle,
        arc=problem.arc,
        samples=SAMPLES,
        dt=0.01,
    )
    return Scenario(
        name=f"panda-random-{problem.index}",
        description="random Panda problem",
        robot=robot,
        q0=np.array(PANDA_Q0),
        end_effector="panda_hand",
        task_type=task_type,
        path=path,
        obstacles=(Sphere("sphere", center=np.array(problem.sphere_center), radius=problem.sphere_radius),),
        links=tuple(robot.chain_segments("panda_hand")),
        control_points=(
            robot.body_point("panda_link4"),
            robot.body_point("panda_link6"),
            robot.body_point("panda_hand"),
        ),
        tolerance=TOLERANCE,
        controller={"type": "qp", **SETTINGS, **PAPER_METHODS_3D},
        distance_model=coal_distance_factory(self_collision=True, srdf=panda_srdf()),
    )


def draw(seed: int, index: int, max_draws: int = 50) -> Problem:
    """Problem ``index`` of campaign ``seed`` (redrawn until the start is clear and the path reachable)."""
    rng = np.random.default_rng([seed, index])
    h0 = hand_start()
    robot = panda()
    state = KinematicState(robot, np.array(PANDA_Q0))
    for attempt in range(1, max_draws + 1):
        r = rng.uniform(0.05, 0.12)
        a0 = rng.uniform(0.0, 2 * np.pi)
        arc = 2 * np.pi * rng.choice([-1.0, 1.0])
        center = h0 - r * np.array([np.cos(a0), np.sin(a0), 0.0])
        k = rng.integers(60, 241)
        angle = a0 + arc * k / SAMPLES
        point = center + r * np.array([np.cos(angle), np.sin(angle), 0.0])
        rho = float(rng.uniform(0.03, 0.06))
        gap = rng.uniform(-0.02, 0.04)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        sphere = Sphere("sphere", center=point + (rho + gap) * u, radius=rho)
        if CoalDistanceModel(robot, [sphere]).evaluate(state, with_rows=False).d.min() < START_CLEARANCE:
            continue
        problem = Problem(index, tuple(center), float(r), float(a0), float(arc), tuple(sphere.center3), rho, attempt)
        try:
            problem_scenario(problem)
        except InputError:
            continue
        return problem
    raise InputError(f"problem {index}: no valid draw in {max_draws} attempts")


def hand_on_path_clearance(problem: Problem) -> np.ndarray:
    """The sphere's distance to the hand's own body placed exactly on the path, per sample (samples + 1,) [m].

    The bodies rigid with the hand frame (every collision body on its parent joint: link 7, the hand, the
    locked fingers) are placed where exact tracking puts them, the hand frame at the path's sample with the
    start orientation held, and measured to the sphere with coal on their convex hulls, as the controllers
    measure them. Where this is below d_s no controller that holds the orientation and keeps d_s can
    track the sample exactly: its error there is at least d_s minus this clearance, whatever the schedule.
    """
    robot = panda()
    model, geometry = robot.model, robot.collision_model
    if geometry is None:
        raise InputError("hand_on_path_clearance: the Panda was loaded without its collision bodies")
    hand = robot.frame_id("panda_hand")
    data, gdata = model.createData(), geometry.createData()
    pin.framesForwardKinematics(model, data, np.array(PANDA_Q0))
    pin.updateGeometryPlacements(model, data, geometry, gdata)
    start = data.oMf[hand]
    joint = model.frames[hand].parentJoint
    rigid = [
        (obj.geometry, start.actInv(gdata.oMg[g]))
        for g, obj in enumerate(geometry.geometryObjects)
        if obj.parentJoint == joint
    ]
    path = problem_scenario(problem).path
    sphere, sphere_placement = obstacle_shape(Sphere("sphere", center=np.array(problem.sphere_center),
                                                     radius=problem.sphere_radius))  # fmt: skip
    request = coal.DistanceRequest()
    out = np.empty(path.samples + 1)
    for k in range(path.samples + 1):
        position, rotation = path.at(float(k))
        placed = pin.SE3(rotation @ start.rotation, position)
        # a fresh result per call: coal 3 keeps a reused result's stale minimum after a penetrating call
        out[k] = min(
            coal.distance(shape, placed * offset, sphere, sphere_placement, request, coal.DistanceResult())
            for shape, offset in rigid
        )
    return out
