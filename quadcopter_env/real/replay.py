"""A real flight beside its simulated twin, as one Rerun recording (``.rrd``), written headless.

    python -m quadcopter_env.real.replay --data <clone> --flight jana10 --model cf21 --seconds 10 --out real_jana10.rrd
    python -m rerun real_jana10.rrd

The twin is ``--model`` (``cf21``: identified from the clone with drag, trims and delay; ``cf21-yaml``: only
its ``QuadParams``; ``cf2x``: the project's preset; ``cf2x_L250``: learnsyslab/drone-models) flown open loop
(RK4, :func:`~quadcopter_env.real.rigid.rollout_path`) by the logged rotor speeds, restarted from the logged
state every ``--restart-every`` seconds so that it stays comparable. Rotor readings of a failed sensor are the
identified motor model's speed from PWM, as in the validation. Frames: W the mocap world (z up), B the body.

Layout, on the timeline ``flight_time`` (s since the flight's first record):

| entity | rows | content |
|---|---|---|
| ``/world`` | static | view coordinates: right-handed, z up (frame W) |
| ``/world/ground`` | static | grid under the flown stretch |
| ``/world/real``, ``/world/twin`` | n | ``Transform3D``: position (m, W) and attitude (body to world) |
| ``/world/real/body``, ``/world/twin/body`` | static | the X arms (front arms red; the twin's blue) |
| ``/world/mocap`` | per mocap record | the mocap position (``estPose``), where the log has it |
| ``/world/trails/real``, ``.../twin`` | n - 1 | segment from the previous position (the twin's: none into a restart) |
| ``/plots/position_error_m`` | n | ``|p_twin - p_real|`` (m) |
| ``/plots/attitude_error_deg`` | n | angle of the rotation between the twin's and the logged attitude (deg) |
| ``/plots/specific_force_m_s2/measured``, ``.../predicted`` | n | accelerometer; one-step prediction (m/s^2, B) |
| ``/events/restarts`` | per restart | text log: the twin restarted from the logged state |

The file is written to ``NAME.rrd.partial`` and renamed to ``NAME.rrd`` once complete. Rerun is imported
lazily (``pip install 'quadcopter_env[replay]'``). Bad input is reported in one line, exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from pathlib import Path

import numpy as np

from quadcopter_env.real.flight import FLIGHTS_DIR, Flight, load_flight
from quadcopter_env.real.identify import identify, impute_rotors
from quadcopter_env.real.rigid import RigidModel, attitude_error_rad, rollout_path
from quadcopter_env.real.thrust_stand import ThrustStandError
from quadcopter_env.real.usd_log import UsdLogError, read_usd_log
from quadcopter_env.real.validate import default_models, model_inputs
from quadcopter_env.viz.render import ARM_RGB, FRONT_ARM_RGB, rotor_positions_C
from quadcopter_env.viz.rerun_writer import import_rerun, quat_to_rerun

TIMELINE = "flight_time"
MODELS = ("cf21", "cf21-yaml", "cf2x", "cf2x_L250")
ARM_LENGTH_M = 0.046  # drawing only: the Crazyflie's centre-to-rotor distance
TWIN_ARM_RGB, TWIN_FRONT_RGB = (40, 90, 230), (120, 170, 255)
TRAIL_SECONDS = 3.0
PANELS = (
    ("position_error_m", "Position error |p_twin - p| (m, W)"),
    ("attitude_error_deg", "Attitude error (deg)"),
    ("specific_force_m_s2", "Specific force, measured and predicted (m/s^2, B)"),
)


class ReplayError(ValueError):
    """Input the command cannot replay; the message is one line."""


@dataclasses.dataclass(frozen=True)
class Twin:
    """A flight's stretch and its twin, sample by sample.

    | field | shape | unit, frame |
    |---|---|---|
    | ``flight`` | | the logged :class:`~quadcopter_env.real.flight.Flight` (whole) |
    | ``index`` | (n,) | the stretch's sample indices into ``flight`` |
    | ``time_s`` | (n,) | s since the flight's first record |
    | ``pos_W_m``, ``quat_WB`` | (n, 3), (n, 4) | the twin's position (m, W) and attitude ``(w, x, y, z)`` |
    | ``restart`` | (n,) | bool: the twin restarts from the logged state at this sample |
    | ``sf_pred_B_m_s2`` | (n, 3) | the model's one-step specific force (m/s^2, B) |
    | ``pos_err_m``, ``att_err_rad`` | (n,) | twin against log |
    """

    flight: Flight
    index: np.ndarray
    time_s: np.ndarray
    pos_W_m: np.ndarray
    quat_WB: np.ndarray
    restart: np.ndarray
    sf_pred_B_m_s2: np.ndarray
    pos_err_m: np.ndarray
    att_err_rad: np.ndarray


def fly_twin(model: RigidModel, f: Flight, start_s: float, seconds: float, restart_every_s: float) -> Twin:
    """Fly ``model`` beside ``f`` over ``[start_s, start_s + seconds]`` (s since its first record), restarting it
    from the logged state every ``restart_every_s``; ``ReplayError`` if the stretch holds fewer than 2 samples."""
    t = f.time_s - f.time_s[0]
    index = np.flatnonzero((t >= start_s) & (t <= start_s + seconds))
    if index.size < 2:
        raise ReplayError(f"{f.name}: no records in {start_s:g}-{start_s + seconds:g} s (the log is {t[-1]:.1f} s)")
    rotors, rotors_yaw, rotor_acc = model_inputs(model, f)
    h = max(1, round(restart_every_s / f.dt_s))
    pos = np.empty((index.size, 3))
    quat = np.empty((index.size, 4))
    restart = np.zeros(index.size, dtype=bool)
    for a in range(0, index.size - 1, h):  # no restart at the last sample: it would fly nothing
        seg = index[a : a + h + 1]  # the segment's start and the samples it flies to
        s0 = seg[0]
        steps = seg[:-1]
        dt = (f.time_s[seg[1:]] - f.time_s[steps])[:, None]
        p, q = rollout_path(
            model,
            f.pos_W_m[s0][None],
            f.vel_W_m_s[s0][None],
            f.quat_WB[s0][None],
            f.gyro_B_rad_s[s0][None],
            rotors[steps][:, None],
            dt,
            rotor_acc[steps][:, None],
            rotors_yaw[steps][:, None],
        )
        # Row j of the path is sample seg[j]; the next segment's restart overwrites the last row.
        pos[a : a + seg.size], quat[a : a + seg.size] = p[:, 0], q[:, 0]
        restart[a] = True
    sf = model.specific_force_B_m_s2(rotors[index], f.vel_B_m_s[index])
    return Twin(
        flight=f,
        index=index,
        time_s=t[index],
        pos_W_m=pos,
        quat_WB=quat,
        restart=restart,
        sf_pred_B_m_s2=sf,
        pos_err_m=np.linalg.norm(pos - f.pos_W_m[index], axis=1),
        att_err_rad=attitude_error_rad(quat, f.quat_WB[index]),
    )


def blueprint() -> object:
    """The 3D scene (left) beside the error and specific-force panels and the restart log (right)."""
    import_rerun()
    import rerun.blueprint as rrb

    trail = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-TRAIL_SECONDS),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    scene = rrb.Spatial3DView(
        origin="/world",
        name="Real flight and twin (frame W, z up)",
        overrides={"/world/trails/real": trail, "/world/trails/twin": trail, "/world/mocap": trail},
    )
    panels = [rrb.TimeSeriesView(origin=f"/plots/{group}", name=title) for group, title in PANELS]
    panels.append(rrb.TextLogView(origin="/events", name="Restarts"))
    return rrb.Blueprint(rrb.Horizontal(scene, rrb.Vertical(*panels), column_shares=[3, 2]), collapse_panels=True)


def write_twin_recording(path: str | Path, twin: Twin, model_name: str, mocap: dict | None = None) -> Path:
    """Write ``twin`` (and the mocap positions ``{"time_s", "pos_W_m"}``, if given) to ``path``; returns it."""
    rr = import_rerun()
    path = Path(path)
    if path.suffix != ".rrd":
        raise ReplayError(f"--out must end in .rrd, got {str(path)!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    f, i = twin.flight, twin.index
    rec = rr.RecordingStream("quadcopter_env")
    rec.save(partial, default_blueprint=blueprint())
    rec.send_recording_name(f"{f.name} beside its {model_name} twin")

    def static(entity: str, archetype: object) -> None:
        rec.log(entity, archetype, static=True, strict=True)

    def send(entity: str, times_s: np.ndarray, columns: object) -> None:
        index = [rr.TimeColumn(TIMELINE, duration=np.round(times_s * 1e9).astype("timedelta64[ns]"))]
        rec.send_columns(entity, indexes=index, columns=columns, strict=True)

    static("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    lo, hi = f.pos_W_m[i].min(axis=0) - 0.3, f.pos_W_m[i].max(axis=0) + 0.3
    ks = np.linspace(0.0, 1.0, 9)
    ground = [[[lo[0] + k * (hi[0] - lo[0]), lo[1], 0.0], [lo[0] + k * (hi[0] - lo[0]), hi[1], 0.0]] for k in ks]
    ground += [[[lo[0], lo[1] + k * (hi[1] - lo[1]), 0.0], [hi[0], lo[1] + k * (hi[1] - lo[1]), 0.0]] for k in ks]
    static("world/ground", rr.LineStrips3D(ground, colors=[150, 160, 170], radii=0.002))
    tips = rotor_positions_C(ARM_LENGTH_M, "x")
    arms = [[[0.0, 0.0, 0.0], tip] for tip in tips]
    front = (0, 3)  # M1 front-right, M4 front-left
    for name, arm, nose in (("real", ARM_RGB, FRONT_ARM_RGB), ("twin", TWIN_ARM_RGB, TWIN_FRONT_RGB)):
        colors = [nose if j in front else arm for j in range(4)]
        static(f"world/{name}/body", rr.LineStrips3D(arms, colors=colors, radii=0.004))
    static("world/trails/real", rr.LineStrips3D.from_fields(colors=[90, 90, 90], radii=0.002))
    static("world/trails/twin", rr.LineStrips3D.from_fields(colors=list(TWIN_ARM_RGB), radii=0.002))
    static("plots/position_error_m", rr.SeriesLines(names=["|p_twin - p|"]))
    static("plots/attitude_error_deg", rr.SeriesLines(names=["angle"]))
    static("plots/specific_force_m_s2/measured", rr.SeriesLines(names=["x meas", "y meas", "z meas"]))
    static(
        "plots/specific_force_m_s2/predicted",
        rr.SeriesLines(names=[f"{a} {model_name}" for a in "xyz"], widths=1.0),
    )

    t = twin.time_s
    send("world/real", t, rr.Transform3D.columns(translation=f.pos_W_m[i], quaternion=quat_to_rerun(f.quat_WB[i])))
    send("world/twin", t, rr.Transform3D.columns(translation=twin.pos_W_m, quaternion=quat_to_rerun(twin.quat_WB)))
    send("world/trails/real", t[1:], rr.LineStrips3D.columns(strips=np.stack([f.pos_W_m[i][:-1], f.pos_W_m[i][1:]], 1)))
    keep = ~twin.restart[1:]  # no segment into a restart: the twin jumps back to the log there
    twin_strips = np.stack([twin.pos_W_m[:-1], twin.pos_W_m[1:]], 1)[keep]
    send("world/trails/twin", t[1:][keep], rr.LineStrips3D.columns(strips=twin_strips))
    send("plots/position_error_m", t, rr.Scalars.columns(scalars=twin.pos_err_m))
    send("plots/attitude_error_deg", t, rr.Scalars.columns(scalars=np.degrees(twin.att_err_rad)))
    send("plots/specific_force_m_s2/measured", t, rr.Scalars.columns(scalars=f.acc_B_m_s2[i]))
    send("plots/specific_force_m_s2/predicted", t, rr.Scalars.columns(scalars=twin.sf_pred_B_m_s2))
    starts = np.flatnonzero(twin.restart)
    text = [f"{model_name} twin restarted from the logged state at {t[k]:.3f} s" for k in starts]
    send("events/restarts", t[starts], rr.TextLog.columns(text=text, level=["INFO"] * starts.size))
    if mocap is not None and mocap["time_s"].size:
        send("world/mocap", mocap["time_s"], rr.Points3D.columns(positions=mocap["pos_W_m"]))
        static("world/mocap", rr.Points3D.from_fields(colors=[20, 150, 60], radii=0.006))
    rec.flush()
    rec.disconnect()
    os.replace(partial, path)
    return path


def mocap_positions(f_path: Path, t0_s: float, t_range_s: tuple[float, float]) -> dict | None:
    """The log's ``estPose`` (mocap) positions in ``t_range_s`` (s since ``t0_s``), or None if it has none."""
    log = read_usd_log(f_path)
    if "estPose" not in log.events or "mocap_pos_x_m" not in log.events["estPose"]:
        return None
    e = log.events["estPose"]
    t = e["time_s"] - t0_s
    keep = (t >= t_range_s[0]) & (t <= t_range_s[1])
    pos = np.stack([e[f"mocap_pos_{a}_m"][keep] for a in "xyz"], axis=1)
    return {"time_s": t[keep], "pos_W_m": pos}


