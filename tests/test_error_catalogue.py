"""The error catalogue (docs/errors.md): every user mistake, what qpik answers, one test per row.

Each row is run twice: through the library (``cmd_*`` functions called directly, so the exception's class
is seen) and through ``qpik.cli.main`` (exit status 2, one line on stderr, no traceback).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from helpers import PLANAR_URDF, ROOT, chain_urdf, continuous_urdf, mimic_urdf, paper_toml

from qpik import exceptions as ex
from qpik.cli import build_parser, main

MESHLESS_URDF = """<robot name="arm">
  <link name="base"/>
  <link name="l1"><collision><geometry><mesh filename="{mesh}"/></geometry></collision></link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="fixed"><parent link="l1"/><child link="tip"/><origin xyz="1 0 0"/></joint>
</robot>
"""


def _scene(tmp: Path, replace: dict[str, str] | None = None, append: str = "") -> str:
    return str(paper_toml(tmp, replace, append))


def _urdf_scene(tmp: Path, urdf_text: str, extra_robot: str = "") -> str:
    urdf = tmp / "arm.urdf"
    urdf.write_text(urdf_text)
    return _scene(tmp, {f'urdf = "{PLANAR_URDF}"': f'urdf = "{urdf}"{extra_robot}'})


def _run(*args):
    return ["run", *args]


def _damaged(tmp: Path, damage: str) -> list[str]:
    """``view`` of a saved 3-sample run with one kind of damage (its files written here)."""
    import json

    import numpy as np

    from qpik.runs import execute, prepare_run
    from qpik.trajectory import sidecar_path

    npz = tmp / "run.npz"
    execute(prepare_run("paper", "pinv", None, {}), steps=3).trajectory.save(npz)
    meta_path = sidecar_path(npz)
    meta = json.loads(meta_path.read_text())
    if damage == "truncated":
        npz.write_bytes(npz.read_bytes()[:500])
    elif damage == "text":
        npz.write_text("q = 1, 2, 3\n")
    elif damage == "nan":
        with np.load(npz) as data:
            arrays = {k: data[k] for k in data.files}
        arrays["q"][1, 0] = np.nan
        np.savez_compressed(npz, **arrays)
    else:
        damaged = {"list": [meta], "extra": {**meta, "colour": "red"}, "steps": dict(meta, steps=None)}[damage]
        if damage == "steps":
            del damaged["steps"]
        meta_path.write_text(json.dumps(damaged))
    return ["view", str(npz), "--html", str(tmp / "replay.html")]


#: id → (arguments builder, expected exception class, message excerpt (regex))
CATALOGUE = {
    "urdf-missing": (lambda t: _run(_scene(t, {str(PLANAR_URDF): "/nowhere/arm.urdf"}), "-c", "pinv"),
                     ex.RobotLoadError, "URDF file not found: /nowhere/arm.urdf"),
    "urdf-malformed": (lambda t: _run(_urdf_scene(t, "<robot name='x'><link name='a'>"), "-c", "pinv"),
                       ex.RobotLoadError, "malformed URDF .*arm.urdf: .*XML"),
    "urdf-no-movable-joint": (lambda t: _run(_urdf_scene(t, "<robot name='x'><link name='a'/></robot>"), "-c", "pinv"),
                              ex.RobotLoadError, "has no movable joint"),
    "urdf-mesh-missing": (lambda t: _run(_urdf_scene(t, MESHLESS_URDF.format(mesh="missing/link.stl"),
                                                     '\ncollision = true\ncollision_bodies = ["l1"]'), "-c", "pinv"),
                          ex.RobotLoadError, "cannot load collision geometry"),
    "frame-unknown": (lambda t: _run(_scene(t, {'end_effector = "M_E"': 'end_effector = "M_EE"'}), "-c", "pinv"),
                      ex.FrameNotFound, "unknown frame 'M_EE' \\(did you mean 'M_E'\\?\\); known: .*J1"),
    "control-point-unknown": (lambda t: _run(_scene(t, {'["J3", "J4"]': '["J3", "J5"]'}), "-c", "gpm"),
                              ex.FrameNotFound, "unknown frame 'J5'"),
    "joint-unknown": (lambda t: _run(_scene(t, {'end_effector = "M_E"': 'end_effector = "M_E"\nlocked_joints = ["J9"]'
                                                }), "-c", "pinv"),
                      ex.UnknownNameError, "unknown joint 'J9'.*known: J1, J2, J3, J4"),
    "scenario-unknown": (lambda t: _run("papr", "-c", "pinv"), ex.UnknownNameError,
                         "unknown scenario 'papr' \\(did you mean 'paper'\\?\\); known: .*paper-g2"),
    "scenario-file-missing": (lambda t: _run(str(t / "none.toml"), "-c", "pinv"), ex.ScenarioError,
                              "scenario file not found"),
    "controller-unknown": (lambda t: _run("paper", "-c", "gmp"), ex.UnknownNameError,
                           "unknown controller 'gmp' \\(did you mean 'gpm'\\?\\)"),
    "solver-unknown": (lambda t: _run("paper", "-c", "qp", "--solver", "daqpp"), ex.UnknownNameError,
                       "unknown QP solver 'daqpp' \\(did you mean 'daqp'\\?\\)"),
    "solver-not-installed": (lambda t: _run("paper", "-c", "qp", "--solver", "mosek"), ex.SolverNotAvailable,
                             "'mosek' is not installed; install it with: pip install mosek"),
    "solver-on-closed-form": (lambda t: _run("paper", "-c", "gpm", "--solver", "daqp"), ex.InputError,
                              "uses no QP solver"),
    "parameter-unknown": (lambda t: _run("paper", "-c", "gpm", "--set", "etaa=1"), ex.UnknownNameError,
                          "'etaa' \\(did you mean 'eta'\\?\\)"),
    "parameter-wrong-type": (lambda t: _run("paper", "-c", "gpm", "--set", "eta=big"), ex.InputError,
                             "parameter 'eta' expects float, got 'big'"),
    "parameter-nan": (lambda t: _run("paper", "-c", "gpm", "--set", "eta=nan"), ex.InputError,
                      "parameter 'eta' must be a finite number"),
    "parameter-inf": (lambda t: _run("paper", "-c", "qp", "--set", "xi=inf"), ex.InputError,
                      "parameter 'xi' must be a finite number"),
    "parameter-out-of-range": (lambda t: _run("paper", "-c", "gpm", "--set", "eta=-1"), ex.InputError,
                               "eta .* must be > 0"),
    "set-syntax": (lambda t: _run("paper", "-c", "pinv", "--set", "damping"), ex.InputError, "--set expects key=value"),
    "q0-nan": (lambda t: _run(_scene(t, {"q0 = [0.5235987755982988,": "q0 = [nan,"}), "-c", "pinv"),
               ex.InputError, "q0 must be finite"),
    "q0-inf": (lambda t: _run(_scene(t, {"q0 = [0.5235987755982988,": "q0 = [inf,"}), "-c", "pinv"),
               ex.InputError, "q0 must be finite"),
    "q0-wrong-size": (lambda t: _run(_scene(t, {"q0 = [0.5235987755982988,": "q0 = ["}), "-c", "pinv"),
                      ex.InputError, "q0 must have 4 entries"),
    "obstacle-nan": (lambda t: _run(_scene(t, {"center = [3.4641016151377544, 2.0]": "center = [nan, 2.0]"}),
                                    "-c", "pinv"),
                     ex.InputError, "circle 'circle0' center must be finite"),
    "obstacle-radius-negative": (lambda t: _run(_scene(t, {"radius = 1.0": "radius = -1.0"}), "-c", "pinv"),
                                 ex.InputError, "circle 'circle0' radius must be a positive finite number"),
    "obstacle-radius-inf": (lambda t: _run(_scene(t, {"radius = 1.0": "radius = inf"}), "-c", "pinv"),
                            ex.InputError, "radius must be a positive finite number"),
    "obstacle-type-unknown": (lambda t: _run(_scene(t, {'type = "circle"\nname': 'type = "cirle"\nname'}),
                                             "-c", "pinv"),
                              ex.UnknownNameError, "unknown obstacle type 'cirle' \\(did you mean 'circle'\\?\\)"),
    "path-nan": (lambda t: _run(_scene(t, {"center = [3.4641016151377544, 2.0, 0.0]": "center = [nan, 2.0, 0.0]"}),
                                "-c", "pinv"),
                 ex.InputError, "circle path center must be 3 finite numbers"),
    "path-radius-negative": (lambda t: _run(_scene(t, {"radius = 2.0": "radius = -2.0"}), "-c", "pinv"),
                             ex.InputError, "circle path radius must be positive"),
    "path-dt-nan": (lambda t: _run(_scene(t, {"dt = 0.01": "dt = nan"}), "-c", "pinv"),
                    ex.InputError, "dt must be a positive finite number"),
    "path-samples-zero": (lambda t: _run(_scene(t, {"samples = 360": "samples = 0"}), "-c", "pinv"),
                          ex.InputError, "samples must be a positive integer"),
    "path-out-of-reach": (lambda t: _run(_scene(t, {"radius = 2.0": "radius = 5.0"}), "-c", "pinv"),
                          ex.InputError, "the path leaves the arm's reach"),
    "ds-not-below-dinfl": (lambda t: _run("paper", "-c", "qp", "--set", "d_s=0.3", "--set", "d_infl=0.2"),
                           ex.InputError, "d_s < d_infl"),
    "toml-syntax": (lambda t: _run(_scene(t, {"[path]": "[path"}), "-c", "pinv"),
                    ex.ScenarioError, "TOML syntax error .*line \\d+"),
    "toml-too-deep": (lambda t: _run(_scene(t, append="\ndeep = " + "[" * 5000 + "]" * 5000 + "\n"), "-c", "pinv"),
                      ex.ScenarioError, "nests its arrays or tables too deeply"),
    "links-leave-out-chain": (lambda t: _run(_scene(t, {'control_points = ["J3", "J4"]':
                                                        'control_points = ["J3", "J4"]\nlinks = []'}), "-c", "qp"),
                              ex.ScenarioError, "links leave out the chain's link\\(s\\) link1, link2"),
    "output-empty": (lambda t: _run("paper", "-c", "pinv", "--json", ""), ex.InputError, "--json is empty"),
    "save-device": (lambda t: _run("paper", "-c", "pinv", "--save", "/dev/null"), ex.InputError,
                    "--save '/dev/null' is not a regular file"),
    "toml-key-unknown": (lambda t: _run(_scene(t, {"[task]": "[tsak]"}), "-c", "pinv"), ex.ScenarioError,
                         "unknown key 'tsak' in the scenario file \\(did you mean 'task'\\?\\)"),
    "toml-key-missing": (lambda t: _run(_scene(t, {'end_effector = "M_E"\n': ""}), "-c", "pinv"),
                         ex.ScenarioError, "\\[robot\\] lacks 'end_effector'"),
    "toml-wrong-type": (lambda t: _run(_scene(t, {'["J3", "J4"]': "3"}), "-c", "pinv"), ex.ScenarioError,
                        "control_points must be a list of strings"),
    "trajectory-missing": (lambda t: ["view", str(t / "none.npz")], ex.InputError, "trajectory files not found"),
    # issue 14, second round: sizes, booleans, huge obstacles, configurations, URDF structure
    "samples-out-of-range": (lambda t: _run("paper", "-c", "pinv", "--set", "samples=1e20"),
                             ex.InputError, "samples must be a whole number in 2..1,000,000, got '1e20'"),
    "path-samples-one": (lambda t: _run(_scene(t, {"samples = 360": "samples = 1"}), "-c", "pinv"),
                         ex.InputError, "path samples must be at least 2"),
    "path-samples-too-many": (lambda t: _run(_scene(t, {"samples = 360": "samples = 9223372036854775807"}),
                                             "-c", "pinv"),
                              ex.InputError, "path samples must be at most 1,000,000"),
    "urdf-too-many-joints": (lambda t: _run(_urdf_scene(t, chain_urdf(201)), "-c", "pinv"),
                             ex.RobotLoadError, "has 201 joints; qpik loads models of at most 200 joints"),
    "urdf-mimic-joint": (lambda t: _run(_urdf_scene(t, mimic_urdf()), "-c", "pinv"),
                         ex.RobotLoadError, "joint 'J4' mimics 'J3' \\(<mimic>\\)"),
    "q0-beyond-limits": (lambda t: _run(_scene(t, {"q0 = [0.5235987755982988,": "q0 = [13.09,"}), "-c", "hqp"),
                         ex.InputError, "joint 'J1' is at 13.09, outside its limits \\[-6.28319, 6.28319\\]"),
    "q0-continuous-not-unit": (lambda t: _run(_continuous_scene(t), "-c", "pinv"), ex.InputError,
                               "joint 'J1' has \\[0.0, 0.0\\].*continuous joints take a \\(cos θ, sin θ\\) pair"),
    "obstacle-boolean": (lambda t: _run(_scene(t, {"radius = 1.0": "radius = true"}), "-c", "pinv"),
                         ex.InputError, "circle 'circle0' radius must be a number, got True \\(booleans are not"),
    "obstacle-too-large": (lambda t: _run(_scene(t, {"center = [3.4641016151377544, 2.0]": "center = [1e150, 2.0]"}),
                                          "-c", "pinv"),
                           ex.InputError, "circle 'circle0' center must be at most 1e\\+06 m in magnitude"),
    "obstacle-leaves-bound": (lambda t: _run(_scene(t, append=_FAST), "-c", "pinv"),
                              ex.InputError, "obstacle 'fast' moving at .* beyond the bound of 1e\\+06 m"),
    "trajectory-truncated": (lambda t: _damaged(t, "truncated"), ex.InputError, "cannot read trajectory .*run.npz"),
    "trajectory-not-npz": (lambda t: _damaged(t, "text"), ex.InputError, "not an .npz archive"),
    "trajectory-nan": (lambda t: _damaged(t, "nan"), ex.InputError, "q holds a non-finite value at sample 1"),
    "sidecar-not-object": (lambda t: _damaged(t, "list"), ex.InputError, "must be a JSON object, got a list"),
    "sidecar-key-unknown": (lambda t: _damaged(t, "extra"), ex.InputError, "unknown key 'colour'"),
    "sidecar-key-missing": (lambda t: _damaged(t, "steps"), ex.InputError, "lacks the key 'steps'"),
    "output-folder-missing": (lambda t: _run("paper", "--save", str(t / "no" / "t.npz")), ex.InputError,
                              "--save .*folder .* does not exist"),
    "output-is-folder": (lambda t: _run("paper", "--json", str(t)), ex.InputError, "--json .* is a folder"),
    "output-unknown-figure": (lambda t: _run("paper", "--plot", str(t / "x.unknownext")), ex.InputError,
                              "unknown file type '.unknownext'"),
    "output-not-writable": (lambda t: _run("paper", "--html", "/sys/x.html"), ex.InputError,
                            "cannot write in folder '/sys'"),
    "output-twice": (lambda t: _run("paper", "--json", str(t / "r.traj.json"), "--save", str(t / "r.npz")),
                     ex.InputError, "both name"),
    "out-is-file": (lambda t: ["compare", "--controllers", "pinv", "--out", _scene(t)], ex.InputError,
                    "--out .* is a file; expected a folder"),
    "controllers-empty": (lambda t: ["compare", "--controllers", ","], ex.InputError,
                          "--controllers expects a comma-separated list of controllers, got ','"),
    "controllers-twice": (lambda t: ["compare", "--controllers", "gpm,gpm"], ex.InputError,
                          "controller 'gpm' is given twice"),
    "campaign-seed-negative": (lambda t: ["campaign", "--controllers", "pinv", "--seed", "-1"], ex.InputError,
                               "seed must be a whole number ≥ 0, got -1"),
    "campaign-parameter-refused": (lambda t: ["campaign", "--controllers", "gpm", "--set", "eta=-1"], ex.InputError,
                                   "eta .* must be > 0"),
    "grid-point-twice": (lambda t: ["sweep", "-c", "gpm", "--grid", "eta=1,1.0"], ex.InputError,
                         "value 1.0 is the same point as 1"),
}  # fmt: skip

_FAST = '\n[[obstacles]]\ntype = "circle"\nname = "fast"\ncenter = [1.0, 9.0]\nradius = 0.3\nvelocity = [0.0, -1e6]\n'


def _continuous_scene(tmp: Path) -> str:
    urdf = tmp / "continuous.urdf"
    urdf.write_text(continuous_urdf())
    return _scene(tmp, {str(PLANAR_URDF): str(urdf), "q0 = [0.5235987755982988,": "q0 = [0.0, 0.0,"})


@pytest.mark.parametrize("case", sorted(CATALOGUE))
def test_library_raises_the_documented_error(tmp_path, case):
    make_args, error, message = CATALOGUE[case]
    args = build_parser().parse_args(make_args(tmp_path))
    with pytest.raises(error, match=message):
        args.func(args)


@pytest.mark.parametrize("case", sorted(CATALOGUE))
def test_command_exits_2_with_one_line(tmp_path, capsys, case):
    make_args, _, message = CATALOGUE[case]
    code = main(make_args(tmp_path))
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert re.search(message, captured.err), captured.err
    assert "Traceback" not in captured.err + captured.out
    assert len(captured.err.strip().splitlines()) == 1, captured.err


def test_catalogue_documents_every_row():
    doc = (ROOT / "docs" / "errors.md").read_text()
    documented = set(re.findall(r"^\| `([a-z0-9-]+)` \|", doc, flags=re.M))
    assert documented == set(CATALOGUE), documented ^ set(CATALOGUE)
