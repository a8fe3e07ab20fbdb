"""One training for every reader of the same run (agents.train.reuse): reused only for the very same inputs."""

from __future__ import annotations

import contextlib
import io
import threading

import pytest

import agents.train.reuse as reuse
from agents.train import train_once
from tests.test_training import tiny_config


def _quiet(**kwargs):
    with contextlib.redirect_stdout(io.StringIO()):
        return train_once(**kwargs)


def test_the_same_inputs_reuse_the_run_and_other_inputs_train_it_afresh(tmp_path, monkeypatch):
    config = tiny_config()
    first = _quiet(config=config, output_dir=tmp_path, run_name="r", config_name="ppo_hover")
    assert first.status == "finished" and (first.run_dir / reuse.INPUTS_NAME).is_file()
    model = (first.run_dir / "model.zip").read_bytes()

    trained = []
    real_train = reuse.train
    monkeypatch.setattr(reuse, "train", lambda *a, **k: trained.append(k) or real_train(*a, **k))
    again = _quiet(config=config, output_dir=tmp_path, run_name="r", config_name="ppo_hover")
    assert trained == [] and again.to_dict() == first.to_dict() and again.run_dir == first.run_dir

    other = _quiet(config=tiny_config("seed=1"), output_dir=tmp_path, run_name="r", config_name="ppo_hover")
    assert len(trained) == 1 and other.seed == 1 and (other.run_dir / "model.zip").read_bytes() != model
    stopping = _quiet(config=config, output_dir=tmp_path, run_name="r", config_name="ppo_hover", stop_at_criterion=True)
    assert len(trained) == 2 and stopping.seed == 0


def test_a_run_that_did_not_end_or_has_no_inputs_record_is_trained_again(tmp_path, monkeypatch):
    config = tiny_config()
    first = _quiet(config=config, output_dir=tmp_path, run_name="r", config_name="ppo_hover")
    digest = reuse.training_inputs_digest(config, False)
    assert reuse.reusable_run(first.run_dir, digest) is not None
    assert reuse.reusable_run(first.run_dir, "0" * 64) is None
    metrics = first.run_dir / "metrics.json"
    metrics.write_text(metrics.read_text().replace('"status": "finished"', '"status": "interrupted"'))
    assert reuse.reusable_run(first.run_dir, digest) is None
    (first.run_dir / reuse.INPUTS_NAME).unlink()
    assert reuse.reusable_run(first.run_dir, digest) is None


def test_two_callers_at_once_train_once(tmp_path, monkeypatch):
    config = tiny_config()
    trained = []
    real_train = reuse.train
    monkeypatch.setattr(reuse, "train", lambda *a, **k: trained.append(k) or real_train(*a, **k))
    results = []

    def call():
        results.append(train_once(config, output_dir=tmp_path, run_name="r", config_name="ppo_hover"))

    with contextlib.redirect_stdout(io.StringIO()):
        threads = [threading.Thread(target=call) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert len(trained) == 1 and len(results) == 2
    assert results[0].to_dict() == results[1].to_dict()


@pytest.mark.parametrize("change", ["config", "stop"])
def test_the_inputs_digest_changes_with_the_config_and_the_stop_rule(change):
    config = tiny_config()
    base = reuse.training_inputs_digest(config, False)
    other = reuse.training_inputs_digest(tiny_config("seed=3"), False) if change == "config" else None
    other = other or reuse.training_inputs_digest(config, True)
    assert other != base and reuse.training_inputs_digest(tiny_config(), False) == base
