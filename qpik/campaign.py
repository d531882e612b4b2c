"""A randomised campaign on the planar arm: many random scenes, success rates with confidence intervals.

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

Each scene is then classified by :func:`classify` (a geometric test, no controller involved) and every
controller runs on the scenes that pass it; success rates get 95% Wilson score intervals
(:func:`wilson_interval`) and the metrics their medians.

Reachability test (:func:`classify`). The arm is a chain of total length L fixed at its base A (J1);
no configuration with every link outside the disc can have M_E farther from A than the shortest path
from A to M_E that stays outside the disc *in the chain's homotopy class* (a taut string, "rope
length"). The class is fixed by the start configuration (links cannot cross the disc) and is measured
by the winding Δφ: the angle about C swept from A to M_E along the chain, Δφ = Σ_i ∠(p_{i+1} − C, p_i − C).
When M_E moves along the path its angle about C changes by the path's own unwrapped angle, so
Δφ(k) = Δφ(0) + (φ_B(k) − φ_B(0)). With ρ_A = ‖A − C‖, ρ_B = ‖M_E − C‖, β = arccos(r/ρ) and
t = √(ρ² − r²), the shortest such path has length

    ℓ(Δφ) = √(ρ_A² + ρ_B² − 2 ρ_A ρ_B cos Δφ)            if |Δφ| ≤ β_A + β_B (straight),
    ℓ(Δφ) = t_A + t_B + r (|Δφ| − β_A − β_B)              otherwise (tangent, arc, tangent),

and sample k is out of reach when ℓ(Δφ(k)) > L. On the paper's scene this gives exactly THEORY §1's
bounds: G1 reaches 360° counter-clockwise but only ≈122° clockwise; G2 ≈101° CCW and ≈241° CW. The
test also rejects scenes where the disc covers the base (J1 or the pedestal), where the start of the
path is out of reach (‖M_E,ref(0) − A‖ outside [r_in, L], r_in = max(0, 2 max l_i − L)), where a link
of the start configuration is inside the disc, and where the path leaves the workspace annulus
(‖M_E,ref(k) − A‖ outside [r_in, L]). The test is necessary, not sufficient: a scene it passes can
still be too hard for every controller.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError, UnknownNameError
from qpik.geometry import Circle
from qpik.paths import CirclePath, Reference
from qpik.scenarios.base import Scenario
from qpik.state import KinematicState
from qpik.sweep import Progress, run_parallel

log = logging.getLogger(__name__)

#: two-sided 95% normal quantile z_{0.975}
Z95 = 1.959963984540054

#: metrics summarised by their medians
MEDIAN_KEYS = (
    "arc_deg",
    "tracking_error_max",
    "tracking_error_rms",
    "min_clearance_links",
    "min_clearance_control_points",
    "joint_path_length",
    "max_joint_step",
    "step_time_median_us",
    "iterations_mean",
)

#: reasons a scene is out of reach, in the order they are tested
REASONS = {
    "base_in_obstacle": "the circle covers the arm's base (J1 or the pedestal)",
    "start_out_of_reach": "the start of the path is outside the arm's workspace annulus",
    "start_ik_failed": "no start configuration reached the start of the path",
    "start_penetrates": "a link of the start configuration is inside the circle",
    "path_in_obstacle": "the reference path enters the circle",
    "leaves_workspace": "the path leaves the arm's workspace annulus",
    "rope_length": "the chain would have to wrap around the circle beyond its length (rope-length bound)",
}

_TOL = 1e-9


# --------------------------------------------------------------------------- statistics
def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (Wilson 1927).

    With p̂ = k/n:  centre = (p̂ + z²/2n) / (1 + z²/n),
    half-width = z / (1 + z²/n) · √(p̂(1 − p̂)/n + z²/4n²).

    Args:
        successes: k, 0 ≤ k ≤ n.
        n: trials; n = 0 gives the uninformative (0, 1).
        z: normal quantile (1.96 for 95%).

    Raises:
        InputError: k outside 0..n.
    """
    if n < 0 or successes < 0 or successes > n:
        raise InputError(f"Wilson interval needs 0 ≤ successes ≤ n, got {successes} of {n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


# --------------------------------------------------------------------------- reachability
@dataclass(frozen=True)
class Reachability:
    """The verdict of the geometric test.

    Attributes:
        feasible: no reachability argument rules the scene out.
        reason: '' or a key of REASONS.
        message: one line for people.
        first_unreachable_sample: first sample k the bound excludes (None when none is).
        reachable_arc_deg: arc of the path [deg] before that sample (the whole arc when feasible).
        winding0: Δφ(0), the start chain's winding about C [rad] (NaN when not computed).
        max_rope_ratio: max over the samples of ℓ(Δφ(k)) / L (≤ 1 when feasible; NaN if not computed).
    """

    feasible: bool
    reason: str = ""
    message: str = ""
    first_unreachable_sample: int | None = None
    reachable_arc_deg: float = float("nan")
    winding0: float = float("nan")
    max_rope_ratio: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN → None)."""
        out = dataclasses.asdict(self)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _segment_point_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    ab = b - a
    den = float(ab @ ab)
    s = 0.0 if den < 1e-18 else float(np.clip((c - a) @ ab / den, 0.0, 1.0))
    return float(np.linalg.norm(a + s * ab - c))


def rope_length(rho_a: float, rho_b: np.ndarray, winding: np.ndarray, r: float) -> np.ndarray:
    """Shortest length from A to B outside a disc of radius r, in the homotopy class of winding Δφ.

    Args:
        rho_a: ‖A − C‖ > r [m].
        rho_b: ‖B − C‖ ≥ r [m] (array).
        winding: Δφ, the unwrapped angle about C from A to B [rad] (array).
        r: disc radius [m].

    Returns:
        ℓ [m] (see the module docstring; eq. of the taut string around a disc).
    """
    rho_b = np.asarray(rho_b, dtype=float)
    phi = np.abs(np.asarray(winding, dtype=float))
    beta_a = math.acos(min(1.0, r / rho_a))
    beta_b = np.arccos(np.minimum(1.0, r / rho_b))
    straight = np.sqrt(np.maximum(0.0, rho_a**2 + rho_b**2 - 2 * rho_a * rho_b * np.cos(phi)))
    wrapped = math.sqrt(max(0.0, rho_a**2 - r**2)) + np.sqrt(np.maximum(0.0, rho_b**2 - r**2))
    wrapped = wrapped + r * (phi - beta_a - beta_b)
    return np.where(phi <= beta_a + beta_b, straight, wrapped)


@dataclass(frozen=True)
class ArmGeometry:
    """The planar chain as the reachability test sees it.

    Attributes:
        base: A, the fixed first joint (2,) [m].
        root: the robot's root (world origin of the model) (2,) [m]; root→A is the pedestal.
        lengths: link lengths l_i [m].
    """

    base: np.ndarray
    root: np.ndarray
    lengths: np.ndarray

    @property
    def reach(self) -> float:
        """L = Σ l_i [m]."""
        return float(self.lengths.sum())

    @property
    def inner_reach(self) -> float:
        """r_in = max(0, 2 max l_i − L) [m]."""
        return max(0.0, 2 * float(self.lengths.max()) - self.reach)


def _chain_points(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    """World xy of the chain's joints and end: A, p_2, ..., M_E ((links + 1) × 2) [m]."""
    state = KinematicState(scenario.robot, q)
    a, b = scenario.link_distances().world_segments(state)
    return np.vstack([a[:, :2], b[-1:, :2]])


