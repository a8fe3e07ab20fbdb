"""The learning-rate schedule of ``agents.train`` (saved in a run's ``model.zip`` by reference to this path)."""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class LearningRateSchedule:
    """SB3 learning-rate schedule: ``rate * progress_remaining ** power`` (progress runs from 1 to 0).

    ``constant`` keeps the rate, ``linear`` and ``quadratic`` anneal it to 0 at the end of the budget, so the
    last updates are small and the deterministic policy settles instead of wandering.
    """

    rate: float
    kind: str = "constant"

    KINDS = ("constant", "linear", "quadratic")

    def __post_init__(self) -> None:
        if self.kind not in self.KINDS:
            raise ValueError(f"learning-rate schedule must be one of {', '.join(self.KINDS)}, got {self.kind!r}")
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"learning_rate must be a positive number, got {self.rate!r}")

    def __call__(self, progress_remaining: float) -> float:
        power = self.KINDS.index(self.kind)
        return self.rate * max(0.0, progress_remaining) ** power
