"""Reference paths for the end-effector: a circle in any plane, or a polyline of waypoints.

A path is sampled at k = 0..samples; sample 0 is where the motion starts and samples 1..samples are
the references the controller tracks, one per control step of ``dt`` seconds. Orientation, where a
task needs one, is the start orientation turned about the circle's axis by the same angle as the
position (``rotates = True``) or held fixed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from qpik.exceptions import InputError
from qpik.validation import has_boolean

__all__ = ["CirclePath", "Reference", "WaypointsPath"]


@dataclass(frozen=True)
class Reference:
    """The reference of one sample.

    Attributes:
        k: sample index (1-based for control steps, 0 for the start).
        t: time [s].
        position: reference position of the end-effector (3,) [m].
        angle: path angle α at this sample [rad] (circles; the arc length fraction times 2π otherwise).
        rotation: rotation of the reference frame relative to the start (3×3).
    """

    k: int
    t: float
    position: np.ndarray
    angle: float
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))


#: fewest samples of a path: one step would hold the start, so its arc is never tracked
MIN_SAMPLES = 2
#: most samples of a path (each sample costs its reference, its q and its metrics: bounded before allocating)
MAX_SAMPLES = 1_000_000


def _check_samples(samples, dt) -> tuple[int, float]:
    """The validated (samples, dt): a whole number in [MIN_SAMPLES, MAX_SAMPLES], a positive finite dt [s].

    Raises:
        InputError: a boolean, a non-integer, too few or too many samples, or a bad dt.
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise InputError(f"path samples must be a positive integer, got {samples!r}")
    if samples < MIN_SAMPLES:
        raise InputError(
            f"path samples must be at least {MIN_SAMPLES} (one sample never leaves the start), got {samples!r}"
        )
    if samples > MAX_SAMPLES:
        raise InputError(f"path samples must be at most {MAX_SAMPLES:,} (a documented bound), got {samples!r}")
    if has_boolean(dt):
        raise InputError(f"path dt must be a number of seconds, got {dt!r} (booleans are not numbers)")
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise InputError(f"path dt must be a number of seconds, got {dt!r}") from None
    if not np.isfinite(dt) or dt <= 0:
        raise InputError(f"path dt must be a positive finite number of seconds, got {dt!r}")
    return int(samples), dt


def _vector(value, size: int, what: str) -> np.ndarray:
    if has_boolean(value):
        raise InputError(f"{what} must be {size} numbers, got {value!r} (booleans are not numbers)")
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be {size} numbers, got {value!r}") from None
    if arr.size != size or not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be {size} finite numbers, got {value!r}")
    return arr


_IDENTITY = np.eye(3)
_IDENTITY.setflags(write=False)
_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