def arm_geometry(scenario: Scenario) -> ArmGeometry:
    """The base, root and link lengths of the scenario's chain (at q0)."""
    points = _chain_points(scenario, scenario.q0)
    state = KinematicState(scenario.robot, scenario.q0)
    first_joint = scenario.links[0].joint
    parent = scenario.robot.model.parents[first_joint]
    root = np.array(state.joint_placement(parent).translation[:2])
    return ArmGeometry(base=points[0], root=root, lengths=np.linalg.norm(np.diff(points, axis=0), axis=1))


def _planar_circle(scenario: Scenario) -> Circle:
    circles = [o for o in scenario.obstacles if isinstance(o, Circle)]
    if not scenario.planar or len(circles) != 1 or len(scenario.obstacles) != 1:
        raise InputError(
            f"the reachability test needs a planar scene with exactly one circle obstacle; "
            f"scenario {scenario.name!r} has {len(scenario.obstacles)} obstacle(s), task {scenario.task_type!r}"
        )
    return circles[0]


def classify_points(
    arm: ArmGeometry,
    center: np.ndarray,
    radius: float,
    path_xy: np.ndarray,
    chain: np.ndarray,
    arc_deg: Any,
) -> Reachability:
    """The geometric reachability test of the module docstring, on plain geometry.

    Args:
        arm: base, root and link lengths of the chain.
        center: circle centre C (2,) [m].
        radius: circle radius r [m].
        path_xy: the references M_E,ref(k), k = 0..K ((K + 1) × 2) [m].
        chain: the start configuration's chain A, p_2, ..., M_E ((links + 1) × 2) [m].
        arc_deg: ``arc_deg(k)``, the path's arc after k samples [deg].
    """
    c, r = np.asarray(center, dtype=float), float(radius)
    L, r_in = arm.reach, arm.inner_reach
    total = len(path_xy) - 1

    def verdict(reason: str, k: int | None = None, **extra: float) -> Reachability:
        arc = arc_deg(max(k - 1, 0)) if k is not None else float("nan")
        message = REASONS[reason] + (f" (sample {k}, after {arc:.1f} deg)" if k is not None and k > 0 else "")
        return Reachability(False, reason, message, k, arc, **extra)

    if _segment_point_distance(arm.root, arm.base, c) < r - _TOL:
        return verdict("base_in_obstacle")
    reach_from_base = np.linalg.norm(path_xy - arm.base, axis=1)
    if not (r_in - _TOL <= reach_from_base[0] <= L + _TOL):
        return verdict("start_out_of_reach", 0)
    if np.linalg.norm(chain[-1] - path_xy[0]) > 1e-6:
        return verdict("start_ik_failed", 0)
    clearance = min(_segment_point_distance(p, q, c) for p, q in itertools.pairwise(chain)) - r
    if clearance < -_TOL:
        return verdict("start_penetrates", 0)
    rho_path = np.linalg.norm(path_xy - c, axis=1)
    inside = np.flatnonzero(rho_path < r - _TOL)
    if inside.size:
        return verdict("path_in_obstacle", int(inside[0]))
    out = np.flatnonzero((reach_from_base < r_in - _TOL) | (reach_from_base > L + _TOL))
    if out.size:
        return verdict("leaves_workspace", int(out[0]))
    angles = np.arctan2(chain[:, 1] - c[1], chain[:, 0] - c[0])
    winding0 = float(np.sum(_wrap(np.diff(angles))))
    path_angles = np.arctan2(path_xy[:, 1] - c[1], path_xy[:, 0] - c[0])
    winding = winding0 + np.concatenate([[0.0], np.cumsum(_wrap(np.diff(path_angles)))])
    rope = rope_length(float(np.linalg.norm(arm.base - c)), rho_path, winding, r)
    ratio = float(rope.max() / L)
    over = np.flatnonzero(rope > L + _TOL)
    if over.size:
        return verdict("rope_length", int(over[0]), winding0=winding0, max_rope_ratio=ratio)
    return Reachability(True, reachable_arc_deg=arc_deg(total), winding0=winding0, max_rope_ratio=ratio)


