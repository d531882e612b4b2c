"""`qpik campaign`: Wilson intervals, the reachability test on hand-made scenes, reproducible draws."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from qpik.cli import main
from qpik.exceptions import InputError
from qpik.paths import CirclePath
from qpik.runs import build_controller, comparable
from qpik.scenarios import load_scenario
from qpik.state import KinematicState
from qpik.studies.campaign import (
    CampaignConfig,
    Scene,
    arm_geometry,
    classify,
    classify_points,
    classify_scene,
    draw_scene,
    draw_scenes,
    rope_length,
    run_campaign,
    scene_scenario,
    wilson_interval,
)

Z = 1.959963984540054


# --------------------------------------------------------------------------- Wilson
def test_wilson_by_hand():
    # k = 0: the interval is [0, z²/(n + z²)]; k = n: [n/(n + z²), 1]
    assert wilson_interval(0, 10) == pytest.approx((0.0, Z**2 / (10 + Z**2)))
    assert wilson_interval(12, 12) == pytest.approx((12 / (12 + Z**2), 1.0))
    # 7 of 12, worked by hand: centre (7/12 + z²/24)/(1 + z²/12) = 0.563126,
    # half-width z/(1 + z²/12)·sqrt((7/12)(5/12)/12 + z²/576) = 0.243613
    lo, hi = wilson_interval(7, 12)
    assert lo == pytest.approx(0.563126 - 0.243613, abs=2e-6)
    assert hi == pytest.approx(0.563126 + 0.243613, abs=2e-6)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(InputError):
        wilson_interval(5, 4)


# --------------------------------------------------------------------------- reachability
def test_rope_length_is_continuous_where_the_string_starts_to_wrap():
    rho_a, rho_b, r = 3.0, 2.0, 1.0
    boundary = math.acos(r / rho_a) + math.acos(r / rho_b)
    below, above = rope_length(rho_a, np.array([rho_b, rho_b]), np.array([boundary - 1e-9, boundary + 1e-9]), r)
    assert below == pytest.approx(above, abs=1e-7)
    assert below == pytest.approx(math.sqrt(rho_a**2 - r**2) + math.sqrt(rho_b**2 - r**2), abs=1e-7)
    # a full extra turn adds the circumference
    far = rope_length(rho_a, np.array([rho_b]), np.array([boundary + 2 * math.pi]), r)[0]
    assert far - above == pytest.approx(2 * math.pi * r, abs=1e-7)


@pytest.mark.parametrize(
    ("name", "arc", "feasible", "first_bad"),
    [
        ("paper", 2 * math.pi, True, None),  # G1: the full turn CCW (THEORY §1)
        ("paper", -2 * math.pi, False, 123),  # G1 clockwise: ≈122° (THEORY §1)
        ("paper-g2", 2 * math.pi, False, 101),  # G2: ≈101° CCW
        ("paper-g2", -2 * math.pi, False, 241),  # G2: ≈241° CW
    ],
)
def test_theory_bounds_on_the_paper_scenes(name, arc, feasible, first_bad):
    verdict = classify(load_scenario(name).with_settings({"arc": arc}))
    assert verdict.feasible is feasible
    assert verdict.first_unreachable_sample == first_bad
    if not feasible:
        assert verdict.reason == "rope_length" and verdict.max_rope_ratio > 1


def test_classifier_on_hand_made_scenes(paper):
    arm = arm_geometry(paper)
    assert arm.base == pytest.approx([0.0, 2.0]) and arm.reach == pytest.approx(8.0) and arm.inner_reach == 0
    chain0 = np.array([[0, 2], [1, 3.732051], [2.732051, 4.732051], [4.464102, 3.732051], [5.464102, 2.0]])

    def verdict(center, r, R, alpha0=0.0, arc=2 * math.pi, chain=chain0):
        path = CirclePath(center=(*center, 0.0), radius=R, start_angle=alpha0, arc=arc, samples=360)
        xy = np.array([path.reference(k).position[:2] for k in range(361)])
        return classify_points(arm, np.array(center), r, xy, np.asarray(chain, float), path.arc_deg)

    c = (2 * math.sqrt(3), 2.0)
    assert verdict(c, 1.0, 2.0).feasible  # the paper's G1 itself
    assert verdict((0.3, 2.2), 0.5, 5.0).reason == "base_in_obstacle"  # the circle covers J1
    assert verdict((0.5, 1.0), 0.6, 5.0).reason == "base_in_obstacle"  # ... or the pedestal
    assert verdict((5.0, 2.0), 1.0, 4.0, alpha0=0.0).reason == "start_out_of_reach"  # start 9 m from J1
    assert verdict(c, 1.0, 2.0, alpha0=0.5).reason == "start_ik_failed"  # q0 does not put M_E on the start
    # the start chain is fine, but a circle that cuts link l3 at θ0 with its path starting at M_E
    cut = np.array([3.6, 4.2])
    R = float(np.linalg.norm(chain0[-1] - cut))
    a0 = math.atan2(chain0[-1][1] - cut[1], chain0[-1][0] - cut[0])
    assert verdict(tuple(cut), 0.5, R, alpha0=a0).reason == "start_penetrates"
    # the path swings out of the 8 m disc about J1 half-way round
    far = np.array([7.0, 2.0])
    a0 = math.atan2(chain0[-1][1] - far[1], chain0[-1][0] - far[0])
    R = float(np.linalg.norm(chain0[-1] - far))
    out = verdict(tuple(far), 0.3, R, alpha0=a0)
    assert out.reason == "leaves_workspace" and 0 < out.first_unreachable_sample < 360


# --------------------------------------------------------------------------- random scenes
def _same_verdict(a, b) -> bool:
    fields = dataclasses.asdict(a), dataclasses.asdict(b)
    return all(
        math.isclose(x, y, rel_tol=1e-12) or (math.isnan(x) and math.isnan(y))
        if isinstance(x, float) and isinstance(y, float)
        else x == y
        for x, y in zip(fields[0].values(), fields[1].values(), strict=True)
    )


def test_scenes_are_reproducible_and_start_on_the_path():
    config = CampaignConfig(scenes=12, seed=7)
    a, b = draw_scenes(config), draw_scenes(config)
    assert a == b
    assert draw_scene(dataclasses.replace(config, scenes=3), 5) == a[5]  # independent of the campaign size
    assert draw_scene(dataclasses.replace(config, seed=8), 5) != a[5]
    feasible = [s for s in a if s.reach.feasible]
    assert feasible, "12 scenes with no reachable one"
    base = load_scenario("paper")
    for scene in feasible:
        scenario = scene_scenario(base, scene, config)
        state = KinematicState(scenario.robot, scenario.q0)
        x = state.frame_position(scenario.robot.frame_id("M_E"))
        np.testing.assert_allclose(x, scenario.path.reference(0).position, atol=1e-8)
        assert 0.6 <= scene.radius <= 1.4 and 0.7 <= scene.path_radius - scene.radius <= 1.3
        # the scene's verdict from its scenario and from its own numbers: two routes through the trigonometry,
        # equal in every verdict and to rounding in the figures (one unit in the last place seen)
        for reach in (classify(scenario), classify_scene(config, scene)):
            assert _same_verdict(reach, scene.reach), (reach, scene.reach)
    assert len({s.q0 for s in a}) == len(a)


def test_campaign_runs_keep_the_base_scenes_controller_settings():
    """A campaign scene is the paper scene moved: its methods run as the paper's (no step limit)."""
    config = CampaignConfig(scenes=12, seed=7)
    scene = next(s for s in draw_scenes(config) if s.reach.feasible)
    scenario = scene_scenario(load_scenario("paper"), scene, config)
    for name in ("pinv", "gpm", "ejm-newton"):
        assert build_controller(scenario, name).params.limit_step is False
        assert build_controller(scenario, name, {"limit_step": True}).params.limit_step is True


