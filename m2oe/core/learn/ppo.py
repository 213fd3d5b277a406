"""PPO (Eq. 8) with the M2oE load-balancing term (Eq. 9), in the style of rsl_rl.

``L = L_surrogate + λ_v·L_value − λ_e·L_entropy (+ λ_lb·L_lb for policies with gates)``, with a
clipped surrogate, a clipped value loss, gradient-norm clipping and rsl_rl's adaptive learning
rate, which keeps the KL between the rollout policy and the updated one near ``desired_kl``:
rsl_rl's rule (divide by 1.5 when the KL exceeds twice the target, multiply by 1.5 when it falls
below half of it, within [min, max]), applied once per update to the KL the update reached (the
mean over its last epoch's minibatches).

rsl_rl applies the rule before every minibatch step.  But the KL is measured against the rollout
policy, so within an update it grows with every step taken: the first minibatches always raised
the rate (the very first sees KL 0) and the last ones lowered it, and once one minibatch was over
twice the target every later one was too, so a single update could take the rate from its
settled value to the floor (seen at iteration 81 of a CPU run: 7.6e-5 to 1e-5, then 5 updates to
climb back).  Measured on the CPU defaults (64 worlds, 1152-sample minibatches, action std 0.3),
the rate logged at the update's end sat at the 1e-5 floor in most iterations while the mean KL
sat at the target, although with the rate held fixed the KL follows it (0.10 at 1e-3, 1.5e-3 at
1e-5, 1.6e-5 at 1e-6, ``docs/fidelity.md``): the KL was measured right, the per-minibatch
reaction to a quantity that accumulates within the update was not.  Once per update, the rate
settles where an update's KL lies in the target band, and the logged rate is the one its steps used.

A minibatch whose loss or gradient is not finite is not applied: the fused Adam skips it (its
``found_inf``), and the update counts it (``nonfinite_steps``), so one bad batch cannot poison the
weights.

The update never waits for the device between minibatches: the learning rate is a tensor that
the schedule changes in place and the fused Adam reads, and the loss terms are summed on the
device and read once at the end.
"""

from __future__ import annotations

import math

import torch

from m2oe.core.learn.config import PPOConfig
from m2oe.core.learn.distributed import Distributed
from m2oe.core.learn.policies import ActorCritic, PolicyEvaluation, load_balancing_loss
from m2oe.core.learn.storage import Batch, RolloutStorage