def _path_xy(path: Any, steps: int | None = None) -> np.ndarray:
    total = path.samples if steps is None else min(int(steps), path.samples)
    return np.array([path.reference(k).position[:2] for k in range(total + 1)])


def classify(scenario: Scenario, steps: int | None = None) -> Reachability:
    """The geometric reachability test of the module docstring, for the first ``steps`` samples.

    Raises:
        InputError: not a planar scene with one circle.
    """
    circle = _planar_circle(scenario)
    return classify_points(
        arm_geometry(scenario),
        circle.center,
        circle.radius,
        _path_xy(scenario.path, steps),
        _chain_points(scenario, scenario.q0),
        scenario.path.arc_deg,
    )


# --------------------------------------------------------------------------- random scenes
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

    def __post_init__(self):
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
    if not isinstance(scenario.path, CirclePath):
        raise InputError(f"a campaign needs a base scene with a circle path; {name!r} has {type(scenario.path)}")
    _planar_circle(scenario)
    return scenario


def scene_path(base: Scenario, scene: Scene, config: CampaignConfig) -> CirclePath:
    """The reference path of ``scene`` (the paper's eq. 4.2 with the scene's C, R and α0)."""
    return dataclasses.replace(
        base.path,
        center=(scene.center[0], scene.center[1], float(base.path.center[2])),
        radius=scene.path_radius,
        start_angle=scene.alpha0,
        arc=config.arc,
        samples=config.samples,
    )


