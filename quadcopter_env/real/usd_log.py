"""Reader (and a small writer, for tests) of the Crazyflie micro-SD deck's binary log, versions 1 and 2.

The format, as the firmware's ``usddeck.c`` writes it (all little-endian):

| part | bytes | meaning |
|---|---|---|
| magic | ``uint8`` | ``0xBC`` |
| version | ``uint16`` | 1: ``uint32`` timestamps in ms; 2: ``uint64`` timestamps in us |
| event types | ``uint16`` | how many event types the header describes |
| per event type | ``uint16`` id, name ``\\0``, ``uint16`` n, n x ``"group.name(T)\\0"`` | ``T``: one of ``BbHhIife`` |
| records | ``uint16`` id, timestamp, the variables packed | until the last 4 bytes |
| CRC | ``uint32`` | ``zlib.crc32`` of every byte before it |

:func:`read_usd_log` returns, per event type, NumPy arrays under names that carry the unit: the raw name
with ``.``, ``(`` dropped, and a unit suffix where the variable has a known unit (table :data:`UNITS`);
``time_s`` is the timestamp in seconds.
"""

from __future__ import annotations

import dataclasses
import struct
import zlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

MAGIC = 0xBC
VERSIONS = (1, 2)
TYPE_CODES = "BbHhIife"
# Timestamp struct code and seconds per tick, by version.
_TIMESTAMP = {1: ("I", 1e-3), 2: ("Q", 1e-6)}
_RPM_TO_RAD_S = 2.0 * np.pi / 60.0
_G_M_S2 = 9.81  # 1 g, the firmware's GRAVITY_MAGNITUDE (physicalConstants.h): acc.x..z are logged in g

#: Variables with a known unit: ``name -> (output name, factor to SI)``.
UNITS: dict[str, tuple[str, float]] = {
    **{f"stateEstimate.{a}": (f"pos_{a}_m", 1.0) for a in "xyz"},
    **{f"stateEstimate.v{a}": (f"vel_{a}_m_s", 1.0) for a in "xyz"},
    **{f"stateEstimate.q{a}": (f"quat_{a}", 1.0) for a in "xyzw"},
    **{f"gyro.{a}": (f"gyro_{a}_rad_s", np.pi / 180.0) for a in "xyz"},
    **{f"acc.{a}": (f"acc_{a}_m_s2", _G_M_S2) for a in "xyz"},
    **{f"rpm.m{i}": (f"rotor_speed_m{i}_rad_s", _RPM_TO_RAD_S) for i in range(1, 5)},
    **{f"pwm.m{i}_pwm": (f"pwm_m{i}", 1.0) for i in range(1, 5)},
    "pm.vbatMV": ("vbat_V", 1e-3),
    "pm.vbat": ("vbat_V", 1.0),
    **{f"locSrv.{a}": (f"mocap_pos_{a}_m", 1.0) for a in "xyz"},
    **{f"locSrv.q{a}": (f"mocap_quat_{a}", 1.0) for a in "xyzw"},
}


class UsdLogError(ValueError):
    """A micro-SD log that cannot be read; the message names the file and the problem in one line."""


@dataclasses.dataclass(frozen=True)
class EventType:
    """One event type of a log header.

    | field | meaning |
    |---|---|
    | ``event_id`` | the ``uint16`` id its records carry |
    | ``name`` | e.g. ``fixedFrequency``, ``estPose`` |
    | ``variables`` | the raw variable names, e.g. ``gyro.x`` |
    | ``types`` | one ``struct`` code per variable |
    """

    event_id: int
    name: str
    variables: tuple[str, ...]
    types: str

    @property
    def payload_bytes(self) -> int:
        return struct.calcsize("<" + self.types)


