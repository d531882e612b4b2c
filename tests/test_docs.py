"""Every Python snippet of docs/api.md and README.md runs (each file's snippets in order, in one namespace)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FENCE = re.compile(r"```python\n(.*?)```", re.DOTALL)


@pytest.mark.parametrize("doc", ["docs/api.md", "README.md"])
def test_the_snippets_run(doc, capsys):
    blocks = FENCE.findall((ROOT / doc).read_text())
    assert blocks, f"{doc} has no Python snippet"
    namespace: dict = {"__name__": "__doc_snippets__"}
    for i, block in enumerate(blocks):
        exec(compile(block, f"{doc}[snippet {i + 1}]", "exec"), namespace)
    printed = capsys.readouterr().out
    assert printed.strip(), f"{doc}: the snippets print what they show"


def test_the_api_reference_lists_every_public_parameter():
    """docs/api.md's reference is written from the signatures and docstrings: it fails when a public
    parameter has no docstring entry or the page is behind the code (run python docs/api_reference.py)."""
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location("api_reference", ROOT / "docs" / "api_reference.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["api_reference"] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    section, missing = module.reference()
    assert missing == []
    assert module.page_with(section) == (ROOT / "docs" / "api.md").read_text(), "run python docs/api_reference.py"
    page = "\n".join(section)
    # the parameters a user of the first page needs, with their defaults
    for text in ("load_arm(urdf, package_dirs=(), locked_joints=(), q_reference=None, convex=True",
                 "bodies=None, distances=None, name='damper', self_include=(), self_exclude=())",
                 "| `eta` |"):  # fmt: skip
        assert text in page, text
