"""The plumbing every command shares (tuning/cli.py): one ``--set`` value parser, one set of
exit codes, one JSON writer, and ``follow-eval --config`` like the other commands.

The three commands (``follow-tune``, ``follow-train``, ``follow-eval``) must read ``--set``
values the same way: YAML-typed, with ``3e-4`` a float (PyYAML alone reads it as a string),
and a value that is not YAML is one error line naming the argument.
"""

from __future__ import annotations

import ast
import json
import math
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from follow_env.config import ConfigError
from tuning import cli, tune
from tuning import evaluate as ev
from tuning.train import cli as train_cli

ROOT = Path(__file__).resolve().parents[1]
OPEN_WALK = """\
version: 1
name: open_walk
duration: 2.0
robot: {pose: [0.0, 0.0, 0.0]}
person: {waypoints: [[1.8, 0.0], [4.0, 0.0]], speed: 1.0, height: 1.6}
"""


# ------------------------------------------------------------- the value parser
@pytest.mark.parametrize(("raw", "expected"), [
    ("3e-4", 3e-4), ("1E5", 1e5), ("-2.5e+3", -2.5e3), ("3.0e-4", 3e-4), ("0.5", 0.5),
    ("7", 7), ("true", True), ("false", False), ("[1,2]", [1, 2]), ("[1e-3, 2]", [1e-3, 2]),
    ("{a: 1, b: 1e-2}", {"a": 1, "b": 1e-2}), ("null", None), ("", None),
    ("pillars", "pillars"), ("[open, slalom]", ["open", "slalom"]),
])
def test_values_are_yaml_typed_with_exponent_floats(raw, expected):
    value = cli.parse_value(raw)
    assert value == expected and type(value) is type(expected)


def test_bad_yaml_is_one_error_naming_the_argument():
    with pytest.raises(ConfigError, match=r"^--set ppo\.n_steps: not valid YAML: .*line 1"):
        cli.parse_assignment("ppo.n_steps=[1, 2")
    with pytest.raises(ConfigError, match=r"^--set: expected KEY=VALUE, got 'ppo.n_steps'"):
        cli.parse_assignment("ppo.n_steps")
    assert cli.parse_assignment(" eval.families =[open]") == ("eval.families", ["open"])


def test_every_command_reads_set_values_alike():
    """One parser behind the three commands: 3e-4 is a float in each of them."""
    train_args = train_cli.build_parser().parse_args(["--set", "ppo.learning_rate=3e-4"])
    assert train_cli.resolve_config(train_args).ppo["learning_rate"] == 3e-4
    tune_args = tune.build_parser().parse_args(["--set", "env_kwargs.lost_timeout=3e0"])
    lost = tune.resolve_config(tune_args)[0].env_kwargs["lost_timeout"]
    assert lost == 3.0 and isinstance(lost, float)
    eval_args = ev.settings(ev.build_parser(), ev.build_parser().parse_args([]), [])
    assert cli.apply_assignments(eval_args.env_kwargs, ["lost_timeout=3e0"]) == {
        "lost_timeout": 3.0}


@pytest.mark.parametrize("main", [tune.main, train_cli.main, ev.main],
                         ids=["follow-tune", "follow-train", "follow-eval"])
