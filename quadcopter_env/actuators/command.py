"""An actuator's command table: what the command it takes is, entry by entry, and how it follows from the action.

Every shipped actuator's command is affine in the action per entry, after clipping to [-1, 1], and some entries
are whole counts: entry ``j`` of the action ``a`` is

``u = clip(a_j, -1, 1)``, ``c_j = low_j + (u + 1) / 2 (high_j - low_j)``, then ``floor(c_j + 0.5)`` for counts,

evaluated as ``high_j u`` when the range is symmetric (``low_j == -high_j``: the same value, exactly 0 at
``u = 0``). An actuator module declares its table as ``COMMAND`` (a :class:`CommandTable`, checked by
:func:`~quadcopter_env.registration.register_actuator`); the exports (``agents.export``) generate the numpy map,
the C header's map and the ONNX graph's from it, and refuse an actuator without one. The env's compiled
``command_s`` stays the actuator's own; tests/test_command_table.py checks that the table reproduces it.

A bound is a number, or the name of a model parameter (:data:`MODEL_BOUNDS`: ``"omega_min"``, ``"omega_max"``)
read from the nominal model of the run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

#: The model parameters a bound may name: ``name -> (unit, the C header's macro of it)``.
MODEL_BOUNDS: dict[str, tuple[str, str]] = {
    "omega_min": ("rad/s", "QUAD_POLICY_OMEGA_MIN_RAD_S"),
    "omega_max": ("rad/s", "QUAD_POLICY_OMEGA_MAX_RAD_S"),
}


@dataclasses.dataclass(frozen=True)
class CommandEntry:
    """One entry of an actuator's command.

    ===========  ===========================================================================================
    field        meaning
    ===========  ===========================================================================================
    meaning      what it is; ``{motor}`` is the airframe's motor of the entry (a per-motor command)
    unit         its unit (``"counts"``: a whole number, held in a float)
    low, high    the command at the action -1 and +1: a number, or a model parameter (:data:`MODEL_BOUNDS`)
    counts       True: rounded half up to a whole count, ``floor(c + 0.5)``
    macro        the C header's ``#define QUAD_POLICY_<macro>`` of ``high`` (None: a literal, or the model
                 parameter's macro); entries may share one
    ===========  ===========================================================================================
    """

    meaning: str
    unit: str
    low: float | str
    high: float | str
    counts: bool = False
    macro: str | None = None

    @property
    def symmetric(self) -> bool:
        """Whether the range is ``[-high, high]`` (then the map is ``high u``)."""
        return not isinstance(self.low, str) and not isinstance(self.high, str) and self.low == -self.high


@dataclasses.dataclass(frozen=True)
class CommandTable:
    """An actuator's command: its entries and names (module ``COMMAND``; :mod:`quadcopter_env.actuators.command`).

    ============  ========================================================================================
    field         meaning
    ============  ========================================================================================
    actuator      the env's ``action`` keyword
    name          the ONNX file's second output
    c_argument    the C header's argument that receives the command
    c_function    the C header's map ``(action, command)``
    summary       one line: what the command is
    entries       one :class:`CommandEntry` per action entry
    per_motor     whether action entry j drives motor j of the airframe
    usage         the C header's lines on the map and how to send the command; ``{function}``, ``{arg}`` and
                  ``{order}`` (the airframe's motors to the firmware's M1..M4, per-motor tables) are filled in
    ============  ========================================================================================
    """

    actuator: str
    name: str
    c_argument: str
    c_function: str
    summary: str
    entries: tuple[CommandEntry, ...]
    per_motor: bool
    usage: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for entry in self.entries:
            for bound in (entry.low, entry.high):
                if isinstance(bound, str) and bound not in MODEL_BOUNDS:
                    raise ValueError(
                        f"command table of {self.actuator!r}: bound {bound!r} is not a model parameter; use a number "
                        f"or one of {', '.join(MODEL_BOUNDS)}"
                    )
            if entry.counts and (entry.low != 0 or isinstance(entry.high, str)):
                raise ValueError(f"command table of {self.actuator!r}: a counts entry runs from 0 to a number")

    @property
    def meanings(self) -> tuple[str, ...]:
        return tuple(entry.meaning for entry in self.entries)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(entry.unit for entry in self.entries)

    @property
    def counts(self) -> np.ndarray:
        """``(ACTION_SIZE,)`` bool: the entries that are whole counts."""
        return np.array([entry.counts for entry in self.entries])

    def entry_texts(self, motors: tuple[str, ...]) -> tuple[str, ...]:
        """Each entry as ``"meaning (unit)"``, the motors of ``motors`` filled in."""
        return tuple(
            f"{entry.meaning.format(motor=motor)} ({entry.unit})"
            for entry, motor in zip(self.entries, motors, strict=True)
        )

    def bounds(self, model: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` float64 ``(ACTION_SIZE,)`` of the entries, model parameters read from ``model``."""

        def value(bound: float | str) -> float:
            return float(model[bound]) if isinstance(bound, str) else float(bound)

        return (
            np.array([value(entry.low) for entry in self.entries]),
            np.array([value(entry.high) for entry in self.entries]),
        )

    def unrounded(self, action: np.ndarray, model: Mapping[str, float]) -> np.ndarray:
        """``(..., ACTION_SIZE)`` float64: the affine map of the clipped action, before counts are rounded."""
        u = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        low, high = self.bounds(model)
        symmetric = np.array([entry.symmetric for entry in self.entries])
        return np.where(symmetric, high * u, low + 0.5 * (u + 1.0) * (high - low))

    def of_action(self, action: np.ndarray, model: Mapping[str, float]) -> np.ndarray:
        """``(..., ACTION_SIZE)`` float64: the command of actions ``(..., ACTION_SIZE)`` (module docstring)."""
        value = self.unrounded(action, model)
        return np.where(self.counts, np.floor(value + 0.5), value)

    def full_scale(self, model: Mapping[str, float]) -> np.ndarray:
        """``(ACTION_SIZE,)``: each entry's largest magnitude ``max(|low|, |high|)``."""
        low, high = self.bounds(model)
        return np.maximum(np.abs(low), np.abs(high))


def check_command_table(module_name: str, table: object, action_size: int) -> None:
    """Refuse in one line a module's ``COMMAND`` that is no :class:`CommandTable` of ``action_size`` entries."""
    if not isinstance(table, CommandTable):
        raise ValueError(
            f"actuator module {module_name}: COMMAND must be a quadcopter_env.actuators.command.CommandTable "
            "(docs/extending.md)"
        )
    if len(table.entries) != action_size:
        raise ValueError(
            f"actuator module {module_name}: COMMAND has {len(table.entries)} entries, ACTION_SIZE is {action_size}"
        )
