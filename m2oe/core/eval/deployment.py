"""What both exports of a trained actor share: the graph they trace (raw observations in, the
deterministic action out), the inputs it is traced with, the checks before export, and the
deployment metadata written into each file (ONNX metadata properties, a JSON extra file of the
TorchScript archive).

The metadata is what a robot's controller needs beside the weights to turn the model's output into
drive targets and to build its input:

* ``action_scales``, ``module_types``, ``joint_names`` (per module type, in its slot order) and
  ``default_joint_pos`` (per morphology, ``[M][J]`` rad): a limb joint's position target is
  ``default_joint_pos + action_scales["arm"] · action`` (rad), a wheel's velocity target
  ``action_scales["wheel"] · action`` (rad/s), as :mod:`m2oe.core.task.actions` maps them in
  training; slots past a module type's joints are padding;
* ``observation_layout``: for ``tokens`` (per module) and ``general``, each Table I term's
  ``[start, stop)`` slice, in the frames :mod:`m2oe.core.task.observations` documents; the inputs
  are raw observations (the normalizer is inside the model), padded module slots are zero with
  ``mask`` False;
* ``inputs`` and ``outputs``: each one's shape, a number where the file fixes it, a name where it
  is free;
* ``policy_kind``, ``checkpoint_iteration``, ``morph_names`` (the training morphologies, in
  order) and ``morphologies`` (the strings ``m2oe --morphs`` reads for them).
"""

from __future__ import annotations

import json
from typing import Any

import torch

from m2oe.core.eval.inference import InferenceActor, TrainedPolicy
from m2oe.core.task.config import TaskConfig
from m2oe.core.task.observations import GENERAL_TERMS, ObservationTerm, module_terms
from m2oe.morph import module_type, morphology_from_string

INPUT_NAMES = ("tokens", "general", "mask")
OUTPUT_NAMES = ("actions",)


class ActionGraph(torch.nn.Module):
    """The inference actor with only its action as output (exported graphs return tensors)."""

    def __init__(self, inference: InferenceActor) -> None:
        super().__init__()
        self.inference = inference

    def forward(self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.inference(tokens, general, mask).mean


def example_inputs(
    trained: TrainedPolicy, num_modules: int, batch: int, device: torch.device | str | None = None
) -> tuple[torch.Tensor, ...]:
    """Zero observations of the export's shapes, every module real, on ``device`` (default: the
    policy's)."""
    d = trained.dims
    device = next(trained.policy.parameters()).device if device is None else device
    return (
        torch.zeros(batch, num_modules, d["module_obs_dim"], device=device),
        torch.zeros(batch, d["general_obs_dim"], device=device),
        torch.ones(batch, num_modules, dtype=torch.bool, device=device),
    )


def check_exportable(trained: TrainedPolicy, num_modules: int, batch: int) -> None:
    """Refuse, in one line, an export the policy cannot make: no module or robot, a kind that does
    not export, more modules than a kind of fixed module count was trained for."""
    if num_modules < 1 or batch < 1:
        raise ValueError(f"export needs num_modules >= 1 and batch >= 1, got {num_modules} and {batch}")
    if not trained.spec.exportable:
        raise ValueError(f"a {trained.kind} policy does not export")
    if trained.spec.fixed_module_count and num_modules > trained.max_modules:
        raise ValueError(
            f"the {trained.kind} policy was trained for at most {trained.max_modules} modules, not {num_modules}"
        )


def _slices(terms: tuple[ObservationTerm, ...]) -> dict[str, list[int]]:
    slices, start = {}, 0
    for term in terms:
        slices[term.name] = [start, start + term.dim]
        start += term.dim
    return slices


def deployment_metadata(trained: TrainedPolicy, batch: int | str, num_modules: int | str) -> dict[str, Any]:
    """The metadata of the module docstring for ``trained``, exported for ``batch`` robots of
    ``num_modules`` module slots (a name where the file leaves that size free); the action scales
    are those of the training run's task (the default task's when the checkpoint travels without
    one, as evaluation then uses)."""
    token_terms = module_terms(trained.layout)
    widths = {"module_obs_dim": token_terms, "general_obs_dim": GENERAL_TERMS}
    for key, terms in widths.items():
        if trained.dims[key] != sum(t.dim for t in terms):
            raise ValueError(
                f"checkpoint {str(trained.path)!r} has {key} = {trained.dims[key]}, "
                f"but this task's observation has {sum(t.dim for t in terms)}"
            )
    actions = (trained.task or TaskConfig()).actions
    morphologies = [morphology_from_string(m) for m in trained.train_morphs]
    return {
        "policy_kind": trained.kind,
        "checkpoint_iteration": trained.iteration,
        "morph_names": list(trained.morph_names),
        "morphologies": list(trained.train_morphs),
        "inputs": {
            "tokens": [batch, num_modules, trained.dims["module_obs_dim"]],
            "general": [batch, trained.dims["general_obs_dim"]],
            "mask": [batch, num_modules],
        },
        "outputs": {"actions": [batch, num_modules, trained.dims["action_dim"]]},
        "observation_layout": {"tokens": _slices(token_terms), "general": _slices(GENERAL_TERMS)},
        "module_types": list(trained.layout.module_types),
        "joint_names": {t: list(module_type(t).joint_names) for t in trained.layout.module_types},
        "action_scales": {"arm": actions.arm_scale, "wheel": actions.wheel_scale},
        "default_joint_pos": {m.name: m.default_joint_pos.tolist() for m in morphologies},
    }


def metadata_strings(metadata: dict[str, Any]) -> dict[str, str]:
    """``metadata`` as string properties (ONNX's form): strings as they are, everything else as JSON."""
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in metadata.items()}
