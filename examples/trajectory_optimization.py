"""Open-loop trajectory optimization for the Minimal robot through the differentiable Newton rollout.

The robot starts at rest on its two wheels and limb end.  The decision variables are the whole
command sequence: both wheel velocity targets and all seven arm position targets at every control
step.  The loss is the squared distance of the root's final ground position from a target, plus a
small penalty on command changes between steps (so the optimizer does not chatter the drives).
Gradients of that loss come from one backward pass through every physics step and every contact,
which is what a gradient-free simulator cannot give; Adam takes the steps.

    python examples/trajectory_optimization.py --target 0.5 0.2 --iterations 40 --out loss.json

prints the loss curve and, with ``--out``, writes it (and the optimized commands) as JSON; with
``--plot`` also a PNG of the curve.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from m2oe.backends.newton.diff import DiffRollout
from m2oe.morph import MINIMAL

SMOOTHNESS = 1e-4  # weight of the squared command change between control steps (rad², rad²/s²)


def settle(sim: DiffRollout) -> tuple[torch.Tensor, torch.Tensor]:
    """The standing state at rest on the ground, after one horizon of holding the pose."""
    with torch.no_grad():
        tr = sim()
    return tr.joint_q[-1].clone(), tr.joint_qd[-1].clone()


def optimize(sim: DiffRollout, target: torch.Tensor, iterations: int, lr: float) -> tuple[list[float], torch.Tensor]:
    """Adam on the command sequence; returns the loss before every step and the best commands."""
    q0, qd0 = settle(sim)
    actions = sim.default_actions().requires_grad_(True)
    optimizer = torch.optim.Adam([actions], lr=lr)
    losses: list[float] = []
    best = actions.detach().clone()
    for _ in range(iterations):
        optimizer.zero_grad()
        tr = sim(actions, q0, qd0)
        displacement = tr.root_pos[-1, :2] - tr.root_pos[0, :2]
        reach = (displacement - target).square().sum()
        loss = reach + SMOOTHNESS * (actions[1:] - actions[:-1]).square().sum()
        loss.backward()
        if not losses or loss.item() < min(losses):
            best = actions.detach().clone()
        losses.append(loss.item())
        print(
            f"iter {len(losses) - 1:3d}  loss {loss.item():.4e}  miss {reach.sqrt().item() * 100:5.1f} cm  "
            f"root displacement ({displacement[0].item():+.3f}, {displacement[1].item():+.3f}) m",
            flush=True,
        )
        optimizer.step()
    return losses, best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", type=float, nargs=2, default=(0.5, 0.2), help="root displacement x y (m)")
    parser.add_argument("--horizon", type=int, default=30, help="control steps of 20 ms")
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--lr", type=float, default=0.1, help="Adam step (rad/s for wheels, rad for the arm)")
    parser.add_argument("--out", type=Path, default=None, help="write the loss curve and commands as JSON")
    parser.add_argument("--plot", type=Path, default=None, help="write the loss curve as a PNG")
    args = parser.parse_args()
    if args.iterations < 1:
        parser.error(f"--iterations must be >= 1, got {args.iterations}")

    sim = DiffRollout(MINIMAL, horizon=args.horizon)
    losses, actions = optimize(sim, torch.tensor(args.target), args.iterations, args.lr)
    print(f"loss {losses[0]:.4e} -> {min(losses):.4e} over {len(losses)} iterations")
    if args.out is not None:
        args.out.write_text(
            json.dumps({"target": list(args.target), "losses": losses, "actions": actions[:, 0].tolist()}, indent=2)
        )
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3))
        ax.semilogy(losses)
        ax.set_xlabel("iteration")
        ax.set_ylabel("loss (m²)")
        ax.set_title(f"Minimal: reach {args.target[0]:+.2f}, {args.target[1]:+.2f} m in {args.horizon * 0.02:.1f} s")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)


if __name__ == "__main__":
    main()
