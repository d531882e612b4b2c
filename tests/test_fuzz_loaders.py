"""Fuzzing the scenario and URDF loaders: random mutations of valid files raise only QpikError."""

from __future__ import annotations

import contextlib
import re
import tempfile
from pathlib import Path

from helpers import PAPER_TOML, PLANAR_URDF
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpik.exceptions import QpikError
from qpik.robot import Robot
from qpik.scenarios import load_scenario_file

TOML_TEXT = PAPER_TOML.read_text().replace('"../urdf/planar4.urdf"', f'"{PLANAR_URDF}"')
URDF_TEXT = PLANAR_URDF.read_text()
TOML_LINES = TOML_TEXT.splitlines()

VALUES = st.sampled_from(
    ['"x"', "-1.0", "0", "1e308", "nan", "inf", "-inf", "[]", "[1]", "[1, 2, 3, 4, 5]", "true", '["J9"]',
     "{a = 1}", '"../nowhere.urdf"', "[[1, 2], [3]]", "3", '"circle"', '"sphere"', "[nan, 0]", "1e-300"]
)  # fmt: skip


@st.composite
def toml_mutation(draw):
    """A valid scenario file with one to three edits: a value replaced, a line dropped or duplicated,
    a key renamed, or a character deleted."""
    lines = list(TOML_LINES)
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        kind = draw(st.sampled_from(["value", "drop", "dup", "rename", "char"]))
        line = lines[i]
        if kind == "value" and "=" in line:
            key = line.split("=", 1)[0]
            lines[i] = f"{key}= {draw(VALUES)}"
        elif kind == "drop":
            del lines[i]
        elif kind == "dup":
            lines.insert(i, line)
        elif kind == "rename" and "=" in line:
            lines[i] = draw(st.sampled_from(["x", "_", "type2"])) + line
        elif kind == "char" and line:
            j = draw(st.integers(0, len(line) - 1))
            lines[i] = line[:j] + line[j + 1 :]
        if not lines:
            break
    return "\n".join(lines) + "\n"


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(toml_mutation())
def test_mutated_scenario_files_raise_only_qpik_errors(text):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.toml"
        path.write_text(text)
        with contextlib.suppress(QpikError):
            load_scenario_file(path)


@st.composite
def urdf_mutation(draw):
    """The planar URDF with edits: an attribute value replaced, a tag removed, or text truncated."""
    text = URDF_TEXT
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["attr", "truncate", "drop_tag", "axis"]))
        if kind == "attr":
            spans = [m.span(1) for m in re.finditer(r'="([^"]*)"', text)] or [(0, 0)]
            a, b = draw(st.sampled_from(spans))
            text = text[:a] + draw(st.sampled_from(["", "x", "-1", "nan", "1 2", "J1", "link1", "0 0 0"])) + text[b:]
        elif kind == "truncate":
            text = text[: draw(st.integers(0, len(text)))]
        elif kind == "drop_tag":
            tags = [m.span() for m in re.finditer(r"<(joint|link|limit|axis|origin)[^>]*/?>", text)] or [(0, 0)]
            a, b = draw(st.sampled_from(tags))
            text = text[:a] + text[b:]
        else:
            text = text.replace('<axis xyz="0 0 -1"/>', '<axis xyz="0 0 0"/>', 1)
    return text


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(urdf_mutation())
def test_mutated_urdfs_raise_only_qpik_errors(text):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "arm.urdf"
        path.write_text(text)
        try:
            robot = Robot.from_urdf(path)
            robot.chain_segments("M_E") if robot.model.existFrame("M_E") else None
        except QpikError:
            pass


def test_every_key_with_every_bad_value_raises_only_qpik_errors(tmp_path):
    values = ['"x"', "-1.0", "0", "1e308", "nan", "inf", "[]", "[1]", "[1, 2, 3, 4, 5]", "true", '["J9"]', "{a = 1}",
              '"../nowhere.urdf"', "[[1, 2], [3]]", "3", "[nan, 0]", "[[1, 2, 3]]", '[["J1", "J3"]]']  # fmt: skip
    keyed = [i for i, line in enumerate(TOML_LINES) if "=" in line and not line.lstrip().startswith("#")]
    tried = 0
    for i in keyed:
        key = TOML_LINES[i].split("=", 1)[0]
        for value in values:
            lines = list(TOML_LINES)
            lines[i] = f"{key}= {value}"
            path = tmp_path / "scene.toml"
            path.write_text("\n".join(lines) + "\n")
            with contextlib.suppress(QpikError):
                load_scenario_file(path)
            tried += 1
    assert tried > 300
