"""Sweeps and multi-seed studies on Ray Tune: tiny budgets, one local Ray for the module (a killed sweep has its
own, in the process that is killed).

The tiny trials start at the target, level and at rest. There the untrained policy, whose mean action starts
at hover, meets the criterion at its first evaluation (before any update), and a policy that starts at full
throttle crashes every episode: a clear best and a clear loser for the scheduler, whatever the reward.
"""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import ray
import yaml

import agents.sweep.cli as sweep_module
from agents.config import DEFAULT_CONFIG, load_config
from agents.sweep import (
    LOCAL_OBJECT_STORE_BYTES,
    UNMET_S,
    distribution,
    failure_penalty,
    main,
    median_objective,
    objective_note,
    parse_seeds,
)
from agents.train import main as train_main

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "n_envs=16",
    "n_steps=64",
    "batch_size=256",
    "n_epochs=2",
    "n_timesteps=4096",
    "eval_freq=1024",
    "eval_episodes=10",
    "stop_successes=10",
    "env.episode_seconds=5.0",
]
AT_REST = [f"env.{key}=0.0" for key in ("start_position_m", "start_euler_rad", "start_velocity_m_s")]
AT_REST.append("env.start_body_rate_rad_s=0.0")


def sweep_file(tmp_path: Path, name: str = "sweep.yaml", **changes) -> Path:
    sweep = {
        "config": str(DEFAULT_CONFIG),
        "set": [*TINY, *AT_REST],
        "search": {
            "learning_rate": {"loguniform": [1.0e-3, 1.0e-2]},
            "policy_kwargs.initial_action": {"grid": ["hover", 1.0]},
        },
        "search_algorithm": "random",
        "num_samples": 1,
        "max_concurrent_trials": 1,
        "scheduler": {
            "type": "asha",
            "time_attr": "timesteps",
            "max_t": 4096,
            "grace_period": 1024,
            "reduction_factor": 2,
        },
    }
    sweep.update(changes)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(sweep, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def local_ray():
    # ray.init installs its own SIGTERM handler and shutdown leaves it: restore ours for the tests after these.
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    ray.init(address="local", num_cpus=2, include_dashboard=False, object_store_memory=LOCAL_OBJECT_STORE_BYTES)
    yield
    ray.shutdown()
    for s, handler in handlers.items():
        signal.signal(s, handler)


# ----------------------------------------------------------------------------------------------------
# Checked before Ray starts


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"serach": {}}, r"unknown key\(s\) \['serach'\] in .*sweep.yaml; known keys: config, set, search"),
        ({"search": {}}, r"search must map config keys to distributions"),
        ({"search": {"learning_rate": {"loguniform": [1.0e-2, 1.0e-3]}}}, r"search.learning_rate: .*low < high"),
        ({"search": {"learning_rate": {"loguniform": [0.0, 1.0e-3]}}}, r"loguniform needs 0 < low"),
        ({"search": {"n_epochs": {"int": [2.5, 10]}}}, r"search.n_epochs: int takes \[low, high\], two integers"),
        ({"search": {"n_epochs": {"normal": [2, 10]}}}, r"search.n_epochs must be one of \{uniform: \.\.\."),
        ({"search": {"n_envs": {"uniform": [64, 256]}}}, r"'n_envs' in .*sweep.yaml: search.n_envs = 64.0 must be int"),
        ({"search": {"learning_rte": {"choice": [1.0e-3]}}}, r"unknown key 'learning_rte'"),
        ({"search": {"policy_kwargs.log_std": {"choice": [-1.0]}}}, r"unknown key\(s\) \['log_std'\] in policy_kwargs"),
        ({"search": {"env.episode_secs": {"choice": [5.0]}}}, r"search.env.episode_secs = 5.0: .*episode_secs"),
        ({"search": {"n_envs": {"choice": []}}}, r"choice takes a non-empty list"),
        ({"search_algorithm": "optuna"}, r"grid entries need search_algorithm: random"),
        ({"num_samples": 0}, r"num_samples must be a positive integer"),
        ({"scheduler": {"type": "asha", "max_t": 10}}, r"scheduler asha needs grace_period"),
        ({"scheduler": {"type": "asha", "max_t": 10, "grace_period": 20}}, r"grace_period <= max_t"),
        ({"scheduler": {"type": "hyperband"}}, r"scheduler must be a mapping with type asha \| median \| none"),
        ({"set": ["n_envs=0"]}, r"'n_envs' .* must be a positive integer"),
        ({"seeds_per_trial": 0}, r"seeds_per_trial must be a positive integer, got 0"),
        ({"seeds_per_trial": 2, "search": {"seed": {"choice": [1, 2]}}}, r"seeds_per_trial 2 .* do not search seed"),
        ({"seeds_per_trial": 3, "set": [*TINY, "seed=999983"]}, r"seeds_per_trial 3: seed 999985: .*EVAL_SEED"),
        (
            {"evaluate_base_first": True, "search": {"n_epochs": {"choice": [3, 4]}}},
            r"evaluate_base_first: the training config's n_epochs = 2 lies outside \{'choice': \[3, 4\]\}",
        ),
    ],
)
def test_bad_sweep_configs_fail_in_one_line_before_ray_starts(tmp_path, monkeypatch, capsys, changes, match):
    monkeypatch.setattr(sweep_module, "start_ray", lambda *a: pytest.fail("Ray started for a bad sweep config"))
    path = sweep_file(tmp_path, **changes)
    with pytest.raises(SystemExit) as exit_info:
        main(["--config", str(path), "--output-dir", str(tmp_path / "sweeps"), "--name", "bad"])
    assert exit_info.value.code == 2
    message = capsys.readouterr().err.strip().splitlines()[-1]
    assert message.startswith("python -m agents.sweep: error: ")
    assert re.search(match, message), message
    assert not (tmp_path / "sweeps").exists()


