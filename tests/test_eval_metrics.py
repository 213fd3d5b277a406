"""Table III metrics, gate statistics and the inference actor on synthetic data (no simulator)."""

from __future__ import annotations

import csv
import io
import math
from types import SimpleNamespace

import pytest
import torch

from m2oe.core.eval.evaluation import (
    EvalProtocol,
    EvalResult,
    GateStatistics,
    MorphologyResult,
    Step,
    TrackingStatistics,
    evaluation_task,
    to_module_order,
)
from m2oe.core.eval.inference import InferenceActor
from m2oe.core.eval.plots import ema
from m2oe.core.eval.suite import SuiteResult, suite_csv, suite_markdown
from m2oe.core.eval.tables import table_csv, table_markdown
from m2oe.core.learn.normalizer import ObservationNormalizer
from m2oe.core.learn.policies import ActorOutput, PolicyConfig, build_actor_critic, policy_config
from m2oe.core.task.config import TaskConfig
from m2oe.core.task.env import Observations

B = torch.tensor


def finished(env_ids: list[int], time_out: list[float], nonfinite: list[float]) -> dict[str, torch.Tensor]:
    """``extras["finished"]`` of four envs as :meth:`MultiMorphEnv.step` reports it (only the keys
    read here); rows not in the mask hold a failed, non-finite end, which must be ignored."""
    ids = (B(env_ids, dtype=torch.long),)
    return {
        "mask": torch.zeros(4, dtype=torch.bool).index_put_(ids, B(True)),
        "termination/time_out": torch.zeros(4).index_put_(ids, B(time_out, dtype=torch.float32)),
        "termination/nonfinite": torch.ones(4).index_put_(ids, B(nonfinite, dtype=torch.float32)),
    }


def tracking_step(lin: list[float], ang: list[float], done: list[bool], fin: dict[str, torch.Tensor]) -> Step:
    extras = {"tracking_error": {"lin_vel": B(lin), "ang_vel": B(ang)}, "finished": fin}
    return Step(
        obs=None,
        output=ActorOutput(torch.zeros(4, 1, 9)),
        module_order=torch.zeros(4, 1, dtype=torch.long),
        dones=B(done),
        extras=extras,
    )


def test_tracking_metrics_equal_hand_computed_values():
    """Two morphologies of two envs, three steps: env 0 falls at step 1, env 3 goes non-finite at
    step 1 (its error there is not a measurement), env 1 times out at step 2."""
    stats = TrackingStatistics(B([0, 0, 1, 1]), ["a", "b"])
    stats.add_step(tracking_step([0.1, 0.2, 0.3, 0.4], [1, 2, 3, 4], [False] * 4, finished([], [], [])))
    stats.add_step(
        tracking_step([0.3, 0.2, 0.5, 9.0], [1, 0, 1, 9], [True, False, False, True], finished([0, 3], [0, 0], [0, 1]))
    )
    stats.add_step(
        tracking_step([0.2, 0.2, 0.1, 0.2], [0, 0, 0, 2], [False, True, False, False], finished([1], [1], [0]))
    )
    a, b = stats.results()
    # a: six measured env-steps; lin (0.1+0.2+0.3+0.2+0.2+0.2)/6, ang (1+2+1+0+0+0)/6
    assert (a.lin_vel_mae, a.ang_vel_mae, a.env_steps) == (pytest.approx(0.2), pytest.approx(4 / 6), 6)
    # b: env 3's non-finite step is left out; lin (0.3+0.5+0.1+0.4+0.2)/5, ang (3+1+0+4+2)/5
    assert (b.lin_vel_mae, b.ang_vel_mae, b.env_steps) == (pytest.approx(0.3), pytest.approx(2.0), 5)
    # a: episodes = 2 finished + env 0's running one (env 1 ended on the last step); one fell
    assert (a.falls, a.episodes, a.fall_rate) == (1, 3, pytest.approx(1 / 3))
    # b: env 3's non-finite end is a failure; env 2 and env 3 are running at the end
    assert (b.falls, b.episodes, b.fall_rate) == (1, 3, pytest.approx(1 / 3))


def make_result(values: list[tuple[float, float, float]], kind: str = "m2oe", run: str = "run") -> EvalResult:
    morphs = [
        MorphologyResult(f"m{i}", lin, ang, fall, lin_vel_xy_mae=lin, falls=i, episodes=10, env_steps=100)
        for i, (lin, ang, fall) in enumerate(values)
    ]
    return EvalResult(kind, f"{run}/model_000001.pt", EvalProtocol(num_worlds=4, num_steps=25), morphs)


