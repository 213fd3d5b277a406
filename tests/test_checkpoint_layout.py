"""Checkpoints written before module types had their own joints (layout version 1: ``arm``
modules, 9 joint slots, no type feature) load under the versioned layout and give the actions
they gave then (``tests/data/policy_actions.pt``, recorded with the old code by
``tests/data/record_policy_actions.py``); a layout version-2 ``dims`` records its module types."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from m2oe.cli import main
from m2oe.core.eval.inference import load_trained_policy
from m2oe.core.task.layout import LAYOUT_VERSION, TokenLayout, layout_from_dims

ROOT = Path(__file__).resolve().parents[1]
RECORDED = torch.load(ROOT / "tests" / "data" / "policy_actions.pt", weights_only=True)


# The recording also holds model_001450/1475 of each run, which results/ no longer keeps, and the
# policies then shipped (the same runs' iteration 1500), which later runs have replaced.
KEPT = sorted(name for name in RECORDED["actions"] if name.startswith("results/") and (ROOT / name).exists())


def test_every_committed_version_one_run_was_recorded() -> None:
    committed = {str(p.relative_to(ROOT)) for p in (ROOT / "results" / "table3-cpu").glob("*/model_*.pt")}
    assert len(committed) == 3 and committed <= set(KEPT)


@pytest.mark.parametrize("checkpoint", KEPT)
def test_an_old_checkpoint_gives_the_actions_it_gave_before(checkpoint: str) -> None:
    trained = load_trained_policy(ROOT / checkpoint)
    assert trained.layout == TokenLayout(("arm",), 9) and trained.layout.module_obs_dim == 33
    tokens, general, mask = RECORDED["tokens_general_mask"]
    with torch.no_grad():
        actions = trained.inference(tokens, general, mask).mean * mask.unsqueeze(-1)
    torch.testing.assert_close(actions, RECORDED["actions"][checkpoint], atol=1e-6, rtol=0)


def test_layout_version_two_records_the_module_types_and_checks_the_width() -> None:
    layout = TokenLayout(("wheel", "limb"), 7)
    dims = {"module_obs_dim": layout.module_obs_dim, "action_dim": 7, **layout.dims()}
    assert dims["layout_version"] == LAYOUT_VERSION and layout_from_dims(dims) == layout
    with pytest.raises(ValueError, match="tokens of 34 values"):
        layout_from_dims({**dims, "module_obs_dim": 34})
    with pytest.raises(ValueError, match="newer"):
        layout_from_dims({**dims, "layout_version": LAYOUT_VERSION + 1})
    assert layout_from_dims({"module_obs_dim": 33, "action_dim": 9}) == TokenLayout(("arm",), 9)


def test_the_layout_records_whether_tokens_hold_the_rolling_direction() -> None:
    layout = TokenLayout(("arm", "wheel"), 9, rolling_direction=True)
    dims = {"module_obs_dim": 37, "action_dim": 9, **layout.dims()}
    assert layout.module_obs_dim == 37 and layout_from_dims(dims) == layout
    assert not layout_from_dims({**dims, "module_obs_dim": 35, "rolling_direction": False}).rolling_direction
    with pytest.raises(ValueError, match="with the rolling direction make 37"):
        layout_from_dims({**dims, "module_obs_dim": 35})
    with pytest.raises(ValueError, match="rolling_direction = 'yes'; expected true or false"):
        layout_from_dims({**dims, "rolling_direction": "yes"})


@pytest.mark.slow
@pytest.mark.sim
def test_a_committed_run_resumes_under_the_new_layout(tmp_path: Path) -> None:
    """``results/table3-cpu/m2oe`` (written with layout version 1, its env state holding the 7 arm
    targets of each module) resumes for one more iteration and then records version 2."""
    run = tmp_path / "m2oe"
    run.mkdir()
    for name in ("config.json", "progress.csv", "model_001500.pt"):
        shutil.copy(ROOT / "results" / "table3-cpu" / "m2oe" / name, run / name)
    torch.set_num_threads(1)
    assert main(["train", "--resume", str(run), "--iterations", "1501", "--device", "cpu"]) == 0
    ckpt = torch.load(run / "model_001501.pt", weights_only=False)
    assert ckpt["dims"]["layout_version"] == LAYOUT_VERSION and ckpt["dims"]["module_types"] == ["arm"]
    assert ckpt["local_states"][0]["env"]["limb_target"].shape == (3 * 64, 3, 9)
