"""Hooks into the runner's loop, for extras that are not training (rendered clips, custom logs).

A callback subclasses :class:`RunnerCallback` and overrides the hooks it needs; the runner is
given a list of them (``Runner(..., callbacks=[...])``) and calls every hook on the main rank of a
run with a run directory, where its logs are open (``runner.writer``, ``runner.wandb``), in list
order.  A callback reads the runner and its env and must not change them: a run trains, and
resumes, the same with or without its callbacks.
"""

from __future__ import annotations

from typing import Any


class RunnerCallback:
    """The hooks of :meth:`m2oe.core.learn.runner.Runner.learn`; each does nothing unless overridden."""

    def on_learn_start(self, runner: Any) -> None:
        """Once the logs are open, before the first iteration of this ``learn()`` call."""

    def on_step(self, runner: Any) -> None:
        """After every env step of a rollout (``runner.env`` holds the new state)."""

    def on_iteration_end(self, runner: Any, metrics: dict[str, float]) -> None:
        """After iteration ``runner.iteration`` is logged, with its metrics."""

    def on_learn_end(self, runner: Any) -> None:
        """When ``learn()`` ends (finished or stopped), before the logs close."""