def test_table_average_is_the_mean_over_morphologies():
    """Table III's "Average" column, on the paper's own JointMLP and M2oE numbers, one row each."""
    mlp = make_result([(0.1938, 0.5897, 0.0), (0.4276, 0.6457, 0.1), (0.9454, 0.6281, 0.5)], "jointmlp")
    ours = make_result([(0.1464, 0.1977, 0.0), (0.0989, 0.2100, 0.0), (0.1257, 0.1445, 0.0)])
    avg = mlp.average()
    assert avg["lin_vel_mae"] == pytest.approx(0.5223, abs=1e-4)
    assert avg["ang_vel_mae"] == pytest.approx(0.6212, abs=1e-4)
    assert avg["fall_rate"] == pytest.approx(0.2)
    assert ours.average()["lin_vel_mae"] == pytest.approx(0.1237, abs=1e-4)
    assert ours.average()["ang_vel_mae"] == pytest.approx(0.1841, abs=1e-4)
    md = table_markdown([mlp, ours])
    assert "| jointmlp | 0.1938 | 0.5897 | 0.4276 | 0.6457 | 0.9454 | 0.6281 | 0.5223 | 0.6212 |" in md
    assert "| m2oe | 0.1464 | 0.1977 | 0.0989 | 0.2100 | 0.1257 | 0.1445 | 0.1237 | 0.1841 |" in md
    assert "| jointmlp | 0.0000 (0/10) | 0.1000 (1/10) | 0.5000 (2/10) | 0.2000 |" in md
    assert "4 envs per morphology, 25 control steps" in md
    rows = list(csv.DictReader(io.StringIO(table_csv([mlp, ours]))))
    assert [(r["model"], r["morphology"]) for r in rows[:4]] == [("jointmlp", m) for m in ("m0", "m1", "m2", "average")]
    assert float(rows[3]["lin_vel_mae"]) == pytest.approx(avg["lin_vel_mae"])
    assert (rows[3]["falls"], rows[3]["episodes"], rows[3]["env_steps"]) == ("3", "30", "300")
    assert len(rows) == 8


def test_the_suite_table_and_csv_give_each_morphology_once_with_the_seen_and_unseen_means():
    rows = [
        MorphologyResult(name, lin, 0.1, falls / 4, lin, falls, 4, 100)
        for name, lin, falls in (("minimal", 0.1, 0), ("chain2_arm", 0.3, 1), ("star3_arm", 0.5, 0))
    ]
    modules = {"minimal": 1, "chain2_arm": 2, "star3_arm": 3}
    driven = {"minimal": 0.7, "chain2_arm": 0.5, "star3_arm": 0.3}
    result = SuiteResult("m2oe", "run/model_000010.pt", EvalProtocol(4, 25), rows, {"minimal"}, modules, [], driven)
    md = suite_markdown([result], "zeroshot")
    assert "| chain2_arm | 2 | unseen | 0.3000 | 0.1000 | 0.500 | 0.2500 (1/4) |" in md
    assert "| unseen | 2 | 0.4000 | 0.1000 | 0.1250 |" in md and "unseen / seen Lin.: 4.00" in md
    csv_rows = list(csv.DictReader(io.StringIO(suite_csv([result]))))
    assert [(r["morphology"], r["modules"], r["seen"]) for r in csv_rows] == [
        ("minimal", "1", "True"),
        ("chain2_arm", "2", "False"),
        ("star3_arm", "3", "False"),
    ]
    assert float(csv_rows[2]["lin_vel_mae"]) == 0.5 and csv_rows[1]["falls"] == "1"
    assert [float(r["lin_vel_x"]) for r in csv_rows] == [0.7, 0.5, 0.3]
    assert csv_rows[0]["checkpoint"] == "run/model_000010.pt" and csv_rows[0]["num_steps"] == "25"


def test_tables_label_repeated_kinds_by_run_and_refuse_mixed_results():
    a, b = make_result([(0.1, 0.2, 0.0)], run="seed0"), make_result([(0.3, 0.4, 0.0)], run="seed1")
    md = table_markdown([a, b])
    assert "| m2oe (seed0) | 0.1000" in md and "| m2oe (seed1) | 0.3000" in md
    with pytest.raises(ValueError, match="same morphologies and protocol"):
        table_markdown([a, make_result([(0.1, 0.2, 0.0), (0.1, 0.2, 0.0)])])


def test_to_module_order_inverts_the_token_permutation():
    x = B([[[10.0], [11.0], [12.0]], [[20.0], [21.0], [22.0]]])
    order = B([[2, 0, 1], [0, 1, 2]])  # env 0: token 0 drives module 2, token 1 module 0, token 2 module 1
    assert to_module_order(x, order).squeeze(-1).tolist() == [[11.0, 12.0, 10.0], [20.0, 21.0, 22.0]]


