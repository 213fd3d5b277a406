"""Evaluation, recording and ONNX export of real checkpoints on the small Newton scene.

The checkpoints come from the runner itself (one short iteration on the shared two-env scene), so
they have exactly the format and run directory `m2oe train` writes.
"""

from __future__ import annotations

import csv
from dataclasses import asdict
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from pxr import Usd, UsdGeom
from test_eval_metrics import small_policy
from test_policies import single_thread  # noqa: F401 (autouse fixture)

from m2oe.cli import main
from m2oe.core.eval.evaluation import EvalProtocol, build_evaluation_env, evaluate, evaluation_env
from m2oe.core.eval.inference import check_drivable, load_trained_policy
from m2oe.core.eval.tables import write_tables
from m2oe.core.learn.checkpoint import load_checkpoint
from m2oe.core.learn.config import PPOConfig, RunnerConfig
from m2oe.core.learn.runner import Runner
from m2oe.core.task.config import TaskConfig
from m2oe.core.task.env import MultiMorphEnv
from m2oe.morph import morphology_from_string
from m2oe.morph.distribution import MorphDistribution

pytestmark = [pytest.mark.slow, pytest.mark.sim]

PROTOCOL = EvalProtocol(num_worlds=2, num_steps=12)
DISTRIBUTION = MorphDistribution(module_types=("arm", "wheel", "limb"))


@pytest.fixture(scope="module")
def runs(flat_scene, tmp_path_factory):
    """Run directories of an M2oE and a JointMLP policy trained for one tiny iteration."""
    task = TaskConfig()
    env = MultiMorphEnv(flat_scene, task)
    out = {}
    for kind in ("m2oe", "jointmlp"):
        run_dir = tmp_path_factory.mktemp(kind)
        record = {"train": {"morphs": env.morph_names, "task": asdict(task), "distribution": asdict(DISTRIBUTION)}}
        runner = Runner(
            env,
            small_policy(kind),
            PPOConfig(num_learning_epochs=1, num_mini_batches=1),
            RunnerConfig(num_steps_per_env=2, max_iterations=1),
            run_dir,
            extra_config=record,
        )
        runner.learn()
        out[kind] = run_dir
    return out


def eval_env(scene, trained, protocol=PROTOCOL):
    return evaluation_env(scene, trained, protocol)


@pytest.fixture(scope="module")
def m2oe_result(flat_scene, runs):
    trained = load_trained_policy(runs["m2oe"])
    return trained, evaluate(eval_env(flat_scene, trained), trained, PROTOCOL, gates=True, max_query_points=100)


def test_evaluation_measures_every_env_step_of_every_morphology(m2oe_result, tmp_path):
    trained, result = m2oe_result
    assert trained.task is not None and trained.iteration == 1
    assert [m.name for m in result.morphologies] == ["minimal", "dragon", "tricycle"]
    for m in result.morphologies:
        assert m.env_steps == PROTOCOL.num_worlds * PROTOCOL.num_steps
        assert np.isfinite([m.lin_vel_mae, m.ang_vel_mae, m.fall_rate]).all() and m.lin_vel_mae > 0
        assert m.episodes >= PROTOCOL.num_worlds
    md, csv_path = write_tables([result], tmp_path, 1.62, "newton")
    assert "| Model | Minimal Lin. | Minimal Ang. | Dragon Lin." in md.read_text()
    rows = list(csv.DictReader(csv_path.open()))
    assert [r["morphology"] for r in rows] == ["minimal", "dragon", "tricycle", "average"]


def test_gate_record_covers_real_modules_only(m2oe_result):
    _, result = m2oe_result
    gates = result.gates
    assert gates is not None and gates.mean_gates.shape == (3, 3, 6)
    for i, modules in enumerate((1, 2, 3)):
        assert np.allclose(gates.mean_gates[i, :modules].sum(-1), 1.0, atol=1e-5)
        assert np.isnan(gates.mean_gates[i, modules:]).all()
    assert len(gates.queries) >= 3 and gates.queries.shape[1] == 16  # the small gate's width
    assert set(gates.query_morph.tolist()) == {0, 1, 2}
    assert (gates.query_module < np.array([1, 2, 3])[gates.query_morph]).all()


def test_missing_checkpoint_is_refused_clearly(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_trained_policy(tmp_path / "model_000001.pt")
    with pytest.raises(ValueError, match="no checkpoint"):
        load_trained_policy(tmp_path)
    assert main(["eval", str(tmp_path / "nothing.pt"), "--device", "cpu"]) == 2


def test_foreign_and_mismatched_checkpoints_are_refused_clearly(runs, tmp_path):
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match=r"not a checkpoint of `m2oe train` \(it lacks \[.policy_kind."):
        load_trained_policy(tmp_path / "other.pt")
    ckpt = torch.load(runs["m2oe"] / "model_000001.pt", weights_only=False)
    ckpt["policy_config"]["gate_dim"] = 32  # the weights are those of a 16-wide gate
    torch.save(ckpt, tmp_path / "model_000001.pt")
    with pytest.raises(ValueError, match="weights do not fit a 'm2oe' policy"):
        load_trained_policy(tmp_path / "model_000001.pt")


