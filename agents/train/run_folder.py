"""The run folder of ``agents.train``: its summary (the ``training`` section of ``metrics.json``), its files, each
written atomically, and the checks a new or resumed run's folder passes before any work starts."""

from __future__ import annotations

import csv
import dataclasses
import json
import pickle
import shlex
import time
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.logger import CSVOutputFormat, Logger, make_output_format
from stable_baselines3.common.vec_env import VecNormalize

from agents.config import load_config
from agents.files import atomic_write, atomic_write_text, check_parent_folder, read_json_document


@dataclasses.dataclass
class TrainingSummary:
    """How a run went: the ``training`` section of its ``metrics.json``."""

    run_dir: Path
    seed: int
    n_timesteps: int  #: the budget
    num_timesteps: int = 0  #: env steps trained
    train_seconds: float = 0.0  #: training clock (evaluations and checkpoints excluded)
    rollout_seconds: float = 0.0  #: the part of the clock spent collecting rollouts (the rest: PPO updates)
    status: str = "running"  #: running, finished, stopped_at_criterion, interrupted (early_stopped: by a sweep)
    criterion_timesteps: int | None = None  #: env steps when a periodic evaluation first met the criterion
    criterion_seconds: float | None = None  #: training clock then
    stop_timesteps: int | None = None  #: with stop_at_criterion: env steps when training stopped
    stop_seconds: float | None = None  #: training clock then
    resumes: int = 0
    stop_signal: str | None = None  #: the signal (SIGINT, SIGTERM) that stopped the last session, if any
    evaluations: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    @property
    def criterion_met(self) -> bool:
        return self.criterion_timesteps is not None

    @property
    def steps_per_second(self) -> float:
        return self.num_timesteps / self.train_seconds if self.train_seconds > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        """The ``training`` section of ``metrics.json``. The folder's path is left out: the section describes the
        folder it is in, wherever that folder is moved or copied."""
        out = dataclasses.asdict(self)
        del out["run_dir"]
        out["criterion_met"] = self.criterion_met
        out["steps_per_second"] = round(self.steps_per_second, 1)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], run_dir: str | Path | None = None) -> TrainingSummary:
        """The summary of the run in ``run_dir`` from its ``training`` section.

        A path stored by older versions is used only when ``run_dir`` is not given.
        """
        fields = {f.name for f in dataclasses.fields(cls)} - {"run_dir"}
        folder = Path(run_dir if run_dir is not None else data.get("run_dir", "."))
        return cls(run_dir=folder, **{k: v for k, v in data.items() if k in fields})

    @property
    def finished_budget(self) -> bool:
        """Whether the run has trained its whole budget."""
        return self.num_timesteps >= self.n_timesteps


class RunFolder:
    """The files of one run (see the module docstring), each written atomically."""

    def __init__(self, path: Path) -> None:
        self.path = path

    @property
    def metrics(self) -> Path:
        return self.path / "metrics.json"

    def save_policy(self, model: Any, venv: Any) -> None:
        atomic_write(self.path / "model.zip", model.save)
        atomic_write(self.path / "vecnormalize.pkl", venv.save)

    def write_config(self, config: Mapping[str, Any]) -> None:
        atomic_write_text(self.path / "config.yaml", yaml.safe_dump(dict(config), sort_keys=False))

    def add_command(self, argv: Sequence[str]) -> None:
        path = self.path / "command.txt"
        previous = path.read_text() if path.is_file() else ""
        atomic_write_text(path, previous + shlex.join(["python", "-m", "agents.train", *argv]) + "\n")

    def write_training(self, summary: TrainingSummary) -> None:
        document = read_json_document(self.metrics)
        document["training"] = summary.to_dict()
        atomic_write_text(self.metrics, _dump_json(document))

    def logger(self, tensorboard: bool) -> Logger:
        """SB3's logger for this folder: ``progress.csv`` continued (not truncated) on resume, and TensorBoard."""
        formats = [ContinuedCSV(self.path / "progress.csv")]
        if tensorboard:
            formats.append(make_output_format("tensorboard", str(self.path)))
        return Logger(str(self.path), formats)


def _dump_json(document: Mapping[str, Any]) -> str:
    return json.dumps(document, indent=2) + "\n"