def _rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix for a unit ``axis`` and ``angle`` [rad]."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@dataclass(frozen=True)
class CirclePath:
    """p(α) = c + R (cos α · u + sin α · v), α = start_angle + k · arc / samples.

    ``normal`` is the rotation axis (motion is counter-clockwise about it for a positive ``arc``);
    u is the world x axis projected on the circle's plane (the y axis when x is along the normal) and
    v = normal × u, so that for normal = +z, u = x and v = y (the paper's eq. 4.2).

    Attributes:
        center: circle centre (3,) [m].
        radius: [m].
        normal: rotation axis (3,), normalised on construction.
        start_angle: α0 [rad].
        arc: total signed arc [rad] (2π for a full CCW turn).
        samples: number of control steps.
        dt: sample time [s].
        rotates: whether the reference orientation turns with α about ``normal``.
    """

    center: np.ndarray
    radius: float
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    start_angle: float = 0.0
    arc: float = 2 * np.pi
    samples: int = 360
    dt: float = 0.01
    rotates: bool = False
    _positions: ClassVar[np.ndarray]  # the references of samples 0..samples, set on construction

    def __post_init__(self):
        object.__setattr__(self, "center", _vector(self.center, 3, "circle path center"))
        normal = _vector(self.normal, 3, "circle path normal")
        if np.linalg.norm(normal) < 1e-12:
            raise InputError("circle path normal must be a non-zero vector")
        object.__setattr__(self, "normal", normal / np.linalg.norm(normal))
        for name in ("radius", "start_angle", "arc"):
            value = getattr(self, name)
            if has_boolean(value):
                raise InputError(f"circle path {name} must be a number, got {value!r} (booleans are not numbers)")
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise InputError(f"circle path {name} must be a number, got {value!r}") from None
            if not np.isfinite(value):
                raise InputError(f"circle path {name} must be finite, got {value!r}")
            object.__setattr__(self, name, value)
        if self.radius <= 0:
            raise InputError(f"circle path radius must be positive, got {self.radius}")
        samples, dt = _check_samples(self.samples, self.dt)
        object.__setattr__(self, "samples", samples)
        object.__setattr__(self, "dt", dt)
        u, v = self.basis
        k = np.arange(samples + 1)
        alpha = self.start_angle + k * self.step_angle
        with np.errstate(over="ignore", invalid="ignore"):
            positions = self.center + self.radius * (np.cos(alpha)[:, None] * u + np.sin(alpha)[:, None] * v)
        positions.setflags(write=False)
        object.__setattr__(self, "_positions", positions)

    @property
    def basis(self) -> tuple[np.ndarray, np.ndarray]:
        """The in-plane unit vectors (u, v) (computed once)."""
        cached = self.__dict__.get("_basis")
        if cached is not None:
            return cached
        n = self.normal
        x = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = x - (x @ n) * n
        u /= np.linalg.norm(u)
        basis = (u, np.cross(n, u))
        object.__setattr__(self, "_basis", basis)
        return basis

    @property
    def step_angle(self) -> float:
        """Δα = arc / samples [rad]."""
        return self.arc / self.samples

    def reference(self, k: int) -> Reference:
        """The reference of sample k (0..samples).

        Args:
            k: the sample (0..samples).
        """
        delta = k * self.step_angle
        if 0 <= k <= self.samples:
            p = self._positions[k]
        else:
            u, v = self.basis
            alpha = self.start_angle + delta
            p = self.center + self.radius * (np.cos(alpha) * u + np.sin(alpha) * v)
        rotation = _rotation_about(self.normal, delta) if self.rotates else _IDENTITY
        return Reference(k=k, t=k * self.dt, position=p, angle=self.start_angle + delta, rotation=rotation)

    def arc_deg(self, k: int) -> float:
        """Arc travelled after k samples [deg] (absolute value).

        Args:
            k: the sample (0..samples).
        """
        return float(abs(np.degrees(k * self.step_angle)))

    def at(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(position [m], rotation relative to the start) at progress s [samples, real]; at a whole s in
        0..samples exactly the reference of that sample.

        Args:
            s: the progress [samples], a real number in 0..samples.
        """
        if float(s).is_integer() and 0 <= s <= self.samples:
            ref = self.reference(int(s))
            return ref.position, ref.rotation
        u, v = self.basis
        delta = s * self.step_angle
        alpha = self.start_angle + delta
        p = self.center + self.radius * (np.cos(alpha) * u + np.sin(alpha) * v)
        return p, (_rotation_about(self.normal, delta) if self.rotates else _IDENTITY)

    def rate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(dp/ds [m per sample], the reference's angular rate about world axes [rad per sample]) at s:
        dp/ds = R Δα (−sin α · u + cos α · v), ω = Δα · normal when the orientation turns (else 0).

        Args:
            s: the progress [samples], a real number in 0..samples.
        """
        u, v = self.basis
        step = self.step_angle
        alpha = self.start_angle + s * step
        dp = self.radius * step * (-np.sin(alpha) * u + np.cos(alpha) * v)
        return dp, (step * self.normal if self.rotates else np.zeros(3))

    def frame_at(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(position, rotation, dp/ds, angular rate) at s: :meth:`at` and :meth:`rate` in one call (one cosine
        and sine) [m, 1, m per sample, rad per sample].

        Args:
            s: the progress [samples], a real number in 0..samples.
        """
        floats = self.__dict__.get("_floats")
        if floats is None:  # the centre and the basis as Python floats (a control loop calls this every cycle)
            u, v = self.basis
            floats = (self.center.tolist(), u.tolist(), v.tolist())
            object.__setattr__(self, "_floats", floats)
        center, u, v = floats
        step = self.step_angle
        delta = s * step
        c, n = math.cos(self.start_angle + delta), math.sin(self.start_angle + delta)
        r, rs = self.radius, self.radius * step
        if float(s).is_integer() and 0 <= s <= self.samples:  # a sample's point, exactly :meth:`at`'s
            position = self._positions[int(s)]
        else:
            position = np.array([center[i] + r * (c * u[i] + n * v[i]) for i in range(3)])
        dp = np.array([rs * (c * v[i] - n * u[i]) for i in range(3)])
        if not self.rotates:
            return position, _IDENTITY, dp, _ZERO3
        return position, _rotation_about(self.normal, delta), dp, step * self.normal


@dataclass(frozen=True)
class WaypointsPath:
    """A polyline through ``points`` (W×3 [m]), sampled uniformly in arc length at samples + 1 points.

    Attributes:
        points: the waypoints (W×3, W ≥ 2) [m].
        samples: the number of samples along the polyline (≥ 1).
        dt: the period of one sample [s].
        rotates: False: the reference keeps the start orientation (the polyline has no rotation of its own).
    """

    points: np.ndarray
    samples: int = 100
    dt: float = 0.01
    rotates: bool = False

    def __post_init__(self):
        if has_boolean(self.points):
            raise InputError(f"waypoints must be numbers, got {self.points!r} (booleans are not numbers)")
        try:
            pts = np.array(self.points, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"waypoints must be a list of [x, y, z] points, got {self.points!r}") from None
        if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] not in (2, 3):
            raise InputError(f"waypoints must be at least two [x, y] or [x, y, z] points, got shape {pts.shape}")
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
        if not np.all(np.isfinite(pts)):
            raise InputError("waypoints must be finite")
        object.__setattr__(self, "points", pts)
        samples, dt = _check_samples(self.samples, self.dt)
        object.__setattr__(self, "samples", samples)
        object.__setattr__(self, "dt", dt)

    @property
    def _cumulative(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.points, axis=0), axis=1))])

    def reference(self, k: int) -> Reference:
        """The reference of sample k (0..samples).

        Args:
            k: the sample (0..samples).
        """
        cum = self._cumulative
        s = cum[-1] * k / self.samples
        p = np.array([np.interp(s, cum, self.points[:, i]) for i in range(3)])
        fraction = k / self.samples
        return Reference(k=k, t=k * self.dt, position=p, angle=2 * np.pi * fraction)

    def arc_deg(self, k: int) -> float:
        """Fraction of the path done after k samples, as degrees of a full turn.

        Args:
            k: the sample (0..samples).
        """
        return 360.0 * k / self.samples

    def at(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(position [m], rotation relative to the start: the identity) at progress s [samples, real],
        the polyline at arc length L s / samples (for a whole s, the reference of that sample).

        Args:
            s: the progress [samples], a real number in 0..samples.
        """
        cum = self._cumulative
        arc = cum[-1] * s / self.samples
        return np.array([np.interp(arc, cum, self.points[:, i]) for i in range(3)]), _IDENTITY

    def rate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(dp/ds [m per sample], angular rate 0) at s: the unit direction of the segment that s lies on
        (the one ahead at a waypoint) times L / samples.

        Args:
            s: the progress [samples], a real number in 0..samples.
        """
        cum = self._cumulative
        arc = cum[-1] * s / self.samples
        i = int(np.clip(np.searchsorted(cum, arc, side="right") - 1, 0, len(cum) - 2))
        while i < len(cum) - 2 and cum[i + 1] - cum[i] <= 0.0:  # skip repeated waypoints
            i += 1
        segment = self.points[i + 1] - self.points[i]
        length = float(np.linalg.norm(segment))
        direction = segment / length if length > 0 else np.zeros(3)
        return direction * (cum[-1] / self.samples), np.zeros(3)


Path = CirclePath | WaypointsPath
