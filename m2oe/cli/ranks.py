"""A CPU run on several cores: one process (a data-parallel rank) for each.

A CPU iteration is a Python loop of small torch ops around the simulator's steps; a second thread
in the same process gains little on them, a second process all of its core
(``bench/RESULTS.md``, "Threads on the CPU").  So ``m2oe train`` on the CPU runs a run of N
threads as R processes, the most (up to N) that share its worlds evenly, each with N // R threads
and ``--envs`` / R of the worlds.  The ranks average their gradients and observation statistics
over gloo (:mod:`m2oe.core.learn.distributed`) as ranks under ``torchrun`` do; unlike there,
``--envs`` counts the worlds of the whole run.  Rank 0 writes the run directory.

SIGINT and SIGTERM sent to this process reach every rank once (the ranks leave the terminal's
process group, so that a Ctrl-C is not delivered twice), and the ranks stop after the same
iteration with a checkpoint.  Ranks left waiting on one that failed are ended.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import multiprocessing.connection
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

FAILED_RANK_GRACE_S = 60.0  # how long the other ranks may take to notice a failed one and exit


def cpu_ranks(threads: int, envs: int) -> int:
    """How many processes a CPU run of ``threads`` threads and ``envs`` worlds trains in: the most,
    up to ``threads``, that split the worlds evenly."""
    return max(d for d in range(1, min(threads, envs) + 1) if envs % d == 0)


def run_processes(saved: dict[str, Any], threads: int, envs: int, resumed: Path | None) -> int:
    """How many processes a CPU run started here trains in: as many as its threads share its
    worlds evenly (``saved``: the resumed run's ``config.json``, which keeps its own)."""
    if not saved:
        return cpu_ranks(threads, envs)
    processes = int(saved.get("world_size", 1))
    if processes > 1 and not saved.get("train", {}).get("split_worlds", False):
        raise ValueError(
            f"--resume {str(resumed)!r}: the run was trained under torchrun in {processes} processes; "
            f"resume it the same way (torchrun --nproc-per-node {processes} -m m2oe.cli train --resume ...)"
        )
    return processes


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rank_main(args: argparse.Namespace, rank: int, ranks: int, port: int) -> None:
    """One rank: the sub-command again, in a process group of ``ranks``, on its share of the worlds."""
    from m2oe.cli import run_command

    os.setsid()  # out of the terminal's process group: the launcher forwards its signals
    os.environ.update(
        RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(ranks), MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port)
    )
    args.split_worlds = True
    sys.exit(run_command(args))


def _exit_status(code: int | None) -> int:
    """A process's exit code as a shell reports it (a signal's death as 128 + its number)."""
    return 1 if code is None else (128 - code if code < 0 else code)


def launch(args: argparse.Namespace, ranks: int) -> int:
    """Run the parsed ``m2oe train`` ``args`` in ``ranks`` processes; rank 0's exit status."""
    port = _free_port()
    spawn = mp.get_context("spawn")
    procs = [spawn.Process(target=_rank_main, args=(args, r, ranks, port), name=f"m2oe-rank{r}") for r in range(ranks)]

    def forward(signum: int, frame: Any) -> None:
        for p in procs:
            if p.pid is not None and p.exitcode is None:
                os.kill(p.pid, signum)

    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for p in procs:
            p.start()
        _wait(procs)
        return _exit_status(procs[0].exitcode)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for p in procs:
            if p.exitcode is None:
                p.kill()
            p.join()


def _wait(procs: list[Any]) -> None:
    """Until every rank has ended; once one has failed, the others get ``FAILED_RANK_GRACE_S`` to
    end on their own (a collective waiting on the failed rank never would) and are then killed."""
    running = list(procs)
    deadline = None
    while running:
        timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
        ready = multiprocessing.connection.wait([p.sentinel for p in running], timeout)
        if not ready:  # the grace is over
            for p in running:
                p.kill()
            deadline = time.monotonic() + FAILED_RANK_GRACE_S  # wait on for the kills
            continue
        for p in [p for p in running if p.sentinel in ready]:
            p.join()
            running.remove(p)
            if p.exitcode != 0 and deadline is None:
                deadline = time.monotonic() + FAILED_RANK_GRACE_S
