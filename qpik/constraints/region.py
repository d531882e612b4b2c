"""FrameRegion: keep a frame's origin inside a region (a box, a cone), as barrier rows in displacement units.

For each face of the region, h(p) ≥ 0 is the frame's distance inside it [m] (less the ``margin``), and the row
asks one sample to use at most the fraction γ (``gain``, 0 < γ ≤ 1) of what is left:

    −∇hᵀ J_p Δq ≤ γ h(p)          (h(q ⊕ Δq) ≥ (1 − γ) h(q) to first order: the frame never leaves)

with J_p the frame's world position Jacobian. Like the velocity damper (shared THEORY §4), the rows are in metres
per sample and do not change with dt (a barrier written per second, γ/dt, would let the margin close 1/dt times
faster at a shorter sample). Regions:

- :class:`RegionBox` ``(lower, upper)``: the axis-aligned box lower ≤ p ≤ upper [m] (world axes); one row per
  finite side, h = p_i − lower_i or upper_i − p_i (rows ``NAME:x_min`` … ``NAME:z_max``).
- :class:`RegionCone` ``(apex, axis, half_angle)``: the solid cone of apex a, unit axis u and half angle α; with
  s = (p − a)·u and r the distance of p from the axis, h = s sin α − r cos α (the distance to the cone's surface)
  and ∇h = sin α u − cos α (p − a − s u)/r (row ``NAME:cone``): a camera's line of sight, a tool's approach cone.

The rows hold the margin to first order; a step's second-order residue can take the frame a little past it (up
to 3 mm for the Panda's hand at its full joint speeds, tests/test_region.py): a ``margin`` of 5 mm keeps it in
the region. A row whose h is already negative (the frame outside by more than :data:`VIOLATION_TOLERANCE`) is
reported as violated: the step then moves the frame back in, as far as γ allows, with status "relaxed".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from qpik.constraints.base import Constraint, Inequality
from qpik.exceptions import InputError
from qpik.tasks.frame import check_position

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: a frame farther outside its region than this counts as violated [m]
VIOLATION_TOLERANCE = 1e-3


@dataclass(frozen=True)
class RegionBox:
    """The box lower ≤ p ≤ upper in world axes [m]; a side at ±inf is free.

    Attributes:
        lower: (3,) [m].
        upper: (3,) [m].
    """

    lower: Sequence[float]
    upper: Sequence[float]


@dataclass(frozen=True)
class RegionCone:
    """The solid cone of apex ``apex`` [m], axis ``axis`` (normalised) and half angle ``half_angle`` [rad].

    Attributes:
        apex: (3,) [m].
        axis: (3,), any length > 0.
        half_angle: α in (0, π/2) [rad].
    """

    apex: Sequence[float]
    axis: Sequence[float]
    half_angle: float


class FrameRegion(Constraint):
    """The origin of ``frame`` kept inside ``region`` (module doc); h in metres per sample.

    Args:
        robot: the robot.
        frame: the frame's name.
        region: a :class:`RegionBox` or a :class:`RegionCone`.
        gain: γ, the fraction of the remaining distance a sample may use, 0 < γ ≤ 1.
        margin: the distance kept from the region's faces [m], ≥ 0.
        name: prefix of the row names (default ``region:FRAME``).

    Raises:
        FrameNotFound: ``frame`` is not a frame of the robot.
        InputError: a bad region (lower > upper, no finite side, a zero axis, α outside (0, π/2)), gain or margin.
    """

    def __init__(
        self,
        robot: Robot,
        frame: str,
        region: RegionBox | RegionCone,
        gain: float = 0.5,
        margin: float = 0.0,
        name: str | None = None,
    ):
        self.robot, self.frame, self.frame_id = robot, frame, robot.frame_id(frame)
        prefix = name or f"region:{frame}"
        for what, v in (("gain", gain), ("margin", margin)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"{prefix}: {what} must be a finite number, got {v!r}")
        if not 0 < gain <= 1:
            raise InputError(
                f"{prefix}: gain γ must be in (0, 1] (the fraction of the margin a sample may use), got {gain}"
            )
        if margin < 0:
            raise InputError(f"{prefix}: margin must be ≥ 0 [m], got {margin}")
        self.gain, self.margin, self.region = float(gain), float(margin), region
        if isinstance(region, RegionBox):
            lo, hi = _bounds(region.lower, prefix, "lower"), _bounds(region.upper, prefix, "upper")
            if np.any(lo > hi):
                raise InputError(f"{prefix}: the box needs lower ≤ upper, got {lo.tolist()} and {hi.tolist()}")
            sides = [(i, -1.0, lo[i], f"{prefix}:{'xyz'[i]}_min") for i in range(3) if np.isfinite(lo[i])]
            sides += [(i, 1.0, hi[i], f"{prefix}:{'xyz'[i]}_max") for i in range(3) if np.isfinite(hi[i])]
            if not sides:
                raise InputError(f"{prefix}: the box has no finite side")
            self._axes = np.array([s[0] for s in sides])
            self._signs = np.array([s[1] for s in sides])
            self._walls = np.array([s[2] for s in sides])
            self.names = tuple(s[3] for s in sides)
            self._cone = False
        elif isinstance(region, RegionCone):
            self._apex = check_position(region.apex, f"{prefix}: cone apex")
            axis = check_position(region.axis, f"{prefix}: cone axis")
            norm = float(np.linalg.norm(axis))
            if not norm > 0:
                raise InputError(f"{prefix}: the cone axis must not be zero")
            self._axis = axis / norm
            alpha = region.half_angle
            if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not 0 < alpha < math.pi / 2:
                raise InputError(f"{prefix}: the cone's half angle must be in (0, π/2) rad, got {alpha!r}")
            self._sin, self._cos = math.sin(alpha), math.cos(alpha)
            self.names = (f"{prefix}:cone",)
            self._cone = True
        else:
            raise InputError(f"{prefix}: region must be a RegionBox or a RegionCone, got {type(region).__name__}")
        self.last_h = np.full(len(self.names), np.inf)

    def distances(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """(h [m], ∇h (rows, 3)) of the frame's origin at ``state``: its distance inside each face (less the margin)
        and the gradient of that distance with respect to the origin's position."""
        _, p = state.frame_views(self.frame_id)
        if not self._cone:
            h = self._signs * (self._walls - p[self._axes]) - self.margin
            grad = np.zeros((len(self.names), 3))
            grad[np.arange(len(self.names)), self._axes] = -self._signs
            return h, grad
        d = p - self._apex
        s = float(d @ self._axis)
        w = d - s * self._axis
        r = float(np.linalg.norm(w))
        h = np.array([s * self._sin - r * self._cos - self.margin])
        radial = w / r if r > 1e-12 else np.zeros(3)
        return h, (self._sin * self._axis - self._cos * radial)[None, :]

    def evaluate(self, state: KinematicState, dt: float = 0.0) -> Inequality:
        """Rows −∇hᵀ J_p Δq ≤ γ h [m] (``dt`` does not enter)."""
        h, grad = self.distances(state)
        self.last_h = h
        J = pin.getFrameJacobian(state.model, state.data, self.frame_id, _LWA)[:3]
        return Inequality(-(grad @ J), self.gain * h, self.names)

    def violated(self) -> np.ndarray:
        """The rows whose frame was outside the region by more than :data:`VIOLATION_TOLERANCE` at the last
        evaluation."""
        return self.last_h < -VIOLATION_TOLERANCE


def _bounds(values: Sequence[float], prefix: str, what: str) -> np.ndarray:
    """Three numbers (±inf allowed) [m]."""
    try:
        arr = np.array(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{prefix}: the box's {what} corner must be 3 numbers [m], got {values!r}") from None
    if arr.size != 3 or np.any(np.isnan(arr)):
        raise InputError(f"{prefix}: the box's {what} corner must be 3 numbers [m] (±inf: free), got {values!r}")
    return arr
