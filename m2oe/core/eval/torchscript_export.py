"""The trained actor as a TorchScript module, for deployment with torch alone (no m2oe, no Python
class of the policy): ``torch.jit.load(path)(tokens, general, mask)`` returns the actions.

Inputs and output are the ONNX model's (:mod:`m2oe.core.eval.onnx_export`): raw ``tokens``
``[B, M, D]``, ``general`` ``[B, 12]``, ``mask`` ``[B, M]`` bool in, the deterministic action
``[B, M, J]`` out (D = 33, J = 9 for ``arm`` modules), normalizer inside.  The batch is free; so
is ``M`` for the token models (M2oE, Transformer), while a JointMLP, whose input has a fixed
size, takes exactly the ``M`` it was trained for (pad with ``mask`` False).  The module is traced on the CPU (``torch.jit.script``
cannot compile the policies' dataclass outputs) and frozen, its weights constants; ``.to(device)``
moves it.  :mod:`m2oe.core.eval.deployment`'s metadata travels inside the archive as the extra
file :data:`METADATA_FILE`::

    extra = {"m2oe.json": ""}
    policy = torch.jit.load("policy.pt", _extra_files=extra)
    metadata = json.loads(extra["m2oe.json"])
"""

from __future__ import annotations

import copy
import json
import warnings
from pathlib import Path

import torch

from m2oe.core.eval.deployment import ActionGraph, check_exportable, deployment_metadata, example_inputs
from m2oe.core.eval.inference import TrainedPolicy
from m2oe.core.io import atomic_write

METADATA_FILE = "m2oe.json"
TRACE_BATCH = 2  # not 1, so that no operation is traced as a broadcast over a batch of one


def export_torchscript(trained: TrainedPolicy, path: Path | str) -> Path:
    """Write the actor of ``trained`` as a frozen TorchScript module to ``path``, atomically."""
    check_exportable(trained, trained.max_modules, TRACE_BATCH)
    modules = trained.max_modules if trained.spec.fixed_module_count else "modules"
    metadata = deployment_metadata(trained, "batch", modules)
    graph = ActionGraph(copy.deepcopy(trained.inference).cpu()).eval()
    # Traced with autograd on, as the ONNX export is: see onnx_export.py on the Transformer's fast path.
    path = Path(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit's: TorchScript is the format asked for
        warnings.simplefilter("ignore", torch.jit.TracerWarning)  # the JointMLP's padding: its M is fixed, as said
        # No check_trace: it traces again under no_grad, where the Transformer takes its fast path,
        # and reports the two graphs as different; tests/test_export.py compares the actions instead.
        traced = torch.jit.trace(
            graph, example_inputs(trained, trained.max_modules, TRACE_BATCH, "cpu"), check_trace=False
        )
        frozen = torch.jit.freeze(traced)
        atomic_write(path, lambda f: torch.jit.save(frozen, f, _extra_files={METADATA_FILE: json.dumps(metadata)}))
    return path
