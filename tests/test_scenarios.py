"""Scenarios: built-in scenes, TOML files and their validation."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import PAPER_TOML, paper_toml

from qpik.exceptions import FrameNotFound, InputError, QpikError, ScenarioError, UnknownNameError
from qpik.scenarios import BUILTIN, load_scenario


def test_builtin_names():
    assert {"paper", "paper-g2", "paper-g3"} <= set(BUILTIN)


def test_paper_geometry(paper):
    assert paper.obstacles[0].radius == 1.0
    np.testing.assert_allclose(paper.obstacles[0].center, [2 * np.sqrt(3), 2])
    assert paper.samples == 360
    assert paper.path.step_angle == pytest.approx(np.radians(1.0))
    np.testing.assert_allclose(paper.path.reference(1).position[:2], [5.463797, 2.034905], atol=1e-6)
    np.testing.assert_allclose(np.degrees(paper.q0), [30, 30, 60, 30])


def test_g2_starts_on_its_path():
    from qpik.state import KinematicState

    g2 = load_scenario("paper-g2")
    state = KinematicState(g2.robot, g2.q0)
    np.testing.assert_allclose(state.frame_position(g2.robot.frame_id("M_E")), g2.path.reference(0).position, atol=1e-9)


def test_g3_is_a_pose_task():
    g3 = load_scenario("paper-g3")
    assert g3.task().dim == 3


def test_toml_file_equals_builtin(paper):
    scene = load_scenario(str(PAPER_TOML))
    np.testing.assert_allclose(scene.q0, paper.q0, atol=1e-15)
    np.testing.assert_allclose(scene.obstacles[0].center, paper.obstacles[0].center, atol=1e-15)
    for k in (0, 1, 100, 360):
        np.testing.assert_allclose(scene.path.reference(k).position, paper.path.reference(k).position, atol=1e-14)
    assert [s.name for s in scene.links] == [s.name for s in paper.links]
    assert [p.name for p in scene.control_points] == ["J3", "J4"]


def test_unknown_scenario_lists_known():
    with pytest.raises(UnknownNameError, match="paper"):
        load_scenario("papper")


@pytest.mark.parametrize(
    "replace, append, error, message",
    [
        ({"radius = 1.0": "radius = -1.0"}, "", InputError, "radius must be a positive"),
        ({"[task]": "[taks]"}, "", ScenarioError, "unknown key 'taks'.*did you mean 'task'"),
        ({'end_effector = "M_E"': 'end_efector = "M_E"'}, "", ScenarioError, "did you mean 'end_effector'"),
        ({'end_effector = "M_E"': 'end_effector = "M_X"'}, "", FrameNotFound, "unknown frame 'M_X'.*M_E"),
        ({"q0 = [0.5235987755982988,": "q0 = [nan,"}, "", InputError, "q0 must be finite"),
        ({"q0 = [0.5235987755982988,": "q0 = ["}, "", InputError, "q0 must have 4 entries"),
        ({'type = "circle"\nname': 'type = "blob"\nname'}, "", UnknownNameError, "obstacle type 'blob'"),
        ({"samples = 360": "samples = 0"}, "", InputError, "samples must be a positive integer"),
        ({"dt = 0.01": "dt = -0.01"}, "", InputError, "dt must be a positive"),
        ({"samples = 360": "samples = 360\nsampels = 3"}, "", ScenarioError, "did you mean 'samples'"),
        ({"[path]": "[path\n"}, "", ScenarioError, "TOML syntax error.*line"),
        ({'type = "position2d"': 'type = "position9d"'}, "", UnknownNameError, "task type"),
    ],
)
def test_bad_scenario_files(tmp_path, replace, append, error, message):
    with pytest.raises(error, match=message):
        load_scenario(str(paper_toml(tmp_path, replace, append)))


def test_missing_urdf(tmp_path):
    path = paper_toml(tmp_path)
    path.write_text(path.read_text().replace(str(paper_toml.__globals__["PLANAR_URDF"]), "nowhere.urdf"))
    with pytest.raises(QpikError, match="URDF file not found"):
        load_scenario(str(path))


def test_malformed_urdf(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    path = paper_toml(tmp_path)
    path.write_text(path.read_text().replace(str(paper_toml.__globals__["PLANAR_URDF"]), str(bad)))
    with pytest.raises(QpikError, match="malformed URDF"):
        load_scenario(str(path))


def test_urdf_without_movable_joint(tmp_path):
    from qpik.exceptions import RobotLoadError
    from qpik.robot import Robot

    urdf = tmp_path / "fixed.urdf"
    urdf.write_text(
        "<robot name='x'><link name='a'/><link name='b'/>"
        "<joint name='j' type='fixed'><parent link='a'/><child link='b'/></joint></robot>"
    )
    with pytest.raises(RobotLoadError, match="no movable joint"):
        Robot.from_urdf(urdf)


def test_scenario_settings(paper):
    short = paper.with_settings({"samples": "90", "arc": str(np.pi / 2)})
    assert short.samples == 90
    assert short.path.step_angle == pytest.approx(paper.path.step_angle)
    with pytest.raises(UnknownNameError, match="did you mean 'samples'"):
        paper.with_settings({"sample": "3"})
    with pytest.raises(InputError, match="whole number"):
        paper.with_settings({"samples": "2.5"})


def test_path_outside_reach_is_refused(tmp_path):
    path = paper_toml(tmp_path, {"radius = 2.0": "radius = 5.0"})
    with pytest.raises(InputError, match=r"leaves the arm.s reach.*8.0000 m"):
        load_scenario(str(path))
