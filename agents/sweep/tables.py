"""The tables of ``agents.sweep``: a sweep's trials best first (``trials.csv/json``, ``best.yaml``) and a study's
seeds with their distribution (``study.csv/json``)."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.config import load_config
from agents.evaluate.suites import criterion_for
from agents.files import atomic_write_text, read_json_document
from agents.sweep.plan import Plan, trial_seeds
from agents.sweep.trial import UNMET_S, objective_note

#: A sweep table's per-seed columns (with ``seeds_per_trial`` above 1).
SEED_COLUMNS = ("seeds", "seed_criterion_seconds", "seed_criterion_timesteps", "seed_best_successes", "seed_status")


def trial_status(trial: Mapping[str, Any], seeds_per_trial: int = 1) -> str:
    """How a trial ended: criterion_met, finished (its budget), early_stopped (by the scheduler), error, ..."""
    if trial["error"]:
        return "error"
    metrics = trial["metrics"]
    status = metrics.get("status", "not_started")
    complete = len(metrics.get("seeds", [None])) >= seeds_per_trial
    if complete and metrics.get("criterion_met"):
        return "criterion_met"
    if status == "running" or not complete:
        return "early_stopped"
    return "finished" if status == "stopped_at_criterion" else status  # k seeds, too few of them met


def _rank_key(row: Mapping[str, Any]) -> float:
    """Rows best first; a trial stopped before its last seed ranks after every trial that met the criterion."""
    score = row["objective"]
    if score is None:
        return math.inf
    return score + UNMET_S if row["status"] == "early_stopped" and score < UNMET_S else score


def sweep_rows(plan: Plan, trials: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per trial, best first."""
    k = int(plan.sweep.get("seeds_per_trial", 1))
    rows = []
    for trial in trials:
        m = trial["metrics"]
        status = trial_status(trial, k)
        per_seed = {key: m.get(key) for key in SEED_COLUMNS} if k > 1 else {}
        if per_seed and status == "early_stopped":  # Tune ended the seed at hand inside a report made "running"
            per_seed["seed_status"] = ["early_stopped" if s == "running" else s for s in per_seed["seed_status"]]
        run_dir = Path(plan.folder) / "runs" / trial["trial"]
        rows.append(
            {
                "trial": trial["trial"],
                "status": status,
                "objective": _round(m.get("objective"), 3),
                "criterion_seconds": _round(m.get("criterion_seconds"), 2),
                "criterion_timesteps": m.get("criterion_timesteps"),
                "best_successes": m.get("best_successes"),
                "evaluations": m.get("evaluations"),
                "timesteps": m.get("total_timesteps", m.get("timesteps")),
                "train_seconds": _round(m.get("total_train_seconds", m.get("train_seconds")), 2),
                **per_seed,
                **{key: trial["values"].get(key) for key in plan.search},
                "run_dir": str(run_dir if k == 1 else f"{run_dir}_seed{trial_seeds(plan.base, k)[0]}"),
                "error": trial["error"],
            }
        )
    rows.sort(key=_rank_key)
    return [{"rank": rank, **row} for rank, row in enumerate(rows, 1)]


