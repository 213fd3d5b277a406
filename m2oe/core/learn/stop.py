"""Clean stops of a training run: a signal asks the loop to finish its iteration first."""

from __future__ import annotations

import signal
import threading
from typing import Any


class StopSignals:
    """While active, SIGINT and SIGTERM ask the training loop to stop after the current iteration
    (``received`` names the signal) instead of raising inside a simulator call; a second SIGINT
    raises ``KeyboardInterrupt`` as usual.  Outside the main thread it does nothing."""

    def __init__(self) -> None:
        self.received: str | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.received is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.received = signal.Signals(signum).name
        print(f"\n{self.received}: stopping after this iteration (checkpoint and report follow)", flush=True)

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
