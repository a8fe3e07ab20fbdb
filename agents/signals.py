"""Signals as a run's phases allow them: :class:`SignalGuard` turns SIGINT and SIGTERM into one
``KeyboardInterrupt`` where a phase may stop, and holds them while files are written."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any


class SignalGuard:
    """While active (``with guard:``), SIGINT and SIGTERM stop the work as ``KeyboardInterrupt``, once.

    SIGTERM (``timeout``, ``kill``, a job scheduler) thus stops a run as Ctrl-C does. Only the first signal
    raises; any later one, and any signal inside ``with guard.holding():``, is noted and waits, so a second
    Ctrl-C cannot tear the save that follows the first. Inside ``with guard.raising():`` (within a holding block)
    the first signal raises again, at once on entry if one was noted before: the phases a signal may stop are
    the raising blocks. ``received`` is the first signal (None: none came). Outside the main thread (where
    Python cannot set handlers) it does nothing.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: int | None = None
        self._holding = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> SignalGuard:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, old in self._previous.items():
            signal.signal(s, old)
        self._previous = {}

    @contextlib.contextmanager
    def holding(self) -> Iterator[None]:
        """Within the block, signals are noted, not raised."""
        with self._hold(True):
            yield

    @contextlib.contextmanager
    def raising(self) -> Iterator[None]:
        """Within the block the first signal raises ``KeyboardInterrupt`` (on entry, if it came before)."""
        with self._hold(False):
            if self.received is not None:
                raise KeyboardInterrupt
            yield

    @contextlib.contextmanager
    def _hold(self, holding: bool) -> Iterator[None]:
        before, self._holding = self._holding, holding
        try:
            yield
        finally:
            self._holding = before

    def _handle(self, signum: int, frame: Any) -> None:
        first = self.received is None
        if first:
            self.received = signum
        if self._holding or not first:  # the first signal interrupts; later ones wait for the save
            print("saving the run: it stops once its files are complete", file=sys.stderr, flush=True)
            return
        raise KeyboardInterrupt
