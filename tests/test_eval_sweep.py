"""Command sweeps: the command syntax, yaw-rate commands, the measured speeds and the sweep's table,
on the small shared Newton scene with a hand-written policy, and `m2oe eval --commands` end to end
with the shipped M2oE policy on the MuJoCo plugin."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from test_policies import single_thread  # noqa: F401 (autouse fixture)

from m2oe.cli import main
from m2oe.cli.overrides import apply, parse_dotlist
from m2oe.core.eval.evaluation import EvalProtocol, evaluation_env
from m2oe.core.eval.sweep import DEFAULT_SWEEP, SweepCommand, parse_command, run_sweep, write_sweep_tables
from m2oe.core.learn.policies import ActorOutput
from m2oe.core.task.commands import VelocityCommand
from m2oe.core.task.config import CommandsConfig, FixedCommand, TaskConfig
from m2oe.core.task.layout import TokenLayout
from m2oe.morph import MINIMAL

SHIPPED = Path(__file__).parents[1] / "assets" / "policies" / "m2oe.pt"
PROTOCOL = EvalProtocol(num_worlds=2, num_steps=20)
COMMAND = slice(6, 9)  # the command's place in the general observation


def wheel_policy() -> SimpleNamespace:
    """A policy that spins every wheel at the rim speed of the commanded v_x, arms at their pose."""
    radius, scale = MINIMAL.modules[0].wheel_radius, TaskConfig().actions.wheel_scale

    def act(obs):
        mean = torch.zeros(*obs.mask.shape, 9)
        mean[..., 7:] = (obs.general[:, COMMAND][:, 0] / (radius * scale))[:, None, None]
        return ActorOutput(mean)

    layout = TokenLayout(("arm",), 9)
    return SimpleNamespace(act=act, task=TaskConfig(), path=Path("wheels.pt"), kind="wheels", layout=layout)


def test_commands_are_read_in_their_syntax():
    assert parse_command("0.4") == SweepCommand(FixedCommand(0.4, 0.0, 0.0, "heading"))
    assert parse_command("-0.8,0,h0") == SweepCommand(FixedCommand(-0.8))
    assert parse_command("0,0,w-0.5") == SweepCommand(FixedCommand(0.0, 0.0, -0.5, "yaw_rate"))
    assert parse_command(" 0.8 , push") == SweepCommand(FixedCommand(0.8), pushes=True)
    for entry in DEFAULT_SWEEP:
        assert parse_command(entry.spec()) == entry


@pytest.mark.parametrize("bad", ["", "fast", "0.8,0,x1", "0.8,0,w", "0.8,0,h0,1", "push", "nan", "0.8,0,winf"])
def test_bad_command_syntax_is_refused_in_one_line(bad):
    with pytest.raises(ValueError, match=r"cannot be read; expected V_X\[,V_Y\[,hHEADING\|wRATE\]\]\[,push\]") as e:
        parse_command(bad)
    assert "\n" not in str(e.value) and repr(bad) in str(e.value)


def test_the_cli_refuses_bad_command_syntax_in_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        main(["eval", str(SHIPPED), "--commands", "0.4", "0.8,fast"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1
    assert "'0.8,fast' cannot be read; expected V_X[,V_Y[,hHEADING|wRATE]][,push]" in err


def test_a_fixed_command_is_heading_or_yaw_rate_and_old_configs_keep_heading():
    old = CommandsConfig(fixed_command=[0.8, 0.0, 0.5])  # as a config.json of before yaw-rate commands
    assert old.fixed_command == FixedCommand(0.8, 0.0, 0.5, "heading")
    turn = CommandsConfig(fixed_command=FixedCommand(0.0, 0.0, 0.5, "yaw_rate"))
    saved = json.loads(json.dumps(dataclasses.asdict(turn)))
    assert saved["fixed_command"] == [0.0, 0.0, 0.5, "yaw_rate"] and CommandsConfig(**saved) == turn
    with pytest.raises(ValueError, match=r"CommandsConfig.fixed_command: \[0.8, 0, 0, 'spin'\] is not a fixed"):
        CommandsConfig(fixed_command=[0.8, 0, 0, "spin"])
    with pytest.raises(ValueError, match="evaluation command"):
        EvalProtocol(command=(0.8, 0.0, 0.3, "rate"))
    layers = parse_dotlist(["task.commands.fixed_command=[0,0,0.5,yaw_rate]"])
    assert apply({"task": TaskConfig()}, layers)["task"].commands == turn


def test_a_yaw_rate_command_holds_its_rate_whatever_the_heading():
    cfg = CommandsConfig(fixed_command=FixedCommand(0.6, 0.0, 0.3, "yaw_rate"), resampling_time_s=(0.05, 0.05))
    c = VelocityCommand(4, cfg, torch.device("cpu"), torch.Generator().manual_seed(0))
    c.resample(torch.ones(4, dtype=torch.bool))
    for yaw in torch.linspace(-3.0, 3.0, 10):  # resampled every other step
        c.update(0.02, torch.full((4,), float(yaw)))
        torch.testing.assert_close(c.command, torch.tensor([[0.6, 0.0, 0.3]]).expand(4, 3))


@pytest.mark.slow
@pytest.mark.sim
def test_a_yaw_rate_command_is_the_target_of_every_env_step(flat_scene):
    protocol = dataclasses.replace(PROTOCOL, command=FixedCommand(0.0, 0.0, -0.5, "yaw_rate"))
    env = evaluation_env(flat_scene, wheel_policy(), protocol)
    env.reset()
    for _ in range(protocol.num_steps):
        assert torch.all(env.commands.command == torch.tensor([0.0, 0.0, -0.5]))
        env.step(torch.zeros(env.num_robots, env.max_modules, 9))


@pytest.mark.slow
@pytest.mark.sim
def test_the_sweep_runs_every_command_and_measures_the_speed_it_asks_for(flat_scene, tmp_path):
    entries = [parse_command(c) for c in ("0.2", "0.6", "0.6,0,w0.3,push")]
    results = run_sweep(flat_scene, [wheel_policy()], PROTOCOL, entries)
    assert [r.entry for r in results] == entries
    assert [(r.result.protocol.command, r.result.protocol.pushes) for r in results] == list(entries)
    slow, fast = (r.velocities[0] for r in results[:2])  # Minimal, the one the hand policy drives straight
    assert slow.name == "minimal" and fast.lin_vel_x > slow.lin_vel_x + 0.2
    assert fast.steady_lin_vel_x > slow.steady_lin_vel_x + 0.2  # 20 steps < 5 s: the same window
    for r in results:
        assert [m.env_steps for m in r.result.morphologies] == [PROTOCOL.num_worlds * PROTOCOL.num_steps] * 3

    md, csv_path = write_sweep_tables(results, tmp_path, 9.81, "newton")
    rows = list(csv.DictReader(csv_path.open()))
    assert [(r["command"], r["morphology"]) for r in rows] == [
        (e.spec(), m) for e in entries for m in ("minimal", "dragon", "tricycle")
    ]
    assert {(r["command_mode"], r["pushes"]) for r in rows[6:]} == {("yaw_rate", "True")}
    assert float(rows[3]["lin_vel_x"]) == pytest.approx(fast.lin_vel_x)
    table = md.read_text()
    assert table.count("| wheels | `0.6,0,w0.3,push` |") == 3
    head = next(line for line in table.splitlines() if line.startswith("| Model"))
    row = next(line for line in table.splitlines() if line.startswith("| wheels | `0.6,0,h0` | minimal"))
    cells = dict(zip(head.strip("| ").split(" | "), row.strip("| ").split(" | ")))
    assert cells["v_x"] == f"{fast.lin_vel_x:.3f}" and cells["v_x last 5 s"] == f"{fast.steady_lin_vel_x:.3f}"
    assert cells["ω_z"] == f"{fast.ang_vel_z:.3f}" and cells["Falls"] == f"0/{PROTOCOL.num_worlds}"
    assert (
        md.name.startswith("sweep_flat_minimal+dragon+tricycle_wheels_")
        and "_0.2-0-h0+0.6-0-h0+0.6-0-w0.3-push" in md.stem
    )


@pytest.mark.sim
def test_eval_cli_sweeps_the_shipped_policy(tmp_path, capsys):
    argv = ["eval", str(SHIPPED), "--backend", "mujoco", "--morphs", "minimal", "--envs", "2", "--steps", "10"]
    code = main([*argv, "--device", "cpu", "--out", str(tmp_path), "--commands", "0.4", "--commands=-0.8,0,w0.2"])
    assert code == 0
    (csv_path,) = tmp_path.glob("sweep_*.csv")
    rows = list(csv.DictReader(csv_path.open()))
    assert [(r["command"], r["morphology"]) for r in rows] == [("0.4,0,h0", "minimal"), ("-0.8,0,w0.2", "minimal")]
    assert all(int(r["env_steps"]) == 20 for r in rows)
    out = capsys.readouterr().out
    assert "# Command sweep" in out and f"wrote {csv_path}" in out
