"""The viewer's export: a meshcat animation of recorded runs, and the standalone HTML page.

:func:`export_html` writes meshcat's static export (the three.js viewer inlined, the scene and an
animation built with :class:`meshcat.animation.Animation`); the file plays offline.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qpik.exceptions import InputError
from qpik.scenarios.base import Scenario
from qpik.simulation import Trajectory
from qpik.state import KinematicState
from qpik.viewer.scene import ArmDrawing, Scene, arm_points, check_trajectories, line, show_initial
from qpik.viewer.server import MeshcatServer, connect, disconnect
from qpik.viewer.shapes import decompose, obstacles_at

log = logging.getLogger(__name__)

TRACE_CHUNKS = 48  # the animated trace is shown in this many pieces, each appearing when reached


def animation(scene: Scene, trajectories: Sequence[Trajectory], fps: float, max_frames: int) -> Any:
    """A meshcat Animation of every trajectory (one arm each), padded to the longest run.

    Frame f shows sample k = f · stride (the last sample always included); the clip runs at ``fps``
    frames per second.
    """
    scenario = scene.scenario
    samples = max(len(t.q) for t in trajectories)
    stride = max(1, math.ceil(samples / max(1, max_frames)))
    ks = list(range(0, samples, stride))
    if ks[-1] != samples - 1:
        ks.append(samples - 1)
    moving = any(np.any(np.asarray(getattr(o, "velocity", 0.0))) for o in scenario.obstacles)
    states = [KinematicState(scenario.robot, t.q[0]) for t in trajectories]
    chunks = [_trace_chunks(scene, arm, t) for arm, t in zip(scene.arms, trajectories, strict=True)]
    tracks: dict[str, dict[str, list]] = {}

    def key(node: str, T: np.ndarray | None, visible: bool | None) -> None:
        values = tracks.setdefault(node, {})
        if T is not None:
            position, quaternion, scale = decompose(T)
            values.setdefault("position", []).append(position)
            values.setdefault("quaternion", []).append(quaternion)
            values.setdefault("scale", []).append(scale)
        if visible is not None:
            values.setdefault("visible", []).append(bool(visible))

    for k in ks:
        obstacles = obstacles_at(scenario, k) if moving else scenario.obstacles
        if moving:
            for node, pose in scene.obstacle_poses(obstacles):
                key(node, pose, None)
        for arm, traj, state, pieces in zip(scene.arms, trajectories, states, chunks, strict=True):
            sample = min(k, len(traj.q) - 1)
            state.update(traj.q[sample])
            for node, T, visible in arm.poses(state, obstacles):
                key(node, T, visible)
            reference = np.eye(4)
            reference[:3, 3] = traj.x_ref[sample]
            key(arm.reference_node, reference, None)
            for node, first in pieces:
                key(node, None, k >= first)
    return compact_animation(scene.vis, tracks, fps)


_JSTYPE = {"position": "vector3", "quaternion": "quaternion", "scale": "vector3", "visible": "boolean"}


def compact_animation(vis: Any, tracks: Mapping[str, Mapping[str, list[Any]]], fps: float) -> Any:
    """An Animation from per-frame values, without the tracks that never change (the static scene
    already holds the first frame) and with boolean tracks keyed at their changes only."""
    from meshcat.animation import Animation, AnimationClip, AnimationTrack

    anim = Animation(default_framerate=fps)
    for node, props in tracks.items():
        clip = AnimationClip(fps=fps)
        for prop, values in props.items():
            if all(v == values[0] for v in values):
                continue
            if prop == "visible":
                frames = [f for f, v in enumerate(values) if f == 0 or v != values[f - 1]]
                if frames[-1] != len(values) - 1:
                    frames.append(len(values) - 1)
            else:
                frames = list(range(len(values)))
            clip.tracks[prop] = AnimationTrack(prop, _JSTYPE[prop], frames, [values[f] for f in frames])
        if clip.tracks:
            anim.clips[vis[node].path] = clip
    return anim


def _trace_chunks(scene: Scene, arm: ArmDrawing, traj: Trajectory) -> list[tuple[str, int]]:
    """Draw the trace of ``traj`` in pieces; returns (node, sample at which it appears)."""
    x = np.asarray(traj.x, dtype=float)
    n = len(x)
    if n < 2:
        return []
    per = max(1, math.ceil((n - 1) / TRACE_CHUNKS))
    pieces = []
    for c, start in enumerate(range(0, n - 1, per)):
        end = min(start + per, n - 1)
        node = f"{arm.trace_node}/{c:03d}"
        scene.vis[node].set_object(line(x[start : end + 1], arm.trace_rgb))
        pieces.append((node, end))
    return pieces


def export_html(
    scenario: Scenario,
    trajectories: Sequence[Trajectory],
    path: str | Path,
    fps: float = 30.0,
    max_frames: int = 1500,
    labels: Sequence[str] | None = None,
) -> Path:
    """Write a standalone HTML file that plays the trajectories on ``scenario`` offline.

    One arm per trajectory: the first in its URDF colours, the others as coloured ghosts (named by
    controller in meshcat's scene panel). The page is meshcat's static export: the three.js viewer,
    the scene and a :class:`meshcat.animation.Animation` (one key per sample, ``fps`` samples per
    second, at most ``max_frames`` keys per track by striding).

    Args:
        scenario: the scene the trajectories were run on.
        trajectories: one or several recorded runs (same robot).
        path: the HTML file to write.
        fps: samples shown per second of animation.
        max_frames: largest number of animation keys.
        labels: names of the arms (default: the controllers' names).

    Returns:
        The path written.

    Raises:
        InputError: no trajectory, or one whose configurations do not fit the scenario's robot.
    """
    trajectories = check_trajectories(scenario, trajectories)
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number of frames per second, got {fps!r}")
    labels = list(labels) if labels is not None else [t.controller or f"run{i}" for i, t in enumerate(trajectories)]
    out = Path(path)
    server = MeshcatServer()
    vis = connect(server)
    try:
        t0 = time.perf_counter()
        extra = [arm_points(scenario.robot, t.q) for t in trajectories]
        scene = Scene(vis, scenario, [(lab, t.params) for lab, t in zip(labels, trajectories, strict=True)], extra)
        show_initial(scene, trajectories)
        vis.set_animation(animation(scene, trajectories, fps, max_frames), play=True, repetitions=1)
        html = vis.static_html()
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(html)
        log.info("HTML animation written to %s (%.1f MB, %.1f s)", out, len(html) / 1e6, time.perf_counter() - t0)
    finally:
        disconnect(vis)
        server.close()
    return out
