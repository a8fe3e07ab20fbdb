"""The command lines of agents/: an error is one line on stderr (exit status 2), and a task registered from Python
is named with --import MODULE (docs/extending.md)."""

from __future__ import annotations

import re

import hover_yaw_task
import pytest
import yaml

import agents.train.run as train_run
from agents import evaluate, export, replay, sweep, train
from agents.cli import OneLineParser, import_task_modules
from agents.policies import read_run_config
from agents.train.setup import check_config
from quadcopter_env.registration import TASKS

#: Each command, and the arguments it requires before an option.
COMMANDS = {
    "python -m agents.train": (train.main, []),
    "python -m agents.evaluate": (evaluate.main, []),
    "python -m agents.export": (export.main, ["runs/x", "--format", "c"]),
    "python -m agents.replay": (replay.main, ["lqr"]),
    "python -m agents.sweep": (sweep.main, []),
}


def error_line(capsys, main, argv) -> str:
    """The stderr of ``main(argv)``, which must exit with status 2 and print one line and no usage."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and captured.err.endswith("\n"), captured.err
    assert "usage:" not in captured.err and "Traceback" not in captured.err
    return captured.err.rstrip("\n")


@pytest.mark.parametrize("prog", list(COMMANDS))
def test_an_unknown_option_is_one_line_naming_it_and_the_help(prog, capsys):
    main, required = COMMANDS[prog]
    line = error_line(capsys, main, [*required, "--no-such-option"])
    assert line == f"{prog}: error: unrecognized arguments: --no-such-option (see --help)"


def test_argparse_errors_name_the_option(capsys):
    assert error_line(capsys, train.main, ["--seed", "x"]) == (
        "python -m agents.train: error: argument --seed: invalid int value: 'x' (see --help)"
    )
    line = error_line(capsys, export.main, ["runs/x"])
    assert line == "python -m agents.export: error: the following arguments are required: --format/-f (see --help)"
    line = error_line(capsys, evaluate.main, ["lqr", "--episodes"])
    assert line == "python -m agents.evaluate: error: argument --episodes/-n: expected one argument (see --help)"


def test_the_commands_own_checks_are_one_line_with_their_fix(capsys, tmp_path):
    line = error_line(capsys, train.main, ["--set", "n_envs=0", "--output-dir", str(tmp_path)])
    assert line == (
        "python -m agents.train: error: 'n_envs' in the config after --set overrides must be a positive integer, got 0"
    )
    line = error_line(capsys, evaluate.main, ["lqr", "--set", "episode_seconds"])
    assert line == (
        "python -m agents.evaluate: error: --set takes KEY=VALUE (an env keyword, e.g. episode_seconds=5.0), "
        "got 'episode_seconds'"
    )
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_a_multiline_message_is_printed_on_one_line(capsys):
    parser = OneLineParser(prog="prog")
    with pytest.raises(SystemExit) as exit_info:
        parser.fail("first\n  second")
    assert exit_info.value.code == 2 and capsys.readouterr().err == "prog: error: first second\n"


# ----------------------------------------------------------------------------------------------------
# A task registered from Python (tests/hover_yaw_task.py, which does not register itself)


@pytest.fixture
def unregistered(monkeypatch):
    """The registry without hover_yaw (as in a fresh process), restored afterwards."""
    monkeypatch.delitem(TASKS, "hover_yaw", raising=False)
    yield
    TASKS.pop("hover_yaw", None)


def checked(argv):
    parser = train.build_parser()
    return train_run._checked_config(parser, parser.parse_args(argv))


def test_train_names_a_task_module_with_import(unregistered, capsys, tmp_path):
    argv = ["--set", "env.task=hover_yaw", "--set", "env.yaw_command_rad=0.3", "--output-dir", str(tmp_path)]
    line = error_line(capsys, train.main, argv)
    assert line.startswith("python -m agents.train: error: task must be one of 'hover', ")  # the shipped tasks
    assert "'track', got 'hover_yaw'" in line
    assert line.endswith(
        ": a task registered from Python needs its module imported, --import MODULE (a module that calls "
        "register_task('hover_yaw', ...) or defines the task; docs/extending.md)"
    )
    config, _ = checked([*argv, "--import", "hover_yaw_task"])
    assert TASKS["hover_yaw"] is hover_yaw_task  # registered under its NAME by the import
    assert config["imports"] == ["hover_yaw_task"] and config["env"]["task"] == "hover_yaw"
    check_config(config)  # the env of the run's config builds
    line = error_line(capsys, train.main, [*argv, "--import", "no_such_task_module"])
    assert line.startswith("python -m agents.train: error: --import/imports no_such_task_module: cannot import it")
    assert line.endswith("put its folder on PYTHONPATH (or give its dotted name from the current folder)")
    line = error_line(capsys, train.main, [*argv, "--import", "yaml"])
    assert line.endswith(
        "--import/imports yaml: the module registers no task and is none (it lacks the task interface of "
        "docs/extending.md): give a module that calls register_task or defines a task"
    )
    assert list(tmp_path.iterdir()) == []


def test_a_run_folder_imports_the_modules_its_config_names(unregistered, tmp_path):
    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"env": {"task": "hover_yaw"}, "imports": ["hover_yaw_task"]}))
    assert "hover_yaw" not in TASKS
    assert read_run_config(tmp_path)["env"] == {"task": "hover_yaw"}
    assert TASKS["hover_yaw"] is hover_yaw_task  # evaluate, export and replay read run folders this way


def test_a_module_that_registers_a_task_may_be_named_again(unregistered, tmp_path, monkeypatch):
    assert import_task_modules(["quadcopter_env.tasks.track"]) == [TASKS["track"]]
    assert "hover_yaw" not in TASKS
    (tmp_path / "my_task_registry.py").write_text(
        "import hover_yaw_task\nfrom quadcopter_env.registration import register_task\n\n"
        "register_task('hover_yaw', hover_yaw_task)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    for _ in range(2):  # every reader of a run imports its modules: the second import registers nothing new
        import_task_modules(["my_task_registry"])
        assert TASKS["hover_yaw"] is hover_yaw_task


def test_switching_the_task_of_a_config_with_another_tasks_weights_names_both_fixes(capsys, tmp_path):
    """``--set env.task=track`` on a hover config keeps its hover reward weights: the error says how to give the
    task its own, and each fix it names passes every check of agents.train."""
    argv = ["--config", "configs/ppo_hover_cf2x.yaml", "--set", "env.task=track", "--output-dir", str(tmp_path)]
    line = error_line(capsys, train.main, argv)
    fixes = re.search(r"--set env\.reward_weights=null gives task 'track' its default weights, or train with "
                      r"--config (\S+), a track config$", line)  # fmt: skip
    assert line.startswith("python -m agents.train: error: unknown reward term(s) ['position'] of task 'track'")
    assert fixes is not None, line
    shipped = ["--config", fixes.group(1), "--output-dir", str(tmp_path)]
    for fixed in ([*argv, "--set", "env.reward_weights=null"], shipped):
        config, _ = checked(fixed)
        assert config["env"]["task"] == "track"
    assert list(tmp_path.iterdir()) == []


#: A training of a few seconds (no periodic evaluation, no final table).
TINY = ["n_envs=16", "n_steps=64", "batch_size=256", "n_epochs=1", "n_timesteps=1024", "eval_freq=1048576",
        "env.episode_seconds=5.0"]  # fmt: skip


def test_a_run_of_an_imported_task_trains_and_its_readers_import_it_again(unregistered, tmp_path, capsys):
    """``--import hover_yaw_task --set env.task=hover_yaw`` trains; the run's config.yaml keeps the import, so
    the export of the run, in a registry without the task, registers it again and documents its yaw error."""
    sets = [arg for item in [*TINY, "env.task=hover_yaw", "env.yaw_command_rad=0.3"] for arg in ("--set", item)]
    argv = [*sets, "--import", "hover_yaw_task", "--no-eval", "--no-progress-bar", "--output-dir", str(tmp_path)]
    summary = train.main([*argv, "--run-name", "yaw"])
    assert summary.status == "finished"
    saved = yaml.safe_load((summary.run_dir / "config.yaml").read_text())
    assert saved["imports"] == ["hover_yaw_task"] and saved["env"]["task"] == "hover_yaw"
    del TASKS["hover_yaw"]  # as in a new process
    exported = export.main([str(summary.run_dir), "--format", "c", "--no-check"])
    assert TASKS["hover_yaw"] is hover_yaw_task and exported["task"] == "hover_yaw"
    assert exported["observation"][-1]["name"] == "yaw_error_rad" and exported["observation"][-1]["unit"] == "rad"
    header = (summary.run_dir / "policy.h").read_text()
    assert header.startswith("/* policy.h: the policy of yaw for task 'hover_yaw' (yaw_command_rad=0.3)\n")
