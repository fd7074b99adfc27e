"""The controller runs on a real robot: importing it never pulls in a simulator or ML stack."""

from __future__ import annotations

import subprocess
import sys

FORBIDDEN = ("pymunk", "pygame", "torch", "optuna", "stable_baselines3", "gymnasium")


def test_controller_imports_only_numpy_and_stdlib():
    code = (
        "import sys\n"
        "import follow_env.controller as c\n"
        "import follow_env.controller.controller, follow_env.controller.presets\n"
        f"bad = [m for m in {FORBIDDEN!r} if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    bad = [m for m in out.stdout.strip().split(",") if m]
    # gymnasium is allowed only through follow_env/__init__ (env registration)
    assert [m for m in bad if m != "gymnasium"] == [], out.stdout


def test_controller_modules_never_import_gymnasium_themselves():
    """Grep-level check: the controller's own sources import only numpy, yaml and stdlib."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1] / "follow_env" / "controller"
    for path in root.glob("*.py"):
        text = path.read_text()
        for name in FORBIDDEN:
            assert f"import {name}" not in text and f"from {name}" not in text, (path, name)


def test_world_and_sensors_never_import_the_env():
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1] / "follow_env"
    for sub in ("world", "sensors", "scenarios"):
        for path in (root / sub).glob("*.py"):
            text = path.read_text()
            assert "follow_env.envs" not in text and "import gymnasium" not in text, path
    for path in [root / "geometry.py", root / "metrics.py"]:
        assert "pymunk" not in path.read_text(), path
