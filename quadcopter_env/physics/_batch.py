"""Run a compiled row kernel over arrays with any leading batch shape."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def apply_rows(kernel: Callable[..., None], out_width: int, *arrays: np.ndarray) -> np.ndarray:
    """Broadcast the leading axes of ``arrays``, run ``kernel(*rows, out)`` on 2-D views, restore the shape.

    Each array's last axis is its row width; ``out`` gets ``out_width`` columns.
    """
    arrays = tuple(np.asarray(a, dtype=np.float64) for a in arrays)
    lead = np.broadcast_shapes(*(a.shape[:-1] for a in arrays))
    rows = [np.ascontiguousarray(np.broadcast_to(a, (*lead, a.shape[-1]))).reshape(-1, a.shape[-1]) for a in arrays]
    out = np.empty((rows[0].shape[0], out_width))
    kernel(*rows, out)
    return out.reshape(*lead, out_width)
