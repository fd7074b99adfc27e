"""The README's controller example runs and prints what the README says it prints."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_controller_example_output_matches_readme():
    text = (REPO / "README.md").read_text()
    match = re.search(r"```python\n(import numpy as np\nfrom follow_env\.controller.*?)```\n"
                      r"```\n(.*?)```", text, re.S)
    assert match, "the controller example and its output block are in README.md"
    code, expected = match.group(1), match.group(2)
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         check=True).stdout
    assert out == expected
