"""The example plugin (``examples/m2oe-example-plugin``) as a user would use it: pip-installed
into a directory of its own, then found through its entry points by the m2oe CLI and trained with
its module type (in the morphology), its terrain, its reward term and its policy kind at once on
each backend.  And ``docs/extending.md``'s code blocks are the example's own lines, so the page
cannot drift from code that runs."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "examples" / "m2oe-example-plugin"
DOC = ROOT / "docs" / "extending.md"


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict[str, str]:
    """The environment of a process that sees the example installed (in a ``--target`` directory,
    so this venv is left as it was), built from a copy (so the checkout is too)."""
    source, target = tmp_path_factory.mktemp("src") / "plugin", tmp_path_factory.mktemp("site")
    shutil.copytree(PLUGIN, source, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "build"))
    pip = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--target", str(target)]
    done = subprocess.run([*pip, str(source)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(target), os.environ.get("PYTHONPATH")]))}


def m2oe(env: dict[str, str], *args: str) -> str:
    done = subprocess.run(
        [sys.executable, "-m", "m2oe.cli", *args], capture_output=True, text=True, env=env, timeout=600
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


@pytest.fixture
def example(monkeypatch):
    """The example's package importable in this process (not registered)."""
    monkeypatch.syspath_prepend(str(PLUGIN))
    import m2oe_example.module
    import m2oe_example.policy
    import m2oe_example.rewards
    import m2oe_example.terrain

    return m2oe_example


@pytest.fixture
def steer(example, monkeypatch):
    """The example's module type, registered for this test only."""
    from m2oe.morph import modules

    monkeypatch.setitem(modules._RUNTIME, "steer", example.module.STEER_TYPE)
    return example.module


def test_the_steps_climb_and_come_down_at_their_set_heights(example):
    steps = example.terrain.Steps(step_height=0.05, step_length=1.0, count=2)
    x = np.array([0.5, 1.5, 2.5, 3.5, 4.5, -0.5])
    assert np.allclose(steps.height(x, np.zeros_like(x)), [0.0, 0.05, 0.10, 0.05, 0.0, 0.05])
    assert steps.relief == pytest.approx(0.10)
    with pytest.raises(ValueError, match="count = 0 is invalid"):
        example.terrain.Steps(count=0)


def test_the_upright_reward_falls_to_zero_when_the_robot_tips(example):
    from types import SimpleNamespace

    gravity = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.6, -0.8], [0.0, -1.0, 0.0]])
    state = SimpleNamespace(robot=SimpleNamespace(projected_gravity_b=gravity))
    assert example.rewards.upright(state).tolist() == [1.0, 0.0, 0.0]
    assert example.rewards.upright(state, min_cos=0.7).tolist() == [1.0, 1.0, 0.0]


def test_the_per_module_actor_reads_only_its_own_module(example):
    cfg = example.policy.PerModuleConfig(hidden=(16,))
    actor = example.policy.PerModuleActor(33, 12, 9, cfg)
    tokens, general = torch.randn(2, 3, 33), torch.randn(2, 12)
    mask = torch.tensor([[True, True, True], [True, True, False]])
    mean = actor(tokens, general, mask).mean
    tokens[:, 1] += 1.0  # another module's token changes
    again = actor(tokens, general, mask).mean
    assert torch.equal(mean[:, 0], again[:, 0]) and not torch.equal(mean[0, 1], again[0, 1])
    assert torch.all(mean[1, 2] == 0)  # padding


def test_the_steer_module_s_asset_is_what_its_numbers_author(steer):
    from pxr import Usd, UsdPhysics

    assert steer.asset_path().read_text() == steer.asset_text()
    stage = Usd.Stage.Open(str(steer.asset_path()))
    for joint in steer.STEER_TYPE.joints:
        prim = stage.GetPrimAtPath(f"/Steer/joints/{joint.name}")
        authored = UsdPhysics.RevoluteJoint(prim)
        drive = UsdPhysics.DriveAPI(prim, "angular")
        assert authored.GetAxisAttr().Get() == joint.axis
        gains = (drive.GetStiffnessAttr().Get(), drive.GetDampingAttr().Get(), drive.GetMaxForceAttr().Get())
        assert gains == pytest.approx((math.radians(joint.stiffness), math.radians(joint.damping), joint.effort_limit))
        upper = authored.GetUpperLimitAttr().Get()  # the schema's fallback is inf: no limit
        assert (math.radians(upper) if math.isfinite(upper) else None) == pytest.approx(joint.limit)
        assert (joint.kind == "wheel") == (joint.stiffness == 0.0)