class ContinuedCSV(CSVOutputFormat):
    """SB3's CSV log, continuing an existing ``progress.csv``: its rows are kept, and ``time/iterations`` counts
    on from its last row (SB3 restarts the count at every ``learn``)."""

    def __init__(self, path: Path) -> None:
        keys, last = _csv_header_and_last_row(path)
        self.file = path.open("r+" if keys else "w+")
        self.file.seek(0, 2)
        self.keys = keys
        self.separator, self.quotechar = ",", '"'
        iterations = last.get("time/iterations") or "0"
        self.iterations_before = int(float(iterations))

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
        if "time/iterations" in key_values:
            key_values = {**key_values, "time/iterations": key_values["time/iterations"] + self.iterations_before}
        super().write(key_values, key_excluded, step)


def _csv_header_and_last_row(path: Path) -> tuple[list[str], dict[str, str]]:
    if not path.is_file() or path.stat().st_size == 0:
        return [], {}
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        last: dict[str, str] = {}
        for row in reader:
            last = row
        return list(reader.fieldnames or []), last


def plan_run_dir(output_dir: str | Path, name: str | None, config_name: str, seed: int) -> Path:
    """The folder a new run will use (nothing is created); ``FileExistsError`` if ``name`` is taken."""
    output_dir = check_parent_folder(output_dir, "--output-dir")
    base = name or f"{config_name}-seed{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    path, k = output_dir / base, 2
    while path.exists():
        if name:
            raise FileExistsError(f"run folder {path} exists: pick another --run-name, or continue it: --resume {path}")
        path, k = output_dir / f"{base}-{k}", k + 1
    return path


def check_resume(run_dir: str | Path, config: Mapping[str, Any]) -> TrainingSummary:
    """The summary of the run to continue in ``run_dir`` with ``config``; ``ValueError`` if it cannot continue.

    A run continues with its own ``config.yaml``, only the budget ``n_timesteps`` may change; a run that has
    trained its budget continues only with a larger one.
    """
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise FileNotFoundError(f"--resume {run_dir}: not a run folder of agents.train (it has no config.yaml)")
    data = read_json_document(run_dir / "metrics.json").get("training")
    if not (run_dir / "model.zip").is_file() or data is None:
        raise FileNotFoundError(f"--resume {run_dir}: it has no model.zip and metrics.json training section to resume")
    saved = load_config(run_dir / "config.yaml")
    changed = sorted(k for k in set(saved) | set(config) if k != "n_timesteps" and saved.get(k) != config.get(k))
    if changed:
        raise ValueError(
            f"--resume {run_dir} continues the run as its config.yaml says; the given options change "
            f"{', '.join(changed)}: only n_timesteps (the budget) may change, or start a new run"
        )
    summary = TrainingSummary.from_dict(data, run_dir)
    trained, budget = summary.num_timesteps, config["n_timesteps"]
    if trained >= budget:
        reason = (
            f"the run has trained {trained:,} env steps of its budget of {budget:,} ({summary.status})"
            if budget == summary.n_timesteps
            else f"the budget n_timesteps={budget} is not above the {trained:,} env steps the run has trained"
        )
        larger = summary.n_timesteps if summary.n_timesteps > trained else 2 * trained
        raise ValueError(
            f"--resume {run_dir}: {reason}; to train on, raise the budget, e.g. --set n_timesteps={larger}"
        )
    check_run_files(run_dir)
    return summary


def check_run_files(run_dir: Path) -> None:
    """``ValueError`` naming ``model.zip`` or ``vecnormalize.pkl`` of ``run_dir`` if it cannot be read back."""
    for path, what, problem in (
        (run_dir / "model.zip", "a readable SB3 model", _model_problem),
        (run_dir / "vecnormalize.pkl", "readable VecNormalize statistics", _statistics_problem),
    ):
        found = problem(path) if path.is_file() else None
        if found:
            raise ValueError(
                f"--resume {run_dir}: {path} is not {what} ({found}): restore it from a copy of the run, "
                "or start a new run"
            )


def _model_problem(path: Path) -> str | None:
    """What makes ``path`` no SB3 archive: the checksums catch a torn or damaged file, the entries a foreign one."""
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
            missing = sorted({"data", "policy.pth"} - set(archive.namelist()))
    except Exception as err:  # a torn or foreign file fails in zipfile in several ways
        return f"{type(err).__name__}: {err}"
    if damaged:
        return f"its entry {damaged} is damaged"
    return f"it has no {' or '.join(missing)}" if missing else None


def _statistics_problem(path: Path) -> str | None:
    try:
        with path.open("rb") as f:
            statistics = pickle.load(f)
    except Exception as err:  # unpickling a damaged file can raise almost anything
        return f"{type(err).__name__}: {err}"
    return None if isinstance(statistics, VecNormalize) else f"it holds a {type(statistics).__name__}"
