"""``pip install follow-env`` with no extra: the controller alone, on numpy and PyYAML.

A fresh virtualenv (not ``--system-site-packages``) gets the package built from a copy of this
repository's sources, then runs the README's "controller on its own" example exactly as written
and must print what the README says it prints. The C extensions are built by that install too
(``setup.py``, ``optional=True``); whether they were is reported, not required.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "setup.py", "README.md", "follow_env", "tuning")
SKIP = shutil.ignore_patterns("__pycache__", "*.so", "*.pyd", "*.egg-info", "build")


def readme_controller_example() -> tuple[str, str]:
    """The README's controller example and the output block after it."""
    text = (REPO / "README.md").read_text()
    match = re.search(r"```python\n(import numpy as np\nfrom follow_env\.controller.*?)```\n"
                      r"```\n(.*?)```", text, re.S)
    assert match, "the controller example and its output block are in README.md"
    return match.group(1), match.group(2)


def copy_sources(dest: Path) -> Path:
    """The files a build needs, copied so the build writes nothing into the shared tree."""
    dest.mkdir()
    for name in SOURCES:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=SKIP)
        else:
            shutil.copy2(src, dest / name)
    return dest


@pytest.mark.slow
def test_bare_install_runs_the_readme_controller_example(tmp_path: Path):
    code, expected = readme_controller_example()
    src = copy_sources(tmp_path / "src")
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True, system_site_packages=False)
    python = env_dir / ("Scripts/python.exe" if sys.platform == "win32" else "bin/python")

    start = time.perf_counter()
    install = subprocess.run([python, "-m", "pip", "install", "--quiet", str(src)],
                             capture_output=True, text=True)
    assert install.returncode == 0, install.stdout + install.stderr
    print(f"bare install: {time.perf_counter() - start:.1f} s")

    listed = subprocess.run([python, "-m", "pip", "list", "--format=freeze"],
                            capture_output=True, text=True, check=True).stdout
    names = {line.split("==")[0].lower().replace("_", "-") for line in listed.split()}
    assert names - {"pip", "setuptools", "wheel"} == {"follow-env", "numpy", "pyyaml"}, names

    # The example reads configs/curves/default.yaml relative to the working directory; a
    # folder without follow_env/ in it, so the installed package is the one imported.
    run = tmp_path / "run"
    (run / "configs/curves").mkdir(parents=True)
    shutil.copy2(REPO / "configs/curves/default.yaml", run / "configs/curves/default.yaml")
    out = subprocess.run([python, "-c", code], cwd=run, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout == expected

    probe = (
        "import importlib.util, sys\n"
        "import follow_env, follow_env.controller, follow_env.geometry as g\n"
        "assert str(follow_env.__file__).startswith(sys.prefix), follow_env.__file__\n"
        "assert importlib.util.find_spec('gymnasium') is None\n"
        "assert importlib.util.find_spec('pymunk') is None\n"
        "assert 'FollowEnv/PersonFollow-v0' in follow_env.ENV_IDS\n"
        "print('native geometry:', g.NATIVE)\n"
    )
    out = subprocess.run([python, "-c", probe], cwd=run, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    print(out.stdout.strip())

    # the tools say which extra they need instead of failing on a bare import
    tool = env_dir / ("Scripts/follow-tune.exe" if sys.platform == "win32" else "bin/follow-tune")
    out = subprocess.run([tool, "--help"], cwd=run, capture_output=True, text=True)
    assert out.returncode != 0
    assert "pip install 'follow-env[sim,tune]'" in out.stderr, out.stderr
