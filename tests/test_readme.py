"""The README's controller example runs and prints what the README says it prints.

The example is executed in this process (a fresh namespace, its own imports) with its standard
output captured: a subprocess would only add an interpreter start-up.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_controller_example_output_matches_readme(monkeypatch: pytest.MonkeyPatch) -> None:
    """Run from the repository root, as the README's reader does (it opens configs/...)."""
    text = (REPO / "README.md").read_text()
    match = re.search(r"```python\n(import numpy as np\nfrom follow_env\.controller.*?)```\n"
                      r"```\n(.*?)```", text, re.S)
    assert match, "the controller example and its output block are in README.md"
    code, expected = match.group(1), match.group(2)
    monkeypatch.chdir(REPO)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {"__name__": "__main__"})
    assert out.getvalue() == expected
