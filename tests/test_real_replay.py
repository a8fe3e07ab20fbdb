"""``python -m quadcopter_env.real.replay`` on a synthetic clone (:mod:`quadcopter_env.real.synthetic`), read back
without a viewer; the same on the real clone only when ``QUADCOPTER_REAL_DATA`` names one."""

from __future__ import annotations

import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from quadcopter_env.real import replay as real_replay
from quadcopter_env.real.synthetic import FIT_NAMES, HELD_OUT_NAMES, write_synthetic_data

REAL_DATA = os.environ.get("QUADCOPTER_REAL_DATA")
ENTITIES = {
    "/world/real",
    "/world/twin",
    "/world/real/body",
    "/world/twin/body",
    "/world/mocap",
    "/world/trails/real",
    "/world/trails/twin",
    "/plots/position_error_m",
    "/plots/attitude_error_deg",
    "/plots/specific_force_m_s2/measured",
    "/plots/specific_force_m_s2/predicted",
    "/events/restarts",
}


@pytest.fixture(scope="module")
def clone(tmp_path_factory) -> Path:
    return write_synthetic_data(tmp_path_factory.mktemp("clone"), seconds=3.0, names=FIT_NAMES + HELD_OUT_NAMES)


def temporal_rows(path: Path) -> dict[str, int]:
    """``entity -> number of temporal rows`` of a recording."""
    rows: dict[str, int] = defaultdict(int)
    for chunk in rr.chunk.RrdReader(path).stream().collect().stream():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.to_record_batch().num_rows
    return dict(rows)


def test_cli_writes_a_complete_recording(clone, tmp_path, capsys):
    out = tmp_path / "syn.rrd"
    args = ["--data", str(clone), "--flight", "jana10", "--seconds", "2", "--restart-every", "0.5", "--out", str(out)]
    assert real_replay.main(args) == 0
    assert out.is_file() and not out.with_name(out.name + ".partial").exists()
    assert capsys.readouterr().out.startswith(f"wrote {out}")
    rows = temporal_rows(out)
    assert ENTITIES - {e for e in ENTITIES if e.endswith("/body")} <= set(rows), set(rows)
    n = rows["/world/real"]
    assert n == rows["/world/twin"] == rows["/plots/position_error_m"] == round(2.0 / 0.002) + 1
    assert rows["/events/restarts"] == 4  # at 0, 0.5, 1.0, 1.5 s
    static = {c.entity_path for c in rr.chunk.RrdReader(out).stream().collect().stream() if c.is_static}
    assert {"/world/real/body", "/world/twin/body", "/world/ground"} <= static
    verify = [sys.executable, "-m", "rerun", "rrd", "verify", str(out)]
    assert subprocess.run(verify, capture_output=True, timeout=120).returncode == 0


def test_twin_restarts_on_the_log_and_the_truth_like_model_drifts_least(clone):
    from quadcopter_env.real.flight import load_flight
    from quadcopter_env.real.identify import identify
    from quadcopter_env.real.validate import default_models

    ident, _ = identify(clone)
    models = {m.name: m for m in default_models(ident)}
    f = load_flight(clone / "brushed_flights" / "data" / "jana10")
    twins = {name: real_replay.fly_twin(models[name], f, 0.5, 2.0, 0.25) for name in ("cf21", "cf2x")}
    for twin in twins.values():
        starts = np.flatnonzero(twin.restart)
        assert starts.size == 8
        np.testing.assert_allclose(twin.pos_W_m[starts], f.pos_W_m[twin.index[starts]])
        assert np.all(twin.att_err_rad[starts] < 1e-6)
    # cf21 is identified from the same known constants the flight was simulated with; cf2x is another airframe.
    assert twins["cf21"].pos_err_m.max() < 0.01 < twins["cf2x"].pos_err_m.max()
    sf_err = {k: np.sqrt(np.mean((t.sf_pred_B_m_s2 - f.acc_B_m_s2[t.index]) ** 2)) for k, t in twins.items()}
    assert sf_err["cf21"] < 0.2 < sf_err["cf2x"]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"--data": "missing-folder"}, "--data missing-folder: no such folder"),
        ({"--flight": "jana99"}, "--flight jana99: not in brushed_flights/data (it has: jana00 jana01 jana02 jana10)"),
        ({"--model": "cf3"}, "--model cf3: unknown"),
        ({"--seconds": "0"}, "--seconds 0: must be a positive number"),
        ({"--restart-every": "nan"}, "--restart-every nan: must be a positive number"),
        ({"--out": "x.txt"}, "--out x.txt: must end in .rrd"),
    ],
)
def test_bad_input_is_one_line(clone, tmp_path, capsys, change, message):
    args = {"--data": str(clone), "--flight": "jana10", "--out": str(tmp_path / "x.rrd")} | change
    assert real_replay.main([x for kv in args.items() for x in kv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(not REAL_DATA, reason="set QUADCOPTER_REAL_DATA=<clone of crazyflie-data-collection> to run")
def test_real_flight_beside_its_cf21_twin(tmp_path):
    from quadcopter_env.real.identify import identify
    from quadcopter_env.real.validate import default_models

    ident, motor = identify(REAL_DATA)
    path, twin = real_replay.replay(REAL_DATA, "jana10", "cf21", 2.0, 4.0, 0.5, tmp_path / "j.rrd", (ident, motor))
    rows = temporal_rows(path)
    assert ENTITIES - {e for e in ENTITIES if e.endswith("/body")} <= set(rows)
    assert rows["/world/mocap"] > 0
    # The validation's finding on every held-out flight, here over the replayed stretch: cf21 drifts less.
    cf2x = next(m for m in default_models(ident) if m.name == "cf2x")
    other = real_replay.fly_twin(cf2x, twin.flight, 2.0, 4.0, 0.5)
    assert twin.pos_err_m.mean() < other.pos_err_m.mean()