def classify_scene(config: CampaignConfig, scene: Scene, steps: int | None = None) -> Reachability:
    """The reachability verdict of ``scene`` (no Scenario is built: one that leaves the reach is refused)."""
    base = base_scenario(config.base)
    path = scene_path(base, scene, config)
    chain = _chain_points(base, np.array(scene.q0))
    return classify_points(arm_geometry(base), scene.center, scene.radius, _path_xy(path, steps), chain, path.arc_deg)


def scene_scenario(base: Scenario, scene: Scene, config: CampaignConfig) -> Scenario:
    """The Scenario of ``scene``: ``base`` with the scene's circle, path and q0.

    Raises:
        InputError: the path leaves the arm's reach (Scenario refuses it; such scenes are infeasible).
    """
    path = scene_path(base, scene, config)
    circle = base.obstacles[0]
    obstacle = Circle(circle.name, center=scene.center, radius=scene.radius)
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
        ref = _target_reference(start + (target - start) * s / n_sub, alpha)
        last = s == n_sub
        task.target_position = ref.position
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
    task.target_position = state.frame_position(frame)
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
    c0 = np.asarray(base.obstacles[0].center, dtype=float)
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
    if arm.inner_reach - _TOL <= distance <= arm.reach - 1e-6:
        z = float(base.path.center[2])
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


# --------------------------------------------------------------------------- runs
@dataclass(frozen=True)
class SceneTask:
    """One controller on one scene (plain data for the workers)."""

    config: CampaignConfig
    scene: Scene
    controller: str
    params: Mapping[str, str]
    solver: str | None
    steps: int | None


def controller_settings(controllers: Sequence[str], settings: Mapping[str, str]) -> dict[str, dict[str, str]]:
    """Split ``--set`` values: each controller gets the parameters it has.

    Raises:
        UnknownNameError: a controller name, or a key no listed controller has.
    """
    from qpik.presets import controller_class

    fields = {}
    for name in controllers:
        fields[name] = {f.name for f in dataclasses.fields(controller_class(name).Params)}
    known = set().union(*fields.values()) if fields else set()
    for key in settings:
        if key not in known:
            raise UnknownNameError("parameter of the campaign's controllers", key, known)
    return {name: {k: v for k, v in settings.items() if k in fields[name]} for name in controllers}


