"""Memory estimates of the sizes a command asks for, checked before anything is allocated.

A lower bound rather than a measurement: a size that cannot possibly fit on the device is refused
in one line naming the option (:func:`m2oe.cli.main` prints it, exit 2) instead of running out of
memory minutes later; a size admitted here may still run out, which is then one line too.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

# Rough memory per world, a lower bound rather than a measurement: it counts what every backend
# must hold (per-body kinematics and dynamics, dense per-robot mass matrices and their factors)
# and, for training, the rollout storage.  Real use is higher (contacts, solver buffers, Warp's
# arenas); the point is to refuse sizes that cannot possibly fit before anything is allocated.
SIM_BYTES_PER_BODY = 1024  # 256 float32 per body: poses, velocities, inertias, forces, Jacobian rows
SIM_BYTES_PER_DOF_SQUARED = 16  # four dense nv x nv float32 arrays (mass matrix, factor, two work arrays)
BYTES_PER_FLOAT = 4
POSE_BYTES = 7 * BYTES_PER_FLOAT  # a body's position and quaternion in one recorded frame, float32


def estimated_bytes(morphologies: Sequence[Any], num_worlds: int, rollout_steps: int) -> int:
    """A lower bound on the memory ``num_worlds`` worlds of ``morphologies`` take (see the constants)."""
    from m2oe.core.task.observations import obs_dim  # here: torch, which `m2oe --help` does not need

    max_modules = max(m.num_modules for m in morphologies)
    per_world = 0
    for m in morphologies:
        dofs = m.action_dim + 6  # the joints and the floating base
        per_world += SIM_BYTES_PER_BODY * len(m.body_paths) + SIM_BYTES_PER_DOF_SQUARED * dofs * dofs
        token_floats = max_modules * (obs_dim(m) // m.num_modules)  # padded to M_max, as the batch is
        action_floats = max_modules * (m.action_dim // m.num_modules)
        per_world += (
            rollout_steps * BYTES_PER_FLOAT * (2 * token_floats + 2 * action_floats)
        )  # actor + critic, action + mean
    return per_world * num_worlds


def available_bytes(device: str) -> int:
    """Free memory of ``device``: the GPU's free memory, or the host's MemAvailable plus free swap."""
    if device.startswith("cuda"):
        import torch

        free, _ = torch.cuda.mem_get_info(torch.device(device))
        return int(free)
    fields = {}
    with open("/proc/meminfo") as f:
        for line in f:
            key, _, rest = line.partition(":")
            fields[key] = int(rest.split()[0]) * 1024
    return fields.get("MemAvailable", 0) + fields.get("SwapFree", 0)


def check_bytes(option: str, value: Any, need: int, device: str, what: str = "needs", advice: str = "") -> None:
    """Refuse ``option value`` when what it needs (``need`` bytes, a lower bound) exceeds ``device``'s
    free memory; the message says ``what`` needs it and ends with ``advice``."""
    try:
        free = available_bytes(device)
    except (OSError, RuntimeError):  # no /proc (not Linux) or no CUDA query: nothing to compare with
        return
    if need > free:
        gib = 2.0**30
        raise ValueError(
            f"{option} {value}: {what} at least {need / gib:.1f} GiB, but {device} has {free / gib:.1f} GiB free{advice}"
        )


def check_memory(option: str, num_worlds: int, morphologies: Sequence[Any], device: str, rollout_steps: int) -> None:
    """Refuse ``num_worlds`` when even the lower-bound estimate exceeds the device's free memory."""
    need = estimated_bytes(morphologies, num_worlds, rollout_steps)
    what = f"{len(morphologies)} morphologies x {num_worlds} worlds need"
    check_bytes(option, num_worlds, need, device, what, "; use fewer worlds")


def check_rollout_memory(option: str, value: Any, morphology: Any, physics_steps: int, device: str = "cpu") -> None:
    """Refuse a differentiable rollout of ``physics_steps`` steps of ``morphology`` whose states,
    every one kept for the backward pass, need more than ``device``'s free memory even by the
    lower-bound estimate of one world per state."""
    need = estimated_bytes([morphology], 1, 0) * (physics_steps + 1)
    what = f"a differentiable rollout of {morphology.name} keeps {physics_steps + 1:,} physics states, which need"
    check_bytes(option, value, need, device, what, "; use a shorter rollout")


def check_recording_memory(option: str, steps: int, morphologies: Sequence[Any], frames_per_step: float) -> None:
    """Refuse ``steps`` (of ``option``) of recordings, which keep every frame's body poses in
    memory until they are written, that need more than the host's free memory even at float32 poses."""
    bodies = sum(len(m.body_paths) for m in morphologies)
    need = math.ceil(steps * frames_per_step) * bodies * POSE_BYTES
    what = f"recording the poses of {bodies} bodies for that many steps needs"
    check_bytes(option, steps, need, "cpu", what, "; record fewer steps")


def policy_bytes(policy_cfg: Any, morphologies: Sequence[Any], observations: Any) -> int:
    """What the policy of ``policy_cfg`` takes in training (weights, gradients and Adam's two
    moments, float32), counted on torch's meta device: nothing is allocated, so a
    ``gate_ff_dim`` of 10^11 is measured, not tried."""
    import torch

    from m2oe.core.learn.policies import build_actor_critic
    from m2oe.core.task.layout import token_layout
    from m2oe.core.task.observations import CRITIC_OBS_DIM, GENERAL_OBS_DIM

    layout = token_layout(morphologies, observations.rolling_direction)
    dims = {
        "max_modules": max(m.num_modules for m in morphologies),
        "module_obs_dim": layout.module_obs_dim,
        "general_obs_dim": GENERAL_OBS_DIM,
        "action_dim": layout.joints,
        "critic_obs_dim": CRITIC_OBS_DIM if observations.privileged_critic else 0,
    }
    with torch.device("meta"), torch.random.fork_rng(devices=[]):
        model = build_actor_critic(policy_cfg, **dims)
    return 4 * BYTES_PER_FLOAT * sum(p.numel() for p in model.parameters())


def check_training_memory(
    num_worlds: int, morphologies: Sequence[Any], device: str, rollout_steps: int, policy_memory: int
) -> None:
    """Refuse a training run whose configured sizes (worlds, ``runner.num_steps_per_env``, the
    policy's widths) need more than the device's free memory even by the lower-bound estimate."""
    rollout = estimated_bytes(morphologies, num_worlds, rollout_steps)
    try:
        free = available_bytes(device)
    except (OSError, RuntimeError):  # no /proc (not Linux) or no CUDA query: nothing to compare with
        return
    if rollout + policy_memory > free:
        gib = 2.0**30
        raise ValueError(
            f"this run needs at least {(rollout + policy_memory) / gib:.1f} GiB ({num_worlds} worlds x "
            f"{rollout_steps} rollout steps: {rollout / gib:.1f} GiB; the policy: {policy_memory / gib:.1f} GiB), "
            f"but {device} has {free / gib:.1f} GiB free; use fewer --envs, a smaller runner.num_steps_per_env "
            "or a smaller policy"
        )