def test_joint_mlp_refuses_more_modules_than_it_was_trained_for(runs):
    trained = load_trained_policy(runs["jointmlp"])
    four = morphology_from_string("arm,arm,arm,arm")
    with pytest.raises(ValueError, match=r"at most 3 modules.*\(4 modules\)"):
        check_drivable(trained, [four])
    cart = morphology_from_string("wheel,wheel,limb:cart")
    with pytest.raises(ValueError, match=r"has module types \['limb', 'wheel'\]; the policy knows \['arm'\]"):
        check_drivable(trained, [cart])
    with pytest.raises(ValueError, match="at most 3 modules"):  # refused before any scene is built
        build_evaluation_env(trained, PROTOCOL, ["arm,arm,arm,arm"], "newton", "cpu")


def test_joint_mlp_is_evaluated_too(flat_scene, runs):
    trained = load_trained_policy(runs["jointmlp"])
    result = evaluate(
        eval_env(flat_scene, trained, EvalProtocol(num_worlds=2, num_steps=3)),
        trained,
        EvalProtocol(num_worlds=2, num_steps=3),
    )
    assert all(np.isfinite(m.lin_vel_mae) for m in result.morphologies)


@pytest.mark.parametrize("kind", ["m2oe", "jointmlp"])
def test_onnx_actor_matches_the_torch_actor(runs, tmp_path, kind):
    import onnxruntime as ort

    from m2oe.core.eval.onnx_export import export_onnx

    trained = load_trained_policy(runs[kind])
    path = export_onnx(trained, tmp_path / "policy.onnx", batch=4)
    gen = torch.Generator().manual_seed(0)
    tokens, general = torch.randn(4, 3, 33, generator=gen), torch.randn(4, 12, generator=gen)
    mask = torch.tensor([[True, False, False], [True, True, False], [True, True, True], [True, True, True]])
    want = trained.act(SimpleNamespace(tokens=tokens, general=general, mask=mask)).mean.numpy()
    session = ort.InferenceSession(str(path))
    got = session.run(None, {"tokens": tokens.numpy(), "general": general.numpy(), "mask": mask.numpy()})[0]
    assert got.shape == (4, 3, 9)
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert session.get_modelmeta().custom_metadata_map["policy_kind"] == kind


def test_usd_recording_of_a_rollout_has_samples_for_every_body(flat_scene, runs, tmp_path):
    from PIL import Image

    from m2oe.cli.play import play
    from m2oe.core.eval.recording import UsdRecording
    from m2oe.viz.video import VideoRecording

    trained = load_trained_policy(runs["m2oe"])
    env = eval_env(flat_scene, trained, EvalProtocol(num_worlds=2, num_steps=5))
    recording = UsdRecording([g.morphology for g in env.groups], 1.0 / env.dt)
    video = VideoRecording([g.morphology for g in env.groups], 1.0 / env.dt, stride=2)
    try:
        play(env, trained, 5, [recording, video])
        gif = Image.open(video.save(tmp_path / "rollout.gif"))
    finally:
        video.close()
    assert gif.format == "GIF" and gif.n_frames == video.frames == 3  # frames 0, 2 and 4 of the rollout
    assert gif.size[0] > 2 * gif.size[1]  # one panel per morphology, side by side
    stage = Usd.Stage.Open(str(recording.save(tmp_path / "rollout.usd")))
    for g in env.groups:
        prims = recording.body_prims(g.morphology.name)
        assert len(prims) == len(g.morphology.body_paths)
        last = g.body_pose_w[0].numpy()
        for path, pose in zip(prims, last):
            translate = stage.GetPrimAtPath(path).GetAttribute("xformOp:translate")
            assert translate.GetTimeSamples() == [0.0, 1.0, 2.0, 3.0, 4.0]
            np.testing.assert_allclose(np.array(translate.Get(4.0)), pose[:3], atol=1e-5)
        # the viewer's world transform of the root body: the sampled pose plus the morphology's offset
        world = UsdGeom.Xformable(stage.GetPrimAtPath(prims[0])).ComputeLocalToWorldTransform(4.0)
        assert world.ExtractTranslation()[0] == pytest.approx(float(last[0, 0]), abs=1e-5)


def only(directory, pattern):
    """The one file in ``directory`` matching ``pattern``."""
    (match,) = directory.glob(pattern)
    return match


