"""A task of docs/extending.md: hover at the target while turning to a commanded yaw.

The yaw reference ramps from 0 to ``yaw_command_rad`` over ``ramp_s`` seconds of the episode (a reference
that is a function of episode time, kept in the vehicle's task state); the observation gains one entry, the
yaw error to that reference; the ``yaw`` reward term penalises that error instead of the yaw itself. The
start distribution, the termination and the other reward terms are the hover task's.

One registration makes it ``gym.make("Quadcopter-v0", task="hover_yaw", yaw_command_rad=...)``:
``quadcopter_env.registration.register_task("hover_yaw", hover_yaw_task)``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from quadcopter_env.layout import Layout
from quadcopter_env.physics.rotations import euler_from_quat_s
from quadcopter_env.tasks import hover

NAME = "hover_yaw"


@dataclasses.dataclass(frozen=True, eq=False)
class HoverYawTask(hover.HoverTask):
    """:class:`~quadcopter_env.tasks.hover.HoverTask` with a yaw command.

    Attributes:
        yaw_command_rad: the yaw to turn to (rad, in (-pi, pi]).
        ramp_s: seconds over which the yaw reference ramps from 0 to the command (> 0).
    """

    yaw_command_rad: float = 0.5
    ramp_s: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (isinstance(self.yaw_command_rad, (int, float)) and -math.pi < self.yaw_command_rad <= math.pi):
            raise ValueError(f"yaw_command_rad must lie in (-pi, pi], got {self.yaw_command_rad!r}")
        if not (isinstance(self.ramp_s, (int, float)) and self.ramp_s > 0):
            raise ValueError(f"ramp_s must be a number > 0 (s), got {self.ramp_s!r}")


SETTINGS, WEIGHTS = HoverYawTask, hover.RewardWeights
REWARD_TERMS, NUM_TERMS, TERMINATION_REASONS = hover.REWARD_TERMS, hover.NUM_TERMS, hover.TERMINATION_REASONS
#: The hover task's row (initial_s and terminal_s read it as they are), then the command and its ramp.
ROW = hover.ROW.then("hover_yaw_row", (("yaw_command_rad", 1), ("ramp_s", 1)))
ROW_SIZE = ROW.size
STATE = Layout("hover_yaw_state", (("reference_N", 3), ("yaw_reference_rad", 1)))
STATE_SIZE = STATE.size
OBSERVATION = Layout("hover_yaw_observation", (("yaw_error_rad", 1),))
OBSERVATION_SIZE = OBSERVATION.size
_COMMAND, _RAMP, _YAW_REF = ROW.offset("yaw_command_rad"), ROW.offset("ramp_s"), STATE.offset("yaw_reference_rad")


def row(task: HoverYawTask, weights: hover.RewardWeights) -> np.ndarray:
    return ROW.pack(np.concatenate([hover.row(task, weights), [0.0, 0.0]]), yaw_command_rad=task.yaw_command_rad,
                    ramp_s=task.ramp_s)  # fmt: skip


initial_s, terminal_s = hover.initial_s, hover.terminal_s


@njit(cache=True, _nrt=False)
def reference_s(row: np.ndarray, t_s: float, state: np.ndarray) -> None:
    hover.reference_s(row, t_s, state)
    state[_YAW_REF] = row[_COMMAND] * min(1.0, t_s / row[_RAMP])


@njit(cache=True, _nrt=False)
def _yaw_error_s(yaw: float, reference: float) -> float:
    """``yaw - reference`` wrapped to [-pi, pi)."""
    return (yaw - reference + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, _nrt=False)
def observation_s(row: np.ndarray, state: np.ndarray, x: np.ndarray, obs: np.ndarray) -> None:
    obs[0] = _yaw_error_s(euler_from_quat_s(x[6], x[7], x[8], x[9])[2], state[_YAW_REF])


@njit(cache=True, _nrt=False)
def reward_terms_s(
    row: np.ndarray,
    state: np.ndarray,
    x: np.ndarray,
    action: np.ndarray,
    action_hover: np.ndarray,
    terminated: bool,
    terms: np.ndarray,
    yaw: float,
    tilt: float,
) -> float:
    # The hover task's terms (its row leads this one), with the yaw error to the reference as the yaw.
    error = _yaw_error_s(yaw, state[_YAW_REF])
    return hover.reward_terms_s(row, state, x, action, action_hover, terminated, terms, error, tilt)
