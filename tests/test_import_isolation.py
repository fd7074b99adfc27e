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
    assert bad == [], out.stdout


def test_package_import_registers_the_env_ids_without_importing_gymnasium():
    """``import follow_env`` (or the controller) first, gymnasium later: the ids are there."""
    code = (
        "import sys\n"
        "import follow_env, follow_env.controller, follow_env.config\n"
        "assert 'gymnasium' not in sys.modules and 'pymunk' not in sys.modules\n"
        "assert 'FollowEnv/PersonFollow-v0' in follow_env.ENV_IDS\n"
        "import gymnasium as gym\n"
        "assert set(follow_env.ENV_IDS) <= set(gym.registry), sorted(gym.registry)[-8:]\n"
        "env = gym.make('FollowEnv/DiffFixedHead-v0')\n"
        "print(type(env.unwrapped).__name__)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "PersonFollowEnv"


def test_env_ids_registered_when_gymnasium_comes_first_or_through_follow_env_envs():
    for code in ("import gymnasium as gym\nimport follow_env\n",
                 "import follow_env.envs\nimport gymnasium as gym\n",
                 "import gymnasium as gym\n"):
        make = ("gym.make('FollowEnv/PersonFollow-v0')" if "follow_env" in code
                else "gym.make('follow_env.envs:FollowEnv/PersonFollow-v0')")
        out = subprocess.run([sys.executable, "-c", code + make], capture_output=True,
                             text=True)
        assert out.returncode == 0, (code, out.stderr)


def test_asking_whether_gymnasium_is_installed_does_not_lose_the_registration():
    """``importlib.util.find_spec("gymnasium")`` (the tools' check of their extras) between
    ``import follow_env`` and the real import of gymnasium: the ids still get registered."""
    code = ("import importlib.util, follow_env.controller\n"
            "assert importlib.util.find_spec('gymnasium') is not None\n"
            "import tuning  # checks its extras the same way\n"
            "import gymnasium as gym\n"
            "assert 'FollowEnv/PersonFollow-v0' in gym.registry\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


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
