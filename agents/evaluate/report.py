"""What ``agents.evaluate`` reports: the tables, the ``evaluation`` and ``suites`` sections of ``metrics.json``,
and a plot of a few episodes."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluate.suites import criteria
from agents.files import atomic_write_text, read_json_document
from quadcopter_env.physics.params import MOTOR_ORDER
from quadcopter_env.registration import DEFAULT_TASK, task_criterion
from quadcopter_env.tasks.criteria import (
    Criterion,
    Evaluation,
    Rollout,
    format_columns,
)


def format_table(results: Sequence[Evaluation], criterion: Criterion | None = None) -> str:
    """A plain-text table of evaluations on one criterion, one row each, and what its columns mean: the table of
    ``criterion``, by default of the registered criterion whose ``EVALUATION_TYPE`` the results are."""
    return (criterion or _criterion_of(results)).format_table(results)


def _criterion_of(results: Sequence[Evaluation]) -> Criterion:
    """The registered criterion whose ``judge`` gives the type of every one of ``results`` (else the default
    task's)."""
    kinds = {type(r) for r in results}
    return next(
        (c for c in criteria().values() if kinds == {c.EVALUATION_TYPE}),
        task_criterion(DEFAULT_TASK),
    )


def metrics_document(
    results: Sequence[Evaluation],
    env_kwargs: Mapping[str, Any],
    criterion: Criterion | None = None,
) -> dict[str, Any]:
    """The ``evaluation`` section of ``metrics.json``: criterion (default: the default task's; each names
    itself), env keywords, seeds, one entry per controller."""
    return {
        "criterion": dataclasses.asdict(criterion or task_criterion(DEFAULT_TASK)),
        "env": dict(env_kwargs),
        "results": {r.name: r.to_dict() for r in results},
    }


def write_metrics(path: str | Path, evaluation: Mapping[str, Any], **sections: Any) -> Path:
    """Write ``metrics.json`` atomically: its ``evaluation`` section and any other sections given.

    Sections already in the file and not given (such as ``training``, written by ``agents.train``) are kept.
    """
    path = Path(path)
    document = read_json_document(path)
    document.update(sections)
    document["evaluation"] = dict(evaluation)
    return atomic_write_text(path, json.dumps(document, indent=2) + "\n")


def write_suite_metrics(path: str | Path, suites: Mapping[str, Mapping[str, Any]]) -> Path:
    """Merge suites' evaluations into the ``suites`` section of ``metrics.json``, atomically.

    ``suites`` maps a suite name to its :func:`metrics_document`; it replaces that suite's entry. The other
    suites' entries and every other section (``training``, and ``evaluation``: the final evaluation of
    ``agents.train``) are kept.
    """
    path = Path(path)
    document = read_json_document(path)
    kept = document.get("suites")
    document["suites"] = {**(kept if isinstance(kept, dict) else {}), **{k: dict(v) for k, v in suites.items()}}
    return atomic_write_text(path, json.dumps(document, indent=2) + "\n")


def plot_rollouts(rollouts: Mapping[str, Rollout], path: str | Path, episodes: int = 4) -> Path:
    """A PNG with one column per controller: distance to the target, attitude and motor speeds over time."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the installed extras
        raise ImportError("--plot needs matplotlib: pip install 'quadcopter_env[dev]' (or matplotlib)") from err
    names = list(rollouts)
    fig, axes = plt.subplots(3, len(names), figsize=(4.5 * len(names), 8), sharex=True, squeeze=False)
    for col, name in enumerate(names):
        run = rollouts[name]
        t = run.time_s
        for i in range(min(episodes, run.error_m.shape[1])):
            flown = slice(0, run.steps_flown[i])
            color = f"C{i}"
            axes[0, col].semilogy(t[flown], np.maximum(run.error_m[flown, i], 1e-9), color=color, label=f"ep {i}")
            for j, style in enumerate(("-", "--", ":")):
                axes[1, col].plot(t[flown], np.degrees(run.euler_rad[flown, i, j]), style, color=color, lw=0.9)
            for j, style in enumerate(("-", "--", ":", "-.")):
                axes[2, col].plot(t[flown], run.omega_rad_s[flown, i, j], style, color=color, lw=0.8)
        axes[0, col].set_title(name)
        axes[0, col].axhline(task_criterion(DEFAULT_TASK).max_error_m, color="k", lw=0.6, ls="--")
        axes[2, col].axhline(run.omega_hover, color="k", lw=0.6, ls="--")
        axes[2, col].set_xlabel("time (s)")
    axes[0, 0].set_ylabel("distance to target (m)")
    axes[1, 0].set_ylabel("roll -, pitch --, yaw : (deg)")
    for col, name in enumerate(names):  # each airframe's own motor names, on the first column of each layout
        layout = rollouts[name].layout
        if col == 0 or layout != rollouts[names[col - 1]].layout:
            styles = zip(MOTOR_ORDER[layout], ("-", "--", ":", "-."), strict=True)
            motors = ", ".join(f"{motor.split()[0]} {style}" for motor, style in styles)  # "front", "M1", ...
            axes[2, col].set_ylabel(f"motor speed (rad/s)\n{motors}")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def format_suite_summary(results: Mapping[str, Sequence[Evaluation]]) -> str:
    """Successes of every controller (rows) on every suite (columns), ``*`` where it passes, ``-`` not flown."""
    suites = list(results)
    names = list(dict.fromkeys(r.name for rows in results.values() for r in rows))
    rows = []
    for name in names:
        cells = [name]
        for suite in suites:
            r = next((r for r in results[suite] if r.name == name), None)
            cells.append("-" if r is None else f"{r.successes}/{r.episodes}{'*' if r.passed else ' '}")
        rows.append(cells)
    legend = "successes per suite; * passes (95%); - not flown (skipped)"
    return "\n".join([*format_columns(["controller", *suites], rows), legend])
