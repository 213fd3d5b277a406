"""The trained actor as an ONNX model, for deployment without torch.

Inputs are the env's raw observations (the normalizer is part of the graph): ``tokens``
``[B, M, D]`` float32, ``general`` ``[B, 12]`` float32 and ``mask`` ``[B, M]`` bool (True for real modules);
the output ``actions`` ``[B, M, J]`` is the deterministic action (the policy's mean), in the env's
action convention (D = 33 and J = 9 for ``arm`` modules: the checkpoint's token layout).  Shapes
are fixed at export: torch's TorchScript exporter needs the layer-norm widths of the stacked
experts as constants, which it cannot keep once the batch or module axis is dynamic (and the
torch.export-based exporter needs ``onnxscript``, which m2oe does not depend on).  A morphology
with fewer modules than ``M`` is driven by padding its tokens and setting ``mask`` False there; the
token models give exactly the unpadded result.  The model's metadata properties are
:mod:`m2oe.core.eval.deployment`'s (action scales, default joint positions, observation layout,
morphologies), lists and numbers as JSON, and ``batch`` and ``num_modules``."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import onnx
import torch

from m2oe.core.eval.deployment import (
    INPUT_NAMES,
    OUTPUT_NAMES,
    ActionGraph,
    check_exportable,
    deployment_metadata,
    example_inputs,
    metadata_strings,
)
from m2oe.core.eval.inference import TrainedPolicy
from m2oe.core.io import atomic_write

OPSET = 17


def export_onnx(trained: TrainedPolicy, path: Path | str, num_modules: int | None = None, batch: int = 1) -> Path:
    """Write the actor of ``trained`` for ``batch`` robots of up to ``num_modules`` modules
    (default: the module count it was trained for) to ``path``, atomically."""
    num_modules = trained.max_modules if num_modules is None else num_modules
    check_exportable(trained, num_modules, batch)
    metadata = {**deployment_metadata(trained, batch, num_modules), "num_modules": num_modules, "batch": batch}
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
    for key, value in metadata_strings(metadata).items():
        model.metadata_props.add(key=key, value=value)
    onnx.checker.check_model(model)
    path = Path(path)
    atomic_write(path, lambda f: f.write(model.SerializeToString()))
    return path
