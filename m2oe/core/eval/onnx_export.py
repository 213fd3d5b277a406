"""The trained actor as an ONNX model, for deployment without torch.

Inputs are the env's raw observations (the normalizer is part of the graph): ``tokens``
``[B, M, 33]`` float32, ``general`` ``[B, 12]`` float32 and ``mask`` ``[B, M]`` bool (True for real
modules); the output ``actions`` ``[B, M, 9]`` is the deterministic action (the policy's mean), in
the env's action convention.  Shapes are fixed at export: torch's TorchScript exporter needs the
layer-norm widths of the stacked experts as constants, which it cannot keep once the batch or
module axis is dynamic (and the torch.export-based exporter needs ``onnxscript``, which m2oe does
not depend on).  A morphology with fewer modules than ``M`` is driven by padding its tokens and
setting ``mask`` False there; the token models give exactly the unpadded result.  The model's
metadata names the policy kind, ``M`` and the training morphologies.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import onnx
import torch

from m2oe.core.eval.inference import InferenceActor, TrainedPolicy
from m2oe.core.learn.checkpoint import atomic_write

INPUT_NAMES = ("tokens", "general", "mask")
OUTPUT_NAMES = ("actions",)
OPSET = 17


class ActionGraph(torch.nn.Module):
    """The inference actor with only its action as output (ONNX graphs return tensors)."""

    def __init__(self, inference: InferenceActor) -> None:
        super().__init__()
        self.inference = inference

    def forward(self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.inference(tokens, general, mask).mean


def example_inputs(trained: TrainedPolicy, num_modules: int, batch: int) -> tuple[torch.Tensor, ...]:
    """Zero observations of the export's shapes on the policy's device, every module real."""
    d, device = trained.dims, next(trained.policy.parameters()).device
    return (
        torch.zeros(batch, num_modules, d["module_obs_dim"], device=device),
        torch.zeros(batch, d["general_obs_dim"], device=device),
        torch.ones(batch, num_modules, dtype=torch.bool, device=device),
    )


def export_onnx(trained: TrainedPolicy, path: Path | str, num_modules: int | None = None, batch: int = 1) -> Path:
    """Write the actor of ``trained`` for ``batch`` robots of up to ``num_modules`` modules
    (default: the module count it was trained for) to ``path``, atomically."""
    num_modules = trained.max_modules if num_modules is None else num_modules
    if num_modules < 1 or batch < 1:
        raise ValueError(f"ONNX export needs num_modules >= 1 and batch >= 1, got {num_modules} and {batch}")
    if not trained.spec.exportable:
        raise ValueError(f"a {trained.kind} policy does not export to ONNX")
    if trained.spec.fixed_module_count and num_modules > trained.max_modules:
        raise ValueError(
            f"the {trained.kind} policy was trained for at most {trained.max_modules} modules, not {num_modules}"
        )
    graph = ActionGraph(trained.inference).eval()
    buffer = io.BytesIO()
    # Not under no_grad: without autograd, torch's Transformer layers in eval mode take a fused
    # fast path (aten::_transformer_encoder_layer_fwd) that has no ONNX export.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the TorchScript exporter: see the module docstring
        warnings.simplefilter("ignore", torch.jit.TracerWarning)  # shape-dependent padding: shapes are fixed here
        torch.onnx.export(
            graph,
            example_inputs(trained, num_modules, batch),
            buffer,
            dynamo=False,
            input_names=list(INPUT_NAMES),
            output_names=list(OUTPUT_NAMES),
            opset_version=OPSET,
        )
    model = onnx.load_from_string(buffer.getvalue())
    metadata = {
        "policy_kind": trained.kind,
        "num_modules": str(num_modules),
        "batch": str(batch),
        "morph_names": ",".join(trained.morph_names),
        "checkpoint_iteration": str(trained.iteration),
    }
    for key, value in metadata.items():
        model.metadata_props.add(key=key, value=value)
    onnx.checker.check_model(model)
    path = Path(path)
    atomic_write(path, lambda f: f.write(model.SerializeToString()))
    return path