def run_scene(task: SceneTask) -> dict[str, Any]:
    """Run one controller on one scene; the DESIGN §2 object plus ``scene`` and ``feasible``."""
    from qpik.metrics import compute_metrics
    from qpik.presets import controller_class
    from qpik.simulation import simulate
    from qpik.sweep import RunTask, failed_row

    try:
        scenario = scene_scenario(base_scenario(task.config.base), task.scene, task.config)
    except InputError as err:  # a ruled-out scene whose path leaves the reach: no Scenario, no run
        row = failed_row(RunTask(f"scene-{task.scene.index}", task.controller, task.solver, {}, task.steps), str(err))
        row.update(scene=task.scene.index, feasible=task.scene.reach.feasible, refused=True)
        return row
    try:
        cls = controller_class(task.controller)
        controller = cls(scenario, dict(task.params), task.solver if cls.uses_solver else None)
        row = compute_metrics(simulate(controller, scenario, steps=task.steps)).to_dict()
    except Exception as err:  # one scene must not lose the campaign
        message = f"{type(err).__name__}: {err}"
        log.warning("scene %d / %s failed: %s", task.scene.index, task.controller, message)
        row = failed_row(RunTask(f"scene-{task.scene.index}", task.controller, task.solver, {}, task.steps), message)
    row["scene"] = task.scene.index
    row["feasible"] = task.scene.reach.feasible
    return row