@pytest.mark.sim
def test_a_cart_on_the_steer_module_drives_where_its_knuckles_point(steer):
    """On a cart of the steer module carrying a limb (Minimal's tripod), the same wheel speed drives
    straight ahead with the knuckles at zero and off to the left with them steered left."""
    pytest.importorskip("m2oe_mujoco")
    from m2oe.backends import SceneSpec, load
    from m2oe.morph import morphology_from_string

    cart = morphology_from_string("steer,limb:cart")
    assert cart.action_dim == 4 + 7 and cart.modules[0].joint_kinds == ("limb", "limb", "wheel", "wheel")
    ends = []
    for steering in (0.0, 0.3):
        scene = load("mujoco").build(SceneSpec([cart], num_worlds=1))
        try:
            (group,) = scene.groups
            targets = torch.as_tensor(cart.default_joint_pos, dtype=torch.float32)[None].clone()
            targets[0, 0, :4] = torch.tensor([steering, steering, 2.0, 2.0])  # knuckles (rad), wheels (rad/s)
            group.set_targets(targets)
            for _ in range(100):  # 2 s
                scene.step()
            assert group.joint_pos[0, 0, :2].tolist() == pytest.approx([steering] * 2, abs=0.02)
            ends.append(group.root_pos_w[0, :2].tolist())
        finally:
            scene.close()
    (x0, y0), (x1, y1) = ends
    assert x0 > 0.5 and abs(y0) < 0.05  # straight ahead
    assert x1 > 0.4 and y1 > 0.15  # to the left


def test_each_code_block_of_the_page_is_the_example_s_own_code():
    blocks = re.findall(r"```\w+\n# (\S+)\n(.*?)```", DOC.read_text(), re.S)
    assert {path for path, _ in blocks} >= {
        f"examples/m2oe-example-plugin/{p}"
        for p in (
            "pyproject.toml",
            "m2oe_example/rewards.py",
            "m2oe_example/policy.py",
            "m2oe_example/terrain.py",
            "m2oe_example/module.py",
        )
    }
    for path, body in blocks:
        assert body in (ROOT / path).read_text(), f"docs/extending.md's block of {path} is not in that file"


@pytest.mark.slow
@pytest.mark.subprocess
def test_the_installed_example_is_found_and_listed(installed):
    assert re.search(r"steps .*m2oe-example-plugin", m2oe(installed, "terrains"))
    assert re.search(r"steer +4 joints.*m2oe-example-plugin", m2oe(installed, "compose", "--list"))
    assert "permodule" in m2oe(installed, "train", "--help")
    config = m2oe(
        installed,
        *("train", "--policy", "permodule", "--terrain", "steps:step_height=0.03", "--print-config"),
        *("--set", "task.rewards.upright.func=upright", "task.rewards.upright.weight=0.5"),
    )
    assert re.search(r"upright:\n\s+func: upright\n\s+weight: 0.5\n\s+params:\n\s+min_cos: 0.9", config)


@pytest.mark.slow
@pytest.mark.sim
@pytest.mark.subprocess
@pytest.mark.parametrize("backend", ["newton", "mujoco"])
def test_the_installed_example_trains_two_iterations_with_all_four(installed, backend, tmp_path):
    """One run uses the module type (a cart of ``steer`` carrying a limb, beside Minimal), the
    terrain, the reward term and the policy kind; the cart passes the standing check first."""
    if backend == "mujoco":
        pytest.importorskip("m2oe_mujoco")
    run = tmp_path / "run"
    m2oe(
        installed,
        *("train", "--backend", backend, "--device", "cpu", "--envs", "2", "--iterations", "2", "--out", str(run)),
        *("--threads", "1"),  # one process: the ranks' own start is tested elsewhere
        *("--policy", "permodule", "--terrain", "steps:step_height=0.03", "--morphs", "minimal", "steer,limb:cart"),
        *("--set", "task.rewards.upright.func=upright", "task.rewards.upright.weight=0.5"),
    )
    config = json.loads((run / "config.json").read_text())
    assert config["policy"]["kind"] == "permodule"
    task = config["train"]["task"]
    progress = (run / "progress.csv").read_text()
    assert "cart2_steer_limb" in progress.splitlines()[0]  # the cart's own columns
    assert task["terrain"] == "steps:step_height=0.03"
    assert task["rewards"]["upright"] == {"func": "upright", "weight": 0.5, "params": {"min_cos": 0.9}}
    assert len((run / "progress.csv").read_text().splitlines()) == 1 + 2  # a header and two iterations
    assert (run / "model_000002.pt").is_file()
