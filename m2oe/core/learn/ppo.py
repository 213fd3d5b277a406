"""PPO (Eq. 8) with the M2oE load-balancing term (Eq. 9), in the style of rsl_rl.

``L = L_surrogate + λ_v·L_value − λ_e·L_entropy (+ λ_lb·L_lb for policies with gates)``, with a
clipped surrogate, a clipped value loss, gradient-norm clipping and rsl_rl's adaptive learning
rate: divided by 1.5 when the KL between the rollout policy and the current one exceeds twice the
target, multiplied by 1.5 when it falls below half of it.

The update never waits for the device between minibatches: the learning rate is a tensor that
the schedule changes in place and the fused Adam reads, and the loss terms are summed on the
device and read once at the end.
"""

from __future__ import annotations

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

    def adapt_learning_rate(self, kl: torch.Tensor | float) -> None:
        """rsl_rl's schedule: step the learning rate down or up when ``kl`` leaves the target band
        (in place, on the device)."""
        c = self.cfg
        kl = torch.as_tensor(kl, dtype=self.lr.dtype, device=self.lr.device)
        down = (self.lr / 1.5).clamp_min(c.min_learning_rate)
        up = (self.lr * 1.5).clamp_max(c.max_learning_rate)
        lr = torch.where(kl > 2.0 * c.desired_kl, down, torch.where((kl > 0) & (kl < 0.5 * c.desired_kl), up, self.lr))
        self.lr.copy_(lr)

    def update(self, storage: RolloutStorage) -> dict[str, float]:
        """Epochs of minibatch updates on a filled rollout; returns the mean of every loss term."""
        c = self.cfg
        old_std = self.policy.std.detach().clone()  # the std the rollout was sampled with
        sums: dict[str, torch.Tensor] = {}
        count = 0
        for batch in storage.mini_batches(c.num_mini_batches, c.num_learning_epochs):
            ev = self.policy.evaluate(batch, batch.actions)
            if c.schedule == "adaptive":
                with torch.no_grad():
                    kl_batch = gaussian_kl(batch.mean, old_std, ev.mean, self.policy.std, batch.mask).mean()
                    kl = self.dist.all_reduce_mean(kl_batch)  # so every rank steps the same lr
                self.adapt_learning_rate(kl)
                sums["kl"] = sums.get("kl", 0.0) + kl
            terms = self.losses(batch, ev)
            self.optimizer.zero_grad(set_to_none=True)
            self.total_loss(terms).backward()
            self.dist.average_gradients(self.policy.parameters())
            torch.nn.utils.clip_grad_norm_(self.policy.parameters(), c.max_grad_norm)
            self.optimizer.step()
            for name, term in terms.items():
                sums[name] = sums.get(name, 0.0) + term.detach()
            count += 1
        names = list(sums)
        means = (torch.stack([sums[n] for n in names]) / count).tolist() if names else []  # the one read
        stats = dict(zip(names, means))
        stats["learning_rate"] = self.learning_rate
        stats["action_std"] = float(self.policy.std.detach().mean())
        return stats

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate}

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self.lr.fill_(float(state["learning_rate"]))
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr  # the schedule's tensor, not the saved copy
