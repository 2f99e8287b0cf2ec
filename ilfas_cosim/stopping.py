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


PARENT_ENV = "ILFAS_PARENT_PID"  # set by ``run`` for the nodes it starts


def follow_parent(period: float = 0.2) -> None:
    """Stop this process (SIGTERM, so its ``finally`` blocks run) once the process that
    started it, named in ``$ILFAS_PARENT_PID``, is gone: a node of ``run`` killed with -9
    must not sail on alone. The nodes run in sessions of their own (a Ctrl-C reaches them
    through ``run``), so no signal of the parent's death would reach them otherwise."""
    import os
    import threading
    import time

    parent = os.environ.get(PARENT_ENV)
    if not parent or not parent.isdigit():
        return

    def watch() -> None:
        while os.getppid() == int(parent):
            time.sleep(period)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="follow-parent", daemon=True).start()
