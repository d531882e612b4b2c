"""The geometric reachability test of a planar campaign scene (no controller involved).

The arm is a chain of total length L fixed at its base A (J1);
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
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpik.exceptions import InputError
from qpik.geometry import Circle
from qpik.scenarios.base import Scenario
from qpik.state import KinematicState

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

#: tolerance of the geometric tests [m]
GEOMETRY_TOL = 1e-9


#: tolerance of the geometric tests [m]
GEOMETRY_TOL = 1e-9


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


def chain_points(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    """World xy of the chain's joints and end: A, p_2, ..., M_E ((links + 1) × 2) [m]."""
    state = KinematicState(scenario.robot, q)
    a, b = scenario.link_distances().world_segments(state)
    return np.vstack([a[:, :2], b[-1:, :2]])


def arm_geometry(scenario: Scenario) -> ArmGeometry:
    """The base, root and link lengths of the scenario's chain (at q0)."""
    points = chain_points(scenario, scenario.q0)
    state = KinematicState(scenario.robot, scenario.q0)
    first_joint = scenario.links[0].joint
    parent = scenario.robot.model.parents[first_joint]
    root = np.array(state.joint_placement(parent).translation[:2])
    return ArmGeometry(base=points[0], root=root, lengths=np.linalg.norm(np.diff(points, axis=0), axis=1))


def planar_circle(scenario: Scenario) -> Circle:
    """The one circle of a planar scene; InputError unless the scene is planar with exactly one circle."""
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

    if _segment_point_distance(arm.root, arm.base, c) < r - GEOMETRY_TOL:
        return verdict("base_in_obstacle")
    reach_from_base = np.linalg.norm(path_xy - arm.base, axis=1)
    if not (r_in - GEOMETRY_TOL <= reach_from_base[0] <= L + GEOMETRY_TOL):
        return verdict("start_out_of_reach", 0)
    if np.linalg.norm(chain[-1] - path_xy[0]) > 1e-6:
        return verdict("start_ik_failed", 0)
    clearance = min(_segment_point_distance(p, q, c) for p, q in itertools.pairwise(chain)) - r
    if clearance < -GEOMETRY_TOL:
        return verdict("start_penetrates", 0)
    rho_path = np.linalg.norm(path_xy - c, axis=1)
    inside = np.flatnonzero(rho_path < r - GEOMETRY_TOL)
    if inside.size:
        return verdict("path_in_obstacle", int(inside[0]))
    out = np.flatnonzero((reach_from_base < r_in - GEOMETRY_TOL) | (reach_from_base > L + GEOMETRY_TOL))
    if out.size:
        return verdict("leaves_workspace", int(out[0]))
    angles = np.arctan2(chain[:, 1] - c[1], chain[:, 0] - c[0])
    winding0 = float(np.sum(_wrap(np.diff(angles))))
    path_angles = np.arctan2(path_xy[:, 1] - c[1], path_xy[:, 0] - c[0])
    winding = winding0 + np.concatenate([[0.0], np.cumsum(_wrap(np.diff(path_angles)))])
    rope = rope_length(float(np.linalg.norm(arm.base - c)), rho_path, winding, r)
    ratio = float(rope.max() / L)
    over = np.flatnonzero(rope > L + GEOMETRY_TOL)
    if over.size:
        return verdict("rope_length", int(over[0]), winding0=winding0, max_rope_ratio=ratio)
    return Reachability(True, reachable_arc_deg=arc_deg(total), winding0=winding0, max_rope_ratio=ratio)


def path_points(path: Any, steps: int | None = None) -> np.ndarray:
    """The path's references M_E,ref(k) in the plane, k = 0..steps (all samples by default) ((K + 1) × 2) [m]."""
    total = path.samples if steps is None else min(int(steps), path.samples)
    return np.array([path.reference(k).position[:2] for k in range(total + 1)])


def classify(scenario: Scenario, steps: int | None = None) -> Reachability:
    """The geometric reachability test of the module docstring, for the first ``steps`` samples.

    Raises:
        InputError: not a planar scene with one circle.
    """
    circle = planar_circle(scenario)
    return classify_points(
        arm_geometry(scenario),
        circle.center3[:2],
        circle.radius,
        path_points(scenario.path, steps),
        chain_points(scenario, scenario.q0),
        scenario.path.arc_deg,
    )
