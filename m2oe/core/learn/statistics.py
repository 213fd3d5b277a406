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
    ``window`` episodes of each morphology, as rsl_rl keeps its reward buffer; they wait on the
    device until :meth:`state_dict` reads them, once per iteration, so that a rollout step never
    waits for the host.
    """

    def __init__(self, morph_names: list[str], morph_ids: torch.Tensor, window: int) -> None:
        self.morph_names = morph_names
        self.morph_ids = morph_ids
        self.window = window
        self.episodes: dict[str, dict[str, deque[float]]] = {name: {} for name in morph_names}
        self._pending: list[dict[str, torch.Tensor]] = []  # finished-episode values of steps not yet read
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
        """Keep one step's ``extras["finished"]`` (a ``mask`` ``[E]`` and values ``[E]``, valid
        where it is set) on the device; the episodes join the windows at :meth:`state_dict`."""
        if "mask" in finished:
            self._pending.append(dict(finished))

    def _flush(self) -> None:
        """Move the kept steps' episodes into the windows, in the order they ended (step by step,
        env by env): two copies to the host for a whole iteration rather than one per step."""
        if not self._pending:
            return
        keys = [k for k in self._pending[0] if k != "mask"]
        ended = torch.stack([p["mask"] for p in self._pending]).cpu()  # [T, E]
        values = torch.stack([torch.stack([p[k] for k in keys], dim=1) for p in self._pending]).cpu()  # [T, E, K]
        self._pending.clear()
        steps, envs = ended.nonzero(as_tuple=True)
        values, morphs = values[steps, envs], self.morph_ids.cpu()[envs]
        for i, name in enumerate(self.morph_names):
            rows = values[morphs == i].tolist()
            if not rows:
                continue  # a morphology's windows start with its first episode
            for k, key in enumerate(keys):
                self.episodes[name].setdefault(key, deque(maxlen=self.window)).extend(row[k] for row in rows)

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
        """The windows of finished-episode values, per morphology and metric (read on the host)."""
        self._flush()
        return {m: {k: list(v) for k, v in d.items()} for m, d in self.episodes.items()}

    def load_state_dict(self, state: dict[str, dict[str, list[float]]]) -> None:
        self._pending.clear()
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
