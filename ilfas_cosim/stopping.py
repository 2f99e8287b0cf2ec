"""Stop signals as Ctrl-C: ``kill`` and ``timeout`` send SIGTERM, whose default ends a
process at once, skipping the ``finally`` blocks that save a checkpoint, close a recording
or stop child processes. Raising KeyboardInterrupt instead runs them."""

from __future__ import annotations

import signal
from types import FrameType


class StopSignals:
    """Until :meth:`restore`, each of ``signals`` raises KeyboardInterrupt in the main
    thread; :attr:`received` is the last that did. Off the main thread it does nothing
    (signals belong to whoever owns that thread)."""

    def __init__(self, *signals: int) -> None:
        self.received: int | None = None
        self._previous: dict[int, object] = {}
        for sig in signals:
            try:
                self._previous[sig] = signal.signal(sig, self._stop)
            except ValueError:  # not the main thread
                break

    def _stop(self, signum: int, frame: FrameType | None) -> None:
        self.received = signum
        raise KeyboardInterrupt

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()