def _median(values: Sequence[Any]) -> float | None:
    v = np.array([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def summarise(scenes: Sequence[Scene], rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]) -> dict:
    """Success rates (with 95% Wilson intervals) and medians per controller, and the scene counts."""
    feasible = [s for s in scenes if s.reach.feasible]
    reasons: dict[str, int] = {}
    for s in scenes:
        if not s.reach.feasible:
            reasons[s.reach.reason] = reasons.get(s.reach.reason, 0) + 1
    out_rows = []
    for name in controllers:
        mine = [r for r in rows if r.get("controller") == name and r.get("feasible")]
        ok = [r for r in mine if r.get("success")]
        lo, hi = wilson_interval(len(ok), len(mine))
        infeasible = [r for r in rows if r.get("controller") == name and not r.get("feasible")]
        out_rows.append(
            {
                "controller": name,
                "runs": len(mine),
                "successes": len(ok),
                "success_rate": len(ok) / len(mine) if mine else None,
                "wilson_95": [lo, hi],
                "errors": sum(1 for r in mine if r.get("error")),
                "medians": {k: _median([r.get(k) for r in mine]) for k in MEDIAN_KEYS},
                "medians_success": {k: _median([r.get(k) for r in ok]) for k in MEDIAN_KEYS},
                "infeasible_runs": len(infeasible),
                "infeasible_successes": sum(1 for r in infeasible if r.get("success")),
                "infeasible_refused": sum(1 for r in infeasible if r.get("refused")),
            }
        )
    return {
        "scenes": len(scenes),
        "feasible": len(feasible),
        "infeasible": len(scenes) - len(feasible),
        "infeasible_by_reason": dict(sorted(reasons.items())),
        "controllers": out_rows,
    }


@dataclass(frozen=True)
class CampaignResult:
    """Everything a campaign produced.

    Attributes:
        config: the draw.
        controllers: the controllers run.
        scenes: every scene, classified.
        rows: one run object per (feasible scene, controller), plus the infeasible ones when asked.
        summary: :func:`summarise` of the runs.
    """

    config: CampaignConfig
    controllers: tuple[str, ...]
    scenes: tuple[Scene, ...]
    rows: tuple[dict[str, Any], ...]
    summary: dict[str, Any]

    def summary_dict(self) -> dict[str, Any]:
        """The summary with the campaign's settings, JSON-ready."""
        config = dataclasses.asdict(self.config)
        return {"config": config, **self.summary}


def run_campaign(
    config: CampaignConfig,
    controllers: Sequence[str],
    settings: Mapping[str, str] | None = None,
    solver: str | None = None,
    steps: int | None = None,
    run_infeasible: bool = False,
    workers: int | None = 1,
    scheduler: Any = None,
    progress: bool = False,
) -> CampaignResult:
    """Draw and classify the scenes, run every controller on the feasible ones, summarise.

    Args:
        config: the random draw.
        controllers: controller names.
        settings: ``--set`` values, each given to the controllers that have that parameter.
        solver: QP backend for the controllers that use one.
        steps: samples per scene (None: all).
        run_infeasible: also run the scenes the geometric test rules out (a check of the test:
            no controller should succeed on them).
        workers: local processes (1: here; 0 or None: one per CPU).
        scheduler: Dask scheduler address or Client (overrides ``workers``).
        progress: progress bar on stderr.
    """
    if not controllers:
        raise InputError("a campaign needs at least one controller")
    per_controller = controller_settings(controllers, settings or {})
    base_scenario(config.base)
    scenes = draw_scenes(config)
    if steps is not None:
        if steps < 1:
            raise InputError(f"--steps must be at least 1, got {steps}")
        scenes = [
            s if not s.reach.feasible else dataclasses.replace(s, reach=classify_scene(config, s, steps))
            for s in scenes
        ]
    tasks = [
        SceneTask(config, scene, name, per_controller[name], solver, steps)
        for scene in scenes
        if scene.reach.feasible or run_infeasible
        for name in controllers
    ]
    bar = Progress(len(tasks), f"campaign {config.scenes} scenes", enabled=progress)
    try:
        rows = run_parallel(
            run_scene, tasks, workers=workers, scheduler=scheduler, progress=bar, note=lambda t: t.controller
        )
    finally:
        bar.close()
    return CampaignResult(config, tuple(controllers), tuple(scenes), tuple(rows), summarise(scenes, rows, controllers))


# --------------------------------------------------------------------------- outputs
def format_summary(result: CampaignResult) -> str:
    """A Markdown table: success rate with its Wilson interval and the medians per controller."""
    s = result.summary
    c = result.config
    lines = [
        f"Campaign on `{c.base}`: {s['scenes']} scenes (seed {c.seed}), {s['feasible']} reachable, "
        f"{s['infeasible']} ruled out by the geometric test"
        + (": " + ", ".join(f"{k} {v}" for k, v in s["infeasible_by_reason"].items()) if s["infeasible"] else "")
        + ".",
        "",
        "| controller | success | rate | 95% Wilson | median arc [deg] | median min clearance [m] "
        "| median joint path [rad] | median step [us] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in s["controllers"]:
        m = row["medians"]

        def f(v: float | None, fmt: str) -> str:
            return "–" if v is None else format(v, fmt)

        rate = f(row["success_rate"], ".1%")
        lo, hi = row["wilson_95"]
        lines.append(
            f"| {row['controller']} | {row['successes']}/{row['runs']} | {rate} | [{lo:.1%}, {hi:.1%}] "
            f"| {f(m['arc_deg'], '.0f')} | {f(m['min_clearance_links'], '.3f')} "
            f"| {f(m['joint_path_length'], '.2f')} | {f(m['step_time_median_us'], '.0f')} |"
        )
    if any(r["infeasible_runs"] for r in s["controllers"]):
        lines += ["", "Runs on ruled-out scenes (a check of the test): "]
        lines[-1] += ", ".join(
            f"{r['controller']} {r['infeasible_successes']}/{r['infeasible_runs']} succeeded" for r in s["controllers"]
        )
        refused = s["controllers"][0]["infeasible_refused"]
        if refused:
            lines[-1] += f" ({refused} scenes per controller could not be built: their path leaves the arm's reach)"
    return "\n".join(lines)


def plot_campaign(result: CampaignResult, out_dir: str | Path) -> list[Path]:
    """Figures: success rates with Wilson intervals; the scenes' circles by verdict; arc per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    files = []
    rows = result.summary["controllers"]
    names = [r["controller"] for r in rows]
    rates = np.array([r["success_rate"] if r["success_rate"] is not None else np.nan for r in rows])
    lo = np.array([r["wilson_95"][0] for r in rows])
    hi = np.array([r["wilson_95"][1] for r in rows])
    fig, ax = plt.subplots(figsize=(1.2 * len(names) + 3, 3.6))
    x = np.arange(len(names))
    ax.bar(x, rates, color="tab:blue", alpha=0.7)
    ax.errorbar(x, rates, yerr=[rates - lo, hi - rates], fmt="none", ecolor="k", capsize=4)
    for i, r in enumerate(rows):
        ax.text(i, min(1.02, hi[i] + 0.02), f"{r['successes']}/{r['runs']}", ha="center", fontsize=8)
    ax.set_xticks(x, names)
    ax.set_ylim(0, 1.1)
    ax.set_ylabel("success rate (95% Wilson)")
    s = result.summary
    ax.set_title(f"{s['feasible']} reachable of {s['scenes']} random scenes (seed {result.config.seed})", fontsize=9)
    fig.tight_layout()
    files.append(out / "campaign_success.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    base = base_scenario(result.config.base)
    arm = arm_geometry(base)
    fig, ax = plt.subplots(figsize=(6.5, 6))
    colours = {"": "tab:green"}
    palette = ["tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:gray", "tab:olive"]
    for i, reason in enumerate(REASONS):
        colours[reason] = palette[i % len(palette)]
    seen = set()
    for scene in result.scenes:
        reason = scene.reach.reason
        label = None if reason in seen else (reason or "reachable")
        seen.add(reason)
        ax.add_patch(
            plt.Circle(scene.center, scene.radius, fill=False, color=colours[reason], lw=0.6, alpha=0.6, label=label)
        )
        start = np.array(scene.center) + scene.path_radius * np.array([math.cos(scene.alpha0), math.sin(scene.alpha0)])
        ax.plot(*start, ".", color=colours[reason], ms=4)
    chain = _chain_points(base, base.q0)
    ax.plot(chain[:, 0], chain[:, 1], "-o", color="k", lw=1.5, ms=3, label="θ0")
    ax.plot([arm.root[0], arm.base[0]], [arm.root[1], arm.base[1]], "-", color="0.3", lw=3)
    ax.set_aspect("equal")
    pts = np.array([[*s.center, s.radius + s.path_radius] for s in result.scenes])
    lo_xy = np.minimum((pts[:, :2] - pts[:, 2:]).min(axis=0), arm.root) - 0.3
    hi_xy = np.maximum((pts[:, :2] + pts[:, 2:]).max(axis=0), arm.base) + 0.3
    ax.set_xlim(lo_xy[0], hi_xy[0])
    ax.set_ylim(lo_xy[1], hi_xy[1])
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("random circles (rings) and path starts (dots), by verdict", fontsize=9)
    fig.tight_layout()
    files.append(out / "campaign_scenes.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(1.2 * len(names) + 3, 3.6))
    data = [
        [
            r["arc_deg"]
            for r in result.rows
            if r.get("controller") == n and r.get("feasible") and r.get("arc_deg") is not None
        ]
        for n in names
    ]
    if any(data):
        ax.boxplot([d if d else [np.nan] for d in data])
        ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_ylabel("arc tracked before the first failure [deg]")
    ax.set_title("per reachable scene", fontsize=9)
    fig.tight_layout()
    files.append(out / "campaign_arc.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    return files


def write_outputs(result: CampaignResult, out_dir: str | Path) -> list[Path]:
    """``scenes.json``, ``runs.json``, ``summary.json``, ``summary.md`` and the figures."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create output folder {out}: {err}") from None
    (out / "scenes.json").write_text(json.dumps([s.to_dict() for s in result.scenes], indent=2) + "\n")
    (out / "runs.json").write_text(json.dumps(list(result.rows), indent=2) + "\n")
    (out / "summary.json").write_text(json.dumps(result.summary_dict(), indent=2) + "\n")
    (out / "summary.md").write_text(format_summary(result) + "\n")
    files = [out / n for n in ("scenes.json", "runs.json", "summary.json", "summary.md")]
    return files + plot_campaign(result, out)
