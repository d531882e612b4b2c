"""A recorded run, and its files: ``run.npz`` (the arrays) with ``run.traj.json`` beside it (the rest).

The sidecar has its own name (``NAME.traj.json`` for ``NAME.npz``), so that ``--json NAME.json`` and
``--save NAME.npz`` keep both files. Files are written to temporary names first and renamed at the
end, the sidecar before the arrays, so an ``.npz`` never stands without its sidecar. Reading checks
everything a replay relies on (the sidecar's keys and types, the arrays' shapes, finite
configurations) and refuses a damaged file with one :class:`~qpik.exceptions.InputError`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpik.exceptions import InputError

#: the sidecar's suffix (replacing ``.npz``)
SIDECAR_SUFFIX = ".traj.json"


@dataclass(frozen=True)
class Trajectory:
    """A recorded run. Arrays are indexed by sample: k = 0 is the start, 1..completed the steps.

    Attributes:
        scenario: scenario name.
        controller: controller name.
        solver: QP backend used (None for closed-form controllers).
        params: the controller's parameters.
        steps: samples asked for.
        step_angle_deg: path angle per sample [deg] (arc per sample for other paths).
        tolerance: tracking tolerance of the scenario [m].
        q: configurations (completed + 1, nq) [rad].
        x: end-effector positions (completed + 1, 3) [m].
        x_ref: references (completed + 1, 3) [m].
        clearance_links: min link clearance per sample (completed + 1,) [m].
        clearance_control_points: min control-point clearance per sample [m] (nan without points).
        status: controller status per step (completed,).
        iterations: iterations per step (completed,).
        step_time: wall time per step (completed,) [s].
        info: the controllers' per-step scalars (name → (completed,) array).
        link_names: names of the link segments.
        clearance_per_link: clearance of each link per sample (completed + 1, links) [m].
        stop_reason: why the run ended before ``steps`` ('' when it did not).
        scenario_ref: what ``load_scenario`` needs to rebuild the scenario (built-in name or absolute
            file path).
        settings: the scenario settings (SCENARIO_PARAMS, as given to ``--set``) applied to that scene.
        swept_clearance_per_link: clearance of each link over the motion into each sample (completed + 1,
            links) [m]: the smallest of the sub-sampled clearances between samples k − 1 and k, both included
            (qpik.simulation.swept_clearances; row 0 is the start); empty for trajectories recorded without it.
        velocity_ratio: per step, the largest |Δq_v| / (v_max,v · dt) over the joints with a finite positive
            URDF velocity limit (completed,) (> 1: beyond the limits; nan without limits).
        orientation_error: ‖log₃(R_ref R(q)ᵀ)‖ of the tracked rotation rows per sample (completed + 1,) [rad]
            (pose: the full angle, pose2d: about z); empty for position tasks.
        follow: "trajectory" (the reference of sample k is the path's point k) or "path" (the reference
            waits: its progress is ``progress``; qpik.tasks.path).
        dt: the sample time [s] (0 in files of older versions).
        nominal_steps: the path's samples (the nominal duration; ``steps`` is the budget with follow=path).
        progress: the reference's progress s per sample (completed + 1,) [samples]; empty before follow.
        contour_error: the distance from x to the path per sample (completed + 1,) [m]; empty if not measured.
        closest_left_out: per kind of reason (adjacent, srdf, excluded), the self pair left out that came closest
            over the run (qpik.simulation.closest_left_out); empty without self pairs.
    """

    scenario: str
    controller: str
    solver: str | None
    params: Mapping[str, Any]
    steps: int
    step_angle_deg: float
    tolerance: float
    q: np.ndarray
    x: np.ndarray
    x_ref: np.ndarray
    clearance_links: np.ndarray
    clearance_control_points: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    step_time: np.ndarray
    info: Mapping[str, np.ndarray] = field(default_factory=dict)
    link_names: tuple[str, ...] = ()
    clearance_per_link: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    stop_reason: str = ""
    scenario_ref: str = ""
    settings: Mapping[str, Any] = field(default_factory=dict)
    swept_clearance_per_link: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    velocity_ratio: np.ndarray = field(default_factory=lambda: np.zeros(0))
    orientation_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    follow: str = "trajectory"
    nominal_steps: int = 0
    dt: float = 0.0
    progress: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contour_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    closest_left_out: Mapping[str, Any] = field(default_factory=dict)

    @property
    def completed_steps(self) -> int:
        """Number of control steps done."""
        return len(self.status)

    @property
    def tracking_error(self) -> np.ndarray:
        """‖x_ref − x‖ per sample [m]."""
        return np.linalg.norm(self.x_ref - self.x, axis=1)

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz, arrays) and :func:`sidecar_path` of it (metadata); returns the .npz path."""
        return save_trajectory(self, path)

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a trajectory written by ``save`` (see :func:`load_trajectory`)."""
        return load_trajectory(path)


#: the arrays of the .npz, and the number of samples each has beyond the steps done (None: any length)
ARRAYS = {
    "q": 1,
    "x": 1,
    "x_ref": 1,
    "clearance_links": 1,
    "clearance_control_points": 1,
    "status": 0,
    "iterations": 0,
    "step_time": 0,
    "clearance_per_link": None,
    "swept_clearance_per_link": None,
    "velocity_ratio": None,
    "orientation_error": None,
    "progress": None,
    "contour_error": None,
}
#: arrays that files of older versions may lack
_OPTIONAL_ARRAYS = (
    "clearance_per_link", "swept_clearance_per_link", "velocity_ratio", "orientation_error", "progress",
    "contour_error",
)  # fmt: skip

#: the sidecar's keys and their JSON types (``settings`` may be absent in files of older versions)
META: dict[str, tuple[type, ...]] = {
    "scenario": (str,),
    "controller": (str,),
    "solver": (str, type(None)),
    "params": (dict,),
    "steps": (int,),
    "step_angle_deg": (int, float),
    "tolerance": (int, float),
    "link_names": (list,),
    "stop_reason": (str,),
    "scenario_ref": (str,),
    "settings": (dict,),
    "follow": (str,),
    "nominal_steps": (int,),
    "dt": (int, float),
    "closest_left_out": (dict,),
}
_OPTIONAL_META = ("settings", "follow", "nominal_steps", "dt", "closest_left_out")


def sidecar_path(path: str | Path) -> Path:
    """The metadata file of the trajectory ``path``: ``NAME.traj.json`` for ``NAME.npz``."""
    path = Path(path)
    return path.with_name(path.stem + SIDECAR_SUFFIX) if path.suffix == ".npz" else Path(str(path) + SIDECAR_SUFFIX)


def npz_path(path: str | Path) -> Path:
    """``path`` with the .npz suffix ``save`` gives it."""
    path = Path(path)
    return path if path.suffix == ".npz" else path.with_suffix(".npz")


def save_trajectory(traj: Trajectory, path: str | Path) -> Path:
    """Write ``traj`` to ``path`` (.npz) and its sidecar; returns the .npz path."""
    path = npz_path(path)
    meta_path = sidecar_path(path)
    arrays = {name: getattr(traj, name) for name in ARRAYS}
    arrays["status"] = np.asarray(traj.status, dtype=str)
    arrays.update({f"info__{k}": v for k, v in traj.info.items()})
    meta = {name: getattr(traj, name) for name in META}
    meta["link_names"] = list(traj.link_names)
    meta["settings"] = dict(traj.settings)
    tmp_npz = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
    tmp_meta = meta_path.with_name(f".{meta_path.name}.{os.getpid()}.tmp")
    try:
        tmp_meta.write_text(json.dumps(meta, indent=2, default=_jsonable))
        np.savez_compressed(tmp_npz, **arrays)
        os.replace(tmp_meta, meta_path)
        os.replace(tmp_npz, path)
    finally:
        for tmp in (tmp_meta, tmp_npz):
            with contextlib.suppress(OSError):
                tmp.unlink()
    return path


def _read_meta(path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"cannot read the trajectory's metadata {path}: {err}") from None
    if not isinstance(meta, dict):
        raise InputError(f"trajectory metadata {path} must be a JSON object, got a {type(meta).__name__}")
    extra = sorted(set(meta) - set(META))
    if extra:
        raise InputError(f"trajectory metadata {path} has unknown key {extra[0]!r}; expected: {', '.join(META)}")
    for key, types in META.items():
        if key not in meta:
            if key in _OPTIONAL_META:
                continue
            raise InputError(f"trajectory metadata {path} lacks the key {key!r}")
        value = meta[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            names = " or ".join("null" if t is type(None) else t.__name__ for t in types)
            raise InputError(f"trajectory metadata {path}: {key!r} must be {names}, got {value!r:.60}")
    if meta["steps"] < 1:
        raise InputError(f"trajectory metadata {path}: 'steps' must be at least 1, got {meta['steps']}")
    return meta


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise ValueError("not an .npz archive")
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as err:
        reason = "not an .npz archive" if "pickle" in str(err) else (str(err) or type(err).__name__)
        raise InputError(f"cannot read trajectory {path}: {reason} (expected the .npz of 'qpik run --save')") from None


def _check_arrays(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    for name in ARRAYS:
        if name not in arrays and name not in _OPTIONAL_ARRAYS:
            raise InputError(f"trajectory {path} lacks the array {name!r}")
    steps = len(arrays["status"])
    for name, extra in ARRAYS.items():
        if extra is not None and len(arrays[name]) != steps + extra:
            raise InputError(
                f"trajectory {path}: array {name!r} has {len(arrays[name])} samples, {steps + extra} expected"
            )
    q = np.asarray(arrays["q"])
    if q.ndim != 2 or q.shape[0] < 1 or not np.issubdtype(q.dtype, np.number):
        raise InputError(f"trajectory {path}: q must be a (samples, nq) array of numbers, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        k = int(np.argwhere(~np.isfinite(q))[0][0])
        raise InputError(f"trajectory {path}: q holds a non-finite value at sample {k}")


def load_trajectory(path: str | Path) -> Trajectory:
    """Read a trajectory written by :func:`save_trajectory` (or by older versions, sidecar ``NAME.json``).

    Raises:
        InputError: missing, unreadable or damaged files.
    """
    path = Path(path)
    meta_path = sidecar_path(path)
    if not meta_path.is_file() and path.with_suffix(".json").is_file():
        meta_path = path.with_suffix(".json")
    if not path.is_file() or not meta_path.is_file():
        raise InputError(f"trajectory files not found: {path} and {sidecar_path(path)} are both needed")
    meta = _read_meta(meta_path)
    arrays = _read_arrays(path)
    _check_arrays(path, arrays)
    info = {k[len("info__") :]: v for k, v in arrays.items() if k.startswith("info__")}
    kwargs: dict[str, Any] = {k: arrays[k] for k in ARRAYS if k in arrays}
    meta["link_names"] = tuple(meta["link_names"])
    return Trajectory(**meta, **kwargs, info=info)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return str(value)
