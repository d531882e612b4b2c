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