def study_rows(plan: Plan, trials: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per seed, in seed order."""
    rows = []
    for trial in trials:
        m = trial["metrics"]
        rows.append(
            {
                "seed": trial["values"].get("seed"),
                "status": "error" if trial["error"] else m.get("status", "not_started"),
                "criterion_seconds": _round(m.get("criterion_seconds"), 2),
                "criterion_timesteps": m.get("criterion_timesteps"),
                "timesteps": m.get("timesteps"),
                "train_seconds": _round(m.get("train_seconds"), 2),
                "final_successes": m.get("final_successes"),
                "final_passed": m.get("final_passed"),
                "final_ss_error_mean_m": m.get("final_ss_error_mean_m"),
                "run_dir": str(Path(plan.folder) / "runs" / f"seed{trial['values'].get('seed')}"),
                "error": trial["error"],
            }
        )
    return sorted(rows, key=lambda r: r["seed"])


def distribution(values: Sequence[float | None]) -> dict[str, Any]:
    """Median, quartiles and extremes of the values that exist (``n``: how many do)."""
    present = [v for v in values if v is not None]
    if not present:
        return {"n": 0, "median": None, "q1": None, "q3": None, "min": None, "max": None}
    q1, median, q3 = (float(x) for x in np.percentile(present, [25, 50, 75]))
    return {
        "n": len(present),
        "median": median,
        "q1": q1,
        "q3": q3,
        "min": float(min(present)),
        "max": float(max(present)),
    }


def study_summary(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    required = criterion_for({}).required_successes(100)
    return {
        "seeds": len(rows),
        "criterion_met": sum(r["criterion_seconds"] is not None for r in rows),
        "final_passed": sum(bool(r["final_passed"]) for r in rows),
        "criterion_seconds": distribution([r["criterion_seconds"] for r in rows]),
        "criterion_timesteps": distribution([r["criterion_timesteps"] for r in rows]),
        "train_seconds": distribution([r["train_seconds"] for r in rows]),
        "final_successes": distribution([r["final_successes"] for r in rows]),
        "final_ss_error_mean_m": distribution([r["final_ss_error_mean_m"] for r in rows]),
        "required_successes": required,
    }


def text_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    cells = [[_cell(row.get(c)) for c in columns] for row in rows]
    widths = [max(len(c), *(len(r[i]) for r in cells)) if cells else len(c) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(lines)


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        return "/".join(_cell(_round(v, 1) if isinstance(v, float) else v) for v in value)
    if isinstance(value, float):
        return f"{value:,.1f}" if abs(value) >= 1000 else f"{value:.4g}"
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10_000:
        return f"{value:,}"
    return str(value)


def _round(value: float | None, digits: int) -> float | None:
    return None if value is None else round(float(value), digits)


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    columns = list(dict.fromkeys(k for row in rows for k in row))
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        writer.writerows(rows)


def write_best_config(plan: Plan, row: Mapping[str, Any]) -> Path:
    """The best trial's resolved config as ``best.yaml``, which ``agents.train --config`` takes as it is."""
    config = load_config(Path(row["run_dir"]) / "config.yaml")
    met = row["criterion_seconds"] is not None
    result = (
        f"the hover criterion first met after {row['criterion_timesteps']:,} env steps, {row['criterion_seconds']} s"
        if met
        else f"no trial met the hover criterion; best evaluation {row['best_successes']} hovering"
    )
    if "seeds" in row:  # several seeds per trial: the figures are their median
        seconds = "/".join(_cell(_round(v, 2)) for v in row["seed_criterion_seconds"])
        result += f" (median of seeds {', '.join(map(str, row['seeds']))}: {seconds} s)"
    values = ", ".join(f"{k}={row[k]!r}" for k in plan.search)
    header = (
        f"# Best trial of the sweep in {plan.folder} ({row['trial']}): {result}.\n"
        f"# Its values: {values}\n# Train it with: python -m agents.train --config <this file>\n"
    )
    path = Path(plan.folder) / "best.yaml"
    atomic_write_text(path, header + yaml.safe_dump(config, sort_keys=False))
    return path


def mark_early_stopped(plan: Plan, rows: Sequence[Mapping[str, Any]]) -> None:
    """Mark the runs the scheduler ended as ``"early_stopped"`` in their ``metrics.json``.

    Tune ends such a trial inside its report, so its run never writes how it ended and would stay
    ``"running"``; the driver records it for the run folders it can see (on a cluster, those of this machine).
    """
    runs = Path(plan.folder) / "runs"
    for row in rows:
        if row["status"] != "early_stopped":
            continue
        for run_dir in [runs / row["trial"], *runs.glob(f"{row['trial']}_seed*")]:
            path = run_dir / "metrics.json"
            if not path.is_file():
                continue
            document = read_json_document(path)
            if document.get("training", {}).get("status") == "running":
                document["training"]["status"] = "early_stopped"
                atomic_write_text(path, json.dumps(document, indent=2) + "\n")


def report_sweep(plan: Plan, trials: Sequence[Mapping[str, Any]], extra: Mapping[str, Any]) -> list[dict[str, Any]]:
    folder = Path(plan.folder)
    rows = sweep_rows(plan, trials)
    mark_early_stopped(plan, rows)
    columns = [
        "rank",
        "trial",
        "status",
        "objective",
        "criterion_seconds",
        "criterion_timesteps",
        "best_successes",
        "timesteps",
        "train_seconds",
        *(SEED_COLUMNS if plan.sweep.get("seeds_per_trial", 1) > 1 else ()),
        *plan.search,
    ]
    print(text_table(rows, columns))
    print(objective_note())
    write_csv(folder / "trials.csv", rows)
    atomic_write_text(folder / "trials.json", json.dumps({**extra, "trials": rows}, indent=2) + "\n")
    print(f"wrote {folder / 'trials.csv'} and {folder / 'trials.json'}")
    if rows and rows[0]["objective"] is not None:
        print(f"best trial {rows[0]['trial']}: wrote {write_best_config(plan, rows[0])}")
    return rows


def report_study(plan: Plan, trials: Sequence[Mapping[str, Any]], extra: Mapping[str, Any]) -> dict[str, Any]:
    folder = Path(plan.folder)
    rows = study_rows(plan, trials)
    summary = study_summary(rows)
    columns = [
        "seed",
        "status",
        "criterion_seconds",
        "criterion_timesteps",
        "timesteps",
        "train_seconds",
        "final_successes",
        "final_passed",
        "final_ss_error_mean_m",
    ]
    print(text_table(rows, columns))
    stats = [
        {"figure": key, **summary[key]}
        for key in ("criterion_seconds", "criterion_timesteps", "final_successes", "final_ss_error_mean_m")
    ]
    print(text_table(stats, ["figure", "n", "median", "q1", "q3", "min", "max"]))
    print(
        f"criterion met by {summary['criterion_met']} of {summary['seeds']} seeds; "
        f"{summary['final_passed']} of {summary['seeds']} pass on fresh seeds"
    )
    write_csv(folder / "study.csv", rows)
    document = {**extra, "summary": summary, "seeds": rows}
    atomic_write_text(folder / "study.json", json.dumps(document, indent=2) + "\n")
    print(f"wrote {folder / 'study.csv'} and {folder / 'study.json'}")
    return document