def gaussian_kl(
    old_mean: torch.Tensor, old_std: torch.Tensor, mean: torch.Tensor, std: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """KL(old ‖ new) of diagonal Gaussians, summed over real modules' action dims, ``[B]``."""
    per_dim = torch.log(std / old_std) + (old_std**2 + (old_mean - mean) ** 2) / (2 * std**2) - 0.5
    return (per_dim.sum(-1) * mask.to(mean.dtype)).sum(-1)


def noise_cap(cfg: PPOConfig, init_std: float, progress: float) -> float | None:
    """The cap on the action std at ``progress`` (iterations done / the run's iterations): none
    before ``cfg.noise_anneal_start``, then a line from ``init_std`` to ``cfg.noise_std_final``."""
    if cfg.noise_std_final is None or progress <= cfg.noise_anneal_start:
        return None
    share = min(1.0, (progress - cfg.noise_anneal_start) / (1.0 - cfg.noise_anneal_start))
    return init_std + (cfg.noise_std_final - init_std) * share


class PPO:
    """One policy, its Adam optimizer, and the update that turns a rollout into a better policy."""

    def __init__(self, policy: ActorCritic, cfg: PPOConfig, dist: Distributed | None = None) -> None:
        self.policy = policy
        self.cfg = cfg
        self.dist = dist or Distributed()
        device = next(policy.parameters()).device
        self.lr = torch.tensor(cfg.learning_rate, dtype=torch.float32, device=device)
        self.optimizer = torch.optim.Adam(policy.parameters(), lr=self.lr, fused=True)

    @property
    def learning_rate(self) -> float:
        """The current learning rate (reads it from the device)."""
        return float(self.lr)

    def losses(self, batch: Batch, ev: PolicyEvaluation) -> dict[str, torch.Tensor]:
        """The terms of Eq. 8–9 for one minibatch (``load_balance`` only when the policy has gates)."""
        c = self.cfg
        ratio = torch.exp(ev.log_prob - batch.log_prob)
        surrogate = torch.max(
            -batch.advantages * ratio, -batch.advantages * ratio.clamp(1 - c.clip_param, 1 + c.clip_param)
        ).mean()
        if c.use_clipped_value_loss:
            clipped = batch.value + (ev.value - batch.value).clamp(-c.clip_param, c.clip_param)
            value = torch.max((ev.value - batch.returns) ** 2, (clipped - batch.returns) ** 2).mean()
        else:
            value = ((ev.value - batch.returns) ** 2).mean()
        terms = {"surrogate": surrogate, "value": value, "entropy": ev.entropy.mean()}
        if ev.gates is not None:
            terms["load_balance"] = load_balancing_loss(ev.gates, batch.mask)
        return terms

    def total_loss(self, terms: dict[str, torch.Tensor]) -> torch.Tensor:
        c = self.cfg
        loss = terms["surrogate"] + c.value_loss_coef * terms["value"] - c.entropy_coef * terms["entropy"]
        if "load_balance" in terms:
            loss = loss + c.load_balance_coef * terms["load_balance"]
        return loss

    def adapt_learning_rate(self, kl: torch.Tensor) -> None:
        """rsl_rl's rule on the KL an update reached: divide the rate by 1.5 above twice the target,
        multiply it by 1.5 below half of it (in place, on the device)."""
        c = self.cfg
        down = (self.lr / 1.5).clamp_min(c.min_learning_rate)
        up = (self.lr * 1.5).clamp_max(c.max_learning_rate)
        lr = torch.where(kl > 2.0 * c.desired_kl, down, torch.where((kl > 0) & (kl < 0.5 * c.desired_kl), up, self.lr))
        self.lr.copy_(lr)

    @torch.no_grad()
    def cap_noise(self, cap: float) -> None:
        """Lower every action std above ``cap`` to it (the optimizer's state is kept)."""
        self.policy.log_std.clamp_(max=math.log(cap))

    def update(self, storage: RolloutStorage) -> dict[str, float]:
        """Epochs of minibatch updates on a filled rollout; returns the mean of every loss term over
        the applied steps, the KL the update reached, and how many steps were not finite."""
        c = self.cfg
        adaptive = c.schedule == "adaptive"
        old_std = self.policy.std.detach().clone()  # the std the rollout was sampled with
        params = list(self.policy.parameters())
        zero = torch.zeros((), device=self.lr.device)
        sums: dict[str, torch.Tensor] = {}
        nonfinite, last_epoch_kl = zero, zero  # every rank agrees on the KL, hence the rate
        last_epoch = (c.num_learning_epochs - 1) * c.num_mini_batches
        for step, batch in enumerate(storage.mini_batches(c.num_mini_batches, c.num_learning_epochs)):
            ev = self.policy.evaluate(batch, batch.actions, batch.blocks)
            kl = zero
            if adaptive and step >= last_epoch:
                with torch.no_grad():
                    kl = gaussian_kl(batch.mean, old_std, ev.mean, self.policy.std, batch.mask).mean()
            terms = self.losses(batch, ev)
            loss = self.total_loss(terms)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            local = torch.stack([kl.detach(), (~torch.isfinite(loss)).to(torch.float32)])
            kl, bad_loss = self.dist.average_gradients(params, local)  # both alike on every rank now
            last_epoch_kl = last_epoch_kl + kl / c.num_mini_batches
            grad_norm = torch.nn.utils.clip_grad_norm_(params, c.max_grad_norm)  # of the averaged gradients
            skipped = ((bad_loss > 0) | ~torch.isfinite(grad_norm)).to(torch.float32)
            self.optimizer.found_inf = skipped  # the fused Adam skips the step
            self.optimizer.step()
            for name, term in terms.items():
                sums[name] = sums.get(name, zero) + torch.where(skipped > 0, 0.0, term.detach())
            nonfinite = nonfinite + skipped
        self.optimizer.found_inf = None
        if adaptive:
            self.adapt_learning_rate(last_epoch_kl)
        names = list(sums)
        applied = (c.num_learning_epochs * c.num_mini_batches - nonfinite).clamp_min(1.0)
        read = torch.stack([*(sums[n] / applied for n in names), last_epoch_kl, nonfinite, self.lr])
        *means, kl, nonfinite_steps, lr = read.tolist()  # the one read
        stats = dict(zip(names, means))
        if adaptive:
            stats["kl"] = kl
        stats["nonfinite_steps"] = nonfinite_steps
        stats["learning_rate"] = lr
        stats["action_std"] = float(self.policy.std.detach().mean())
        return stats

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate}

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self.lr.fill_(float(state["learning_rate"]))
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr  # the schedule's tensor, not the saved copy
