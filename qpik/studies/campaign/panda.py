"""The Panda campaign's random problems: seeded circle targets with a sphere near the path.

Each problem i (generator ``numpy.random.default_rng([seed, i])``) is a panda-sphere-like scene: the
Panda (fingers locked, 7 DoF) starts at q0 = [0, −0.785, 0, −2.356, 0, 1.571, 0.785] and holds the
hand's orientation (pose task on panda_hand) along a horizontal circle through the hand's start,
radius r ~ U(0.05, 0.12) m, start angle ~ U(0, 2π), either direction, 300 samples of dt = 0.01 s
(one full turn). A sphere of radius ρ ~ U(0.03, 0.06) m is placed near a path sample k* ~ U(60, 240):
its surface is s ~ U(−0.02, 0.04) m from that sample (s < 0: the path enters it), in a uniformly
random direction. A draw is redrawn when the arm at q0 is closer than 0.05 m to the sphere. Distances
are coal's on the convex hulls, self-collision pairs from the SRDF on (as in panda-sphere).

The moving-blocker variant (``blocker="moving"``) keeps every problem's circle and sphere and makes the
sphere cross the path: it moves horizontally, across the path's tangent at k*, at a speed ~ U(0.2, 0.4) m/s
(generator ``default_rng([seed, i, 1])``, so the static problems are unchanged), and passes through its static
place at the time the clock's reference reaches k*; before and after it is away from the path. Its
direction's sign is the one that starts it farther from the arm.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from qpik.collision import CoalDistanceModel, coal_distance_factory
from qpik.distances import obstacle_velocity3
from qpik.exceptions import InputError
from qpik.geometry import Sphere
from qpik.paths import CirclePath
from qpik.rigid import frame_body_clearance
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
    #: the path sample k* the sphere was placed near
    crossing: int = 0
    #: the moving blocker's velocity (blocker="moving") [m/s]
    blocker_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)


#: the kinds of blocker a problem can have
BLOCKERS = ("static", "moving")
#: the moving blocker's speed range [m/s]
BLOCKER_SPEED = (0.2, 0.4)


def hand_start() -> np.ndarray:
    """The Panda hand's position at q0 [m]."""
    robot = panda()
    return KinematicState(robot, np.array(PANDA_Q0)).frame_position(robot.frame_id("panda_hand"))


def problem_scenario(problem: Problem, task_type: str = "pose", blocker: str = "static") -> Scenario:
    """The problem as a scenario (raises InputError when the path leaves the arm's reach).

    ``task_type`` "pose" (the campaign's: the hand holds its orientation) or "position" (the orientation free);
    ``blocker`` "static" (the campaign's sphere) or "moving" (it crosses the path at k*, module doc).
    """
    if task_type not in ("pose", "position"):
        raise InputError(f"Panda campaign: task_type must be 'pose' or 'position', got {task_type!r}")
    if blocker not in BLOCKERS:
        raise InputError(f"Panda campaign: blocker must be 'static' or 'moving', got {blocker!r}")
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
        obstacles=(blocker_sphere(problem, blocker == "moving"),),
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


def blocker_sphere(problem: Problem, moving: bool = False) -> Sphere:
    """The problem's sphere: at rest, or moving so that it is at its static place when the clock's reference
    reaches the crossing sample (its position at t = 0 then)."""
    center = np.array(problem.sphere_center)
    if not moving:
        return Sphere("sphere", center=center, radius=problem.sphere_radius)
    velocity = np.array(problem.blocker_velocity)
    return Sphere("sphere", center=center - velocity * problem.crossing * 0.01, radius=problem.sphere_radius,
                  velocity=velocity)  # fmt: skip


def _blocker_velocity(seed: int, problem: Problem) -> tuple[float, float, float]:
    """The moving blocker's velocity: horizontal, across the path's tangent at the crossing sample, its speed
    drawn from ``default_rng([seed, index, 1])``, its sign the one that starts it farther from the arm."""
    rng = np.random.default_rng([seed, problem.index, 1])
    speed = rng.uniform(*BLOCKER_SPEED)
    angle = problem.start_angle + problem.arc * problem.crossing / SAMPLES
    across = np.array([np.cos(angle), np.sin(angle), 0.0])  # the radius: horizontal, across the tangent
    robot = panda()
    state = KinematicState(robot, np.array(PANDA_Q0))
    best, clearance = across * speed, -np.inf
    for sign in (1.0, -1.0):
        velocity = sign * speed * across
        trial = dataclasses.replace(problem, blocker_velocity=tuple(velocity))
        d = CoalDistanceModel(robot, [blocker_sphere(trial, True)]).evaluate(state, with_rows=False).d.min()
        if d > clearance:
            best, clearance = velocity, d
    return (float(best[0]), float(best[1]), float(best[2]))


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
        problem = Problem(index, tuple(center), float(r), float(a0), float(arc), tuple(sphere.center3), rho, attempt,
                          int(k))  # fmt: skip
        try:
            problem_scenario(problem)
        except InputError:
            continue
        return dataclasses.replace(problem, blocker_velocity=_blocker_velocity(seed, problem))
    raise InputError(f"problem {index}: no valid draw in {max_draws} attempts")


def path_body_clearance(scenario: Scenario, frame: str | None = None) -> np.ndarray:
    """The obstacles' distance to the bodies rigid with ``frame`` placed exactly on the scenario's path, per sample
    (samples + 1,) [m] (:func:`qpik.rigid.frame_body_clearance`).

    The frame (default the scenario's end effector) is placed where exact tracking puts it: at each path sample,
    with its orientation at q0 turned by the path's rotation (what a pose task asks); obstacles that move are taken
    where they are at that sample (velocity × k dt). Where this is below d_s, no controller that holds the pose and
    keeps d_s can track the sample exactly: its error there is at least d_s minus this clearance.
    """
    frame = frame or scenario.end_effector
    robot = scenario.robot
    start = KinematicState(robot, scenario.q0).frame_placement(robot.frame_id(frame))
    path = scenario.path
    poses = []
    for k in range(path.samples + 1):
        position, rotation = path.at(float(k))
        poses.append(pin.SE3(rotation @ start.rotation, position))
    obstacles = list(scenario.obstacles)
    velocities = [obstacle_velocity3(o) for o in obstacles]
    if any(np.any(v) for v in velocities):
        moved = [[o.moved(v * path.dt * k) for o, v in zip(obstacles, velocities, strict=True)]
                 for k in range(path.samples + 1)]  # fmt: skip
        return frame_body_clearance(robot, frame, poses, moved)
    return frame_body_clearance(robot, frame, poses, obstacles)


def hand_on_path_clearance(problem: Problem) -> np.ndarray:
    """The sphere's distance to the hand's own body placed exactly on the path, per sample (samples + 1,) [m].

    The bodies rigid with the hand frame (every collision body on its parent joint: link 7, the hand, the
    locked fingers) are placed where exact tracking puts them, the hand frame at the path's sample with the
    start orientation held, and measured to the sphere with coal on their convex hulls, as the controllers
    measure them (:func:`path_body_clearance`). Where this is below d_s no controller that holds the orientation
    and keeps d_s can track the sample exactly: its error there is at least d_s minus this clearance, whatever
    the schedule.
    """
    return path_body_clearance(problem_scenario(problem), "panda_hand")
