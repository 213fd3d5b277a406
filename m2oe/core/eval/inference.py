"""A trained policy, loaded for inference: a checkpoint of ``m2oe train`` (or a run directory's
latest) becomes an actor that maps raw observations to actions, with the normalizer and the task
configuration it was trained with.  Evaluation, ``play``, ``report`` and ONNX export share it."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from m2oe.backends.spec import MAX_GRAVITY
from m2oe.core.io import atomic_torch_save
from m2oe.core.learn.checkpoint import (
    UnsafeCheckpointError,
    contents_problem,
    latest_checkpoint,
    load_checkpoint,
    network_dims,
)
from m2oe.core.learn.normalizer import ObservationNormalizer
from m2oe.core.learn.policies import (
    ActorCritic,
    ActorOutput,
    PolicySpec,
    build_actor_critic,
    policy_config_from_dict,
    policy_spec,
)
from m2oe.core.task.config import TaskConfig
from m2oe.core.task.layout import TokenLayout, layout_from_dims
from m2oe.core.task.observations import GENERAL_OBS_DIM
from m2oe.core.validation import finite, from_fields

CHECKPOINT_KEYS = ("policy_kind", "policy_config", "morph_names", "dims", "model", "normalizer")


class InferenceActor(torch.nn.Module):
    """The deployed policy: raw observations in, the actor's output (its mean is the action) out.

    It normalizes the observations as training did (the actor's half of
    :class:`~m2oe.core.learn.normalizer.ObservationNormalizer`: tokens and general obs; padded tokens
    zero) and pads a JointMLP's input to the module count it was trained for (its input size is
    fixed), cutting the actions back.  Evaluation, ``m2oe play`` and the ONNX export all run this.
    """

    def __init__(self, policy: ActorCritic, normalizer: ObservationNormalizer | None, max_modules: int) -> None:
        super().__init__()
        self.actor = policy.actor
        self.normalizer = normalizer
        self.pad_to = max_modules if policy_spec(policy.kind).fixed_module_count else None

    def forward(self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> ActorOutput:
        num_modules = tokens.shape[1]
        if self.normalizer is not None:
            tokens = self.normalizer.tokens(tokens) * mask.unsqueeze(-1).to(tokens.dtype)
            general = self.normalizer.general(general)
        pad = 0 if self.pad_to is None else self.pad_to - num_modules
        if pad > 0:
            tokens = torch.nn.functional.pad(tokens, (0, 0, 0, pad))
            mask = torch.nn.functional.pad(mask, (0, pad), value=False)
        out = self.actor(tokens, general, mask)
        return ActorOutput(out.mean[:, :num_modules], out.gates, out.queries) if pad > 0 else out


@dataclass
class TrainedPolicy:
    """A policy restored from a checkpoint, with what is needed to rebuild its task.

    ``task`` is the task configuration of the training run (from ``config.json`` beside the
    checkpoint) or ``None`` when the checkpoint travels alone; ``train_morphs`` are the
    morphology strings it was trained on, in a form :func:`m2oe.morph.morphology_from_string` reads.
    """

    path: Path
    policy: ActorCritic
    inference: InferenceActor
    dims: dict[str, Any]
    layout: TokenLayout  # the tokens it reads: joint slots and module types
    morph_names: list[str]
    train_morphs: list[str]
    task: TaskConfig | None
    iteration: int
    gravity: float | None = None  # m/s² of the training run (None: not recorded)

    @property
    def kind(self) -> str:
        return self.policy.kind

    @property
    def spec(self) -> PolicySpec:
        """What its kind can do (gates, a fixed module count, ONNX export)."""
        return policy_spec(self.kind)

    @property
    def max_modules(self) -> int:
        return int(self.dims["max_modules"])

    @torch.no_grad()
    def act(self, obs: Any) -> ActorOutput:
        """The actor's output for an env's raw observations; its mean is the deterministic action."""
        return self.inference(obs.tokens, obs.general, obs.mask)


def _resolve_checkpoint(path: Path | str) -> Path:
    path = Path(path)
    if path.is_dir():
        return latest_checkpoint(path)
    if not path.exists():
        raise ValueError(
            f"checkpoint {str(path)!r} does not exist; expected a model_<iteration>.pt file or a run directory"
        )
    return path


def _training_record(checkpoint_path: Path, checkpoint: dict[str, Any]) -> dict[str, Any]:
    """The training run's ``train`` record: embedded in a file of :func:`save_policy`, else the
    ``train`` section of the run's ``config.json``, or ``{}`` when there is none."""
    if "train" in checkpoint:
        if not isinstance(checkpoint["train"], dict):
            raise ValueError(
                f"{str(checkpoint_path)!r}: its 'train' record is {checkpoint['train']!r}; expected a dict"
            )
        return dict(checkpoint["train"])
    config = checkpoint_path.parent / "config.json"
    if not config.exists():
        return {}
    try:
        saved = json.loads(config.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(
            f"{str(config)!r}, beside checkpoint {checkpoint_path.name}, is not valid JSON ({exc})"
        ) from exc
    train = saved.get("train", {}) if isinstance(saved, dict) else None
    if not isinstance(train, dict):
        raise ValueError(f"{str(config)!r}: its 'train' section is {train!r}; expected the object `m2oe train` writes")
    return train


def _checked_record(path: Path, record: dict[str, Any]) -> dict[str, Any]:
    """``record``, refused with one line where its morphologies or gravity are not what
    ``m2oe train`` records (a list of morphology strings; m/s² > 0 or none)."""
    morphs, gravity = record.get("morphs", []), record.get("gravity")
    if not (isinstance(morphs, list) and all(isinstance(m, str) for m in morphs)):
        raise ValueError(
            f"the morphologies recorded for checkpoint {str(path)!r} are {morphs!r}; expected a list of strings"
        )
    if gravity is not None and not (finite(gravity) and 0 < gravity <= MAX_GRAVITY):
        raise ValueError(
            f"the gravity recorded for checkpoint {str(path)!r} is {gravity!r}; expected m/s² in (0, {MAX_GRAVITY:g}]"
        )
    return record


def save_policy(checkpoint: Path | str, out: Path | str) -> Path:
    """Write the policy of ``checkpoint`` (a file or run directory) alone, atomically: weights,
    normalizer and iteration, with the run's ``train`` record (morphologies, the distribution a
    ``random:K`` run drew them from, task, gravity) embedded,
    so that the file loads without its run directory.  The optimizer, RNG and env states of a
    training checkpoint are left out: a few hundred kB instead of megabytes."""
    path = _resolve_checkpoint(checkpoint)
    if Path(out).resolve() == path.resolve():
        raise ValueError(f"--export-policy {str(out)!r} is the checkpoint it exports; choose another file")
    ckpt = load_checkpoint(path)
    problem = contents_problem(ckpt, CHECKPOINT_KEYS)
    if problem is not None:
        raise ValueError(f"checkpoint {str(path)!r} cannot be exported: {problem}")
    record = _checked_record(path, _training_record(path, ckpt))
    slim = {k: ckpt[k] for k in (*CHECKPOINT_KEYS, "iteration") if k in ckpt}
    slim["train"] = {
        k: record[k] for k in ("morphs", "distribution", "task", "gravity", "policy", "envs", "seed") if k in record
    }
    atomic_torch_save(slim, out)
    return Path(out)


def _task(path: Path, record: dict[str, Any]) -> TaskConfig | None:
    """The training run's task configuration from its ``train`` record, or None if not recorded."""
    if "task" not in record:
        return None
    try:
        return from_fields(TaskConfig, record["task"])
    except ValueError as exc:
        raise ValueError(f"the task recorded for checkpoint {str(path)!r} is invalid: {exc}") from exc


def load_trained_policy(path: Path | str, device: str = "cpu") -> TrainedPolicy:
    """Restore the policy of a checkpoint (or of a run directory's latest one).

    Refuses, naming the file and what is wrong: a missing path, a file that is not a checkpoint
    of ``m2oe train``, and weights that do not fit the policy its own config describes.
    """
    path = _resolve_checkpoint(path)
    try:
        ckpt = load_checkpoint(path)
    except UnsafeCheckpointError:
        raise
    except Exception as exc:  # any unpickling failure means the same thing to the user
        raise ValueError(f"checkpoint {str(path)!r} could not be read ({type(exc).__name__}: {exc})") from exc
    problem = contents_problem(ckpt, CHECKPOINT_KEYS)
    if problem is not None:
        raise ValueError(f"checkpoint {str(path)!r} cannot be used: {problem}")
    dims = dict(ckpt["dims"])
    try:
        layout = layout_from_dims(dims)
    except ValueError as exc:
        raise ValueError(f"checkpoint {str(path)!r} cannot be used: {exc}") from exc
    try:
        cfg = policy_config_from_dict(dict(ckpt["policy_config"]))
    except ValueError as exc:
        raise ValueError(f"checkpoint {str(path)!r}: its policy_config is invalid: {exc}") from exc
    if cfg.kind != ckpt["policy_kind"]:
        raise ValueError(
            f"checkpoint {str(path)!r} says policy kind {ckpt['policy_kind']!r} but its config says {cfg.kind!r}"
        )
    policy = build_actor_critic(cfg, **network_dims(dims))
    normalizer = None
    if ckpt["normalizer"] is not None:
        normalizer = ObservationNormalizer(dims["module_obs_dim"], dims["general_obs_dim"], dims["critic_obs_dim"])
    try:
        policy.load_state_dict(ckpt["model"])
        if normalizer is not None:
            normalizer.load_state_dict(ckpt["normalizer"])
    except RuntimeError as exc:
        raise ValueError(
            f"checkpoint {str(path)!r}: its weights do not fit a {cfg.kind!r} policy of its config: "
            + " ".join(str(exc).split())
        ) from exc
    if normalizer is not None:
        normalizer.to(device)
    record = _checked_record(path, _training_record(path, ckpt))
    policy = policy.to(device).eval()
    return TrainedPolicy(
        path=path,
        policy=policy,
        inference=InferenceActor(policy, normalizer, int(dims["max_modules"])).eval(),
        dims=dims,
        layout=layout,
        morph_names=list(ckpt["morph_names"]),
        train_morphs=list(record.get("morphs", ckpt["morph_names"])),
        task=_task(path, record),
        iteration=int(ckpt.get("iteration", 0)),
        gravity=record.get("gravity"),
    )


def check_drivable(trained: TrainedPolicy, morphologies: list[Any]) -> None:
    """Refuse morphologies the trained policy cannot drive: module types it was not trained on,
    wider modules, another general observation, or (kinds of a fixed module count, whose input is
    padded to that size) more modules than it was trained with."""
    if int(trained.dims["general_obs_dim"]) != GENERAL_OBS_DIM:
        raise ValueError(
            f"checkpoint {str(trained.path)!r} has general_obs_dim = {trained.dims['general_obs_dim']}, "
            f"but the env has {GENERAL_OBS_DIM}"
        )
    try:
        trained.layout.check_drives(morphologies)
    except ValueError as exc:
        raise ValueError(f"checkpoint {str(trained.path)!r} cannot drive it: {exc}") from exc
    if trained.spec.fixed_module_count:
        too_many = [f"{m.name} ({m.num_modules} modules)" for m in morphologies if m.num_modules > trained.max_modules]
        if too_many:
            raise ValueError(
                f"the {trained.kind} policy of {str(trained.path)!r} was trained for at most {trained.max_modules} modules "
                f"(its input is padded to that size); it cannot drive {', '.join(too_many)}"
            )