def test_eval_cli_runs_an_unseen_morphology_zero_shot(runs, tmp_path, capsys):
    """`m2oe eval` end to end on its own scene: a 4-module robot the M2oE policy never saw."""
    code = main(
        [
            "eval",
            str(runs["m2oe"]),
            "--morphs",
            "arm,arm,arm,arm",
            "--envs",
            "2",
            "--steps",
            "4",
            "--device",
            "cpu",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    rows = list(csv.DictReader(only(tmp_path, "eval_flat_*.csv").open()))
    assert rows[0]["morphology"] != "average" and int(rows[0]["env_steps"]) == 8
    assert "Average Lin." in capsys.readouterr().out


def test_eval_cli_runs_the_wave_terrain_test(runs, tmp_path):
    code = main(
        [
            "eval",
            str(runs["m2oe"] / "model_000001.pt"),
            "--terrain",
            "wave",
            "--morphs",
            "minimal",
            "--envs",
            "2",
            "--steps",
            "4",
            "--device",
            "cpu",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    rows = list(csv.DictReader(only(tmp_path, "eval_wave_*.csv").open()))
    assert [(r["morphology"], r["terrain"]) for r in rows] == [("minimal", "wave"), ("average", "wave")]
    assert "wave terrain" in only(tmp_path, "eval_wave_*.md").read_text()


def test_report_cli_draws_all_three_figures_from_an_m2oe_run(runs, tmp_path):
    code = main(
        [
            "report",
            str(runs["m2oe"]),
            str(runs["jointmlp"]),
            "--envs",
            "2",
            "--steps",
            "6",
            "--device",
            "cpu",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    for pattern in ("learning_curves_*.png", "expert_utilization_*.png", "gate_queries_tsne_*.png"):
        assert only(tmp_path, pattern).stat().st_size > 10_000


def test_play_cli_exports_onnx_without_a_scene(runs, tmp_path):
    import onnx

    assert main(["play", str(runs["jointmlp"]), "--export-onnx", str(tmp_path / "p.onnx"), "--device", "cpu"]) == 0
    model = onnx.load(str(tmp_path / "p.onnx"))
    assert [i.name for i in model.graph.input] == ["tokens", "general", "mask"]
    assert main(["play", str(runs["jointmlp"]), "--record", str(tmp_path / "x.abc"), "--device", "cpu"]) == 2


def test_an_exported_policy_loads_alone_and_acts_as_its_checkpoint(runs, tmp_path):
    out = tmp_path / "alone" / "policy.pt"
    out.parent.mkdir()
    assert main(["play", str(runs["m2oe"]), "--export-policy", str(out), "--device", "cpu"]) == 0
    full, alone = load_trained_policy(runs["m2oe"]), load_trained_policy(out)
    assert (alone.kind, alone.iteration, alone.train_morphs) == (full.kind, full.iteration, full.train_morphs)
    assert alone.task == full.task and alone.gravity == full.gravity
    assert MorphDistribution(**load_checkpoint(out)["train"]["distribution"]) == DISTRIBUTION
    assert out.stat().st_size < sorted(runs["m2oe"].glob("model_*.pt"))[-1].stat().st_size / 2
    tokens, general = torch.randn(4, 3, 33), torch.randn(4, 12)
    mask = torch.tensor([[True, False, False], [True, True, False], [True, True, True], [True, True, True]])
    torch.testing.assert_close(alone.inference(tokens, general, mask).mean, full.inference(tokens, general, mask).mean)


def test_report_refuses_gate_figures_of_a_baseline(runs, tmp_path, capsys):
    code = main(["report", str(runs["jointmlp"]), "--checkpoint", str(runs["jointmlp"]), "--out", str(tmp_path)])
    assert code == 2 and "need an M2oE checkpoint" in capsys.readouterr().err


def test_eval_cli_tabulates_several_checkpoints_on_one_scene(runs, tmp_path):
    code = main(
        [
            "eval",
            str(runs["m2oe"]),
            str(runs["jointmlp"]),
            "--envs",
            "2",
            "--steps",
            "3",
            "--device",
            "cpu",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    rows = list(csv.DictReader(only(tmp_path, "eval_flat_*.csv").open()))
    assert [r["model"] for r in rows] == ["m2oe"] * 4 + ["jointmlp"] * 4
    assert all(int(r["env_steps"]) == 6 for r in rows if r["morphology"] != "average")


def test_play_cli_records_every_morphology(runs, tmp_path, capsys):
    out = tmp_path / "rollout.usd"
    assert main(["play", str(runs["m2oe"]), "--record", str(out), "--steps", "3", "--device", "cpu"]) == 0
    stage = Usd.Stage.Open(str(out))
    roots = [p.GetName() for p in stage.GetDefaultPrim().GetChildren()]
    assert roots == ["Minimal", "Dragon", "Tricycle"]
    bodies = [
        p
        for p in stage.Traverse()
        if p.HasAttribute("xformOp:orient") and p.GetAttribute("xformOp:orient").GetNumTimeSamples() > 0
    ]
    said = capsys.readouterr()
    assert len(bodies) == 10 + 20 + 31 and "(3 frames)" in said.out
    assert "compiling simulator kernels" in said.err and "rolling out 3 steps" in said.err and "3/3" in said.err
