"""The deployable exports as a robot's controller meets them: a TorchScript file and an ONNX file
that run in a Python where m2oe cannot be imported, act as the PyTorch policy does, and carry the
action scales, default joint positions, observation layout and morphologies.

The policies are built by hand (small, their normalizer fed random data) and saved as
``--export-policy`` files, so that no scene is built."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict
from types import SimpleNamespace

import numpy as np
import onnx
import pytest
import torch
from test_eval_metrics import small_policy
from test_policies import single_thread  # noqa: F401 (autouse fixture)

from m2oe.cli import main
from m2oe.core.eval.inference import load_trained_policy
from m2oe.core.eval.onnx_export import export_onnx
from m2oe.core.eval.torchscript_export import METADATA_FILE, export_torchscript
from m2oe.core.learn.config import to_dict
from m2oe.core.learn.normalizer import ObservationNormalizer
from m2oe.core.learn.policies import build_actor_critic
from m2oe.core.task.config import ActionsConfig, TaskConfig
from m2oe.morph import DRAGON, MINIMAL, TRICYCLE

pytestmark = [pytest.mark.slow, pytest.mark.subprocess]

DIMS = {"max_modules": 3, "module_obs_dim": 33, "general_obs_dim": 12, "action_dim": 9, "critic_obs_dim": 13}
TASK = TaskConfig(actions=ActionsConfig(arm_scale=0.2, wheel_scale=8.0))

# Runs in `python -I` outside the checkout with m2oe made unimportable: what a robot without m2oe has.
DEPLOYED = """
import json, sys
sys.modules["m2oe"] = None  # any import of m2oe now fails
import numpy as np, onnx, onnxruntime, torch
inputs = dict(np.load("inputs.npz"))
extra = {"m2oe.json": ""}
policy = torch.jit.load("policy.pt", _extra_files=extra)
batch = {k: torch.from_numpy(v) for k, v in inputs.items()}
jit = policy(batch["tokens"], batch["general"], batch["mask"]).numpy()
session = onnxruntime.InferenceSession("policy.onnx", providers=["CPUExecutionProvider"])
(ort,) = session.run(None, inputs)
assert not any(name == "m2oe" or name.startswith("m2oe.") for name in sys.modules if sys.modules[name] is not None)
onnx_metadata = {p.key: p.value for p in onnx.load("policy.onnx").metadata_props}
np.savez("actions.npz", jit=jit, ort=ort)
print(json.dumps({"jit": json.loads(extra["m2oe.json"]), "onnx": onnx_metadata}))
"""


def exported_policy_file(kind: str, path):
    """A ``--export-policy`` file of a small ``kind`` policy with a normalizer that is not the identity."""
    torch.manual_seed(0)
    policy = build_actor_critic(small_policy(kind), **DIMS)
    normalizer = ObservationNormalizer(33, 12, 13)
    normalizer.update(
        SimpleNamespace(
            tokens=torch.randn(64, 3, 33) * 2 + 1,
            general=torch.randn(64, 12) * 3 - 1,
            mask=torch.ones(64, 3, dtype=torch.bool),
            critic=torch.randn(64, 13),
        )
    )
    torch.save(
        {
            "policy_kind": kind,
            "policy_config": to_dict(small_policy(kind)),
            "morph_names": ["minimal", "dragon", "tricycle"],
            "dims": DIMS,
            "model": policy.state_dict(),
            "normalizer": normalizer.state_dict(),
            "iteration": 7,
            "train": {"morphs": ["minimal", "dragon", "tricycle"], "task": asdict(TASK)},
        },
        path,
    )
    return path


def observations(batch: int, modules: int, seed: int = 0) -> dict[str, np.ndarray]:
    gen = torch.Generator().manual_seed(seed)
    mask = torch.ones(batch, modules, dtype=torch.bool)
    mask[0, 1:] = False  # a Minimal padded to the module slots
    mask[1, 2:] = False  # a Dragon
    tokens = torch.randn(batch, modules, 33, generator=gen) * mask.unsqueeze(-1)
    return {"tokens": tokens.numpy(), "general": torch.randn(batch, 12, generator=gen).numpy(), "mask": mask.numpy()}


KINDS = ("m2oe", "jointmlp", "transformer")


@pytest.fixture(scope="module")
def deployed(tmp_path_factory):
    """Per kind: its policy, the observations, the actions of both exports and their metadata,
    all run in one Python without m2oe (one interpreter start instead of three)."""
    root = tmp_path_factory.mktemp("robots")
    inputs, policies = observations(4, 3), {}
    for kind in KINDS:
        (root / kind).mkdir()
        policies[kind] = load_trained_policy(exported_policy_file(kind, root / f"{kind}.pt"))
        export_torchscript(policies[kind], root / kind / "policy.pt")
        export_onnx(policies[kind], root / kind / "policy.onnx", batch=4)
        np.savez(root / kind / "inputs.npz", **inputs)
    script = f"import os\nfor kind in {KINDS!r}:\n    os.chdir({str(root)!r} + '/' + kind)\n"
    script += "".join(f"    {line}\n" for line in DEPLOYED.strip().splitlines())
    run = subprocess.run([sys.executable, "-I", "-c", script], cwd=root, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    metadata = [json.loads(line) for line in run.stdout.splitlines()]
    return {
        kind: (policies[kind], inputs, np.load(root / kind / "actions.npz"), found)
        for kind, found in zip(KINDS, metadata, strict=True)
    }


@pytest.mark.parametrize("kind", KINDS)
def test_both_exports_run_without_m2oe_and_act_as_the_policy(kind, deployed):
    trained, inputs, actions, metadata = deployed[kind]
    with torch.no_grad():
        expected = trained.inference(*(torch.from_numpy(inputs[k]) for k in ("tokens", "general", "mask"))).mean
    np.testing.assert_allclose(actions["jit"], expected.numpy(), atol=1e-5)
    np.testing.assert_allclose(actions["ort"], expected.numpy(), atol=1e-5)
    assert np.abs(expected.numpy()).max() > 1e-3  # the comparison is not of zeros

    onnx_metadata = {k: v if k == "policy_kind" else json.loads(v) for k, v in metadata["onnx"].items()}
    for found in (metadata["jit"], onnx_metadata):
        assert found["policy_kind"] == kind and found["checkpoint_iteration"] == 7
        assert found["morph_names"] == ["minimal", "dragon", "tricycle"]
        assert found["action_scales"] == {"arm": 0.2, "wheel": 8.0}
        for morphology in (MINIMAL, DRAGON, TRICYCLE):
            np.testing.assert_allclose(found["default_joint_pos"][morphology.name], morphology.default_joint_pos)
        layout = found["observation_layout"]
        assert layout["tokens"]["joint_pos"] == [0, 9] and layout["tokens"]["last_action"] == [24, 33]
        assert layout["general"]["base_lin_vel"] == [0, 3] and layout["general"]["projected_gravity"] == [9, 12]
        assert found["module_types"] == ["arm"]
        assert found["joint_names"]["arm"][0] == "arm_joint1" and found["joint_names"]["arm"][-1] == "wheel_right_joint"
    assert onnx_metadata["inputs"]["tokens"] == [4, 3, 33]
    free = 3 if kind == "jointmlp" else "modules"  # a JointMLP's input size is fixed
    assert metadata["jit"]["inputs"]["tokens"] == ["batch", free, 33]


def test_the_torchscript_token_policies_take_any_batch_and_module_count(tmp_path):
    trained = load_trained_policy(exported_policy_file("m2oe", tmp_path / "source.pt"))
    policy = torch.jit.load(str(export_torchscript(trained, tmp_path / "policy.pt")))
    for batch, modules in ((1, 1), (5, 2), (3, 4)):
        inputs = {k: torch.from_numpy(v) for k, v in observations(max(batch, 2), modules, seed=batch).items()}
        args = [inputs[k][:batch] for k in ("tokens", "general", "mask")]
        with torch.no_grad():
            torch.testing.assert_close(policy(*args), trained.inference(*args).mean, atol=1e-5, rtol=1e-5)


def test_play_exports_torchscript_without_a_scene_and_refuses_a_bad_name(tmp_path, capsys):
    source = exported_policy_file("transformer", tmp_path / "source.pt")
    out = tmp_path / "policy.pt"
    assert main(["play", str(source), "--export-jit", str(out), "--device", "cpu"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    extra = {METADATA_FILE: ""}
    torch.jit.load(str(out), _extra_files=extra)
    assert json.loads(extra[METADATA_FILE])["policy_kind"] == "transformer"
    assert main(["play", str(source), "--export-jit", str(tmp_path / "policy.onnx"), "--device", "cpu"]) == 2
    assert "--export-jit" in capsys.readouterr().err and not (tmp_path / "policy.onnx").exists()
    onnx.checker.check_model(str(export_onnx(load_trained_policy(source), tmp_path / "p.onnx")))
