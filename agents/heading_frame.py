"""The heading frame: a policy that reads its observation turned about the vertical to the vehicle's own heading.

The dynamics are the same at every yaw, and the motor-speed and ``ctbr`` actions are of frame C, so a policy
that sees the frame-N blocks of its observation in the frame H of its heading (frame N turned by the yaw
``psi`` about ``n_z``) meets one problem where it met one per heading. It is told the heading as
``cos psi, sin psi`` (two entries after the observation) to steer the yaw to the target's.

==========================  ===========================================================================
quantity                    in frame H
==========================  ===========================================================================
``psi``                     the twist of ``R_NC`` about ``n_z``: ``atan2(R10 - R01, R00 + R11)``, defined at
                            every attitude but upside down (there ``cos psi, sin psi = 1, 0``)
``R_HC``                    ``Rz(-psi) R_NC``: rows 0 and 1 of ``R_NC`` turned, row 2 kept
frame-N vectors             ``Rz(-psi) x``: the observation's 3-vectors of frame N, as its layout declares
                            them (``Layout.frames``: the measurement's, the task's, the integral)
the rest                    as observed (frame C rates, the action history)
==========================  ===========================================================================

``policy_kwargs.heading_frame: true`` gives a ``HoverPolicy`` or ``MlpPolicy`` this input
(:class:`HeadingFrameExtractor`, actor and critic); it needs ``observation: rotation_matrix``. The exports
compute the same frame before the first layer (:func:`to_heading_frame`, the reference they are tested against).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from quadcopter_env.layout import Layout

#: Entries the heading frame appends to the observation: ``cos psi, sin psi``.
HEADING_SIZE = 2
#: Below this norm of ``(R00 + R11, R10 - R01)`` (upside down) the heading is taken as 0.
DEGENERATE_NORM = 1e-6


@dataclasses.dataclass(frozen=True)
class HeadingBlocks:
    """Where the heading frame reads: the first column of ``R_NC`` and of each frame-N vector."""

    rotation: int
    vectors: tuple[int, ...]

    @classmethod
    def of(cls, layout: Layout) -> HeadingBlocks:
        """The blocks of an observation layout; ``ValueError`` (one line) if it has no rotation matrix."""
        names = {name for name, width in layout.blocks if width}
        if "R_NC" not in names:
            raise ValueError(
                "policy_kwargs.heading_frame turns the observation's rotation matrix: set env.observation: "
                "rotation_matrix"
            )
        return cls(layout.offset("R_NC"), tuple(layout.offset(b) for b in layout.vectors_of("N")))

    def pairs(self) -> list[tuple[int, int]]:
        """The ``(x, y)`` columns each turn mixes: the rotation matrix's rows 0 and 1, column by column, and each
        frame-N vector's first two entries."""
        r = self.rotation
        return [(r + k, r + 3 + k) for k in range(3)] + [(v, v + 1) for v in self.vectors]

    def as_kwargs(self) -> dict[str, Any]:
        return {"rotation": self.rotation, "vectors": list(self.vectors)}


def to_heading_frame(obs: np.ndarray, blocks: HeadingBlocks) -> np.ndarray:
    """``obs`` ``(n, size)`` in frame H, ``cos psi, sin psi`` appended: ``(n, size + 2)``, float32 (NumPy)."""
    obs = np.asarray(obs, dtype=np.float32)
    r = blocks.rotation
    c, s = obs[:, r] + obs[:, r + 4], obs[:, r + 3] - obs[:, r + 1]
    norm = np.sqrt(c * c + s * s)
    flat = norm < DEGENERATE_NORM
    c = np.where(flat, np.float32(1), c / np.where(flat, np.float32(1), norm)).astype(np.float32)
    s = np.where(flat, np.float32(0), s / np.where(flat, np.float32(1), norm)).astype(np.float32)
    out = obs.copy()
    for i, j in blocks.pairs():
        out[:, i] = c * obs[:, i] + s * obs[:, j]
        out[:, j] = -s * obs[:, i] + c * obs[:, j]
    return np.concatenate([out, c[:, None], s[:, None]], axis=1)


def heading_extractor_class() -> type:
    """:class:`HeadingFrameExtractor`, defined on first use so that importing this module does not import torch."""
    global _EXTRACTOR
    if _EXTRACTOR is None:
        _EXTRACTOR = _define_extractor()
    return _EXTRACTOR


_EXTRACTOR: type | None = None


def __getattr__(name: str) -> Any:
    if name == "HeadingFrameExtractor":
        return heading_extractor_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _define_extractor() -> type:
    import gymnasium as gym
    import torch
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class HeadingFrameExtractor(BaseFeaturesExtractor):
        """SB3's features extractor of the heading frame: :func:`to_heading_frame` in torch."""

        def __init__(self, observation_space: gym.spaces.Box, rotation: int, vectors: list[int]) -> None:
            super().__init__(observation_space, int(observation_space.shape[0]) + HEADING_SIZE)
            self.rotation, self.vectors = int(rotation), [int(v) for v in vectors]
            first, second = zip(*HeadingBlocks(self.rotation, tuple(self.vectors)).pairs(), strict=True)
            self.register_buffer("first", torch.tensor(first), persistent=False)
            self.register_buffer("second", torch.tensor(second), persistent=False)

        @torch.no_grad()  # no parameter lies before it: nothing to differentiate
        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            r = self.rotation
            c, s = obs[:, r : r + 1] + obs[:, r + 4 : r + 5], obs[:, r + 3 : r + 4] - obs[:, r + 1 : r + 2]
            norm = torch.sqrt(c * c + s * s)
            flat = norm < DEGENERATE_NORM
            safe = torch.where(flat, torch.ones_like(norm), norm)
            c = torch.where(flat, torch.ones_like(c), c / safe)
            s = torch.where(flat, torch.zeros_like(s), s / safe)
            x, y = obs[:, self.first], obs[:, self.second]
            out = obs.clone()
            out[:, self.first] = c * x + s * y
            out[:, self.second] = -s * x + c * y
            return torch.cat([out, c, s], dim=1)

    HeadingFrameExtractor.__qualname__ = "HeadingFrameExtractor"  # pickled by reference, as HoverPolicy
    return HeadingFrameExtractor