def test_gate_statistics_are_per_module_whatever_the_token_order():
    """Morphology 0: two envs of two modules (env 0's tokens swapped); morphology 1: one module."""
    gates = B(
        [[[0.7, 0.2, 0.1], [0.1, 0.1, 0.8]], [[0.5, 0.5, 0.0], [0.0, 0.0, 1.0]], [[0.2, 0.2, 0.6], [0.3, 0.3, 0.4]]]
    )  # env 2's second row is padding
    queries = torch.arange(12.0).view(3, 2, 2)
    mask = B([[True, True], [True, True], [True, False]])
    order = B([[1, 0], [0, 1], [0, 1]])
    step = Step(
        SimpleNamespace(mask=mask),
        ActorOutput(torch.zeros(3, 2, 9), gates, queries),
        order,
        torch.zeros(3, dtype=torch.bool),
        {},
    )
    stats = GateStatistics(B([0, 0, 1]), ["two", "one"], query_stride=2)
    stats.add_step(step)
    stats.add_step(step)  # skipped by the query sampling (stride 2), counted in the means
    record = stats.record()
    expected = [[[0.3, 0.3, 0.4], [0.35, 0.1, 0.55]], [[0.2, 0.2, 0.6], [math.nan] * 3]]
    assert torch.allclose(torch.from_numpy(record.mean_gates).float(), B(expected), equal_nan=True)
    assert record.queries.tolist() == [[2.0, 3.0], [0.0, 1.0], [4.0, 5.0], [6.0, 7.0], [8.0, 9.0]]
    assert record.query_morph.tolist() == [0, 0, 0, 0, 1]
    assert record.query_module.tolist() == [0, 1, 0, 1, 0]


def small_policy(kind: str) -> PolicyConfig:
    """A small config of ``kind``, for speed: every width of the paper's sizes cut down."""
    own = {
        "m2oe": dict(gate_dim=16, gate_heads=2, gate_ff_dim=32, expert_hidden=(16,)),
        "transformer": dict(transformer_dim=16, transformer_layers=1, transformer_heads=2, transformer_ff_dim=32),
        "jointmlp": dict(mlp_hidden=(32,)),
    }[kind]
    critic = {} if kind == "jointmlp" else dict(critic_dim=16, critic_heads=2, critic_ff_dim=32)
    return policy_config(kind, **own, **critic, critic_hidden=(32,))


def test_inference_actor_normalizes_and_pads_the_joint_mlp():
    """A JointMLP trained for 3 modules drives a 2-module batch as if its input were padded."""
    torch.manual_seed(0)
    policy = build_actor_critic(small_policy("jointmlp"), max_modules=3).eval()
    normalizer = ObservationNormalizer(33, 12)
    normalizer.update(
        Observations(torch.randn(64, 3, 33) * 3 + 1, torch.randn(64, 12), torch.ones(64, 3, dtype=torch.bool), None)
    )
    actor = InferenceActor(policy, normalizer, max_modules=3)
    tokens, general, mask = torch.randn(5, 2, 33), torch.randn(5, 12), torch.ones(5, 2, dtype=torch.bool)
    with torch.no_grad():
        got = actor(tokens, general, mask).mean
        obs = normalizer(
            Observations(
                torch.cat([tokens, torch.zeros(5, 1, 33)], 1),
                general,
                torch.cat([mask, torch.zeros(5, 1, dtype=torch.bool)], 1),
                None,
            )
        )
        want = policy.actor(obs.tokens, obs.general, obs.mask).mean[:, :2]
    assert got.shape == (5, 2, 9)
    assert torch.allclose(got, want)


def test_evaluation_task_fixes_the_command_and_removes_noise():
    trained = TaskConfig()
    trained.observations.add_noise = True
    trained.commands.morph_ranges = {"tricycle": {"ang_vel_z": (0.0, 0.0)}}
    task = evaluation_task(trained, EvalProtocol(seed=7))
    assert task.commands.fixed_command == (0.8, 0.0, 0.0, "heading") and not task.pushes.enabled
    assert task.commands.morph_ranges == {}  # every morphology is commanded alike
    assert not task.observations.add_noise and not task.resets.random_initial_episode_length
    assert task.seed == 7 and trained.observations.add_noise  # the training config is not changed
    trained.pushes.velocity = 2.0
    pushed = evaluation_task(trained, EvalProtocol(pushes=True)).pushes
    assert pushed.enabled and pushed.velocity == 0.5 and pushed.interval_s == (3.0, 7.0)  # PushConfig's defaults


@pytest.mark.parametrize("bad", [{"num_worlds": 0}, {"num_steps": -1}, {"terrain": "moon"}, {"command": (0.8, 0.0)}])
def test_protocol_refuses_bad_values(bad):
    with pytest.raises(ValueError, match="evaluation"):
        EvalProtocol(**bad)


def test_ema_matches_hand_computed_values():
    """span 3 → alpha 0.5; NaN before the first value stays NaN, later NaN holds the average."""
    out = ema([math.nan, 2.0, 4.0, math.nan, 0.0], span=3)
    assert math.isnan(out[0])
    assert out[1:].tolist() == [2.0, 3.0, 3.0, 1.5]
