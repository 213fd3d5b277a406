"""The on-policy runner: it owns the loop (collect · update · log · checkpoint), as rsl_rl's does.

Training is group-based: the env holds every morphology, one rollout batch holds all of them,
and one PPO update serves them all.  Every metric is also reported per morphology, read off the
env's ``morph_ids``.  The runner takes any env with the :class:`m2oe.core.task.env.MultiMorphEnv`
interface; it never touches a simulator.

A run directory holds ``config.json``, ``progress.csv`` (one row per iteration), TensorBoard
events, ``model_<iteration>.pt`` checkpoints and, at the end, ``report.md``.  Resuming from a
checkpoint restores weights, optimizer, normalizer, learning rate, iteration, the RNG states, the
env's state when it offers ``state_dict()``, and the observation the run was about to act on, so
the resumed run repeats the uninterrupted one bit for bit (on CPU).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import random
import signal
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from m2oe.core.learn.checkpoint import (
    atomic_torch_save,
    atomic_write_text,
    capture_rng_state,
    check_compatible,
    checkpoint_path,
    load_checkpoint,
    prune_checkpoints,
    restore_rng_state,
)
from m2oe.core.learn.config import POLICY_KINDS, PolicyConfig, PPOConfig, RunnerConfig, to_dict
from m2oe.core.learn.distributed import Distributed
from m2oe.core.learn.normalizer import ObservationNormalizer
from m2oe.core.learn.policies import build_actor_critic, gate_entropy, policy_spec
from m2oe.core.learn.ppo import PPO
from m2oe.core.learn.storage import RolloutStorage

OBS_FIELDS = ("tokens", "general", "mask", "critic")


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _to_cpu(obj: Any) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: _to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_to_cpu(v) for v in obj)
    return obj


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

    def add_step(self, rewards: torch.Tensor, gate_entropy_per_env: torch.Tensor | None,
                 extras: dict[str, Any] | None = None, dones: torch.Tensor | None = None) -> None:  # fmt: skip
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


class CsvLog:
    """``progress.csv``: one row per iteration.  Columns are the union of every row's keys; when a
    new one appears (a reward term first reported), the file is rewritten with the wider header."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[dict[str, Any]] = []
        self.columns: list[str] = []

    def resume(self, up_to_iteration: int) -> None:
        """Reload the rows of a resumed run, dropping those after the checkpoint's iteration."""
        if not self.path.exists():
            return
        with self.path.open(newline="") as f:
            reader = csv.DictReader(f)
            self.columns = list(reader.fieldnames or [])
            self.rows = [r for r in reader if int(r["iteration"]) <= up_to_iteration]
        self._rewrite()

    def append(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        new = [k for k in row if k not in self.columns]
        if new or not self.path.exists():
            self.columns += new
            self._rewrite()
            return
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, self.columns, restval="").writerow(row)

    def _rewrite(self) -> None:
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, self.columns, restval="")
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_text(self.path, buffer.getvalue())


def _cell(row: dict[str, Any], key: str) -> float:
    value = row.get(key)
    return math.nan if value is None or value == "" else float(value)


def window_summary(rows: list[dict[str, Any]], morph: str) -> dict[str, float]:
    """Over consecutive iterations ``rows``: per-step rollout reward and tracking errors (means of
    the iterations' means) and the fall share (falls / ended episodes, NaN if none ended)."""
    out = {name: float(np.nanmean([_cell(r, f"rollout/{name}/{morph}") for r in rows]))
           for name in ("reward", "lin_vel_error", "ang_vel_error")}  # fmt: skip
    episodes = float(np.nansum([_cell(r, f"rollout/episodes/{morph}") for r in rows]))
    falls = float(np.nansum([_cell(r, f"rollout/falls/{morph}") for r in rows]))
    out["episodes"] = episodes
    out["fall_share"] = falls / episodes if episodes > 0 else math.nan
    return out


def _span(rows: list[dict[str, Any]]) -> str:
    return f"{int(rows[0]['iteration'])}–{int(rows[-1]['iteration'])}"


