"""The machine a benchmark ran on, printed with its figures: timings here are only comparable at a known load."""

from __future__ import annotations

import os
import platform
from typing import Any


def load_average() -> float:
    """The 1-minute load average now."""
    return round(os.getloadavg()[0], 2)


def machine(load_before: float) -> dict[str, Any]:
    """Python, CPUs and the 1-minute load average before the measurement (``load_before``) and now, after it."""
    return {
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_average_1min_before": load_before,
        "load_average_1min_after": load_average(),
    }
