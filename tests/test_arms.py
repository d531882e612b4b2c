"""The built-in 3D scenes panda-sphere and ur5-box, end to end on full runs (< 1 s each).

Must show (issue "any URDF arm"): qp and hqp keep every link at least d_s − 1e-3 m from the obstacle
and track within 2 mm wherever the reference is farther than d_infl from it; the scenario files give
the same runs as the built-ins; example-robot-data's package folders resolve.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qpik.collision import CoalDistanceModel
from qpik.metrics import compute_metrics
from qpik.runs import prepare_run
from qpik.scenarios import load_scenario
from qpik.scenarios.arms import example_robot_data_dir, example_robot_package_dirs, panda, resolve_example_robot, ur5
from qpik.simulation import simulate
from qpik.state import KinematicState

SCENES = {"panda-sphere": "panda_sphere.toml", "ur5-box": "ur5_box.toml"}
ROOT = Path(__file__).resolve().parent.parent
SCENARIO_DIR = ROOT / "qpik" / "scenarios"
EXAMPLE = ROOT / "examples" / "own_arm.py"
TIMING_KEYS = {"step_time_median_us", "step_time_p95_us", "scenario"}


@functools.cache
def run(scene: str, controller: str):
    """(scenario, controller, trajectory) of a full run, with the scene's controller defaults (as the CLI)."""
    scenario, ctl = prepare_run(scene, controller, None, {})
    return scenario, ctl, simulate(ctl, scenario)


def obstacle_clearance(scenario, trajectory) -> np.ndarray:
    """Smallest distance of any robot collision body to any obstacle, per sample [m] (no self pairs)."""
    model = CoalDistanceModel(scenario.robot, scenario.obstacles)
    state = KinematicState(scenario.robot, scenario.q0)
    out = []
    for q in trajectory.q:
        state.update(q)
        out.append(model.evaluate(state, with_rows=False).d.min())
    return np.array(out)


def far_mask(scenario, trajectory, d_infl: float) -> np.ndarray:
    """Samples whose reference point is farther than d_infl from every obstacle."""
    x_ref = trajectory.x_ref
    d = np.min([o.segment_distance(x_ref, x_ref).d for o in scenario.obstacles], axis=0)
    return d > d_infl


@pytest.mark.parametrize("controller", ["qp", "hqp"])
@pytest.mark.parametrize("scene", list(SCENES))
def test_links_keep_the_safety_distance(scene, controller):
    scenario, ctl, traj = run(scene, controller)
    d_s = ctl.params.d_s
    assert d_s == scenario.controller["d_s"] == 0.02  # the scene's d_s reached the controller
    assert traj.completed_steps == scenario.samples
    clearance = obstacle_clearance(scenario, traj)
    assert clearance.min() >= d_s - 1e-3
    assert clearance.min() < d_s + 2e-3  # the obstacle was in the way: the dampers held it off
    assert traj.clearance_links.min() >= d_s - 1e-3  # self-collision pairs included
    metrics = compute_metrics(traj)
    assert metrics.penetration_steps == 0 and metrics.success


@pytest.mark.parametrize("controller", ["qp", "hqp"])
@pytest.mark.parametrize("scene", list(SCENES))
def test_tracking_within_2mm_away_from_the_obstacle(scene, controller):
    scenario, ctl, traj = run(scene, controller)
    far = far_mask(scenario, traj, ctl.params.d_infl)
    assert far.sum() >= 50, "the path must have a part farther than d_infl from the obstacle"
    assert not far.all(), "the path must come near the obstacle"
    error = traj.tracking_error
    assert error[far].max() <= 2e-3
    assert error[~far].max() > 0.01  # near the obstacle the hand had to leave the path


@pytest.mark.parametrize("scene", list(SCENES))
def test_the_baseline_collides(scene):
    scenario, _, traj = run(scene, "pinv")
    assert obstacle_clearance(scenario, traj).min() < -0.05
    assert traj.tracking_error.max() < 1e-3