def replay(
    data_dir: str | Path,
    flight: str,
    model: str = "cf21",
    start_s: float = 0.0,
    seconds: float = 10.0,
    restart_every_s: float = 0.5,
    out: str | Path | None = None,
    identification: tuple | None = None,
) -> tuple[Path, Twin]:
    """Identify on the clone (unless ``identification``, :func:`~quadcopter_env.real.identify.identify`'s
    return, is given), fly ``model``'s twin beside ``flight`` and write the recording (default
    ``real_<flight>.rrd``); ``ReplayError`` (one line) for a missing folder, unknown flight or bad option."""
    data = Path(data_dir)
    if not data.is_dir():
        raise ReplayError(f"--data {data}: no such folder (want a clone of IMRCLab/crazyflie-data-collection)")
    folder = data / FLIGHTS_DIR
    if not folder.is_dir():
        raise ReplayError(
            f"--data {data}: no {FLIGHTS_DIR.as_posix()} folder; is it a crazyflie-data-collection clone?"
        )
    if not (folder / flight).is_file():
        have = " ".join(sorted(p.name for p in folder.iterdir() if p.is_file()))
        raise ReplayError(f"--flight {flight}: not in {FLIGHTS_DIR.as_posix()} (it has: {have})")
    if model not in MODELS:
        raise ReplayError(f"--model {model}: unknown; one of {', '.join(MODELS)}")
    for name, value, low in (("--seconds", seconds, 0.0), ("--restart-every", restart_every_s, 0.0)):
        if not (math.isfinite(value) and value > low):
            raise ReplayError(f"{name} {value:g}: must be a positive number of seconds")
    if not (math.isfinite(start_s) and start_s >= 0.0):
        raise ReplayError(f"--start {start_s:g}: must be a non-negative number of seconds")
    out = Path(out) if out is not None else Path(f"real_{flight}.rrd")
    if out.suffix != ".rrd":
        raise ReplayError(f"--out {out}: must end in .rrd")
    ident, motor = identification if identification is not None else identify(data)
    models = {m.name: m for m in default_models(ident)}
    f = load_flight(folder / flight)
    impute_rotors([f], motor["curve"], motor["lag"])
    twin = fly_twin(models[model], f, start_s, seconds, restart_every_s)
    mocap = mocap_positions(folder / flight, f.time_s[0], (twin.time_s[0], twin.time_s[-1]))
    return write_twin_recording(out, twin, model, mocap), twin


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m quadcopter_env.real.replay", description=__doc__.split("\n")[0])
    parser.add_argument("--data", required=True, help="clone of IMRCLab/crazyflie-data-collection")
    parser.add_argument("--flight", required=True, help="a log under brushed_flights/data, e.g. jana10")
    parser.add_argument("--model", default="cf21", help=f"the twin's parameters: {', '.join(MODELS)} (default cf21)")
    parser.add_argument("--start", type=float, default=0.0, help="stretch start, s since the first record")
    parser.add_argument("--seconds", type=float, default=10.0, help="stretch length (s, default 10)")
    parser.add_argument("--restart-every", type=float, default=0.5, help="twin restart period (s, default 0.5)")
    parser.add_argument("--out", help="the .rrd to write (default real_<flight>.rrd)")
    args = parser.parse_args(argv)
    try:
        path, twin = replay(args.data, args.flight, args.model, args.start, args.seconds, args.restart_every, args.out)
    except (ReplayError, UsdLogError, ThrustStandError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(
        f"wrote {path}: {twin.flight.name} {twin.time_s[0]:.2f}-{twin.time_s[-1]:.2f} s beside its {args.model} twin "
        f"(restarted every {args.restart_every:g} s; mean position error {twin.pos_err_m.mean():.3f} m, "
        f"attitude error {np.degrees(twin.att_err_rad).mean():.2f} deg)"
    )
    print(f"open it: {sys.executable} -m rerun {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