def test_bad_set_value_is_exit_2_and_one_line_in_every_command(main, tmp_path, capsys):
    code = main(["--set", "sensors=[1, 2", "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == cli.EXIT_CONFIG
    assert len(err) == 1 and ": error: --set sensors: not valid YAML" in err[0]


# ------------------------------------------------------------------ exit codes
CLI_MODULES = ("tuning.tune", "tuning.train", "tuning.train.cli", "tuning.train.run",
               "tuning.evaluate", "tuning.play")


@pytest.mark.parametrize("name", CLI_MODULES)
def test_exit_codes_are_the_same_objects_in_every_command(name):
    import importlib

    module = importlib.import_module(name)
    codes = {k: v for k, v in vars(module).items() if k.startswith("EXIT_") and k != "EXIT_HELP"}
    assert codes, f"{name} uses no exit code of tuning.cli"
    for key, value in codes.items():
        assert value is getattr(cli, key) and isinstance(value, cli.ExitCode), key
    assert (cli.EXIT_OK, cli.EXIT_FAILED, cli.EXIT_CONFIG, cli.EXIT_INTERRUPTED) == (0, 1, 2, 130)


SHARED_NAMES = {"EXIT_OK", "EXIT_FAILED", "EXIT_CONFIG", "EXIT_INTERRUPTED", "clean", "jsonable",
                "_jsonable", "write_json", "parse_overrides", "parse_value", "_split_words",
                "split_words", "_Parser"}


def test_the_shared_pieces_are_defined_once():
    """No module of tuning/ but cli.py defines an exit code, a JSON cleaner or writer, a --set
    parser or a one-line-error parser of its own."""
    copies = []
    for path in sorted((ROOT / "tuning").rglob("*.py")):
        if path == ROOT / "tuning" / "cli.py":
            continue
        for node in ast.parse(path.read_text()).body:
            names = []
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                names = [node.name]
            elif isinstance(node, ast.Assign):
                names = [n.id for t in node.targets
                         for n in (t.elts if isinstance(t, ast.Tuple) else [t])
                         if isinstance(n, ast.Name)]
            copies += [f"{path.relative_to(ROOT)}: {n}" for n in names if n in SHARED_NAMES]
    assert copies == []


# ------------------------------------------------------------------------ JSON
def test_jsonable_cleans_nan_inf_and_numpy(tmp_path):
    data = {"nan": math.nan, "inf": -math.inf, "f32": np.float32(0.5), "i64": np.int64(3),
            "flag": np.bool_(True), "array": np.array([1.0, np.nan]), "pair": (1, 2),
            3: "key", "when": datetime(2026, 1, 2, 3, 4, 5)}
    expected = {"nan": None, "inf": None, "f32": 0.5, "i64": 3, "flag": True,
                "array": [1.0, None], "pair": [1, 2], "3": "key", "when": "2026-01-02T03:04:05"}
    assert cli.jsonable(data) == expected
    path = cli.write_json(tmp_path / "sub" / "r.json", data)
    assert json.loads(path.read_text()) == expected
    assert not list(path.parent.glob("*.tmp"))


# ------------------------------------------------------- follow-eval --config
def test_eval_config_file_errors_name_the_key(tmp_path, capsys):
    cases = {"episods: 3\n": "unknown key 'episods'; allowed: [",
             "episodes: ten\n": "episodes: expected an integer, got 'ten'",
             "split: holdout\n": "split: unknown value 'holdout'; choose from ['test', 'train'",
             "video: 1\n": "video: expected true or false, got 1",
             "env_kwargs: [1]\n": "env_kwargs: expected a mapping"}
    for i, (text, message) in enumerate(cases.items()):
        path = tmp_path / f"bad{i}.yaml"
        path.write_text(text)
        code = ev.main(["--config", str(path), "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == cli.EXIT_CONFIG
        assert len(err) == 1 and err[0].startswith(f"follow-eval: error: --config {path}: ")
        assert message in err[0]
    assert ev.main(["--config", str(tmp_path / "none.yaml")]) == cli.EXIT_CONFIG
    assert "file not found" in capsys.readouterr().err


def test_eval_config_end_to_end(tmp_path, capsys):
    """A --config file sets the options and the env kwargs; the command line and --set win."""
    scenario = tmp_path / "open_walk.yaml"
    scenario.write_text(OPEN_WALK)
    out = tmp_path / "eval"
    config = tmp_path / "eval.yaml"
    config.write_text(f"controllers: [follow-only, default]\nscenarios: {scenario}\n"
                      f"episodes: 3\nplots: 0\nno-progress: true\nout: {tmp_path / 'ignored'}\n"
                      "env_kwargs: {lost_timeout: 2.5, terminate_on_collision: false}\n")
    code = ev.main(["--config", str(config), "--episodes", "1", "--out", str(out),
                    "--set", "lost_timeout=3e0"])
    assert code == cli.EXIT_OK, capsys.readouterr().err
    data = json.loads((out / "results.json").read_text())
    assert set(data["controllers"]) == {"follow-only", "default"}
    assert len(data["controllers"]["default"]["episodes"]) == 1  # --episodes beat the file
    kwargs = data["env_kwargs"]
    assert kwargs["lost_timeout"] == 3.0 and kwargs["terminate_on_collision"] is False
    assert not (tmp_path / "ignored").exists()