@dataclasses.dataclass(frozen=True)
class UsdLog:
    """A decoded micro-SD log.

    | field | meaning |
    |---|---|
    | ``path`` | the file read |
    | ``version`` | 1 or 2 |
    | ``events`` | ``{event name: {array name: (n,) array}}``; names from :data:`UNITS`, ``time_s`` in s |
    | ``raw_names`` | ``{event name: {array name: raw variable name}}`` |
    """

    path: str
    version: int
    events: Mapping[str, Mapping[str, np.ndarray]]
    raw_names: Mapping[str, Mapping[str, str]]

    def event(self, name: str) -> Mapping[str, np.ndarray]:
        """The arrays of event type ``name``; :class:`UsdLogError` naming the file if it has none."""
        if name not in self.events:
            raise UsdLogError(f"{self.path}: no records of event {name!r} (has {', '.join(self.events) or 'none'})")
        return self.events[name]

    def require(self, event: str, names: tuple[str, ...]) -> Mapping[str, np.ndarray]:
        """The arrays of ``event``, checked to hold every one of ``names``; else one line naming the missing."""
        arrays = self.event(event)
        missing = [n for n in names if n not in arrays]
        if missing:
            raise UsdLogError(
                f"{self.path}: event {event!r} lacks the field(s) {', '.join(missing)} "
                "(add the log variables to the deck's config.txt)"
            )
        return arrays


def _out_name(raw: str) -> str:
    if raw in UNITS:
        return UNITS[raw][0]
    return raw.replace(".", "_")


def _cstring(data: bytes, start: int, path: str) -> tuple[str, int]:
    end = data.find(b"\0", start)
    if end < 0:
        raise UsdLogError(f"{path}: header truncated (a name has no terminating NUL)")
    try:
        return data[start:end].decode("ascii"), end + 1
    except UnicodeDecodeError as err:
        raise UsdLogError(f"{path}: header holds a non-ASCII name at byte {start}") from err


def _parse_header(data: bytes, path: str) -> tuple[int, dict[int, EventType], int]:
    """``(version, {id: EventType}, offset of the first record)``."""
    if len(data) < 9 or data[0] != MAGIC:
        raise UsdLogError(f"{path}: not a Crazyflie micro-SD log (first byte is not 0xBC)")
    version, n_types = struct.unpack_from("<HH", data, 1)
    if version not in VERSIONS:
        raise UsdLogError(f"{path}: unknown log version {version} (this reader knows versions 1 and 2)")
    index = 5
    types: dict[int, EventType] = {}
    for _ in range(n_types):
        if index + 2 > len(data) - 4:
            raise UsdLogError(f"{path}: header truncated (fewer event types than the {n_types} announced)")
        (event_id,) = struct.unpack_from("<H", data, index)
        name, index = _cstring(data, index + 2, path)
        if index + 2 > len(data) - 4:
            raise UsdLogError(f"{path}: header truncated in event type {name!r}")
        (n_vars,) = struct.unpack_from("<H", data, index)
        index += 2
        names, codes = [], []
        for _ in range(n_vars):
            spec, index = _cstring(data, index, path)
            if len(spec) < 4 or spec[-3] != "(" or spec[-1] != ")" or spec[-2] not in TYPE_CODES:
                raise UsdLogError(f"{path}: event {name!r} has a malformed variable {spec!r} (want 'group.name(T)')")
            names.append(spec[:-3])
            codes.append(spec[-2])
        types[event_id] = EventType(event_id, name, tuple(names), "".join(codes))
    return version, types, index


