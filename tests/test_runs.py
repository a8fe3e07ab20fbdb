"""Runs never lie and never lose data: resume, signals, up-front checks, and the command lines' one-line errors."""

from __future__ import annotations

import atexit
import csv
import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_training import TINY  # the tiny training budget, one definition

import agents.train.callbacks as callbacks_module
import agents.train.run as train_module
from agents import evaluate as evaluate_cli
from agents import replay as replay_cli
from agents.config import apply_overrides, load_config
from agents.policies import baseline_names, load_controller
from agents.schedule import LearningRateSchedule
from agents.train import SignalGuard, main

ROOT = Path(__file__).resolve().parent.parent


def tiny_argv(tmp_path: Path, *extra: str) -> list[str]:
    sets = [arg for item in TINY for arg in ("--set", item)]
    return [*sets, "--output-dir", str(tmp_path), "--no-progress-bar", *extra]


def progress_rows(run: Path) -> list[dict[str, str]]:
    with (run / "progress.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def usage_error(capsys, run, *args) -> str:
    """The one-line error of a command line (argparse exits with status 2), with no traceback."""
    with pytest.raises(SystemExit) as exit_info:
        run(list(args))
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


@functools.cache
def _finished_run() -> Path:
    out = Path(tempfile.mkdtemp(prefix="quadcopter-finished-run-"))
    atexit.register(shutil.rmtree, out, ignore_errors=True)
    summary = main(tiny_argv(out, "--run-name", "done", "--no-eval"))
    assert summary.status == "finished"
    return summary.run_dir


@pytest.fixture
def finished_run() -> Path:
    """A finished tiny run (no final evaluation), trained once and kept pristine: tests copy it."""
    return _finished_run()


# ----------------------------------------------------------------------------------------------------
# Resume


def test_a_moved_run_resumes_from_another_directory_and_writes_only_into_its_folder(
    finished_run, tmp_path, monkeypatch, capsys
):
    copy = tmp_path / "elsewhere" / "copy"
    shutil.copytree(finished_run, copy)
    before = {p.name: p.read_bytes() for p in finished_run.iterdir()}
    rows_before = progress_rows(copy)
    workdir = tmp_path / "cwd"
    workdir.mkdir()
    monkeypatch.chdir(workdir)
    summary = main(["--resume", os.path.relpath(copy, workdir), "--set", "n_timesteps=4096", "--no-progress-bar"])
    out = capsys.readouterr().out
    assert summary.run_dir.resolve() == copy.resolve() and summary.status == "finished"
    # The original folder is untouched, nothing was written in the working directory.
    assert {p.name: p.read_bytes() for p in finished_run.iterdir()} == before
    assert list(workdir.iterdir()) == []
    metrics = json.loads((copy / "metrics.json").read_text())
    assert "run_dir" not in metrics["training"]  # the folder describes itself, wherever it is
    assert set(metrics["evaluation"]["results"]) == {"ppo", "lqr", "balanced"} and "ppo " in out
    # The log is continued: old rows kept, iterations and steps counting on.
    rows = progress_rows(copy)
    assert rows[: len(rows_before)] == rows_before and len(rows) > len(rows_before)
    iterations = [int(r["time/iterations"]) for r in rows]
    steps = [int(r["time/total_timesteps"]) for r in rows]
    assert iterations == sorted(set(iterations)) and steps == sorted(set(steps)) and steps[-1] >= 4096


def test_a_finished_run_resumes_only_with_a_larger_budget(finished_run, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(finished_run, copy)
    before = {p.name: p.read_bytes() for p in copy.iterdir()}
    line = usage_error(capsys, main, "--resume", str(copy), "--no-progress-bar")
    assert "has trained 2,048 env steps of its budget of 2,048 (finished)" in line
    assert "raise the budget, e.g. --set n_timesteps=4096" in line
    line = usage_error(capsys, main, "--resume", str(copy), "--set", "n_timesteps=1024")
    assert "the budget n_timesteps=1024 is not above the 2,048 env steps the run has trained" in line
    assert "e.g. --set n_timesteps=4096" in line
    assert {p.name: p.read_bytes() for p in copy.iterdir()} == before  # not even command.txt changed


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--seed", "5"], "change seed: only n_timesteps"),
        (["--set", "learning_rate=0.01"], "change learning_rate: only n_timesteps"),
        (["--set", "env.episode_seconds=3.0"], "change env: only n_timesteps"),
        (["--config", "configs/ppo_hover.yaml"], "leave out --config"),
        (["--run-name", "other"], "leave out --run-name"),
    ],
)
def test_resume_refuses_options_that_change_the_run(finished_run, tmp_path, capsys, args, needle):
    copy = tmp_path / "copy"
    shutil.copytree(finished_run, copy)
    before = {p.name: p.read_bytes() for p in copy.iterdir()}
    line = usage_error(capsys, main, "--resume", str(copy), "--set", "n_timesteps=4096", *args)
    assert needle in line
    assert {p.name: p.read_bytes() for p in copy.iterdir()} == before


