"""Record the action means of the shipped policies and the committed Table III runs on fixed
observations, so that ``tests/test_checkpoint_layout.py`` can check later layouts load them
unchanged: ``python tests/data/record_policy_actions.py`` writes ``policy_actions.pt`` beside it.
It was run before module types had their own joints, when ``results/table3-cpu`` kept three
checkpoints per run (it now keeps the last)."""

from __future__ import annotations

from pathlib import Path

import torch

from m2oe.core.eval.inference import load_trained_policy

ROOT = Path(__file__).resolve().parents[2]
CHECKPOINTS = sorted(
    [*ROOT.glob("assets/policies/*.pt"), *ROOT.glob("results/table3-cpu/*/model_*.pt")],
    key=lambda p: str(p.relative_to(ROOT)),
)


def fixed_observations() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Eight robots of up to three modules (one, two and three real ones), from a seeded draw."""
    gen = torch.Generator().manual_seed(0)
    mask = torch.tensor([[True, False, False], [True, True, False], [True, True, True]] * 3)[:8]
    tokens = torch.randn(8, 3, 33, generator=gen) * 0.5 * mask.unsqueeze(-1)
    general = torch.randn(8, 12, generator=gen) * 0.5
    return tokens, general, mask


def record() -> dict[str, torch.Tensor]:
    tokens, general, mask = fixed_observations()
    actions = {}
    with torch.no_grad():
        for path in CHECKPOINTS:
            trained = load_trained_policy(path)
            actions[str(path.relative_to(ROOT))] = trained.inference(tokens, general, mask).mean * mask.unsqueeze(-1)
    return actions


if __name__ == "__main__":
    out = Path(__file__).with_name("policy_actions.pt")
    torch.save({"tokens_general_mask": fixed_observations(), "actions": record()}, out)
    print(out, len(CHECKPOINTS))
