"""The error of ``agents.export``: a run folder, file, option or policy that cannot be exported."""

from __future__ import annotations


class ExportError(ValueError):
    """A run folder, file, option or policy that cannot be exported; the message is one line with the fix."""
