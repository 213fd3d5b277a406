"""Training statistics per morphology: what one iteration's rollout shows, and the windows of
finished episodes that rsl_rl-style logs average over.  The runner feeds them; the training log
(:mod:`m2oe.core.learn.log`) writes them."""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import torch

ROLLOUT_MEANS = ("reward", "gate_entropy", "lin_vel_error", "ang_vel_error")
"""Per-step means over an iteration's rollout, per morphology (``rollout/<name>/<morph>``)."""
ROLLOUT_COUNTS = ("episodes", "falls")
"""Counts over an iteration's rollout: episodes that ended, and those that ended other than by time-out."""


class MorphologyStatistics:
    """Per-morphology metrics: rollout means and counts of the current iteration, and finished-
    episode values over a sliding window.

    Rollout metrics accumulate on the device, step by step, and are read once per iteration: the
    step reward, M2oE's gate entropy, the tracking errors ``|v_x − v_x*|`` and ``|ω_z − ω_z*|``
    under the commands being trained on, and how many episodes ended and how many of them failed
    (the fall share).  Episode metrics (``return``, ``length``, ``lin_vel_mae``, ``ang_vel_mae``,
    ``reward/<term>`` — whatever the env reports in ``extras["finished"]``) are kept for the last
    ``window`` episodes of each morphology, as rsl_rl keeps its reward buffer.
    """

    def __init__(self, morph_names: list[str], morph_ids: torch.Tensor, window: int) -> None:
        self.morph_names = morph_names
        self.morph_ids = morph_ids
        self.window = window
        self.episodes: dict[str, dict[str, deque[float]]] = {name: {} for name in morph_names}
        rows = len(ROLLOUT_MEANS) + len(ROLLOUT_COUNTS)
        self._rollout_sums = torch.zeros(rows, len(morph_names), device=morph_ids.device)
        self._steps = 0
        counts = torch.bincount(morph_ids, minlength=len(morph_names)).to(self._rollout_sums.dtype)
        self._env_counts = counts.clamp_min(1.0)

    def add_step(
        self,
        rewards: torch.Tensor,
        gate_entropy_per_env: torch.Tensor | None,
        extras: dict[str, Any] | None = None,
        dones: torch.Tensor | None = None,
    ) -> None:
        """One env step: its rewards ``[E]``, gate entropies, and the env's extras and dones."""
        columns = [rewards, gate_entropy_per_env]
        errors = (extras or {}).get("tracking_error", {})
        columns += [errors.get("lin_vel"), errors.get("ang_vel")]
        if dones is not None:
            time_outs = (extras or {}).get("time_outs")
            failed = dones if time_outs is None else dones & ~time_outs
            columns += [dones, failed]
        else:
            columns += [None, None]
        for row, value in enumerate(columns):
            if value is not None:
                self._rollout_sums[row].index_add_(0, self.morph_ids, value.to(self._rollout_sums.dtype))
        self._steps += 1

    def add_finished(self, finished: dict[str, torch.Tensor]) -> None:
        env_ids = finished.get("env_ids")
        if env_ids is None or env_ids.numel() == 0:
            return
        morphs = self.morph_ids[env_ids].tolist()
        for key, values in finished.items():
            if key == "env_ids":
                continue
            for morph, value in zip(morphs, values.tolist()):
                buffers = self.episodes[self.morph_names[morph]]
                buffers.setdefault(key, deque(maxlen=self.window)).append(float(value))

    def rollout_totals(self) -> torch.Tensor:
        """``[len(ROLLOUT_MEANS) + len(ROLLOUT_COUNTS), n_morph]``: per-step means (rows of
        ``ROLLOUT_MEANS``), then counts summed over the rollout (rows of ``ROLLOUT_COUNTS``)."""
        n = len(ROLLOUT_MEANS)
        means = self._rollout_sums[:n] / (self._env_counts * max(self._steps, 1))
        return torch.cat([means, self._rollout_sums[n:]])

    def reset_rollout(self) -> None:
        self._rollout_sums.zero_()
        self._steps = 0

    def state_dict(self) -> dict[str, dict[str, list[float]]]:
        return {m: {k: list(v) for k, v in d.items()} for m, d in self.episodes.items()}

    def load_state_dict(self, state: dict[str, dict[str, list[float]]]) -> None:
        self.episodes = {m: {k: deque(v, maxlen=self.window) for k, v in state[m].items()} for m in self.morph_names}


def merged_episode_means(per_rank: list[dict[str, dict[str, list[float]]]], morph_names: list[str]) -> dict[str, float]:
    """``episode/<metric>/<morph>`` means over every rank's windows."""
    out: dict[str, float] = {}
    for morph in morph_names:
        keys = sorted({k for rank in per_rank for k in rank[morph]})
        for key in keys:
            values = [v for rank in per_rank for v in rank[morph].get(key, [])]
            out[f"episode/{key}/{morph}"] = sum(values) / len(values) if values else math.nan
    return out