def training_report(rows: list[dict[str, Any]], morph_names: list[str], title: str, window: int | None = None) -> str:
    """Markdown: per morphology, the first and the last ``window`` iterations compared (default a
    third of the run, at most 10): per-step rollout reward, tracking errors at the commands being
    trained on, and the share of ended episodes that failed.  Whole windows, not episode returns,
    so that short runs and random initial episode lengths do not flatter the result."""
    if not rows:
        return f"# {title}\n\nNo iteration ran.\n"
    w = window or max(1, min(10, len(rows) // 3))
    first, last = rows[:w], rows[-w:]
    lines = [f"# {title}", "",
             f"First iterations {_span(first)} vs last iterations {_span(last)} ({w} each); rollout means per "
             "control step under the training commands; fall share = episodes ended by a failure / episodes ended.",
             "", "| morphology | metric | first | last | change |", "|---|---|---|---|---|"]  # fmt: skip
    verdicts = []
    for morph in morph_names:
        a, b = window_summary(first, morph), window_summary(last, morph)
        for key, label in (("reward", "reward per step"), ("lin_vel_error", "|v_x − v_x*| (m/s)"),
                           ("ang_vel_error", "|ω_z − ω_z*| (rad/s)"), ("fall_share", "fall share")):  # fmt: skip
            lines.append(f"| {morph} | {label} | {a[key]:.4g} | {b[key]:.4g} | {b[key] - a[key]:+.4g} |")
        lines.append(f"| {morph} | episodes ended | {a['episodes']:.0f} | {b['episodes']:.0f} | |")
        rose = b["reward"] > a["reward"]
        falls_ok = not (b["fall_share"] > a["fall_share"])  # NaN (no episode ended) is not a rise
        verdicts.append(f"- {morph}: per-step reward {'rose' if rose else 'did not rise'} "
                        f"({a['reward']:.4g} → {b['reward']:.4g}); fall share "
                        f"{'did not rise' if falls_ok else 'rose'} ({a['fall_share']:.3g} → {b['fall_share']:.3g})")
    return "\n".join(lines + ["", *verdicts]) + "\n"


class Runner:
    """PPO on one multi-morphology env: ``learn()`` trains, ``save()``/``load()`` checkpoint."""

    def __init__(
        self,
        env: Any,
        policy_cfg: PolicyConfig,
        ppo_cfg: PPOConfig,
        runner_cfg: RunnerConfig,
        run_dir: Path | str | None = None,
        dist: Distributed | None = None,
        extra_config: dict[str, Any] | None = None,
    ) -> None:
        self.env = env
        self.policy_cfg, self.ppo_cfg, self.cfg = policy_cfg, ppo_cfg, runner_cfg
        self.dist = dist or Distributed()
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.device = torch.device(env.device)
        self.morph_names = list(env.morph_names)
        seed_everything(runner_cfg.seed + self.dist.rank)

        self.obs = env.reset()
        critic_dim = 0 if self.obs.critic is None else int(self.obs.critic.shape[-1])
        self.dims = {
            "max_modules": int(env.max_modules),
            "module_obs_dim": int(env.module_obs_dim),
            "general_obs_dim": int(env.general_obs_dim),
            "action_dim": int(env.module_action_dim),
            "critic_obs_dim": critic_dim,
        }
        self.policy = build_actor_critic(policy_cfg, **self.dims).to(self.device)
        self.dist.broadcast_module(self.policy)
        self.normalizer = (
            ObservationNormalizer(env.module_obs_dim, env.general_obs_dim, critic_dim).to(self.device)
            if runner_cfg.empirical_normalization
            else None
        )
        self.ppo = PPO(self.policy, ppo_cfg, self.dist)
        self.storage = RolloutStorage(
            runner_cfg.num_steps_per_env, env.num_envs, env.max_modules, env.module_obs_dim,
            env.general_obs_dim, env.module_action_dim, critic_dim, self.device,
        )  # fmt: skip
        self.stats = MorphologyStatistics(self.morph_names, env.morph_ids.to(self.device), runner_cfg.episode_window)
        self.iteration = 0
        self.extra_config = extra_config or {}
        self.csv = CsvLog(self.run_dir / "progress.csv") if self.run_dir is not None else None
        self.writer: Any = None  # TensorBoard's SummaryWriter, opened by learn() on the main rank
        self.stop_reason: str | None = None  # why the last learn() ended early, if it did

    # --- the loop -----------------------------------------------------------------------------
    def _normalized(self, obs: Any, update: bool) -> Any:
        if self.normalizer is None:
            return obs
        if update:
            self.normalizer.update(obs, self.dist.all_reduce_sum)
        return self.normalizer(obs)

    @torch.no_grad()
    def collect(self) -> dict[str, float]:
        """Fill the storage with ``num_steps_per_env`` steps of every env and compute GAE."""
        nonfinite = 0
        gamma = self.ppo_cfg.gamma
        for _ in range(self.cfg.num_steps_per_env):
            obs = self._normalized(self.obs, update=True)
            actions, log_prob, value, mean, out = self.policy.act(obs)
            self.obs, rewards, dones, extras = self.env.step(actions)
            rewards = rewards.to(torch.float32)
            entropy = None if out.gates is None else gate_entropy(out.gates, obs.mask)
            self.stats.add_step(rewards, entropy, extras, dones)
            self.stats.add_finished(extras.get("finished", {}))
            nonfinite = nonfinite + extras.get("nonfinite_resets", 0)
            time_outs = extras.get("time_outs")
            if time_outs is not None:  # a timeout is not a terminal state: bootstrap its value
                rewards = rewards + gamma * value * time_outs.to(rewards.dtype)
            self.storage.add(obs, actions, log_prob, value, mean, rewards, dones)
        last = self._normalized(self.obs, update=False)
        last_values = self.policy.critic(last.tokens, last.general, last.mask, last.critic)
        self.storage.compute_returns(last_values, gamma, self.ppo_cfg.lam)
        nonfinite = torch.as_tensor(nonfinite, dtype=torch.float32, device=self.device)
        return {"env/nonfinite_resets": float(self.dist.all_reduce_sum(nonfinite))}

    def iterate(self) -> dict[str, float]:
        """One PPO iteration: collect, update; returns this iteration's metrics (all ranks agree)."""
        t0 = time.perf_counter()
        metrics = self.collect()
        t1 = time.perf_counter()
        losses = self.ppo.update(self.storage)
        self.storage.clear()
        t2 = time.perf_counter()
        self.iteration += 1

        totals = self.stats.rollout_totals()
        n = len(ROLLOUT_MEANS)
        rollout = torch.cat([self.dist.all_reduce_mean(totals[:n]), self.dist.all_reduce_sum(totals[n:])]).tolist()
        self.stats.reset_rollout()
        steps = self.cfg.num_steps_per_env * self.env.num_envs * self.dist.world_size
        metrics.update(
            {
                "iteration": float(self.iteration),
                "total_steps": float(self.iteration * steps),
                "perf/fps": steps / (t2 - t0),
                "perf/collect_s": t1 - t0,
                "perf/update_s": t2 - t1,
            }
        )
        metrics.update({f"loss/{k}": v for k, v in losses.items() if k not in ("kl", "learning_rate", "action_std")})
        metrics.update({f"policy/{k}": losses[k] for k in ("kl", "learning_rate", "action_std") if k in losses})
        for i, morph in enumerate(self.morph_names):
            for row, name in enumerate(ROLLOUT_MEANS + ROLLOUT_COUNTS):
                if name != "gate_entropy":
                    metrics[f"rollout/{name}/{morph}"] = rollout[row][i]
                elif policy_spec(self.policy_cfg.kind).has_gates:
                    metrics[f"gate/entropy/{morph}"] = rollout[row][i]
        metrics.update(merged_episode_means(self.dist.all_gather_object(self.stats.state_dict()), self.morph_names))
        return metrics

    def learn(self, max_iterations: int | None = None, max_minutes: float | None = None) -> list[dict[str, Any]]:
        """Train until iteration ``max_iterations`` (default: the config's), from wherever the run
        is (a resumed run continues); checkpoints every ``save_interval`` iterations and at the end.

        The run also ends, cleanly, after the iteration during which ``max_minutes`` of wall-clock
        time have passed, or after the iteration during which SIGINT (Ctrl-C) or SIGTERM arrived:
        it then writes a checkpoint and the report as at the end, so ``--resume`` continues it.
        A second Ctrl-C interrupts at once.  Returns the metrics of every iteration this call ran.
        """
        target = max_iterations if max_iterations is not None else self.cfg.max_iterations
        main = self.dist.is_main and self.run_dir is not None
        if main:
            self._open_logs()
            print(self.parameter_summary())
        deadline = None if max_minutes is None else time.monotonic() + 60.0 * max_minutes
        bar = tqdm(total=target, initial=self.iteration, disable=not self.dist.is_main, desc="train", unit="it")
        rows: list[dict[str, Any]] = []
        self.stop_reason = None
        with StopSignals() as signals:
            while self.iteration < target:
                metrics = self.iterate()
                rows.append(metrics)
                if main:
                    self._log(metrics)
                returns = [metrics.get(f"rollout/reward/{m}", math.nan) for m in self.morph_names]
                bar.set_postfix({m: f"{r:.3f}" for m, r in zip(self.morph_names, returns)}, refresh=False)
                bar.update(1)
                self.stop_reason = self._stop_reason(signals, deadline, max_minutes)
                end = self.iteration == target or self.stop_reason is not None
                if self.run_dir is not None and (self.iteration % self.cfg.save_interval == 0 or end):
                    self.save(checkpoint_path(self.run_dir, self.iteration))
                    if self.dist.is_main:
                        prune_checkpoints(self.run_dir, self.cfg.keep_checkpoints)
                if self.stop_reason is not None:
                    break
        bar.close()
        if self.stop_reason is not None and self.dist.is_main:
            print(f"stopped after iteration {self.iteration}: {self.stop_reason}")
        if main:
            self.writer.close()
            self.write_report()
        return rows

    def _stop_reason(self, signals: "StopSignals", deadline: float | None, max_minutes: float | None) -> str | None:
        """Why to stop after this iteration (agreed by every rank), or None to go on."""
        local = signals.received is not None or (deadline is not None and time.monotonic() >= deadline)
        flag = torch.tensor(float(local), device=self.device)
        if float(self.dist.all_reduce_sum(flag)) == 0.0:
            return None
        if signals.received is not None:
            return f"{signals.received} received"
        if deadline is not None and time.monotonic() >= deadline:
            return f"--max-minutes {max_minutes:g} reached"
        return "another rank asked to stop"

    # --- logging ------------------------------------------------------------------------------
    def parameter_summary(self) -> str:
        """The parameter counts of all three actors for this env's M_max (the paper matches them)."""
        with torch.random.fork_rng(devices=[]):  # building the models must not move the run's RNG
            actors = {
                kind: build_actor_critic(dataclasses.replace(self.policy_cfg, kind=kind), **self.dims)
                for kind in POLICY_KINDS
            }
        counts = {kind: model.actor_parameter_count() for kind, model in actors.items()}
        listed = " | ".join(f"{k} {n:,}" for k, n in counts.items())
        return (
            f"actor parameters (M_max={self.dims['max_modules']}): {listed}; training {self.policy_cfg.kind} "
            f"(critic {self.policy.critic_parameter_count():,})"
        )

    def config_dict(self) -> dict[str, Any]:
        return {
            "policy": to_dict(self.policy_cfg),
            "ppo": to_dict(self.ppo_cfg),
            "runner": to_dict(self.cfg),
            "morph_names": self.morph_names,
            "dims": self.dims,
            "num_envs": int(self.env.num_envs),
            "world_size": self.dist.world_size,
            **self.extra_config,
        }

    def _open_logs(self) -> None:
        # Imported here: TensorBoard takes a second to import, and only the main rank with a run
        # directory writes events.
        from torch.utils.tensorboard import SummaryWriter

        assert self.run_dir is not None and self.csv is not None
        self.run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.run_dir / "config.json", json.dumps(self.config_dict(), indent=2) + "\n")
        self.csv.resume(self.iteration)
        self.writer = SummaryWriter(str(self.run_dir), purge_step=self.iteration + 1 if self.iteration else None)

    def _log(self, metrics: dict[str, float]) -> None:
        assert self.csv is not None
        for key, value in metrics.items():
            if key != "iteration" and math.isfinite(value):
                self.writer.add_scalar(key, value, self.iteration)
        self.csv.append({k: (int(v) if k == "iteration" else v) for k, v in metrics.items()})

    def write_report(self) -> str:
        """``report.md``: per-morphology return and tracking errors, first vs last iteration."""
        assert self.run_dir is not None and self.csv is not None
        report = training_report(self.csv.rows, self.morph_names, f"Training report: {self.policy_cfg.kind}")
        atomic_write_text(self.run_dir / "report.md", report)
        print(report)
        return report

    # --- checkpoints --------------------------------------------------------------------------
    def _local_state(self) -> dict[str, Any]:
        """What differs between ranks: RNGs, the env, the pending observation, episode windows."""
        env_state = self.env.state_dict() if hasattr(self.env, "state_dict") else None
        return _to_cpu(
            {
                "rng": capture_rng_state(),
                "env": env_state,
                "obs": {f: getattr(self.obs, f) for f in OBS_FIELDS},
                "episodes": self.stats.state_dict(),
            }
        )

    def save(self, path: Path | str) -> None:
        """Write a checkpoint (collective under torch.distributed: every rank must call it)."""
        local_states = self.dist.all_gather_object(self._local_state())
        if not self.dist.is_main:
            return
        atomic_torch_save(
            {
                "iteration": self.iteration,
                "policy_kind": self.policy_cfg.kind,
                "policy_config": to_dict(self.policy_cfg),
                "morph_names": self.morph_names,
                "dims": self.dims,
                "model": self.policy.state_dict(),
                "normalizer": None if self.normalizer is None else self.normalizer.state_dict(),
                "ppo": self.ppo.state_dict(),
                "world_size": self.dist.world_size,
                "local_states": local_states,
            },
            path,
        )

    def load(self, path: Path | str) -> None:
        """Continue from a checkpoint of a run with the same policy and morphologies."""
        ckpt = load_checkpoint(path)
        check_compatible(ckpt, self.policy_cfg, self.morph_names, path)
        if ckpt["world_size"] != self.dist.world_size:
            raise ValueError(
                f"checkpoint {path} was written by {ckpt['world_size']} process(es), "
                f"but this run has {self.dist.world_size}; resume with the same number"
            )
        self.policy.load_state_dict(ckpt["model"])
        if (ckpt["normalizer"] is None) != (self.normalizer is None):
            raise ValueError(
                f"checkpoint {path} has empirical_normalization={ckpt['normalizer'] is not None}, "
                f"but this run has {self.normalizer is not None}"
            )
        if self.normalizer is not None:
            self.normalizer.load_state_dict(ckpt["normalizer"])
        self.ppo.load_state_dict(ckpt["ppo"])
        self.iteration = int(ckpt["iteration"])
        local = ckpt["local_states"][self.dist.rank]
        self.stats.load_state_dict(local["episodes"])
        if local["env"] is not None and hasattr(self.env, "load_state_dict"):
            self.env.load_state_dict(local["env"])
            saved = {f: None if v is None else v.to(self.device) for f, v in local["obs"].items()}
            self.obs = dataclasses.replace(self.obs, **saved)
        else:  # the env cannot be restored: start fresh episodes (not bit-exact, but sound)
            self.obs = self.env.reset()
        restore_rng_state(local["rng"])
