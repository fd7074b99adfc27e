"""Hostile input: what the CLIs and loaders refuse, in one line, and what they never do
(hang, run a mixed comparison silently, score an impossible scenario, overwrite results
from half a study).

Each test reproduces one defect a probe with broken, binary, huge or contradictory input
found, and checks the fixed behaviour. None of them runs a simulated episode, so they hold
while the env is being changed.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from follow_env.config import (
    ConfigError,
    ConfigFileNotFoundError,
    field_prefix,
    from_mapping,
    number_text_hint,
    parse_yaml,
    read_yaml,
    require,
    with_prefix,
)
from follow_env.scenarios import (
    ALLOW_INFEASIBLE_ENV,
    MAX_DURATION,
    InfeasibleScenarioError,
    allowing_infeasible,
    load_scenario,
    scenario_from_dict,
)
from tuning import evaluate as ev
from tuning import tune
from tuning.cli import load_config_file, make_folder
from tuning.policies import (
    CHECKPOINT_DIR,
    CheckpointError,
    newest_good_checkpoint,
    read_manifest,
    write_artifacts,
)
from tuning.storage import make_storage, run_of
from tuning.workers import run_worker, top_up, wait_for_others

optuna.logging.set_verbosity(optuna.logging.WARNING)

BINARY = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe"

FEASIBLE = """\
version: 1
name: hall
duration: 20.0
person: {waypoints: [[1.5, 0.0], [8.0, 0.0]], speed: 1.0}
obstacles:
  - {type: circle, center: [4.0, 2.0], radius: 0.3}
"""

THROUGH_WALL = """\
version: 1
name: through_wall
duration: 20.0
person: {waypoints: [[1.5, 0.0], [8.0, 0.0]], speed: 1.0}
obstacles:
  - {type: circle, center: [4.0, 2.0], radius: 0.3}
  - {type: wall, start: [5.0, -3.0], end: [5.0, 3.0], thickness: 0.2}
