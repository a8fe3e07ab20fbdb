"""The command an exported policy computes from its action: its actuator's command table (``COMMAND`` of the
actuator module, :mod:`quadcopter_env.actuators.command`), never another actuator's.

:func:`command_table_of` finds the table (an actuator without one is refused in one line),
:func:`command_of_action` is its float64 reference, which the C header (:mod:`agents.export.c_export`) and the
ONNX graph (:mod:`agents.export.onnx_export`), both generated from the same table, follow in float32
(:func:`command_tolerance` is how far they may land from it).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from agents.export.errors import ExportError
from quadcopter_env.actuators.command import CommandTable
from quadcopter_env.registration import ACTUATORS, command_table

#: The name of a command table before the tables moved into the actuator modules.
Command = CommandTable


def command_table_of(actuator: str) -> CommandTable:
    """The command table of the registered actuator ``actuator``, or an :class:`ExportError` saying what to add."""
    if actuator not in ACTUATORS:
        raise ExportError(f"action={actuator!r} is no registered actuator (known: {', '.join(ACTUATORS)})")
    table = command_table(actuator)
    if table is None:
        raise ExportError(
            f"action={actuator!r} declares no command table, so the export cannot compute its command: add "
            f"COMMAND = CommandTable(...) to {ACTUATORS[actuator].__name__} (quadcopter_env/actuators/command.py, "
            "docs/extending.md)"
        )
    return table


class _Tables(Mapping):
    """A read-only view of the registered actuators that declare a command table: ``name -> field(table)``."""

    def __init__(self, field: Callable[[CommandTable], Any]) -> None:
        self._field = field

    def __getitem__(self, name: str) -> Any:
        table = command_table(name) if name in ACTUATORS else None
        if table is None:
            raise KeyError(name)
        return self._field(table)

    def __iter__(self) -> Iterator[str]:
        return (name for name in ACTUATORS if command_table(name) is not None)

    def __len__(self) -> int:
        return sum(1 for _ in self)


#: Each registered actuator's command table, by its name (the env's ``action`` keyword).
COMMANDS: Mapping[str, CommandTable] = _Tables(lambda table: table)


def model_bounds(policy: Any) -> dict[str, float]:
    """The model parameters a command table's bounds may name, of an exported policy (rad/s)."""
    return {"omega_min": policy.omega_min_rad_s, "omega_max": policy.omega_max_rad_s}


def command_of_action(policy: Any, action: np.ndarray) -> np.ndarray:
    """The command ``(..., ACTION_SIZE)`` float64 of actions ``(..., ACTION_SIZE)`` for the run's actuator."""
    return command_table_of(policy.actuator).of_action(action, model_bounds(policy))


#: A float32 command entry may differ from :func:`command_of_action` by this many of its full scale (float32
#: rounding of a few operations).
FLOAT32_RELATIVE_TOLERANCE = 8 * float(np.finfo(np.float32).eps)
#: How near a half count ``(a + 1) / 2 * 65535`` may lie for float32 and float64 to round it to different counts:
#: 4 float32 spacings at 65535 (0.016 counts; the float32 map rounds three times, each by half a spacing at most).
TIE_WIDTH_COUNTS = 4 * float(np.spacing(np.float32(65535.0)))


def command_tolerance(policy: Any, action: np.ndarray) -> np.ndarray:
    """``(..., ACTION_SIZE)``: how far an export's float32 command of ``action`` may be from
    :func:`command_of_action`.

    A count is exact, except 1 count where the unrounded command lies within :data:`TIE_WIDTH_COUNTS` of a half
    count, where float32 and float64 may round it to different sides; the other entries get
    :data:`FLOAT32_RELATIVE_TOLERANCE` of their full scale (``omega_max``, or the largest rate).
    """
    table, bounds = command_table_of(policy.actuator), model_bounds(policy)
    unrounded = table.unrounded(action, bounds)
    near_tie = np.abs(unrounded - np.floor(unrounded) - 0.5) <= TIE_WIDTH_COUNTS
    return np.where(table.counts, near_tie.astype(np.float64), FLOAT32_RELATIVE_TOLERANCE * table.full_scale(bounds))