def read_usd_log(path: str | Path) -> UsdLog:
    """Decode one micro-SD log file into arrays with SI units.

    | argument | meaning |
    |---|---|
    | ``path`` | a log file written by the micro-SD deck (version 1 or 2) |

    Raises :class:`UsdLogError` (one line naming the file) for: a missing file, not a log, an unknown
    version, a CRC mismatch, a truncated file, a record of an event type the header does not declare.
    """
    path = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise UsdLogError(f"{path}: cannot read ({err.strerror})") from err
    version, types, index = _parse_header(data, path)
    (crc_stored,) = struct.unpack_from("<I", data, len(data) - 4)
    crc_computed = zlib.crc32(data[:-4]) & 0xFFFFFFFF
    ts_code, ts_scale = _TIMESTAMP[version]
    head = struct.Struct("<H" + ts_code)
    end = len(data) - 4
    offsets: dict[int, list[int]] = {event_id: [] for event_id in types}
    sizes = {event_id: head.size + t.payload_bytes for event_id, t in types.items()}
    # Walk the records once, noting where each starts; the arrays are then gathered per type in one go.
    while index < end:
        if index + 2 > end:
            raise UsdLogError(f"{path}: truncated record at byte {index} (or the CRC is missing)")
        (event_id,) = struct.unpack_from("<H", data, index)
        if event_id not in types:
            if crc_computed != crc_stored:
                raise UsdLogError(f"{path}: CRC mismatch (stored {crc_stored:#010x}, computed {crc_computed:#010x})")
            raise UsdLogError(f"{path}: record at byte {index} has event id {event_id}, which the header lacks")
        if index + sizes[event_id] > end:
            raise UsdLogError(f"{path}: truncated record at byte {index} (file cut short, or the CRC is missing)")
        offsets[event_id].append(index)
        index += sizes[event_id]
    if crc_computed != crc_stored:
        raise UsdLogError(f"{path}: CRC mismatch (stored {crc_stored:#010x}, computed {crc_computed:#010x})")
    buffer = np.frombuffer(data, dtype=np.uint8)
    events: dict[str, dict[str, np.ndarray]] = {}
    raw_names: dict[str, dict[str, str]] = {}
    for event_id, event in types.items():
        starts = np.asarray(offsets[event_id], dtype=np.int64)
        if starts.size == 0:
            continue
        fields = [("event_id", "<u2"), ("stamp", "<" + np.dtype(ts_code).str[1:])]
        fields += [(f"v{i}", "<" + np.dtype(code).str[1:]) for i, code in enumerate(event.types)]
        dtype = np.dtype(fields)  # packed, as the firmware writes them
        rows = buffer[starts[:, None] + np.arange(sizes[event_id])[None, :]]
        records = np.ascontiguousarray(rows).view(dtype).reshape(-1)
        arrays: dict[str, np.ndarray] = {"time_s": records["stamp"].astype(np.float64) * ts_scale}
        names: dict[str, str] = {"time_s": "timestamp"}
        for i, raw in enumerate(event.variables):
            factor = UNITS[raw][1] if raw in UNITS else 1.0
            out = _out_name(raw)
            arrays[out] = records[f"v{i}"].astype(np.float64) * factor
            names[out] = raw
        events[event.name] = arrays
        raw_names[event.name] = names
    return UsdLog(path=path, version=version, events=events, raw_names=raw_names)


def write_usd_log(
    path: str | Path,
    events: list[tuple[int, str, list[tuple[str, str]]]],
    records: list[tuple[int, int, tuple[float, ...]]],
    version: int = 2,
    corrupt_crc: bool = False,
) -> Path:
    """Write a micro-SD log in the firmware's format (for tests and examples).

    | argument | meaning |
    |---|---|
    | ``events`` | ``[(event id, name, [(raw variable name, struct code), ...]), ...]`` |
    | ``records`` | ``[(event id, timestamp in ticks (ms for v1, us for v2), values), ...]`` |
    | ``version`` | the version number written (1 or 2 set the timestamp width; others write v2's) |
    | ``corrupt_crc`` | write a CRC off by one, to test the check |
    """
    out = bytearray([MAGIC])
    out += struct.pack("<HH", version, len(events))
    codes: dict[int, str] = {}
    for event_id, name, variables in events:
        out += struct.pack("<H", event_id) + name.encode("ascii") + b"\0" + struct.pack("<H", len(variables))
        for raw, code in variables:
            out += f"{raw}({code})".encode("ascii") + b"\0"
        codes[event_id] = "".join(code for _, code in variables)
    ts_code = _TIMESTAMP.get(version, _TIMESTAMP[2])[0]
    for event_id, stamp, values in records:
        out += struct.pack("<H" + ts_code + codes[event_id], event_id, stamp, *values)
    crc = zlib.crc32(bytes(out)) & 0xFFFFFFFF
    out += struct.pack("<I", (crc + 1) & 0xFFFFFFFF if corrupt_crc else crc)
    path = Path(path)
    path.write_bytes(bytes(out))
    return path