@pytest.mark.parametrize("scene", list(SCENES))
def test_scenario_file_gives_the_builtin_run(scene):
    path = SCENARIO_DIR / SCENES[scene]
    scenario, ctl, traj = run(str(path), "qp")
    builtin_scenario, builtin_ctl, builtin = run(scene, "qp")
    assert scenario.source is not None and scenario.name == builtin_scenario.name
    assert ctl.params == builtin_ctl.params
    np.testing.assert_allclose(traj.q, builtin.q, atol=1e-9)
    a, b = compute_metrics(traj).to_dict(), compute_metrics(builtin).to_dict()
    for key in set(a) - TIMING_KEYS:
        assert_same(a[key], b[key], key)


def assert_same(a, b, key: str) -> None:
    """Equal values, floats to 1e-9 (also inside dicts such as closest_left_out)."""
    if isinstance(a, float):
        assert a == pytest.approx(b, abs=1e-9), key
    elif isinstance(a, dict) and isinstance(b, dict):
        assert set(a) == set(b), key
        for k in a:
            assert_same(a[k], b[k], f"{key}.{k}")
    else:
        assert a == b, key


def test_example_robot_data_package_dirs_resolve():
    robots = example_robot_data_dir()
    assert robots.name == "robots" and (robots / "panda_description" / "urdf" / "panda.urdf").is_file()
    dirs = [Path(d) for d in example_robot_package_dirs()]
    assert all(d.is_dir() for d in dirs)
    # package://example-robot-data/robots/... resolves under the first folder (share/)
    assert (dirs[0] / "example-robot-data" / "robots") == robots
    srdf = resolve_example_robot("package://example-robot-data/robots/panda_description/srdf/panda.srdf")
    assert srdf.is_file() and srdf == robots / "panda_description" / "srdf" / "panda.srdf"
    for robot in (panda(), ur5()):
        meshes = [
            o.meshPath for o in robot.collision_model.geometryObjects if o.meshPath.endswith((".stl", ".dae", ".obj"))
        ]
        assert meshes and all(Path(m).is_file() and Path(m).is_relative_to(robots) for m in meshes)


def test_builtin_scenes_load_by_name_and_file():
    for scene, file in SCENES.items():
        assert load_scenario(scene).name == scene
        assert load_scenario(str(SCENARIO_DIR / file)).name == scene


def load_example():
    spec = importlib.util.spec_from_file_location("own_arm", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_own_arm_example_avoids_the_box_and_tracks():
    example = load_example()
    m = example.run(**example.panda_files())
    assert m["completed_steps"] == 400 and m["success"]
    assert 0.02 - 1e-3 <= m["min_clearance_links"] < 0.025
    assert 0.01 < m["tracking_error_max"] < 0.12  # it went round the box, and came back within tolerance


def test_own_arm_example_runs_as_a_script_on_another_urdf():
    robots = example_robot_data_dir()
    args = ["--urdf", str(robots / "ur_description" / "urdf" / "ur5_robot.urdf"), "--frame", "tool0", "--steps", "40"]
    for folder in example_robot_package_dirs():
        args += ["--package-dir", folder]
    out = subprocess.run([sys.executable, str(EXAMPLE), *args], capture_output=True, text=True, timeout=120, check=True)
    m = json.loads(out.stdout)
    assert m["completed_steps"] == 40 and m["min_clearance_links"] > 0


def test_docs_show_the_example_and_a_readme_example_that_runs(capsys):
    import inspect
    import re

    docs = (ROOT / "docs" / "arms.md").read_text()
    assert inspect.getsource(load_example().run) in docs
    block = re.search(r"## README example\n\n```python\n(.*?)```", docs, re.S)
    assert block is not None
    exec(compile(block.group(1), "README example", "exec"), {})
    printed = capsys.readouterr().out.split()
    assert printed[0] == "True" and 0.019 <= float(printed[2]) < 0.025
