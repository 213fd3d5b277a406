"""A rollout step never waits for the host (issue 14): ``MultiMorphEnv.step`` with its resets, the
policy's ``act``, the observation normalizer's update and the runner's per-step statistics, for 24 steps on the Newton backend.

On CUDA, torch's sync debug mode turns every synchronising call into an error.  That mode needs
CUDA, so on the CPU :class:`HostReads` stands in for it: a torch function mode that records every
call which reads tensor values on the host (``item``, ``bool(t)``, ``tolist``, ``nonzero``,
boolean-mask indexing, …) or copies Python data to the device, which on a GPU would synchronise.
"""

from __future__ import annotations

import contextlib
import traceback
from typing import Any, Iterator

import pytest
import torch
from torch.overrides import TorchFunctionMode

from m2oe.backends import SceneSpec, load
from m2oe.core.learn.normalizer import ObservationNormalizer
from m2oe.core.learn.policies import POLICIES, build_actor_critic, policy_config
from m2oe.core.learn.statistics import MorphologyStatistics
from m2oe.core.task.config import CommandsConfig, PushConfig, TaskConfig, TerminationsConfig
from m2oe.core.task.env import MultiMorphEnv
from m2oe.morph import MINIMAL, TRICYCLE

pytestmark = [pytest.mark.slow, pytest.mark.sim]

STEPS = 24
DEVICE = "cuda:0" if torch.cuda.is_available() else "cpu"
HOST_READS = {"__bool__", "__int__", "__float__", "__index__", "__format__", "__array__", "item", "tolist", "numpy"}
HOST_READS |= {"cpu", "nonzero", "argwhere", "masked_select", "unique", "unique_consecutive"}
FROM_HOST = {"tensor": 0, "as_tensor": 0, "new_tensor": 1}  # function -> position of its data argument


def _bool_index(index: Any) -> bool:
    items = index if isinstance(index, tuple) else (index,)
    return any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in items)


class HostReads(TorchFunctionMode):
    """Records the torch calls that would synchronise a GPU with the host, with where they were made."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[str] = []

    def __torch_function__(self, func, types, args=(), kwargs=None):
        name = getattr(func, "__name__", repr(func))
        data = args[FROM_HOST[name]] if name in FROM_HOST and len(args) > FROM_HOST[name] else None
        if (
            name in HOST_READS
            or (name in ("__getitem__", "__setitem__") and _bool_index(args[1]))
            or (name in FROM_HOST and not isinstance(data, torch.Tensor))
        ):
            caller = traceback.extract_stack(limit=2)[0]
            self.calls.append(f"{name} at {caller.filename}:{caller.lineno}")
        return func(*args, **(kwargs or {}))


@contextlib.contextmanager
def no_host_sync() -> Iterator[list[str]]:
    """Yields the list of host reads made inside (CPU); on CUDA a synchronising call raises instead."""
    if torch.device(DEVICE).type == "cuda":
        torch.cuda.set_sync_debug_mode("error")
        try:
            yield []
        finally:
            torch.cuda.set_sync_debug_mode("default")
    else:
        with HostReads() as reads:
            yield reads.calls


@pytest.fixture(scope="module")
def scene():
    built = load("newton").build(SceneSpec([MINIMAL, TRICYCLE], num_worlds=2, device=DEVICE))
    yield built
    built.close()


@pytest.mark.parametrize("kind", list(POLICIES))
def test_a_rollout_with_resets_reads_nothing_back_to_the_host(scene, kind: str) -> None:
    """Episodes of 5 steps starting at random points, pushes and command resamples every few
    steps: robots reset at most steps, while others run on."""
    cfg = TaskConfig(
        terminations=TerminationsConfig(episode_length_s=0.1),
        commands=CommandsConfig(resampling_time_s=(0.04, 0.1)),
        pushes=PushConfig(interval_s=(0.02, 0.1)),
        observations={"add_noise": True, "privileged_critic": True},
    )
    env = MultiMorphEnv(scene, cfg)
    obs = env.reset()
    dims = dict(max_modules=env.max_modules, critic_obs_dim=obs.critic.shape[-1])
    policy = build_actor_critic(policy_config(kind), **dims).to(env.device)
    normalizer = ObservationNormalizer(env.module_obs_dim, env.general_obs_dim, obs.critic.shape[-1]).to(env.device)
    stats = MorphologyStatistics(env.morph_names, env.morph_ids, window=100)
    dones = []
    with torch.no_grad(), no_host_sync() as host_reads:
        for _ in range(STEPS):
            normalizer.update(obs)  # as the runner's rollout does, every step
            actions, *_ = policy.act(normalizer(obs))
            obs, rewards, done, extras = env.step(actions)
            stats.add_step(rewards, None, extras, done)
            stats.add_finished(extras["finished"])
            dones.append(done)
    assert host_reads == []
    ended = torch.stack(dones).cpu()
    partial = (ended.any(dim=1) & ~ended.all(dim=1)).sum()
    assert partial >= STEPS // 4, f"only {int(partial)} steps reset some robots but not all"
    windows = stats.state_dict()  # the one host read, as the runner makes it once per iteration
    assert sum(len(windows[m]["return"]) for m in env.morph_names) == int(ended.sum())
    assert all(0 < v <= env.max_episode_length for m in env.morph_names for v in windows[m]["length"])
    assert (
        int(normalizer.tokens.count) == int(env.morph.mask.sum()) * STEPS
        and torch.isfinite(normalizer.tokens.var).all()
    )


def test_the_cpu_stand_in_sees_what_would_synchronise() -> None:
    x = torch.arange(4.0)
    mask = x > 1
    with HostReads() as reads:
        mask.nonzero()
        bool(mask.any())
        x[mask]
        x[0].item()
        torch.tensor([1.0])
        torch.where(mask, x, 0.0).masked_fill_(mask, 1.0)  # these two stay on the device
    assert [call.split()[0] for call in reads.calls] == ["nonzero", "__bool__", "__getitem__", "item", "tensor"]
