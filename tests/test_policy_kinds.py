"""Each policy kind owns its config: checkpoints saved in the earlier flat layout (the preset runs of
``results/table3-cpu/``) load to their kind's config and give the actions they gave before; kinds
come from the registry or from the entry-point group ``m2oe.policies``.

``fixtures/shipped_policy_actions.pt`` holds the deterministic actions of those three policies (then
shipped) on 6 fixed observations (1–3 modules), recorded before the policy configs were split by kind."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path

import pytest
import torch

from m2oe.core.eval.inference import load_trained_policy
from m2oe.core.learn.checkpoint import check_compatible, load_checkpoint
from m2oe.core.learn.policies import (
    PolicySpec,
    build_actor_critic,
    policy_config_from_dict,
    policy_kinds,
    policy_spec,
    registry,
)
from m2oe.core.learn.policies.blocks import MLPCritic
from m2oe.core.learn.policies.jointmlp import JointMLPActor, JointMLPConfig

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = torch.load(Path(__file__).parent / "fixtures" / "shipped_policy_actions.pt", weights_only=True)


@pytest.mark.parametrize("kind", ["m2oe", "transformer", "jointmlp"])
def test_flat_layout_policies_give_the_recorded_actions(kind: str) -> None:
    path = ROOT / "results" / "table3-cpu" / kind / "model_001500.pt"
    ckpt = load_checkpoint(path)
    assert registry.OLD_FLAT_FIELDS <= set(ckpt["policy_config"])  # saved in the flat layout
    trained = load_trained_policy(path)
    assert type(trained.policy.actor).__name__ == {"m2oe": "M2oEActor", "transformer": "TransformerActor"}.get(
        kind, "JointMLPActor"
    )
    with torch.no_grad():
        actions = trained.inference(FIXTURE["tokens"], FIXTURE["general"], FIXTURE["mask"]).mean
    torch.testing.assert_close(actions, FIXTURE["actions"][kind], atol=1e-6, rtol=0)
    check_compatible(ckpt, policy_config_from_dict(ckpt["policy_config"]), ckpt["morph_names"], path)


OLD_LAYOUT_RUNS = sorted(
    p for runs in ("table3-cpu", "table3-seeds") for p in (ROOT / "results" / runs).rglob("config.json")
)
"""Runs committed with the flat policy section (later ones, such as results/zeroshot/, are not)."""


@pytest.mark.parametrize("path", OLD_LAYOUT_RUNS, ids=lambda p: p.parent.name)
def test_committed_runs_policy_sections_load_to_their_kinds_config(path: Path) -> None:
    flat = json.loads(path.read_text())["policy"]
    cfg = policy_config_from_dict(flat)
    own = asdict(cfg)
    assert type(cfg) is policy_spec(flat["kind"]).config and set(own) < set(flat)
    assert all(own[k] == (tuple(v) if isinstance(v, list) else v) for k, v in flat.items() if k in own)
    assert policy_config_from_dict(json.loads(json.dumps(own))) == cfg  # today's layout reads back too


def test_a_flat_dict_with_an_unknown_field_is_refused() -> None:
    flat = json.loads((ROOT / "results" / "table3-cpu" / "m2oe" / "config.json").read_text())["policy"]
    with pytest.raises(ValueError, match=r"policy kind 'm2oe' has no field\(s\) \['wings'\]; its fields are"):
        policy_config_from_dict({**flat, "wings": 2})


@dataclass
class WideMLPConfig(JointMLPConfig):
    kind: str = "widemlp"
    mlp_hidden: tuple[int, ...] = (512,)


WIDE = PolicySpec("widemlp", actor=JointMLPActor, critic=MLPCritic, config=WideMLPConfig, fixed_module_count=True)


def plugins(monkeypatch, **values: str) -> None:
    eps = [metadata.EntryPoint(name, value, registry.ENTRY_POINT_GROUP) for name, value in values.items()]
    monkeypatch.setattr(
        registry.metadata, "entry_points", lambda group: eps if group == registry.ENTRY_POINT_GROUP else []
    )


def test_a_kind_registered_by_an_entry_point_is_listed_and_built(monkeypatch) -> None:
    plugins(monkeypatch, widemlp=f"{__name__}:WIDE", m2oe="elsewhere:SPEC")
    assert policy_kinds() == ("m2oe", "jointmlp", "transformer", "widemlp")  # a built-in name wins
    assert policy_spec("m2oe") is registry.POLICIES["m2oe"]
    policy = build_actor_critic(registry.policy_config("widemlp"), max_modules=2)
    assert policy.kind == "widemlp" and policy.actor.net[0].out_features == 512


def test_a_broken_plugin_kind_is_one_line(monkeypatch) -> None:
    plugins(monkeypatch, broken="no_such_package.kind:SPEC", wrong=f"{__name__}:WideMLPConfig")
    with pytest.raises(ValueError, match=r"policy kind 'broken' \(no_such_package.kind:SPEC\) failed to import"):
        policy_spec("broken")
    with pytest.raises(ValueError, match=r"policy kind 'wrong' points at .*, not a PolicySpec"):
        policy_spec("wrong")
    with pytest.raises(ValueError, match=r"policy kind 'nope' is unknown; expected one of \['m2oe', 'jointmlp'"):
        policy_spec("nope")