def test_scene_value_object_and_config_validation():
    with pytest.raises(InputError):
        CampaignConfig(scenes=0)
    with pytest.raises(InputError):
        CampaignConfig(radius=(1.0, 0.5))
    scene = draw_scene(CampaignConfig(scenes=1, seed=1), 0)
    d = scene.to_dict()
    assert isinstance(scene, Scene) and d["feasible"] == scene.reach.feasible and len(d["q0"]) == 4
    json.dumps(d)


# --------------------------------------------------------------------------- a small campaign
@pytest.fixture(scope="module")
def small():
    config = CampaignConfig(scenes=12, seed=3)
    return config, run_campaign(config, ("pinv",), run_infeasible=True)


def test_small_campaign_counts_and_intervals(small):
    _, result = small
    s = result.summary
    feasible = [x for x in result.scenes if x.reach.feasible]
    assert s["scenes"] == 12 and s["feasible"] == len(feasible) and s["infeasible"] == 12 - len(feasible)
    assert sum(s["infeasible_by_reason"].values()) == s["infeasible"]
    (row,) = s["controllers"]
    assert row["runs"] == len(feasible)
    ok = sum(1 for r in result.rows if r["feasible"] and r["success"])
    assert row["successes"] == ok
    assert row["wilson_95"] == pytest.approx(list(wilson_interval(ok, len(feasible))))
    arcs = sorted(r["arc_deg"] for r in result.rows if r["feasible"])
    assert row["medians"]["arc_deg"] == pytest.approx(float(np.median(arcs)))
    # no controller can succeed where the geometric test says the path is out of reach
    assert row["infeasible_runs"] == 12 - len(feasible) and row["infeasible_successes"] == 0


def test_small_campaign_is_reproducible(small):
    config, result = small
    again = run_campaign(config, ("pinv",), run_infeasible=True, workers=2)
    assert [comparable(r) for r in again.rows] == [comparable(r) for r in result.rows]
    assert again.summary["controllers"][0]["successes"] == result.summary["controllers"][0]["successes"]


def test_campaign_cli(tmp_path, capsys):
    out = tmp_path / "c"
    code = main(["campaign", "--controllers", "pinv", "--scenes", "12", "--seed", "3", "--steps", "30",
                 "--out", str(out), "--json", "-", "--no-progress"])  # fmt: skip
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["config"]["seed"] == 3 and summary["scenes"] == 12
    for name in ("scenes.json", "runs.json", "summary.json", "summary.md", "campaign_success.png"):
        assert (out / name).stat().st_size > 0
    assert "95% Wilson" in (out / "summary.md").read_text()
    runs = json.loads((out / "runs.json").read_text())
    assert all(r["completed_steps"] == 30 for r in runs)


def test_campaign_cli_bad_input(capsys):
    assert main(["campaign", "--controllers", "pinv", "--scenes", "2", "--set", "etaa=1", "--no-progress"]) == 2
    assert "unknown parameter" in capsys.readouterr().err
    assert main(["campaign", "--controllers", "pinv", "--scenes", "0", "--no-progress"]) == 2
