"""Self pairs the user sees and chooses (qpik.self_pairs): the listing with the reasons of the pairs left out,
include and exclude, locked joints, and the run's report of the closest pair left out (Baxter, Panda, UR5)."""

from __future__ import annotations

import json

import coal
import numpy as np
import pinocchio as pin
import pytest

from qpik import compute_metrics, make_controller, simulate
from qpik.cli import main
from qpik.collision import CoalDistanceModel, coal_distance_factory, load_arm
from qpik.constraints import VelocityDamper
from qpik.exceptions import InputError, UnknownNameError
from qpik.paths import CirclePath
from qpik.scenarios.arms import example_robot_data_dir, example_robot_package_dirs, panda, panda_srdf, ur5, ur5_srdf
from qpik.scenarios.base import Scenario
from qpik.self_pairs import self_pairs
from qpik.state import KinematicState

BAXTER = example_robot_data_dir() / "baxter_description"
ARMS = [f"{side}_{j}" for side in ("left", "right") for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")]
_ROBOTS: dict = {}
#: a configuration where an SRDF pair ("User") of the two arms interpenetrates while every checked pair is clear
CROSSED = np.array([-1.684, -0.511, -0.944, 0.827, -2.195, -1.332, 0.501, 0.9, -0.787, 0.183, 0.973, 0.991, -1.132,
                    -1.845])  # fmt: skip


def baxter(moving=tuple(ARMS)):
    """Baxter with the joints ``moving`` free, every other one locked (the head, the grippers' fingers...)."""
    key = tuple(moving)
    if key not in _ROBOTS:
        urdf = BAXTER / "urdf/baxter.urdf"
        full = pin.buildModelFromUrdf(str(urdf))
        locked = [n for n in list(full.names)[1:] if n not in moving]
        _ROBOTS[key] = load_arm(urdf, example_robot_package_dirs(), locked_joints=locked)
    return _ROBOTS[key]


def srdf():
    return BAXTER / "srdf/baxter_manipulation.srdf"


def reasons(report):
    return {frozenset((p.a, p.b)): p.reason for p in report.left_out}


def test_the_listing_gives_every_pair_left_out_its_reason():
    report = self_pairs(baxter(), srdf())
    counts = report.counts()
    assert counts["checked"] == len(report.checked) == len(report.names) > 400
    total = len(baxter().collision_model.geometryObjects)
    assert counts["checked"] + len(report.left_out) == total * (total - 1) // 2  # every pair, once
    why = reasons(report)
    assert why[frozenset(("left_upper_elbow", "right_upper_elbow"))] == "srdf: Never"
    assert why[frozenset(("left_upper_forearm_visual", "right_upper_elbow_visual"))] == "srdf: User"
    assert why[frozenset(("left_upper_shoulder", "left_lower_shoulder"))] == "adjacent (joint left_s1)"
    assert why[frozenset(("torso", "pedestal"))] == "rigid (fixed joints)"
    assert why[frozenset(("l_gripper_l_finger_0", "l_gripper_l_finger_1"))] == "rigid (one link)"
    assert why[frozenset(("l_gripper_l_finger_0", "left_wrist"))].startswith("rigid (locked or frozen joints")
    assert "srdf: User" in report.table() and "left out" in report.table()


def test_locking_an_arm_keeps_its_pairs_with_the_other_arm():
    """Locked, the right arm hangs from the world; its bodies are rigid with one another and with the torso, but not
    adjacent to the left shoulder: left_upper_shoulder keeps its 17 pairs with the right arm (none without the fix)."""

    def shoulder_pairs(robot):
        return {n for n in self_pairs(robot).names if "left_upper_shoulder" in n and any(x.startswith(("right", "r_"))
                                                                                         for x in n)}  # fmt: skip

    free, locked = shoulder_pairs(baxter()), shoulder_pairs(baxter(ARMS[:7]))
    assert len(free) == 17 and locked == free
    why = reasons(self_pairs(baxter(ARMS[:7])))
    assert why[frozenset(("right_upper_shoulder", "right_lower_elbow"))].startswith("rigid (locked or frozen joints")
    assert why[frozenset(("right_upper_shoulder", "torso"))].startswith("rigid (locked or frozen joints right_s0")
    assert frozenset(("left_upper_shoulder", "right_upper_shoulder")) not in why  # checked


@pytest.mark.parametrize("robot_name", ["panda", "ur5"])
def test_arms_without_locked_joints_in_the_way_keep_their_pairs(robot_name):
    """Panda (its SRDF) and UR5 (with and without its SRDF): the pairs of the former rule (bodies on one joint or on
    parent and child joints left out), which joint-level adjacency gives where no locked joint is in the way."""
    robot, srdf_file = (panda(), panda_srdf()) if robot_name == "panda" else (ur5(), ur5_srdf())
    model, objs = robot.model, robot.collision_model.geometryObjects
    for use in (srdf_file,) if robot_name == "panda" else (None, srdf_file):
        disabled = {} if use is None else {frozenset(p) for p in _srdf_links(use)}
        former = set()
        for i in range(len(objs)):
            for j in range(i + 1, len(objs)):
                ji, jj = objs[i].parentJoint, objs[j].parentJoint
                la, lb = model.frames[objs[i].parentFrame].name, model.frames[objs[j].parentFrame].name
                if ji == jj or model.parents[ji] == jj or model.parents[jj] == ji or frozenset((la, lb)) in disabled:
                    continue
                former.add((i, j))
        assert set(self_pairs(robot, use).checked) == former


def _srdf_links(path):
    from qpik.self_pairs import srdf_disabled

    return [tuple(p) for p in srdf_disabled(path)]


def test_include_and_exclude_by_bodies_and_pairs():
    robot = baxter()
    base = self_pairs(robot, srdf())
    pair = ("left_upper_elbow", "right_upper_elbow")
    back = self_pairs(robot, srdf(), include=[pair])
    assert pair in back.names and len(back.checked) == len(base.checked) + 1
    adjacent = self_pairs(robot, srdf(), include=[("left_upper_shoulder", "left_lower_shoulder")])
    assert ("left_upper_shoulder", "left_lower_shoulder") in adjacent.names
    rigid = self_pairs(robot, srdf(), include=[("torso", "pedestal")])  # its distance never changes: stays out
    assert rigid.checked == base.checked
    out = self_pairs(robot, srdf(), include=[pair], exclude=["right_upper_elbow"])  # exclude wins
    assert not any("right_upper_elbow" in n for n in out.names)
    assert reasons(out)[frozenset(pair)] == "excluded"
    assert all(reasons(out)[frozenset(n)] == "excluded" for n in base.names if "right_upper_elbow" in n)
    with pytest.raises(UnknownNameError, match="right_upper_elbw"):
        self_pairs(robot, srdf(), exclude=["right_upper_elbw"])
    with pytest.raises(InputError, match="pairs"):
        self_pairs(robot, srdf(), exclude=[("a", "b", "c")])
    # the damper and the distance model take the same parameters and list the same pairs
    damper = VelocityDamper(robot, d_s=0.02, d_infl=0.1, self_collision=True, srdf=str(srdf()), self_include=[pair],
                            self_exclude=["left_wrist"])  # fmt: skip
    assert damper.self_pair_report == self_pairs(robot, srdf(), include=[pair], exclude=["left_wrist"])
    assert f"damper:{pair[0]}/{pair[1]}" in damper.names


def test_the_run_reports_the_closest_pair_the_srdf_left_out(tmp_path):
    """A run whose every step is 'ok' while two bodies the SRDF disables ("User") interpenetrate: the metrics name
    the pair, its distance and sample, and coal measures the same distance on the two geometries."""
    robot = baxter()
    start = KinematicState(robot, CROSSED).frame_position(robot.frame_id("left_gripper"))
    scene = Scenario(
        name="baxter-crossed", description="", robot=robot, q0=CROSSED, end_effector="left_gripper",
        task_type="position", path=CirclePath(center=start + np.array([0.02, 0.0, 0.0]), radius=0.02,
                                              start_angle=np.pi, arc=np.pi / 2, samples=40, dt=0.01),
        obstacles=(), links=tuple(robot.chain_segments("left_gripper")), control_points=(), tolerance=0.2,
        distance_model=coal_distance_factory(self_collision=True, srdf=srdf()),
    )  # fmt: skip
    traj = simulate(make_controller("qp", scene, {"d_s": 0.02, "d_infl": 0.1, "xi": 0.04}))
    metrics = compute_metrics(traj).to_dict()
    assert set(metrics["statuses"]) == {"ok"}
    hidden = metrics["closest_left_out"]["srdf"]
    assert hidden["pair"] == "left_upper_forearm_visual/right_upper_elbow_visual" and hidden["reason"] == "srdf: User"
    assert hidden["distance"] < -0.05
    gm = robot.collision_model
    state = KinematicState(robot, traj.q[hidden["sample"]])
    gdata = pin.GeometryData(gm)
    pin.updateGeometryPlacements(robot.model, state.data, gm, gdata)
    a, b = (gm.getGeometryId(name) for name in ("left_upper_forearm_visual_0", "right_upper_elbow_visual_0"))
    placed = [coal.Transform3s(gdata.oMg[k].rotation, gdata.oMg[k].translation) for k in (a, b)]
    shapes = [gm.geometryObjects[k].geometry for k in (a, b)]
    measured = coal.distance(shapes[0], placed[0], shapes[1], placed[1], coal.DistanceRequest(), coal.DistanceResult())
    assert hidden["distance"] == pytest.approx(measured, abs=1e-6)
    every = [CoalDistanceModel(robot, [], self_collision=True, srdf=srdf()).left_out(KinematicState(robot, q))
             for q in traj.q]  # fmt: skip
    k = [i for i, r in enumerate(every[0][2]) if r.startswith("srdf")]
    assert hidden["distance"] == pytest.approx(min(float(e[1][k].min()) for e in every), abs=1e-9)
    path = traj.save(tmp_path / "run.npz")  # the files keep it
    assert json.loads((tmp_path / "run.traj.json").read_text())["closest_left_out"]["srdf"]["pair"] == hidden["pair"]
    assert type(traj).load(path).closest_left_out == traj.closest_left_out


def test_qpik_pairs_lists_a_scene(capsys, tmp_path):
    assert main(["pairs", "panda-sphere"]) == 0
    text = capsys.readouterr().out
    assert "44 self pairs checked" in text and "panda_link0 / panda_link2: srdf: Never" in text
    assert main(["pairs", "ur5-box", "--json", str(tmp_path / "p.json")]) == 0
    rows = json.loads((tmp_path / "p.json").read_text())
    assert rows["counts"]["checked"] == len(rows["checked"]) == 16
    assert {"a", "b", "reason"} <= set(rows["left_out"][0])
    assert main(["pairs", "paper"]) == 0 and "no self pairs" in capsys.readouterr().out


def test_a_scene_file_includes_and_excludes(tmp_path):
    from qpik.scenarios import load_scenario

    toml = tmp_path / "scene.toml"
    toml.write_text(
        'name = "ur5-pairs"\n'
        '[robot]\nurdf = "package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"\n'
        'end_effector = "tool0"\nq0 = [0.0, -1.2, 1.6, -1.97, -1.57, 0.0]\n'
        '[self_collision]\nsrdf = "package://example-robot-data/robots/ur_description/srdf/ur5.srdf"\n'
        'include = [["base_link", "wrist_3_link"]]\nexclude = ["ee_link"]\n'
        '[path]\ntype = "circle"\ncenter = [0.4, 0.1, 0.4]\nradius = 0.05\n'
    )
    report = load_scenario(str(toml)).link_distances().self_pair_report
    assert ("base_link", "wrist_3_link") in report.names and not any("ee_link" in n for n in report.names)
    toml.write_text(toml.read_text().replace('exclude = ["ee_link"]', "exclude = [1]"))
    with pytest.raises(InputError, match="exclude"):
        load_scenario(str(toml))
