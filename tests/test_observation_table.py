"""The observation tables of the env's docstring say what the declared layout (quadcopter_env/layout.py) holds:
the same entries in the same order and widths, their units and frames, and the bounds of the space."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from quadcopter_env.envs.env import QuadcopterEnv, observation_space
from quadcopter_env.layout import MEASUREMENT_SIZES, MEASUREMENTS, observation_layout


def _tables(doc: str) -> dict[str, list[list[str]]]:
    """Every Markdown table of ``doc`` by its first two header cells: its data rows as lists of cells."""
    tables, current = {}, None
    for line in doc.splitlines():
        line = line.strip()
        if not line.startswith("|"):
            current = None
            continue
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        if current is None:
            current = tables.setdefault(" | ".join(cells[:2]), [])
        elif not set("".join(cells)) <= set("-: "):
            current.append(cells)
    return tables


TABLES = _tables(QuadcopterEnv.__doc__ or "")


def _unit_suffix(unit: str) -> str:
    """How a layout name spells ``unit`` at its end: ``rad/s`` as ``_rad_s``, ``m/s^2`` as ``_m_s2``."""
    return "_" + unit.replace("/", "_").replace("^", "").replace(" ", "_")


def _bound(text: str) -> float:
    sign, magnitude = (-1.0, text[1:]) if text.startswith("-") else (1.0, text)
    values = {"inf": math.inf, "pi": math.pi, "pi/2": math.pi / 2}
    return sign * values[magnitude]


def _entries(num: str) -> range:
    """The entries a ``Num`` cell names: ``3`` or ``0-8``."""
    first, _, last = num.partition("-")
    return range(int(first), int(last or first) + 1)


def test_the_euler_table_names_every_entry_of_the_default_observation_in_order():
    rows = TABLES["Num | Observation"]
    euler = [row for row in rows if row[0].isdigit()]
    layout = observation_layout("euler")
    names = layout.names()
    assert [int(row[0]) for row in euler] == list(range(layout.size)) == list(range(len(names)))
    space = observation_space()
    assert f"``Box(float32, ({layout.size},))``" in QuadcopterEnv.__doc__
    for (num, label, unit, _frame, low, high), name in zip(euler, names, strict=True):
        assert name.endswith(_unit_suffix(unit)), (num, unit, name)
        for word in re.findall(r"[A-Za-z_]+", label):
            assert f"_{word}_" in f"_{name}_", (num, label, name)
        assert space.low[int(num)] == np.float32(_bound(low)) and space.high[int(num)] == np.float32(_bound(high))


@pytest.mark.parametrize("mode", ["rotation_matrix", "imu"])
def test_the_mode_tables_give_the_blocks_of_each_measurement_in_order(mode):
    rows = TABLES[f"Num ({mode}) | Observation"]
    measurement = MEASUREMENTS[mode]
    assert f'``observation="{mode}"`` ({measurement.size} entries' in QuadcopterEnv.__doc__
    assert len(rows) == len(measurement.blocks)
    for (num, _label, unit, frame), (block, _width) in zip(rows, measurement.blocks, strict=True):
        span = measurement[block]
        assert _entries(num) == range(span.start, span.stop), (mode, num, block)
        assert unit == "-" or block.endswith(_unit_suffix(unit)), (mode, unit, block)
        if "_C_" in block:  # a body-frame quantity
            assert frame == "C", (mode, block, frame)


def test_the_realism_table_places_the_position_error_integral_after_the_measurement():
    (row,) = [row for row in TABLES["Num | Observation"] if row[0].startswith("M")]
    num, _label, unit, frame, low, high = row
    sizes = re.search(r"\(M = (\d+), or (\d+) with ``\"rotation_matrix\"``", QuadcopterEnv.__doc__)
    assert sizes is not None
    assert (int(sizes[1]), int(sizes[2])) == (MEASUREMENT_SIZES["euler"], MEASUREMENT_SIZES["rotation_matrix"])
    for mode in ("euler", "rotation_matrix"):
        layout = observation_layout(mode, integral=True, action_history=2)
        block = "position_error_integral_m_s"
        assert layout.offset(block) == MEASUREMENT_SIZES[mode]
        assert layout.width(block) == len(num.split(",")) == 3
        assert block.endswith(_unit_suffix(unit)) and frame == "N" and (low, high) == ("-b", "b")
        # Then the action history, 4 entries per action.
        assert layout.offset("action_history") == MEASUREMENT_SIZES[mode] + 3
        assert layout.width("action_history") == 8


def test_the_track_table_places_its_blocks_after_the_measurement():
    from quadcopter_env.tasks import track

    rows = TABLES["Num (track) | Observation"]
    blocks = (("velocity_error_m_s", "v", "_error"), ("reference_acceleration_m_s2", "a", "_reference"))
    assert len(rows) == len(track.OBSERVATION.blocks) == len(blocks)
    assert [block for block, _ in track.OBSERVATION.blocks] == [block for block, _, _ in blocks]
    for mode in ("euler", "rotation_matrix", "imu"):
        layout = observation_layout(mode, integral=True, action_history=1, task=track.OBSERVATION)
        at = MEASUREMENT_SIZES[mode]
        for (num, label, unit, frame, low, high), (block, symbol, suffix) in zip(rows, blocks, strict=True):
            first = int(num.split(",")[0].strip().removeprefix("M").removeprefix("+") or 0)  # "M" or "M+3"
            assert layout.offset(block) == at + first and layout.width(block) == len(num.split(",")) == 3
            assert block.endswith(_unit_suffix(unit)) and frame == "N"
            for axis, name in zip("xyz", layout.names()[layout[block]], strict=True):
                assert f"{symbol}{axis}" in label and name.startswith(f"{symbol}{axis}{suffix}")
            entries = observation_layout("euler", task=track.OBSERVATION)[block]
            space = observation_space(None, track.OBSERVATION)
            assert np.all(space.low[entries] == _bound(low)) and np.all(space.high[entries] == _bound(high))
        assert layout.offset("position_error_integral_m_s") == at + track.OBSERVATION.size