def test_bad_seeds_and_a_training_config_given_as_a_sweep_fail_in_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sweep_module, "start_ray", lambda *a: pytest.fail("Ray started for a bad command"))
    out = ["--output-dir", str(tmp_path)]
    (tmp_path / "file.txt").write_text("")
    under_a_file = tmp_path / "file.txt" / "sweeps"
    for argv, match in [
        (["--seeds", "0-1", "--cpus", "0", *out], "--cpus must be at least 1 (every trial trains on one CPU), got 0"),
        (["--seeds", "0-1", "--cpus", "1", "--address", "head:6379", *out], "with --address the trials use the"),
        (["--seeds", "0-1", "--output-dir", str(under_a_file)], f"{tmp_path / 'file.txt'} is a file, not a folder"),
        (["--seeds", "3-1", *out], "--seeds takes a range or list such as 0-9"),
        (["--seeds", "0,0", *out], "a seed is listed twice"),
        (["--seeds", "999990-999999", *out], "overlaps the EVAL_SEED episodes"),
        (["--config", str(DEFAULT_CONFIG), *out], "a training config? give --seeds for a study"),
        (["--resume", str(tmp_path)], "not a sweep folder of agents.sweep"),
        (["--resume", str(_planned_only(tmp_path))], "Tune saved no experiment in it to restore"),
    ]:
        with pytest.raises(SystemExit):
            main(argv)
        assert match in capsys.readouterr().err.strip().splitlines()[-1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt", "planned"]  # no sweep folder was made


def _planned_only(tmp_path: Path) -> Path:
    """A sweep folder whose command was killed before Tune saved anything: a plan.json only."""
    folder = tmp_path / "planned"
    folder.mkdir()
    (folder / "plan.json").write_text(
        json.dumps(
            {"kind": "study", "folder": str(folder), "base": {}, "config_path": str(DEFAULT_CONFIG), "overrides": []}
        )
    )
    return folder


def test_seed_lists_ranges_and_distributions():
    assert parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    assert parse_seeds("5") == [5]
    stats = distribution([4.0, 1.0, 3.0, None, 2.0])
    assert stats == {"n": 4, "median": 2.5, "q1": 1.75, "q3": 3.25, "min": 1.0, "max": 4.0}
    assert distribution([None])["median"] is None


def test_failures_rank_by_their_best_evaluation_after_every_success():
    perfect = {"episodes": 100, "successes": 100, "crash_rate": 0.0, "ss_error_mean_m": 0.001}
    near = {"episodes": 100, "successes": 94, "crash_rate": 0.0, "ss_error_mean_m": 0.03}
    crashed = {"episodes": 100, "successes": 0, "crash_rate": 1.0, "ss_error_mean_m": None}
    assert failure_penalty(perfect) == pytest.approx(0.001)
    assert failure_penalty(perfect) < failure_penalty(near) < failure_penalty(crashed) == 10_011.0
    assert UNMET_S > 3600  # a failure ranks after a trial that met the criterion in an hour of training


def test_a_trial_of_several_seeds_meets_the_criterion_only_when_more_than_half_its_seeds_do():
    fail, worse = UNMET_S + 3.0, UNMET_S + 500.0
    assert median_objective([12.0]) == 12.0
    assert median_objective([30.0, 10.0, 20.0]) == 20.0
    assert median_objective([10.0, fail, 20.0]) == 20.0  # 2 of 3 met: the median is a met seed's
    assert median_objective([10.0, fail, worse]) == fail  # 1 of 3: a failure, ranked by its penalty
    assert median_objective([10.0, 20.0]) == 15.0
    assert median_objective([10.0, fail]) == fail  # 1 of 2 is not more than half: a lucky seed does not win
    assert median_objective([fail, worse]) == (fail + worse) / 2


# ----------------------------------------------------------------------------------------------------
# On local Ray


def test_sweep_completes_stops_the_loser_early_and_its_best_config_trains(local_ray, tmp_path, capsys):
    path = sweep_file(tmp_path, seeds_per_trial=2)
    out = main(["--config", str(path), "--output-dir", str(tmp_path), "--name", "s"])
    folder = tmp_path / "s"
    rows = out["rows"]
    assert [r["policy_kwargs.initial_action"] for r in rows] == ["hover", 1.0]
    best, loser = rows
    # The hover start meets the criterion at each seed's first evaluation, which ends that seed's run.
    assert best["status"] == "criterion_met" and best["criterion_timesteps"] == 1024
    assert best["seeds"] == [0, 1] and best["seed_criterion_timesteps"] == [1024, 1024] and best["timesteps"] == 2048
    assert best["seed_status"] == ["stopped_at_criterion"] * 2
    assert best["objective"] == pytest.approx(sum(best["seed_criterion_seconds"]) / 2, abs=0.01)
    for seed in (0, 1):  # each seed's run folder records how it ended
        training = json.loads((folder / "runs" / f"{best['trial']}_seed{seed}" / "metrics.json").read_text())
        assert training["training"]["status"] == "stopped_at_criterion"
        assert training["training"]["stop_timesteps"] == 1024 == training["training"]["num_timesteps"]
    # ASHA stops the full-throttle start at its first rung, on its first seed, long before its budget.
    assert loser["status"] == "early_stopped" and loser["timesteps"] == 1024 and loser["best_successes"] == 0
    assert loser["seeds"] == [0] and loser["objective"] > UNMET_S
    assert loser["seed_status"] == ["early_stopped"]  # not the "running" of the report Tune ended it in
    stopped = json.loads((folder / "runs" / f"{loser['trial']}_seed0" / "metrics.json").read_text())
    assert stopped["training"]["status"] == "early_stopped"  # not left "running" by Tune's stop
    printed = capsys.readouterr().out
    assert "criterion_met" in printed and "early_stopped" in printed and "best.yaml" in printed
    assert "1024/1024" in printed  # the per-seed figures
    assert printed.count(objective_note()) == 2  # the objective's key: before Tune's table and under this one

    table = json.loads((folder / "trials.json").read_text())
    assert [t["trial"] for t in table["trials"]] == [best["trial"], loser["trial"]]
    assert (folder / "trials.csv").read_text().splitlines()[0].startswith("rank,trial,status,objective")
    csv_rows = list(csv.DictReader((folder / "trials.csv").open()))
    assert csv_rows[0]["rank"] == "1" and csv_rows[1]["seed_status"] == "['early_stopped']"
    for row in rows:  # every trial is an agents.train run folder
        run = Path(row["run_dir"])
        assert (run / "model.zip").is_file() and (run / "config.yaml").is_file()
        assert (run / "command.txt").read_text().startswith("python -m agents.train --config ")

    best_config = load_config(folder / "best.yaml")
    assert best_config == load_config(Path(best["run_dir"]) / "config.yaml") and best_config["seed"] == 0
    assert best_config["learning_rate"] == best["learning_rate"]
    summary = train_main(
        [
            "--config",
            str(folder / "best.yaml"),
            "--output-dir",
            str(tmp_path / "runs"),
            "--no-eval",
            "--no-progress-bar",
            "--stop-at-criterion",
        ]
    )
    assert summary.criterion_timesteps == 1024 and summary.status == "stopped_at_criterion"


def test_a_study_trains_every_seed_and_reports_the_distribution(local_ray, tmp_path, capsys):
    out = main(
        [
            "--seeds",
            "0-2",
            "--config",
            str(DEFAULT_CONFIG),
            "--output-dir",
            str(tmp_path),
            "--name",
            "study",
            *(a for s in [*TINY, "n_timesteps=2048", *AT_REST] for a in ("--set", s)),
        ]
    )
    rows, summary = out["seeds"], out["summary"]
    assert [r["seed"] for r in rows] == [0, 1, 2]
    for row in rows:
        run = Path(row["run_dir"])
        metrics = json.loads((run / "metrics.json").read_text())
        assert run.name == f"seed{row['seed']}" and load_config(run / "config.yaml")["seed"] == row["seed"]
        assert row["status"] == "finished" and row["timesteps"] == 2048 == metrics["training"]["num_timesteps"]
        # The final evaluation on fresh seeds is the run's own, as at the end of agents.train.
        assert row["final_successes"] == metrics["evaluation"]["results"]["ppo"]["successes"]
    assert summary["seeds"] == 3 and summary["criterion_met"] == 3
    assert summary["criterion_timesteps"] == distribution([r["criterion_timesteps"] for r in rows])
    assert summary["criterion_timesteps"]["median"] == 1024.0
    seconds = sorted(r["criterion_seconds"] for r in rows)
    assert summary["criterion_seconds"]["min"] == seconds[0] and summary["criterion_seconds"]["max"] == seconds[-1]
    assert summary["final_passed"] == sum(bool(r["final_passed"]) for r in rows)
    assert json.loads((tmp_path / "study" / "study.json").read_text())["summary"] == summary
    assert "pass on fresh seeds" in capsys.readouterr().out


def test_a_killed_sweep_resumes_its_unfinished_trial_and_finishes(local_ray, tmp_path):
    # From the default start every tiny trial crashes and runs its budget of 8 evaluations.
    path = sweep_file(
        tmp_path,
        set=[*TINY, "n_timesteps=8192"],
        search={"learning_rate": {"loguniform": [1.0e-3, 1.0e-2]}},
        search_algorithm="optuna",
        evaluate_base_first=True,
        num_samples=2,
        scheduler={"type": "none"},
    )
    folder = tmp_path / "k"
    command = [
        sys.executable,
        "-m",
        "agents.sweep",
        "--config",
        str(path),
        "--output-dir",
        str(tmp_path),
        "--name",
        "k",
        "--cpus",
        "1",
    ]
    log = (tmp_path / "killed.log").open("w")
    proc = subprocess.Popen(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not _evaluations(folder) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        assert _evaluations(folder), f"no trial evaluated before the kill: see {tmp_path / 'killed.log'}"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the command, and the Ray it started (fate-shared)
        proc.wait()
    (killed_run,) = (folder / "runs").iterdir()
    killed = json.loads((killed_run / "metrics.json").read_text())["training"]
    assert 1 <= len(killed["evaluations"]) < 8 and killed["status"] == "running"

    out = main(["--resume", str(folder)])
    rows = out["rows"]
    assert len(rows) == 2 and {r["status"] for r in rows} == {"finished"}
    assert all(r["timesteps"] == 8192 and r["evaluations"] == 8 for r in rows)
    # The first trial was the training config's own learning rate; the second one TPE's proposal.
    assert load_config(killed_run / "config.yaml")["learning_rate"] == load_config(DEFAULT_CONFIG)["learning_rate"]
    assert sorted(r["learning_rate"] == 5.0e-3 for r in rows) == [False, True]
    resumed = json.loads((killed_run / "metrics.json").read_text())["training"]
    assert resumed["resumes"] == 1 and resumed["num_timesteps"] == 8192
    assert resumed["evaluations"][: len(killed["evaluations"])] == killed["evaluations"]
    assert len((killed_run / "command.txt").read_text().splitlines()) == 2


def _evaluations(folder: Path) -> int:
    for metrics in (folder / "runs").glob("*/metrics.json"):
        try:
            return len(json.loads(metrics.read_text())["training"]["evaluations"])
        except (ValueError, KeyError):
            pass
    return 0
