"""One training for every reader of the same run: :func:`train_once` trains a run folder, or hands back the run
it already holds when that run came from the very same inputs.

A notebook and a test that fly the same recipe (the same config, seed and stop rule) then share one training,
even when they run in two processes at once: the second waits on a lock file beside the folder and reads the
first one's run. The inputs are the config, the stop rule, the sources of ``quadcopter_env`` and ``agents``, and
the versions of the libraries that train, hashed into ``inputs.sha256`` in the folder when the run ends; a run
whose inputs differ in any of them, or which did not end (``interrupted``), is trained afresh.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from filelock import FileLock

from agents.files import atomic_write_text, read_json_document
from agents.train.run import train
from agents.train.run_folder import TrainingSummary
from quadcopter_env._kernel_cache import sources_digest

INPUTS_NAME = "inputs.sha256"
#: How a run may have ended to be reused: trained whole, or stopped where its criterion was met.
REUSABLE_STATUSES = ("finished", "stopped_at_criterion")
#: The distributions whose versions change what a training computes.
TRAINING_LIBRARIES = ("numpy", "numba", "gymnasium", "torch", "stable-baselines3")
_ROOT = Path(__file__).resolve().parents[2]


def training_inputs_digest(config: Mapping[str, Any], stop_at_criterion: bool) -> str:
    """SHA-256 of what a training's result depends on: the config, the stop rule, the sources of ``quadcopter_env``
    and ``agents`` (:func:`quadcopter_env._kernel_cache.sources_digest`) and :data:`TRAINING_LIBRARIES`' versions."""
    digest = hashlib.sha256()
    digest.update(json.dumps({"config": config, "stop": stop_at_criterion}, sort_keys=True, default=repr).encode())
    for package in ("quadcopter_env", "agents"):
        digest.update(sources_digest(_ROOT / package).encode())
    for name in TRAINING_LIBRARIES:
        digest.update(f"{name}=={importlib.metadata.version(name)}".encode())
    return digest.hexdigest()


def reusable_run(run_dir: Path, digest: str) -> TrainingSummary | None:
    """The summary of the run in ``run_dir`` if it ended and came from the inputs ``digest``; else None."""
    try:
        if (run_dir / INPUTS_NAME).read_text() != digest:
            return None
        training = read_json_document(run_dir / "metrics.json")["training"]
    except (OSError, ValueError, KeyError):
        return None
    summary = TrainingSummary.from_dict(training, run_dir)
    return summary if summary.status in REUSABLE_STATUSES else None


def train_once(
    config: Mapping[str, Any],
    *,
    output_dir: str | Path,
    run_name: str,
    config_name: str,
    stop_at_criterion: bool = False,
) -> TrainingSummary:
    """:func:`agents.train.train` into ``output_dir/run_name``, unless that folder holds a run of the same inputs
    (:func:`training_inputs_digest`), which is returned as it is. A folder of other inputs is replaced."""
    run_dir = Path(output_dir) / run_name
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    digest = training_inputs_digest(config, stop_at_criterion)
    with FileLock(str(run_dir.parent / f".{run_name}.lock")):
        summary = reusable_run(run_dir, digest)
        if summary is not None:
            return summary
        shutil.rmtree(run_dir, ignore_errors=True)
        summary = train(
            config,
            output_dir=output_dir,
            run_name=run_name,
            config_name=config_name,
            stop_at_criterion=stop_at_criterion,
        )
        if summary.status in REUSABLE_STATUSES:
            atomic_write_text(run_dir / INPUTS_NAME, digest)
        return summary
