"""The random scenes of a planar campaign: drawn per (seed, index), classified by the reachability test.

Protocol (docs/experiments_sweep.md): scene i of a campaign with seed s draws, from its own generator
``numpy.random.default_rng((s, i))`` (so a scene does not depend on how many others there are, nor on
which worker runs it):

- the restriction circle's centre C, uniform in a square of half-width ``center_halfwidth`` [m]
  around the base scene's centre (the paper's C = (2√3, 2));
- its radius r, uniform in ``radius`` [m], and the path radius R = r + g with g uniform in ``gap`` [m]
  (the paper: r = 1, R = 2, so g = l5 = 1);
- the start angle α0, uniform in [0, 2π) (the paper: α0 = 0); the path is the paper's eq. 4.2,
  M_E,ref(k) = C + R (cos(α0 + kΔα), sin(α0 + kΔα)), counter-clockwise over ``arc`` in ``samples`` steps;
- the start configuration: θ0 (the paper's) moved by damped least squares until M_E sits on the
  path's start M_E,ref(0), then a random self-motion: a joint-space direction v ~ N(0, I) projected
  on the null space of J_E at every sub-step, P v / ‖P v‖ (P = I − J⁺J), walked for a length m
  uniform in ``self_motion`` [rad], with Newton corrections that keep M_E on M_E,ref(0).

Each scene is then classified by the geometric test of :mod:`qpik.studies.campaign.reach` (no
controller involved); every controller runs on the scenes that pass it
(:mod:`qpik.studies.campaign.run`); success rates get 95% Wilson score intervals and the metrics
their medians (:mod:`qpik.studies.campaign.statistics`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError
from qpik.geometry import Circle
from qpik.paths import CirclePath, Reference
from qpik.scenarios.base import Scenario
from qpik.state import KinematicState
from qpik.studies.campaign.reach import (
    GEOMETRY_TOL,
    Reachability,
    arm_geometry,
    chain_points,
    classify_points,
    path_points,
    planar_circle,
)


@dataclass(frozen=True)
class CampaignConfig:
    """The random draw of a campaign (ranges are uniform, [low, high]).

    Attributes:
        scenes: number of scenes.
        seed: the campaign's seed; scene i uses ``default_rng((seed, i))``.
        base: planar base scene (robot, θ0, task) by name or file.
        center_halfwidth: half-width of the square of circle centres around the base scene's centre [m].
        radius: range of the circle radius r [m].
        gap: range of R − r, the path's distance outside the circle [m].
        self_motion: range of the length of the random self-motion of q0 [rad].
        arc: signed arc of the path [rad] (2π: a full counter-clockwise turn).
        samples: control steps per scene.
    """

    scenes: int = 200
    seed: int = 2026
    base: str = "paper"
    center_halfwidth: float = 2.0
    radius: tuple[float, float] = (0.6, 1.4)
    gap: tuple[float, float] = (0.7, 1.3)
    self_motion: tuple[float, float] = (0.0, 1.0)
    arc: float = 2 * math.pi
    samples: int = 360

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"a campaign's seed must be a whole number ≥ 0, got {self.seed!r}")
        if self.scenes < 1:
            raise InputError(f"a campaign needs at least one scene, got {self.scenes}")
        for name in ("radius", "gap", "self_motion"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and 0 <= low <= high):
                raise InputError(f"campaign {name} must be a range 0 ≤ low ≤ high, got {(low, high)}")
        if self.radius[0] <= 0 or self.gap[0] <= 0:
            raise InputError("campaign radius and gap ranges must be positive")
        if self.samples < 1 or not math.isfinite(self.arc) or self.arc == 0:
            raise InputError(f"campaign path needs samples ≥ 1 and a non-zero arc, got {self.samples}, {self.arc}")


@dataclass(frozen=True)
class Scene:
    """One random scene (plain data: it pickles, and rebuilds its Scenario anywhere).

    Attributes:
        index: position in the campaign.
        center: circle centre C (x, y) [m].
        radius: circle radius r [m].
        path_radius: R [m].
        alpha0: start angle α0 [rad].
        self_motion: length of the random self-motion [rad].
        q0: start configuration [rad].
        reach: the reachability verdict.
    """

    index: int
    center: tuple[float, float]
    radius: float
    path_radius: float
    alpha0: float
    self_motion: float
    q0: tuple[float, ...]
    reach: Reachability = field(default_factory=lambda: Reachability(True))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "index": self.index,
            "center": list(self.center),
            "radius": self.radius,
            "path_radius": self.path_radius,
            "alpha0": self.alpha0,
            "alpha0_deg": math.degrees(self.alpha0),
            "self_motion": self.self_motion,
            "q0": list(self.q0),
            "feasible": self.reach.feasible,
            "reach": self.reach.to_dict(),
        }


@functools.lru_cache(maxsize=4)
def base_scenario(name: str) -> Scenario:
    """The base scene (loaded once per process)."""
    from qpik.scenarios import load_scenario

    scenario = load_scenario(name)
    circle_path(scenario)
    planar_circle(scenario)
    return scenario


def circle_path(scenario: Scenario) -> CirclePath:
    """The circle path of a campaign's base scene.

    Raises:
        InputError: the scene's path is not a circle.
    """
    if not isinstance(scenario.path, CirclePath):
        raise InputError(
            f"a campaign needs a base scene with a circle path; {scenario.name!r} has {type(scenario.path).__name__}"
        )
    return scenario.path


def scene_path(base: Scenario, scene: Scene, config: CampaignConfig) -> CirclePath:
    """The reference path of ``scene`` (the paper's eq. 4.2 with the scene's C, R and α0)."""
    return dataclasses.replace(
        circle_path(base),
        center=np.array([scene.center[0], scene.center[1], float(circle_path(base).center[2])]),
        radius=scene.path_radius,
        start_angle=scene.alpha0,
        arc=config.arc,
        samples=config.samples,
    )


def classify_scene(config: CampaignConfig, scene: Scene, steps: int | None = None) -> Reachability:
    """The reachability verdict of ``scene`` (no Scenario is built: one that leaves the reach is refused)."""
    base = base_scenario(config.base)
    path = scene_path(base, scene, config)
    chain = chain_points(base, np.array(scene.q0))
    return classify_points(
        arm_geometry(base), np.array(scene.center), scene.radius, path_points(path, steps), chain, path.arc_deg
    )


def scene_scenario(base: Scenario, scene: Scene, config: CampaignConfig) -> Scenario:
    """The Scenario of ``scene``: ``base`` with the scene's circle, path and q0.

    Raises:
        InputError: the path leaves the arm's reach (Scenario refuses it; such scenes are infeasible).
    """
    path = scene_path(base, scene, config)
    circle = base.obstacles[0]
    obstacle = Circle(circle.name, center=np.array(scene.center), radius=scene.radius)
    return dataclasses.replace(
        base,
        name=f"{base.name}-campaign-{config.seed}-{scene.index:04d}",
        description=f"random scene {scene.index} of campaign seed {config.seed} on {base.name}",
        q0=np.array(scene.q0),
        path=path,
        obstacles=(obstacle,),
    )


def _target_reference(position: np.ndarray, alpha: float) -> Reference:
    return Reference(k=0, t=0.0, position=np.asarray(position, dtype=float), angle=alpha)


def reach_point(
    scenario: Scenario, q: np.ndarray, target: np.ndarray, alpha: float, iterations: int = 200
) -> tuple[np.ndarray, float]:
    """Move the end-effector of ``scenario`` from ``q`` onto ``target`` by damped least squares.

    The target is approached along a straight line in sub-steps of ≤ 0.25 m, each followed by
    damped Newton iterations δq = Jᵀ(JJᵀ + λ²I)⁻¹ e (λ = 0.05), then polished with λ → 0.

    Returns:
        (q, error): the configuration and the remaining task error norm [m].
    """
    from qpik.controllers.pinv import damped_pinv

    task = scenario.task()
    state = KinematicState(scenario.robot, q)
    frame = scenario.robot.frame_id(scenario.end_effector)
    start = state.frame_position(frame)
    target = np.asarray(target, dtype=float)
    n_sub = max(1, math.ceil(float(np.linalg.norm(target - start)) / 0.25))
    error = float("inf")
    for s in range(1, n_sub + 1):
        task.target_position = _target_reference(start + (target - start) * s / n_sub, alpha).position
        last = s == n_sub
        for _ in range(iterations if last else 20):
            e = task.error(state)
            error = float(np.linalg.norm(e))
            if error < (1e-12 if last else 1e-6):
                break
            damping = 0.05 if error > 1e-3 else 0.0
            try:
                dq = damped_pinv(task.jacobian(state), damping) @ e
            except np.linalg.LinAlgError:
                dq = damped_pinv(task.jacobian(state), 0.05) @ e
            state.update(pin.integrate(scenario.robot.model, state.q, dq))
    return np.array(state.q), error


def self_motion(
    scenario: Scenario, q: np.ndarray, direction: np.ndarray, length: float, alpha: float, step: float = 0.02
) -> np.ndarray:
    """Walk ``length`` [rad] through the null space of the task from ``q`` (M_E stays where it is).

    Each sub-step moves by ``step`` along P v / ‖P v‖ (P = I − J⁺J, the null-space projector of the
    paper's eq. 2.1), then two Newton iterations put the end-effector back on its start position.
    """
    from qpik.controllers.pinv import damped_pinv

    if length <= 0:
        return np.array(q)
    task = scenario.task()
    state = KinematicState(scenario.robot, q)
    frame = scenario.robot.frame_id(scenario.end_effector)
    task.target_position = state.frame_position(frame)  # the end-effector stays where it is
    model = scenario.robot.model
    n_sub = max(1, math.ceil(length / step))
    h = length / n_sub
    for _ in range(n_sub):
        J = task.jacobian(state)
        try:
            P = np.eye(model.nv) - damped_pinv(J) @ J
        except np.linalg.LinAlgError:
            break
        d = P @ direction
        norm = float(np.linalg.norm(d))
        if norm < 1e-9:
            break
        state.update(pin.integrate(model, state.q, h * d / norm))
        for _ in range(2):
            e = task.error(state)
            try:
                state.update(pin.integrate(model, state.q, damped_pinv(task.jacobian(state)) @ e))
            except np.linalg.LinAlgError:
                break
    return np.array(state.q)


def draw_scene(config: CampaignConfig, index: int) -> Scene:
    """Scene ``index`` of the campaign (deterministic in (seed, index)), classified."""
    base = base_scenario(config.base)
    rng = np.random.default_rng((config.seed, index))
    c0 = planar_circle(base).center3[:2]
    center = c0 + rng.uniform(-config.center_halfwidth, config.center_halfwidth, size=2)
    radius = float(rng.uniform(*config.radius))
    path_radius = radius + float(rng.uniform(*config.gap))
    alpha0 = float(rng.uniform(0.0, 2 * math.pi))
    length = float(rng.uniform(*config.self_motion))
    direction = rng.normal(size=base.robot.nv)
    scene = Scene(
        index=index,
        center=(float(center[0]), float(center[1])),
        radius=radius,
        path_radius=path_radius,
        alpha0=alpha0,
        self_motion=length,
        q0=tuple(float(v) for v in base.q0),
    )
    arm = arm_geometry(base)
    start = center + path_radius * np.array([math.cos(alpha0), math.sin(alpha0)])
    distance = float(np.linalg.norm(start - arm.base))
    if arm.inner_reach - GEOMETRY_TOL <= distance <= arm.reach - 1e-6:
        z = float(circle_path(base).center[2])
        q, _ = reach_point(base, base.q0, np.array([start[0], start[1], z]), alpha0)
        q = self_motion(base, q, direction, length, alpha0)
        scene = dataclasses.replace(scene, q0=tuple(float(v) for v in q))
    return dataclasses.replace(scene, reach=classify_scene(config, scene))


def replace_reach(config: CampaignConfig, scene: Scene, steps: int | None) -> Scene:
    """``scene`` classified again for its first ``steps`` samples."""
    return dataclasses.replace(scene, reach=classify_scene(config, scene, steps))


def draw_scenes(config: CampaignConfig) -> list[Scene]:
    """All the campaign's scenes, classified."""
    return [draw_scene(config, i) for i in range(config.scenes)]