def test_resume_of_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert "no config.yaml" in usage_error(capsys, main, "--resume", str(tmp_path / "nothing"))
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "config.yaml").write_text(yaml.safe_dump(load_config()))
    assert "no model.zip" in usage_error(capsys, main, "--resume", str(tmp_path / "half"))


@pytest.mark.parametrize("damage", ["torn model.zip", "foreign model.zip", "torn vecnormalize.pkl"])
def test_resume_of_a_damaged_run_names_the_file_before_any_work(finished_run, tmp_path, capsys, monkeypatch, damage):
    copy = tmp_path / "copy"
    shutil.copytree(finished_run, copy)
    kind, name = damage.split()
    if kind == "foreign":
        shutil.make_archive(str(copy / "model"), "zip", copy, "config.yaml")  # a zip, but not of SB3
    else:
        data = (copy / name).read_bytes()
        (copy / name).write_bytes(data[: len(data) // 2])
    before = {p.name: p.read_bytes() for p in copy.iterdir()}
    monkeypatch.setattr(train_module, "make_training_env", lambda *a: pytest.fail("work started"))
    line = usage_error(capsys, main, "--resume", str(copy), "--set", "n_timesteps=4096")
    what = "a readable SB3 model" if name == "model.zip" else "readable VecNormalize statistics"
    assert f"--resume {copy}: {copy / name} is not {what} (" in line
    assert line.endswith("restore it from a copy of the run, or start a new run")
    assert kind != "foreign" or "(it has no data or policy.pth)" in line
    assert {p.name: p.read_bytes() for p in copy.iterdir()} == before


def test_resume_below_the_steps_trained_names_that_reason(tmp_path, capsys, monkeypatch):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(callbacks_module, "evaluate_controller", interrupt)  # stopped at 1,024 of its 2,048 steps
    with pytest.raises(SystemExit):
        main(tiny_argv(tmp_path, "--run-name", "half"))
    monkeypatch.undo()
    line = usage_error(capsys, main, "--resume", str(tmp_path / "half"), "--set", "n_timesteps=512")
    assert "the budget n_timesteps=512 is not above the 1,024 env steps the run has trained" in line
    assert line.endswith("raise the budget, e.g. --set n_timesteps=2048")  # its own budget


def test_a_new_budget_on_resume_retimes_the_learning_rate_schedule_and_says_so(finished_run, tmp_path, capsys):
    """The schedule spans the budget, as SB3's does when learn continues a model: the rates logged show it."""
    copy = tmp_path / "copy"
    shutil.copytree(finished_run, copy)
    main(["--resume", str(copy), "--set", "n_timesteps=4096", "--no-eval", "--no-progress-bar"])
    config = load_config(copy / "config.yaml")
    schedule = LearningRateSchedule(config["learning_rate"], config["learning_rate_schedule"])
    assert schedule.kind == "quadratic" and schedule(0.5) > 0
    line = (
        "the quadratic learning-rate schedule spans the new budget of 4,096 env steps (it spanned 2,048): at the "
        f"2,048 trained, the rate goes from 0 to {schedule(0.5):.3g}"
    )
    assert line in capsys.readouterr().out.splitlines()
    # SB3 logs an update's rate in the next update's row: the rates of the updates at 1,024 and 3,072 steps.
    rollout = config["n_envs"] * config["n_steps"]
    rates = {int(row["time/total_timesteps"]) - rollout: float(row["train/learning_rate"])
             for row in progress_rows(copy) if row["train/learning_rate"]}  # fmt: skip
    assert rates == pytest.approx({1024: schedule(1 - 1024 / 2048), 3072: schedule(1 - 3072 / 4096)}, rel=1e-12)


# ----------------------------------------------------------------------------------------------------
# Signals


def wait_for(predicate, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError
        time.sleep(0.1)


def default_sigint() -> None:
    # A caller that ignores SIGINT (a background job of a shell script) would pass that on to the command.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_saves_the_run_and_marks_it_interrupted_and_a_second_one_is_harmless(tmp_path, signum):
    sets = [arg for item in [*TINY, "n_timesteps=1000000"] for arg in ("--set", item)]
    cmd = [sys.executable, "-m", "agents.train", *sets, "--output-dir", str(tmp_path), "--run-name", "s"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint
    )
    run = tmp_path / "s"
    try:
        # The first checkpoint, and SB3's first log row (written after the rollout the checkpoint ends).
        wait_for(lambda: (run / "metrics.json").is_file() and (run / "progress.csv").is_file()
                 and len(progress_rows(run)) > 0, 300)  # fmt: skip
        proc.send_signal(signum)
        time.sleep(0.05)
        proc.send_signal(signum)  # a second one, typically during the save
        _, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err
    assert f"stopped by {signal.Signals(signum).name}" in err and f"--resume {run}" in err
    training = json.loads((run / "metrics.json").read_text())["training"]
    assert training["status"] == "interrupted" and training["stop_signal"] == signal.Signals(signum).name
    # The checkpoint is the latest state: the log is not ahead of it.
    assert int(progress_rows(run)[-1]["time/total_timesteps"]) <= training["num_timesteps"]
    controller, _ = load_controller(run)
    assert controller(np.zeros((1, 12), dtype=np.float32)).shape == (1, 4)
    assert not [p for p in run.iterdir() if p.name.startswith(".")]  # no torn temporary file


#: ``python -c`` script: the command ``agents.train ARGS...`` that sends itself signal SIGNUM when it calls
#: ``agents.train.run.POINT`` (a function, or ``Class.method``): a signal at an exact moment of the start on any
#: machine.
SIGNAL_AT = """
import os, sys
import agents.train.run as train
point, signum, *args = sys.argv[1:]
owner_name, _, name = point.rpartition(".")
owner = getattr(train, owner_name) if owner_name else train
called = getattr(owner, name)
def signalled(*a, **kw):
    os.kill(os.getpid(), int(signum))
    return called(*a, **kw)
setattr(owner, name, signalled)
sys.argv = ["agents.train", *args]
train.main()
"""


def train_signalled_at(point: str, signum: int, *args: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-c", SIGNAL_AT, point, str(int(signum)), *args]
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600, preexec_fn=default_sigint)


#: ``python -m agents.train`` with a Ctrl-C of its own as it starts to import Stable-Baselines3 (after numpy and
#: torch): at a fixed point of the libraries' loading, whatever the machine's load.
_CTRL_C_WHILE_LOADING = """
import os, runpy, signal, sys


class CtrlCAtImport:
    def find_spec(self, name, path=None, target=None):
        if name == "stable_baselines3":
            sys.meta_path.remove(self)
            os.kill(os.getpid(), signal.SIGINT)
        return None


sys.meta_path.insert(0, CtrlCAtImport())
sys.argv[0] = "agents.train"
runpy.run_module("agents.train", run_name="__main__", alter_sys=True)
"""


def test_a_ctrl_c_while_the_libraries_load_ends_the_command_in_one_line(tmp_path):
    command = [sys.executable, "-c", _CTRL_C_WHILE_LOADING, *tiny_argv(tmp_path)]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300, preexec_fn=default_sigint)
    assert done.returncode == 130, done.stderr
    assert done.stderr.splitlines() == ["stopped by SIGINT while the libraries loaded: nothing was written"]
    assert done.stdout == "" and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("point", "signum"),
    [("make_training_env", signal.SIGINT), ("build_model", signal.SIGTERM)],
    ids=["building the envs, SIGINT", "building the model, SIGTERM"],
)
def test_a_signal_before_the_run_folder_exists_stops_at_once_with_nothing_written(tmp_path, point, signum):
    done = train_signalled_at(point, signum, *tiny_argv(tmp_path, "--run-name", "s"))
    name = signal.Signals(signum).name
    assert done.returncode == 128 + signum, done.stderr
    assert done.stderr.splitlines() == [f"stopped by {name} before training started: nothing was written"]
    assert "training " not in done.stdout and list(tmp_path.iterdir()) == []


def test_a_signal_while_the_run_folder_is_made_stops_before_training_and_resume_continues_it(tmp_path, capsys):
    done = train_signalled_at("RunFolder.add_command", signal.SIGINT, *tiny_argv(tmp_path, "--run-name", "s"))
    run = tmp_path / "s"
    assert done.returncode == 130 and "Traceback" not in done.stderr, done.stderr
    assert f"stopped by SIGINT after 0 env steps: saved {run / 'model.zip'}" in done.stderr
    assert "training " not in done.stdout  # it stopped before training
    training = json.loads((run / "metrics.json").read_text())["training"]
    assert training["status"] == "interrupted" and training["stop_signal"] == "SIGINT"
    assert training["num_timesteps"] == 0 and (run / "config.yaml").is_file() and (run / "command.txt").is_file()
    summary = main(["--resume", str(run), "--no-eval", "--no-progress-bar"])
    assert summary.status == "finished" and summary.num_timesteps == 2048 and summary.resumes == 1


def test_a_signal_while_a_resumed_run_loads_leaves_its_folder_unchanged(finished_run, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(finished_run, copy)
    before = {p.name: p.read_bytes() for p in copy.iterdir()}
    args = ["--resume", str(copy), "--set", "n_timesteps=4096", "--no-progress-bar"]
    done = train_signalled_at("_load_for_resume", signal.SIGINT, *args)
    assert done.returncode == 130, done.stderr
    again = f"python -m agents.train {' '.join(args)}"
    assert done.stderr.splitlines() == [
        f"stopped by SIGINT before training started: {copy} is unchanged; continue it with: {again}"
    ]
    assert {p.name: p.read_bytes() for p in copy.iterdir()} == before


def test_only_the_first_signal_interrupts_and_signals_during_a_save_are_held():
    with SignalGuard() as guard, guard.holding():
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)
    assert guard.received == signal.SIGINT
    with SignalGuard() as guard:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        os.kill(os.getpid(), signal.SIGINT)  # a second signal while the first is handled: held
        time.sleep(0.01)
    assert guard.received == signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


# ----------------------------------------------------------------------------------------------------
# Everything checked before any folder is made


@pytest.mark.parametrize(
    ("item", "needle"),
    [
        ("learning_rate=-1", r"'learning_rate' in .* must lie in (0, inf), got -1"),
        ("gamma=2", r"'gamma' in .* must lie in (0, 1], got 2"),
        ("gae_lambda=5", r"'gae_lambda' in .* must lie in [0, 1], got 5"),
        ("clip_range=-1", r"'clip_range' in .* must lie in (0, inf)"),
        ("ent_coef=-1", r"'ent_coef' in .* must lie in [0, inf)"),
        ("vf_coef=-0.5", r"'vf_coef' in .* must lie in [0, inf)"),
        ("max_grad_norm=0", r"'max_grad_norm' in .* must lie in (0, inf)"),
        ("batch_size=1", r"'batch_size' in .* must be at least 2"),
        ("policy_kwargs.log_std_init=abc", r"policy_kwargs.log_std_init in .* must be a finite number"),
        ("policy_kwargs.net_arch=[64, -1]", r"policy_kwargs.net_arch in .* must be a list of positive layer sizes"),
        ("policy_kwargs.ortho_init=maybe", r"policy_kwargs.ortho_init in .* must be true or false"),
        ("policy_kwargs.initial_action=2.0", r"policy_kwargs.initial_action .* 'hover', or 1 or 4 actions"),
        ("normalize.norm_obs=maybe", r"normalize.norm_obs in .* must be true or false, got 'maybe'"),
        ("normalize.clip_obs=-1", r"'normalize.clip_obs' in .* must lie in (0, inf)"),
    ],
)
def test_every_ppo_value_is_checked_before_a_folder_is_made(tmp_path, capsys, item, needle):
    import re

    line = usage_error(capsys, main, *tiny_argv(tmp_path, "--set", item))
    assert re.search(needle.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[").replace("]", r"\]"), line)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError):
        apply_overrides(load_config(), [item])


def test_the_shipped_config_passes_the_checks():
    config = load_config()
    assert apply_overrides(config, []) == config


def test_an_output_dir_under_a_file_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    (tmp_path / "file.txt").write_text("")
    monkeypatch.setattr(train_module, "make_training_env", lambda *a: pytest.fail("work started"))
    line = usage_error(capsys, main, *tiny_argv(tmp_path / "file.txt" / "runs"))
    assert line.endswith(
        f"--output-dir {tmp_path / 'file.txt' / 'runs'}: {tmp_path / 'file.txt'} is a file, not a folder: "
        "choose another --output-dir"
    )
    assert "--output-dir" in usage_error(capsys, main, *tiny_argv(tmp_path / "file.txt"))
    assert [p.name for p in tmp_path.iterdir()] == ["file.txt"]


def test_missing_optional_packages_and_taken_run_names_are_reported_first(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(train_module, "_installed", lambda module: False)
    line = usage_error(capsys, main, *tiny_argv(tmp_path, "--tensorboard"))
    assert "--tensorboard needs TensorBoard: pip install tensorboard" in line
    assert "--replay needs the Rerun SDK" in usage_error(capsys, main, *tiny_argv(tmp_path, "--replay"))
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    (tmp_path / "taken").mkdir()
    line = usage_error(capsys, main, *tiny_argv(tmp_path, "--run-name", "taken"))
    assert f"run folder {tmp_path / 'taken'} exists" in line
    assert [p.name for p in tmp_path.iterdir()] == ["taken"] and not list((tmp_path / "taken").iterdir())


# ----------------------------------------------------------------------------------------------------
# agents.evaluate and agents.replay


def test_evaluate_help_lists_every_baseline(capsys):
    with pytest.raises(SystemExit):
        evaluate_cli.main(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert ", ".join(baseline_names()) in out and len(baseline_names()) > 2


@pytest.mark.parametrize("cli", [evaluate_cli.main, replay_cli.main], ids=["evaluate", "replay"])
def test_sources_that_are_neither_run_folders_nor_baselines(tmp_path, capsys, cli):
    out = ["-o", str(tmp_path / "x.rrd")] if cli is replay_cli.main else []
    assert usage_error(capsys, cli, "runs/x", *out).endswith("error: no run folder at runs/x")
    line = usage_error(capsys, cli, "lqrr", *out)
    assert "unknown baseline 'lqrr' (and no run folder of that name here); known: lqr, " in line
    (tmp_path / "file.txt").write_text("")
    assert "is a file, not a run folder" in usage_error(capsys, cli, str(tmp_path / "file.txt"), *out)


@pytest.mark.parametrize(
    ("damage", "needle"),
    [
        ("model.zip", "model.zip is not a readable SB3 model"),
        ("vecnormalize.pkl", "vecnormalize.pkl is not readable VecNormalize statistics"),
        ("metrics.json", "metrics.json is not valid JSON"),
        ("config.yaml", "config.yaml is not valid YAML"),
    ],
)
@pytest.mark.parametrize("cli", [evaluate_cli.main, replay_cli.main], ids=["evaluate", "replay"])
def test_a_damaged_run_file_is_named_before_any_episode_flies(finished_run, tmp_path, capsys, damage, needle, cli):
    if cli is replay_cli.main and damage == "metrics.json":
        pytest.skip("agents.replay does not read metrics.json")
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    data = (run / damage).read_bytes()
    (run / damage).write_bytes(data[: len(data) // 2] + (b"\n: [" if damage == "config.yaml" else b""))
    out = ["-o", str(tmp_path / "x.rrd")] if cli is replay_cli.main else ["-n", "3"]
    line = usage_error(capsys, cli, str(run), *out)
    assert needle in line and str(run / damage) in line
    assert not (tmp_path / "x.rrd").exists()


def test_evaluate_checks_its_outputs_and_counts_first(tmp_path, capsys):
    assert "--episodes must be at least 1" in usage_error(capsys, evaluate_cli.main, "lqr", "-n", "0")
    line = usage_error(capsys, evaluate_cli.main, "lqr", "-n", "2", "--plot", str(tmp_path / "missing" / "p.png"))
    assert f"the folder {tmp_path / 'missing'} does not exist" in line
    line = usage_error(capsys, evaluate_cli.main, "lqr", "-n", "2", "-o", str(tmp_path / "missing" / "m.json"))
    assert "does not exist" in line
    assert list(tmp_path.iterdir()) == []


def test_evaluate_of_a_baseline_writes_metrics_only_where_asked(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    results = evaluate_cli.main(["lqr", "-n", "3", "--set", "episode_seconds=5.0"])
    assert set(results) == {"lqr"} and list(tmp_path.iterdir()) == []
    evaluate_cli.main(["lqr", "-n", "3", "--set", "episode_seconds=5.0", "-o", "lqr.json"])
    assert json.loads((tmp_path / "lqr.json").read_text())["suites"]["nominal"]["results"]["lqr"]["episodes"] == 3


def test_replay_checks_its_output_and_episodes_first(tmp_path, capsys):
    line = usage_error(capsys, replay_cli.main, "lqr", "-o", str(tmp_path / "missing" / "x.rrd"))
    assert f"the folder {tmp_path / 'missing'} does not exist" in line
    assert "--episodes must be at least 1" in usage_error(capsys, replay_cli.main, "lqr", "-o", "x.rrd", "-n", "0")
    assert list(tmp_path.iterdir()) == []