"""


def one_error_line(capsys, prog: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"{prog}: error: "), err
    return err


def write(path: Path, text: str | bytes) -> Path:
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


# =========================================================== the YAML reader
def test_read_yaml_names_the_file_and_what_is_wrong(tmp_path: Path) -> None:
    with pytest.raises(ConfigFileNotFoundError, match=r"^--config: file not found: .*nope"):
        read_yaml(tmp_path / "nope.yaml", "--config")
    with pytest.raises(FileNotFoundError):  # still what older callers catch
        read_yaml(tmp_path / "nope.yaml", "--config")
    with pytest.raises(ConfigError, match=r"^--config: .*folder is a directory, not a YAML"):
        read_yaml((tmp_path / "folder").mkdir() or tmp_path / "folder", "--config")
    binary = write(tmp_path / "image.yaml", BINARY)
    with pytest.raises(ConfigError, match=r"image\.yaml is not UTF-8 text \(byte 0x89 at "
                                          r"offset 0\)"):
        read_yaml(binary, "--config")
    nul = write(tmp_path / "nul.yaml", b"a: 1\x00\n")
    with pytest.raises(ConfigError, match="contains NUL bytes"):
        read_yaml(nul, "--config")
    broken = write(tmp_path / "broken.yaml", "a: 1\nb: [1, 2\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml: not valid YAML: syntax error at "
                                          r"line 3, column 1"):
        read_yaml(broken, "--config")
    assert read_yaml(write(tmp_path / "empty.yaml", ""), "--config") is None


def test_duplicate_keys_are_refused_with_key_and_lines(tmp_path: Path) -> None:
    """PyYAML keeps the last of two equal keys silently; the reader refuses them."""
    path = write(tmp_path / "dup.yaml", "trials: 5\nseed: 1\nnested:\n  a: 1\n  a: 2\n")
    with pytest.raises(ConfigError, match=r"dup\.yaml: not valid YAML: duplicate key 'a' at "
                                          r"line 5 \(first at line 4\)$"):
        read_yaml(path, "--config")
    with pytest.raises(ConfigError, match="duplicate key 'x'"):
        parse_yaml("x: 1\nx: 1\n")
    assert parse_yaml("a: &A {x: 1}\nb:\n  <<: *A\n  y: 2\n") == {"a": {"x": 1},
                                                                  "b": {"x": 1, "y": 2}}


def test_permission_denied_is_one_line(tmp_path: Path, monkeypatch) -> None:
    path = write(tmp_path / "secret.yaml", "a: 1\n")

    def denied(self: Path) -> bytes:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", denied)  # works when the tests run as root too
    with pytest.raises(ConfigError, match=r"secret\.yaml: permission denied"):
        read_yaml(path, "--config")


def test_a_file_under_a_file_is_not_found(tmp_path: Path) -> None:
    blocker = write(tmp_path / "plain", "x")
    with pytest.raises(ConfigFileNotFoundError, match="a parent is a file"):
        read_yaml(blocker / "c.yaml", "--config")


@pytest.mark.parametrize("content", [BINARY, None, "a: 1\na: 2\n"])
def test_tune_config_file_errors_exit_2_in_one_line(tmp_path: Path, capsys, content) -> None:
    path = tmp_path / "cfg.yaml"
    if content is None:
        path.mkdir()
    else:
        write(path, content)
    with pytest.raises(ConfigError):
        load_config_file(path)
    code = tune.main(["--config", str(path), "--out", str(tmp_path / "out")])
    err = one_error_line(capsys, "follow-tune")
    assert code == 2 and str(path) in err and "--config" in err


# ===================================================== numbers read as text
def test_a_number_read_as_text_says_how_pyyaml_reads_it() -> None:
    """PyYAML (YAML 1.1) reads ``1.0e+300`` as a float but ``1.0e300`` and ``1e300`` as text:
    an exponent needs a dot and a sign."""
    assert parse_yaml("x: 1.0e+300")["x"] == 1e300
    assert parse_yaml("x: 1.0e300")["x"] == "1.0e300"
    assert parse_yaml("x: 1e300")["x"] == "1e300"

    from follow_env.config import _convert

    with pytest.raises(ConfigError) as err:
        _convert("1.0e300", float, "objective.jerk_ref")
    message = str(err.value)
    assert message.startswith("objective.jerk_ref: expected a number, got the text '1.0e300'")
    assert "write 1.0e+300" in message
    assert "write 1.0e-3" in number_text_hint("1e-3")
    assert ".inf" in number_text_hint("inf")
    assert number_text_hint("12") == "" and number_text_hint("abc") == ""
    with pytest.raises(ConfigError, match=r"person\.speed: expected a number, got the text "
                                          r"'1\.5e0' .*write 1\.5e\+0"):
        scenario_from_dict(parse_yaml(FEASIBLE.replace("speed: 1.0", "speed: 1.5e0")))


# ===================================================== nested field paths
@dataclass(frozen=True)
class Avoidance:
    form: str = "patent"
    gain: float = 1.0

    def __post_init__(self) -> None:
        require(self.gain > 0, "gain", f"must be > 0, got {self.gain}")


@dataclass(frozen=True)
class Controller:
    avoidance: Avoidance = field(default_factory=Avoidance)


def test_nested_config_errors_keep_their_dotted_prefix() -> None:
    with pytest.raises(ConfigError, match=r"^controller\.avoidance: unknown key 'fomr'; "
                                          r"allowed keys are \['form', 'gain'\]$"):
        from_mapping(Controller, {"avoidance": {"fomr": 1}}, "controller")
    with pytest.raises(ConfigError, match=r"^controller\.avoidance\.gain: must be > 0"):
        from_mapping(Controller, {"avoidance": {"gain": -1.0}}, "controller")
    # code that builds a nested config without knowing where it sits
    with pytest.raises(ConfigError, match=r"^controller\.avoidance: unknown key 'fomr'"), \
            field_prefix("controller"):
        from_mapping(Controller, {"avoidance": {"fomr": 1}})
    assert with_prefix("motion", "motion_limit: bad") == "motion.motion_limit: bad"
    assert with_prefix("motion", "motion.kp: bad") == "motion.kp: bad"
    assert with_prefix("obstacles", "[2].radius: bad") == "obstacles[2].radius: bad"


# ============================================================ scenarios
def test_scenario_duration_is_capped() -> None:
    """The world retries a blocked respawn once per 0.1 s of episode: 1e9 s would spin."""
    for duration in (1e9, 1e12, MAX_DURATION + 1):
        data = parse_yaml(FEASIBLE.replace("duration: 20.0", f"duration: {duration!r}"))
        with pytest.raises(ConfigError, match=r"^duration: must be <= 3600 \[s\]"):
            scenario_from_dict(data)
    ok = scenario_from_dict(parse_yaml(FEASIBLE.replace("20.0", f"{MAX_DURATION!r}")))
    assert ok.duration == MAX_DURATION


def test_eval_refuses_a_huge_duration_at_once(tmp_path: Path, capsys) -> None:
    path = write(tmp_path / "forever.yaml", FEASIBLE.replace("20.0", "1.0e+12"))
    t0 = time.monotonic()
    code = ev.main(["--scenarios", str(path), "--out", str(tmp_path / "o"), "--no-progress"])
    err = one_error_line(capsys, "follow-eval")
    assert code == 2 and "forever.yaml: duration: must be <= 3600" in err
    assert time.monotonic() - t0 < 30.0


@pytest.mark.parametrize("kind", ["binary", "directory"])
def test_unreadable_scenario_files_are_one_line(tmp_path: Path, capsys, kind: str) -> None:
    path = tmp_path / "s.yaml"
    if kind == "binary":
        write(path, BINARY)
        expected = "is not UTF-8 text"
    else:
        path.mkdir()
        expected = "is a directory"
    with pytest.raises(ConfigError, match=expected):
        load_scenario(path)
    code = ev.main(["--scenarios", str(path), "--out", str(tmp_path / "o"), "--no-progress"])
    err = one_error_line(capsys, "follow-eval")
    assert code == 2 and expected in err and str(path) in err and "not found" not in err


def test_infeasible_scenario_is_refused_unless_allowed(tmp_path: Path, capsys,
                                                       monkeypatch) -> None:
    monkeypatch.delenv(ALLOW_INFEASIBLE_ENV, raising=False)
    assert load_scenario(write(tmp_path / "ok.yaml", FEASIBLE)).name == "hall"
    path = write(tmp_path / "wall.yaml", THROUGH_WALL)
    with pytest.raises(InfeasibleScenarioError) as err:
        load_scenario(path)
    message = str(err.value)
    assert message.startswith(f"{path}: infeasible: the person's path passes 0 m from "
                              "obstacles[1]")
    assert "check=False" in message and "--allow-infeasible" in message
    assert "\n" not in message
    # on purpose: the flag, the context manager, the environment variable
    assert load_scenario(path, check=False).name == "through_wall"
    with allowing_infeasible():
        assert load_scenario(path).name == "through_wall"
    assert ALLOW_INFEASIBLE_ENV not in __import__("os").environ  # restored
    monkeypatch.setenv(ALLOW_INFEASIBLE_ENV, "1")
    assert load_scenario(path).name == "through_wall"
    monkeypatch.delenv(ALLOW_INFEASIBLE_ENV)
    code = ev.main(["--scenarios", str(path), "--out", str(tmp_path / "o"), "--no-progress"])
    err_line = one_error_line(capsys, "follow-eval")
    assert code == 2 and "wall.yaml: infeasible" in err_line


def test_allow_infeasible_reaches_the_spec_builder(tmp_path: Path) -> None:
    path = write(tmp_path / "wall.yaml", THROUGH_WALL)
    with pytest.raises(ConfigError, match="infeasible"):
        ev.build_specs("test", [], [str(path)], 2)
    with allowing_infeasible():
        specs = ev.build_specs("test", [], [str(path)], 2)
    assert [s.family for s in specs] == ["through_wall", "through_wall"]
    parser = ev.build_parser()
    assert parser.parse_args(["--allow-infeasible"]).allow_infeasible is True


# ============================================= follow-eval: one env per table
def _run_folder(tmp_path: Path, name: str, env_id: str, kwargs: str = "{reward: {alive: 1.0}}"
                ) -> Path:
    run = tmp_path / name
    (run / "best").mkdir(parents=True)
    write(run / "config.yaml", f"env_id: {env_id}\nenv_kwargs: {kwargs}\n")
    return run


def test_a_model_trained_on_another_env_is_refused(tmp_path: Path, capsys) -> None:
    run = _run_folder(tmp_path, "run", "FollowEnv/PersonFollow-v0")
    code = ev.main(["--env-id", "FollowEnv/OmniFixedHead-v0", "--controllers",
                    f"ppo:{run},default", "--families", "open", "--episodes", "1",
                    "--out", str(tmp_path / "o"), "--no-progress"])
    err = one_error_line(capsys, "follow-eval")
    assert code == 2
    assert "trained on FollowEnv/PersonFollow-v0, not FollowEnv/OmniFixedHead-v0" in err
    assert "one table compares controllers on one env" in err
    assert not (tmp_path / "o" / "results.json").exists()


def test_the_table_env_is_the_models_env_for_every_controller(tmp_path: Path) -> None:
    from follow_env.baselines import make_controllers

    run = _run_folder(tmp_path, "run", "FollowEnv/DiffFixedHead-v0")
    ctrls = make_controllers(f"ppo:{run},default")
    env_id, kwargs = ev.resolve_env(ctrls, None, {"lost_timeout": 3.0})
    assert env_id == "FollowEnv/DiffFixedHead-v0"
    assert kwargs == {"reward": {"alive": 1.0}, "lost_timeout": 3.0}
    for ctrl in ctrls:  # every controller now plays exactly this env
        assert ctrl.env_id(env_id) == env_id
        own = {k: v for k, v in ctrl.env_kwargs(kwargs).items() if k != "curves"}
        assert own == kwargs
    assert ev.resolve_env(ctrls, "FollowEnv/DiffFixedHead-v0", {})[0] == env_id
    assert ev.resolve_env(make_controllers("default,apf"), None, {}) == (
        "FollowEnv/PersonFollow-v0", {})


def test_two_models_of_different_envs_are_refused(tmp_path: Path) -> None:
    from follow_env.baselines import make_controllers

    a = _run_folder(tmp_path, "a", "FollowEnv/DiffFixedHead-v0")
    b = _run_folder(tmp_path, "b", "FollowEnv/OmniFixedHead-v0")
    c = _run_folder(tmp_path, "c", "FollowEnv/DiffFixedHead-v0", "{lost_timeout: 9.0}")
    with pytest.raises(ConfigError, match="trained on FollowEnv/DiffFixedHead-v0 and 'ppo:b'"):
        ev.resolve_env(make_controllers(f"ppo:{a},ppo:{b}"), None, {})
    with pytest.raises(ConfigError, match=r"different env_kwargs \(lost_timeout: None vs 9\.0"):
        ev.resolve_env(make_controllers(f"ppo:{a},ppo:{c}"), None, {})


def test_evaluate_refuses_a_controller_on_another_env(tmp_path: Path) -> None:
    from follow_env.baselines import make_controllers
    from follow_env.evaluation import EpisodeSpec

    run = _run_folder(tmp_path, "run", "FollowEnv/DiffFixedHead-v0")
    spec = EpisodeSpec("open", 1, 0.5)
    with pytest.raises(ConfigError, match="was trained on FollowEnv/DiffFixedHead-v0, not "
                                          "FollowEnv/OmniFixedHead-v0"):
        ev.evaluate(make_controllers(f"ppo:{run},default"), [spec], "FollowEnv/OmniFixedHead-v0")
    # without --env-id every controller plays the model's env and training kwargs
    env_id, _ = ev.resolve_env(make_controllers(f"ppo:{run},default"), None, {})
    assert env_id == "FollowEnv/DiffFixedHead-v0"


# ============================================================== messages
def test_tune_negative_seed_names_seed(tmp_path: Path, capsys) -> None:
    code = tune.main(["--seed", "-3", "--out", str(tmp_path / "o")])
    err = one_error_line(capsys, "follow-tune")
    assert code == 2 and err.startswith("follow-tune: error: seed: must be in [0, ")
    assert "sampler_options" not in err


@pytest.mark.parametrize(("argv", "message"), [
    (["--seed", "-1"], "--seed: must be in [0, "),
    (["--out", "FILE"], "--out: "),
    (["--json", "FILE/r.json"], "--json: "),
])
def test_eval_bad_seed_and_out_are_one_line(tmp_path: Path, capsys, argv, message) -> None:
    plain = write(tmp_path / "plain.txt", "x")
    argv = [a.replace("FILE", str(plain)) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "o")]
    code = ev.main(["--families", "open", "--episodes", "1", "--no-progress", *argv])
    err = one_error_line(capsys, "follow-eval")
    assert code == 2 and message in err
    if "--seed" not in message:
        assert "is a file, not a folder" in err


def test_make_folder_says_the_parent_is_a_file(tmp_path: Path) -> None:
    plain = write(tmp_path / "plain", "x")
    with pytest.raises(ConfigError, match=r"^out: .*plain is a file, not a folder$"):
        make_folder(plain, "out")
    with pytest.raises(ConfigError, match=r"^out: cannot create .*deep: its parent .*plain "
                                          r"is a file, not a folder$"):
        make_folder(plain / "sub" / "deep", "out")
    assert make_folder(tmp_path / "a" / "b", "out").is_dir()


def test_storage_under_a_regular_file_says_so(tmp_path: Path) -> None:
    plain = write(tmp_path / "plain", "x")
    for url in (f"sqlite:///{plain}/sub/study.db", f"journal:{plain}/study.journal"):
        with pytest.raises(ConfigError) as err:
            make_storage(url)
        assert "is a file, not a folder" in str(err.value) and "File exists" not in str(err.value)


def test_several_curve_controllers_name_the_bad_file(tmp_path: Path, capsys) -> None:
    good = Path(__file__).resolve().parents[1] / "configs" / "curves" / "default.yaml"
    bad = write(tmp_path / "bad_curves.yaml", "k_x: {family: constant, value: 1.0}\n"
                                             "k_x: {family: constant, value: 2.0}\n")
    for content, expected in ((None, "duplicate key 'k_x'"), (BINARY, "not UTF-8")):
        if content is not None:
            write(bad, content)
        code = ev.main(["--controllers", f"curves:{good},b=curves:{bad}", "--families", "open",
                        "--out", str(tmp_path / "o"), "--no-progress"])
        err = one_error_line(capsys, "follow-eval")
        assert code == 2 and f"curves:{bad}" in err and expected in err
    write(bad, "colour: red\n")
    with pytest.raises(ConfigError, match=rf"--controllers b=curves:{bad}: "):
        ev.build_controllers([f"curves:{good},b=curves:{bad}"])


def _checkpoint(run: Path, step: int) -> Path:
    folder = run / CHECKPOINT_DIR / f"step_{step:09d}"
    return write_artifacts(folder, {"model.zip": lambda p: p.write_bytes(b"weights" * step)},
                           {"algo": "ppo", "num_timesteps": step})


def test_a_damaged_checkpoint_names_the_newest_good_one(tmp_path: Path) -> None:
    run = tmp_path / "run"
    write((run.mkdir() or run) / "config.yaml", "algo: ppo\n")
    older, newer = _checkpoint(run, 10), _checkpoint(run, 20)
    assert newest_good_checkpoint(run) == newer
    write(newer / "model.zip", b"trunc")
    assert newest_good_checkpoint(run) == older
    with pytest.raises(CheckpointError) as err:
        read_manifest(newer)
    message = str(err.value)
    assert "does not match its SHA-256" in message
    assert f"the newest good checkpoint is {older}" in message
    assert f"follow-train --resume {older}" in message
    write(older / "model.zip", b"x")
    with pytest.raises(CheckpointError, match=r"no other checkpoint of .* is intact"):
        read_manifest(newer)


# ================================================= two processes, one study
def _study(tmp_path: Path) -> optuna.Study:
    return optuna.create_study(storage=make_storage(f"sqlite:///{tmp_path}/study.db"),
                               study_name="s", direction="maximize")


def test_each_process_counts_its_own_trials(tmp_path: Path) -> None:
    """Two invocations sharing one study ran 3 and 5 of its 8 trials: each counts its own."""
    from tuning.report import trials_of_run

    study = _study(tmp_path)
    top_up(study, 8)
    started = time.time() - 1.0
    calls = {"n": 0}

    def objective(trial: optuna.trial.Trial) -> float:
        calls["n"] += 1
        return trial.suggest_float("x", 0.0, 1.0)

    first = run_worker(study, objective, should_stop=lambda: calls["n"] >= 3, run_id="A")
    second = run_worker(study, objective, run_id="B")
    assert (first.finished, second.finished) == (3, 5)
    trials = study.get_trials()
    assert [run_of(t) for t in trials].count("A") == 3
    assert len(trials_of_run(trials, "A")) == 3 and len(trials_of_run(trials, "B")) == 5
    assert len(trials_of_run(trials, None, started)) == 8  # the old count: everybody's


def test_finish_waits_for_the_other_process_trial(tmp_path: Path) -> None:
    """The first process to finish waits for the trial another still runs, so its results
    come from the whole study."""
    study = _study(tmp_path)
    top_up(study, 2)
    run_worker(study, lambda t: t.suggest_float("x", 0.0, 1.0), run_id="A",
               should_stop=lambda: len(study.get_trials(states=(TrialState.COMPLETE,))) >= 1)
    other = optuna.load_study(study_name="s", storage=make_storage(
        f"sqlite:///{tmp_path}/study.db"))
    from tuning.storage import record_worker
    from tuning.workers import claim

    trial = claim(other)
    record_worker(trial, "B")  # a live worker (this process), so it is not recovered

    def finish_later() -> None:
        time.sleep(0.5)
        other.tell(trial, trial.suggest_float("x", 0.0, 1.0))

    thread = threading.Thread(target=finish_later)
    thread.start()
    seen: list[list[int]] = []
    t0 = time.monotonic()
    left = wait_for_others(study, lambda: None, poll=0.05, announce=seen.append)
    thread.join()
    assert left == [] and seen == [[trial.number]] and time.monotonic() - t0 >= 0.4
    assert len(study.get_trials(states=(TrialState.COMPLETE,))) == 2
    # a deadline stops the waiting and returns what is still running
    top_up(study, 3)
    third = claim(other)
    record_worker(third, "B")
    assert wait_for_others(study, lambda: None, deadline=time.time(), poll=0.01) == [
        third.number]


def test_finish_counts_this_run_and_notes_running_trials(tmp_path: Path, capsys) -> None:
    import json

    from tuning.report import finish
    from tuning.search_space import SearchSpace

    cfg = tune.config_from_mapping({  # the small space: float parameters only
        "space": "small", "curves": {"active": ["k_x", "k_rz"]}, "validation": {"episodes": 0},
        "selection": {"candidates": 1}, "plots": False, "progress": False,
        "out": str(tmp_path / "out"), "workers": 1})
    setup = tune.prepare_light(cfg)
    assert isinstance(setup.space, SearchSpace)
    study = _study(tmp_path)
    top_up(study, 8)
    space = setup.space

    def objective(trial: optuna.trial.Trial) -> float:
        params = {n: trial.suggest_float(n, lo, hi)
                  for n, (lo, hi) in zip(space.names, space.bounds)}
        return sum(params.values())

    count = {"n": 0}

    def three() -> bool:
        count["n"] += 1
        return count["n"] > 3

    run_worker(study, objective, should_stop=three, run_id="mine")
    run_worker(study, objective, run_id="theirs")
    out = Path(cfg.out)
    out.mkdir()
    assert finish(setup, study, out, time.time() - 60, 1.0, [], run_id="mine") == 0
    printed = capsys.readouterr().out
    assert "this run: 3 trials" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["this_run"]["finished_trials"] == 3
    assert summary["trials"]["complete"] == 8 and "incomplete" not in summary
    best = max(study.get_trials(states=(TrialState.COMPLETE,)), key=lambda t: t.value)
    assert summary["best_trial"]["number"] == best.number
    finish(setup, study, out, time.time() - 60, 1.0, [], run_id="mine", still_running=[9])
    err = capsys.readouterr().err
    assert "other processes are still running trial(s) [9]" in err
    assert "rerun the same command" in err
    assert json.loads((out / "summary.json").read_text())["incomplete"] == {
        "running_trials": [9]}
