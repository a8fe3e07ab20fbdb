"""A scratch task for the tests: the hover task with one more way to end, ``"landed"`` (below a height).

It keeps the hover task's reward terms, so the single env takes its hover-shaped fast path; a termination
reason the hover task does not have must still be named right there and in the vector env.
"""

from __future__ import annotations

import dataclasses

from numba import njit

from quadcopter_env.tasks import hover

NAME = "landed_scratch"
#: Height (m) below which an episode ends as "landed".
LANDED_BELOW_Z_M = 0.8


@dataclasses.dataclass(frozen=True, eq=False)
class LandedScratchTask(hover.HoverTask):
    """:class:`~quadcopter_env.tasks.hover.HoverTask`, ending as ``"landed"`` below :data:`LANDED_BELOW_Z_M`."""


SETTINGS, WEIGHTS = LandedScratchTask, hover.RewardWeights
REWARD_TERMS, NUM_TERMS = hover.REWARD_TERMS, hover.NUM_TERMS
TERMINATION_REASONS = (*hover.TERMINATION_REASONS, "landed")
_LANDED = len(hover.TERMINATION_REASONS)
ROW, ROW_SIZE, STATE, STATE_SIZE = hover.ROW, hover.ROW_SIZE, hover.STATE, hover.STATE_SIZE
OBSERVATION, OBSERVATION_SIZE = hover.OBSERVATION, hover.OBSERVATION_SIZE
row, initial_s, reference_s = hover.row, hover.initial_s, hover.reference_s
observation_s, reward_terms_s = hover.observation_s, hover.reward_terms_s


@njit(cache=True, _nrt=False)
def terminal_s(row, state, x, tilt):
    code = hover.terminal_s(row, state, x, tilt)
    if code == 0 and x[2] < LANDED_BELOW_Z_M:
        return _LANDED
    return code
