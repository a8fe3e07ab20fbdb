"""What the render and the replay draw around a task's episodes: a :class:`Scene`, from the task's ``scene`` hook
(:func:`quadcopter_env.registration.task_scene`)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """The views' frame of a task's episodes.

    ================  ==================================================================  ============
    field             meaning                                                             unit, frame
    ================  ==================================================================  ============
    ``centre_N``      ``(3,)`` where the views centre (the hover target, the path's centre)  m, N
    ``half_width_m``  ``(3,)`` half widths of the box the views frame (the flight volume)  m
    ``ground_z_m``    height of the ground drawn under it                                 m
    ================  ==================================================================  ============
    """

    centre_N: np.ndarray
    half_width_m: np.ndarray
    ground_z_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre_N", np.array(self.centre_N, dtype=np.float64).reshape(3))
        object.__setattr__(self, "half_width_m", np.broadcast_to(self.half_width_m, (3,)).astype(np.float64))
        object.__setattr__(self, "ground_z_m", float(self.ground_z_m))

    @property
    def size_m(self) -> float:
        """The largest half width (m): the scale the views draw their markers at."""
        return float(np.max(self.half_width_m))
