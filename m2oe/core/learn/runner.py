"""The on-policy runner: it owns the loop (collect · update · log · checkpoint), as rsl_rl's does.

Training is group-based: the env holds every morphology, one rollout batch holds all of them,
and one PPO update serves them all.  Every metric is also reported per morphology, read off the
env's ``morph_ids``.  The runner takes any env with the :class:`m2oe.core.task.env.MultiMorphEnv`
interface; it never touches a simulator.  An env that offers ``robot_blocks`` (its robots in
consecutive blocks of one morphology) gets minibatches stratified by block, which the token
policies evaluate without padding.

A run directory holds ``config.json``, ``progress.csv`` (one row per iteration), TensorBoard
events, ``model_<iteration>.pt`` checkpoints and, at the end, ``report.md``; with the ``wandb``
logger the W&B run's id in ``wandb_run.json`` (:mod:`m2oe.core.learn.wandb_log`).  Extras such as
rendered clips hook into the loop as callbacks (:mod:`m2oe.core.learn.callbacks`).  Resuming from a
checkpoint restores weights, optimizer, normalizer, learning rate, iteration, the RNG states, the
env's state when it offers ``state_dict()``, and the observation the run was about to act on, so
the resumed run repeats the uninterrupted one bit for bit (on CPU).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import random
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from tqdm import tqdm

from m2oe.core.io import atomic_torch_save, atomic_write_text
from m2oe.core.learn.callbacks import RunnerCallback
from m2oe.core.learn.checkpoint import (
    NonFiniteStateError,
    capture_rng_state,
    check_compatible,
    checkpoint_path,
    holds_run,
    load_checkpoint,
    network_dims,
    nonfinite_entry,
    prune_checkpoints,
    restore_rng_state,
)
from m2oe.core.learn.config import PPOConfig, RunnerConfig, to_dict
from m2oe.core.learn.distributed import Distributed
from m2oe.core.learn.log import CsvLog, training_report
from m2oe.core.learn.normalizer import ObservationNormalizer
from m2oe.core.learn.policies import (
    POLICIES,
    PolicyConfig,
    build_actor_critic,
    gate_entropy,
    policy_config,
    policy_spec,
)
from m2oe.core.learn.ppo import PPO, noise_cap
from m2oe.core.learn.statistics import ROLLOUT_COUNTS, ROLLOUT_MEANS, MorphologyStatistics, merged_episode_means
from m2oe.core.learn.stop import StopSignals, stop_reason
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
        callbacks: Sequence[RunnerCallback] = (),
    ) -> None:
        self.env = env
        self.policy_cfg, self.ppo_cfg, self.cfg = policy_cfg, ppo_cfg, runner_cfg
        self.dist = dist or Distributed()
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.device = torch.device(env.device)
        self.morph_names = list(env.morph_names)
        if runner_cfg.threads is not None:  # the run's, shared by its processes
            torch.set_num_threads(max(1, runner_cfg.threads // self.dist.world_size))
        seed_everything(runner_cfg.seed + self.dist.rank)

        self.obs = env.reset()
        critic_dim = 0 if self.obs.critic is None else int(self.obs.critic.shape[-1])
        self.dims = {
            "max_modules": int(env.max_modules),
            "module_obs_dim": int(env.module_obs_dim),
            "general_obs_dim": int(env.general_obs_dim),
            "action_dim": int(env.module_action_dim),
            "critic_obs_dim": critic_dim,
            **(env.layout.dims() if hasattr(env, "layout") else {}),
        }
        self.policy = build_actor_critic(policy_cfg, **network_dims(self.dims)).to(self.device)
        self.dist.broadcast_module(self.policy)
        obs_dims = (env.module_obs_dim, env.general_obs_dim, critic_dim)
        self.normalizer = (
            ObservationNormalizer(*obs_dims).to(self.device) if runner_cfg.empirical_normalization else None
        )
        self.ppo = PPO(self.policy, ppo_cfg, self.dist)
        self.storage = RolloutStorage(
            runner_cfg.num_steps_per_env,
            env.num_robots,
            env.max_modules,
            env.module_obs_dim,
            env.general_obs_dim,
            env.module_action_dim,
            critic_dim,
            self.device,
            robot_blocks=getattr(env, "robot_blocks", None),  # minibatches by morphology block, if offered
        )
        self.stats = MorphologyStatistics(self.morph_names, env.morph_ids.to(self.device), runner_cfg.episode_window)
        self.iteration = 0
        self.extra_config = extra_config or {}
        self.csv = CsvLog(self.run_dir / "progress.csv") if self.run_dir is not None else None
        self.writer: Any = None  # TensorBoard's SummaryWriter, opened by learn() on the main rank
        self.wandb: Any = None  # the W&B run (runner.logger "wandb"), opened by learn() on the main rank
        self.callbacks = list(callbacks)
        self._hooked: list[RunnerCallback] = []  # the callbacks while learn() runs on the main rank
        self.stop_reason: str | None = None  # why the last learn() ended early, if it did

    # --- the loop -----------------------------------------------------------------------------
    def _observed(self, obs: Any, pending: torch.Tensor | None) -> Any:
        """``obs`` merged into the statistics, then normalized; under DDP its statistics are also
        added to ``pending``, the rollout's sum that the ranks merge at its end."""
        if self.normalizer is None:
            return obs
        stats = self.normalizer.batch_stats(obs)
        self.normalizer.merge(stats)
        if pending is not None:
            pending += stats
        return self.normalizer(obs)

    @torch.no_grad()
    def collect(self) -> dict[str, float]:
        """Fill the storage with ``num_steps_per_env`` steps of every env and compute GAE."""
        counts = {"nonfinite_resets": 0, "nonfinite_actions": 0, "limited_targets": 0}  # summed on the device
        gamma = self.ppo_cfg.gamma
        synced = self.normalizer is not None and self.dist.enabled
        start = copy.deepcopy(self.normalizer.state_dict()) if synced else None  # the statistics every rank shares
        pending = torch.zeros_like(self.normalizer.batch_stats(self.obs)) if synced else None
        for _ in range(self.cfg.num_steps_per_env):
            obs = self._observed(self.obs, pending)
            actions, log_prob, value, mean, out = self.policy.act(obs)
            self.obs, rewards, dones, extras = self.env.step(actions)
            for callback in self._hooked:
                callback.on_step(self)
            rewards = rewards.to(torch.float32)
            entropy = None if out.gates is None else gate_entropy(out.gates, obs.mask)
            self.stats.add_step(rewards, entropy, extras, dones)
            self.stats.add_finished(extras.get("finished", {}))
            for key in counts:
                counts[key] = counts[key] + torch.as_tensor(extras.get(key, 0), device=self.device).sum()
            time_outs = extras.get("time_outs")
            if time_outs is not None:  # a timeout is not a terminal state: bootstrap its value
                rewards = rewards + gamma * value * time_outs.to(rewards.dtype)
            self.storage.add(obs, actions, log_prob, value, mean, rewards, dones)
        last = self.obs if self.normalizer is None else self.normalizer(self.obs)
        last_values = self.policy.critic(last.tokens, last.general, last.mask, last.critic)
        self.storage.compute_returns(last_values, gamma, self.ppo_cfg.lam)
        if synced:  # every rank's rollout, merged alike on every rank
            self.normalizer.load_state_dict(start)
            self.normalizer.merge(self.dist.all_reduce_sum(pending))
        totals = self.dist.all_reduce_sum(
            torch.stack([torch.as_tensor(v, device=self.device) for v in counts.values()]).to(torch.float32)
        ).tolist()
        return {f"env/{key}": total for key, total in zip(counts, totals)}

    def iterate(self) -> dict[str, float]:
        """One PPO iteration: collect, update; returns this iteration's metrics (all ranks agree)."""
        cap = noise_cap(self.ppo_cfg, self.policy_cfg.init_noise_std, self.iteration / self.cfg.max_iterations)
        if cap is not None:
            self.ppo.cap_noise(cap)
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
        steps = self.cfg.num_steps_per_env * self.env.num_robots * self.dist.world_size
        metrics.update(
            {
                "iteration": float(self.iteration),
                "total_steps": float(self.iteration * steps),
                "perf/fps": steps / (t2 - t0),
                "perf/collect_s": t1 - t0,
                "perf/update_s": t2 - t1,
            }
        )
        policy_stats = ("kl", "learning_rate", "action_std", "nonfinite_steps")
        metrics.update({f"loss/{k}": v for k, v in losses.items() if k not in policy_stats})
        metrics.update({f"policy/{k}": losses[k] for k in policy_stats if k in losses})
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
        A run directory that already holds a run is refused unless this runner continues it
        (after :meth:`load`), as ``m2oe train`` refuses it.
        """
        target = max_iterations if max_iterations is not None else self.cfg.max_iterations
        main = self.dist.is_main and self.run_dir is not None
        self._refuse_another_runs_dir()
        if main:
            self._open_logs()
            print(self.parameter_summary())
            self._hooked = self.callbacks
            for callback in self._hooked:
                callback.on_learn_start(self)
        deadline = None if max_minutes is None else time.monotonic() + 60.0 * max_minutes
        bar = tqdm(total=target, initial=self.iteration, disable=not self.dist.is_main, desc="train", unit="it")
        rows: list[dict[str, Any]] = []
        self.stop_reason = None
        nonfinite_run = 0  # iterations in a row whose update refused a non-finite step
        with StopSignals() as signals:
            while self.iteration < target:
                metrics = self.iterate()
                rows.append(metrics)
                if main:
                    self._log(metrics)
                for callback in self._hooked:
                    callback.on_iteration_end(self, metrics)
                returns = [metrics.get(f"rollout/reward/{m}", math.nan) for m in self.morph_names]
                bar.set_postfix({m: f"{r:.3f}" for m, r in zip(self.morph_names, returns)}, refresh=False)
                bar.update(1)
                nonfinite_run = nonfinite_run + 1 if metrics.get("policy/nonfinite_steps", 0.0) > 0 else 0
                self.stop_reason = stop_reason(signals, deadline, max_minutes, nonfinite_run, self.dist, self.device)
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
            for callback in self._hooked:
                callback.on_learn_end(self)
            self._hooked = []
            self._close_logs()
            self.write_report()
        return rows

    def _refuse_another_runs_dir(self) -> None:
        """A new run (iteration 0) writing into a directory that holds a run would truncate its
        progress log and mix its checkpoints with the old run's: refused before anything is written.
        The main rank, which writes it, looks; every rank learns the answer before it writes."""
        held = self.dist.is_main and self.run_dir is not None and self.iteration == 0 and holds_run(self.run_dir)
        if float(self.dist.all_reduce_sum(torch.tensor(float(held), device=self.device))) > 0:
            raise ValueError(
                f"run directory {str(self.run_dir)!r} already holds a run; give a new or empty directory, "
                "or load() one of its checkpoints to continue it"
            )

    # --- logging ------------------------------------------------------------------------------
    def parameter_summary(self) -> str:
        """The parameter counts of the built-in actors at their defaults and of this run's, for this
        env's M_max (the paper matches them)."""
        ours = self.policy_cfg
        with torch.random.fork_rng(devices=[]):  # building the models must not move the run's RNG
            actors = {
                kind: build_actor_critic(ours if kind == ours.kind else policy_config(kind), **network_dims(self.dims))
                for kind in dict.fromkeys([*POLICIES, ours.kind])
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
            "num_worlds": int(self.env.num_robots) // len(self.morph_names) * self.dist.world_size,  # every rank's
            "num_robots": int(self.env.num_robots) * self.dist.world_size,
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
        if self.cfg.logger == "wandb":
            from m2oe.core.learn.wandb_log import WandbLog

            self.wandb = WandbLog(self.run_dir, self.cfg.wandb_project, self.config_dict())

    def _close_logs(self) -> None:
        self.writer.close()
        if self.wandb is not None:
            self.wandb.close()
            self.wandb = None

    def _log(self, metrics: dict[str, float]) -> None:
        assert self.csv is not None
        for key, value in metrics.items():
            if key != "iteration" and math.isfinite(value):
                self.writer.add_scalar(key, value, self.iteration)
        self.csv.append({k: (int(v) if k == "iteration" else v) for k, v in metrics.items()})
        if self.wandb is not None:
            self.wandb.log(metrics)

    def write_report(self) -> str:
        """``report.md``: per-morphology return and tracking errors, first vs last iteration.
        Written, not printed (``m2oe train`` prints it): a library caller's stdout stays its own."""
        assert self.run_dir is not None and self.csv is not None
        report = training_report(self.csv.rows, self.morph_names, f"Training report: {self.policy_cfg.kind}")
        atomic_write_text(self.run_dir / "report.md", report)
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
        """Write a checkpoint (collective under torch.distributed: every rank must call it).  One
        with a non-finite number anywhere in it is not written (:class:`NonFiniteStateError`), so
        that the newest checkpoint on disk is always one a resume can continue from."""
        local_states = self.dist.all_gather_object(self._local_state())
        if not self.dist.is_main:
            return
        checkpoint = {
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
        }
        found = nonfinite_entry(checkpoint, "")
        if found is not None:
            raise NonFiniteStateError(
                f"not writing checkpoint {str(path)!r}: its {found[0]} {found[1]}; the run's earlier "
                "checkpoints are kept and the newest of them stays the latest (lower ppo.learning_rate, "
                "or look for non-finite observations or rewards)"
            )
        atomic_torch_save(checkpoint, path)

    def load(self, path: Path | str) -> None:
        """Continue from a checkpoint of a run with the same policy and morphologies."""
        ckpt = load_checkpoint(path)
        check_compatible(ckpt, self.policy_cfg, self.morph_names, path)
        if ckpt["world_size"] != self.dist.world_size:
            raise ValueError(
                f"checkpoint {path} was written by {ckpt['world_size']} process(es), "
                f"but this run has {self.dist.world_size}; resume with the same number"
            )
        if (ckpt["normalizer"] is None) != (self.normalizer is None):
            raise ValueError(
                f"checkpoint {path} has empirical_normalization={ckpt['normalizer'] is not None}, "
                f"but this run has {self.normalizer is not None}"
            )
        try:
            self.policy.load_state_dict(ckpt["model"])
            if self.normalizer is not None:
                self.normalizer.load_state_dict(ckpt["normalizer"])
            self.ppo.load_state_dict(ckpt["ppo"])
        except (RuntimeError, KeyError) as exc:  # other shapes or keys: another task's sizes
            raise ValueError(f"checkpoint {path} does not fit this run's policy: {' '.join(str(exc).split())}") from exc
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
