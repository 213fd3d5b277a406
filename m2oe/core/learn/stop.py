"""Clean stops of a training run: a signal asks the loop to finish its iteration first; a deadline
or a run of non-finite updates ends it too, and the exit status says why."""

from __future__ import annotations

import signal
import threading
import time
from typing import Any

import torch

from m2oe.core.learn.distributed import Distributed

MAX_NONFINITE_UPDATES = 3
NONFINITE_STOP = "non-finite updates"  # how a stop reason for them begins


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


def stop_reason(
    signals: StopSignals,
    deadline: float | None,
    max_minutes: float | None,
    nonfinite_run: int,
    dist: Distributed,
    device: torch.device,
) -> str | None:
    """Why to stop after this iteration (agreed by every rank), or None to go on.  Updates that
    refuse non-finite steps ``MAX_NONFINITE_UPDATES`` iterations in a row stop the run; the
    checkpoint written then is checked finite in full, as every checkpoint is."""
    if nonfinite_run >= MAX_NONFINITE_UPDATES:  # the losses, hence this count, agree on every rank
        return (
            f"{NONFINITE_STOP}: the PPO update refused a non-finite loss or gradient in {nonfinite_run} "
            "iterations in a row (see policy/nonfinite_steps); the checkpoint written now was checked finite "
            "in full (weights, optimizer state, learning rate, normalizer, env and RNG state); look for "
            "non-finite observations or rewards, or lower ppo.learning_rate"
        )
    local = signals.received is not None or (deadline is not None and time.monotonic() >= deadline)
    if float(dist.all_reduce_sum(torch.tensor(float(local), device=device))) == 0.0:
        return None
    if signals.received is not None:
        return f"{signals.received} received"
    if deadline is not None and time.monotonic() >= deadline:
        return f"--max-minutes {max_minutes:g} reached"
    return "another rank asked to stop"


def stop_status(reason: str | None) -> int:
    """The exit status of a run that ended for ``reason``: 0 when it finished or reached
    ``--max-minutes``, 128 + the signal's number when SIGINT (130) or SIGTERM (143) stopped it, as
    a shell reports a process that signal ended, so that a script can tell a stopped run from a
    finished one (the checkpoint and report are written either way); 1 when non-finite updates
    stopped it."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        if reason is not None and reason.startswith(signum.name):
            return 128 + int(signum)
    if reason is not None and reason.startswith(NONFINITE_STOP):
        return 1
    return 0
