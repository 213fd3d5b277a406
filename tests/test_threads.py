"""How many CPU threads a run uses (``--threads``, ``runner.threads``): every usable core by
default, recorded in ``config.json`` and kept on resume, refused where this process cannot run it;
and one seed and one thread count give the same run."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from test_reliability import SMALL, small_env_of, small_without
from test_runner import read_csv

import m2oe.cli.train as train_cli
import m2oe.cli.train_config as train_config
from m2oe.backends.base import usable_cores
from m2oe.cli import main, ranks
from m2oe.cli.ranks import cpu_ranks
from m2oe.cli.rundir import RunLock
from m2oe.core.learn.checkpoint import checkpoint_path, load_checkpoint

UNPINNED = small_without("--threads")  # these tests choose the thread count


def _threads(run: Path) -> int:
    return json.loads((run / "config.json").read_text())["runner"]["threads"]


@pytest.mark.parametrize(
    "threads, envs, processes", [(1, 64, 1), (2, 64, 2), (6, 64, 4), (16, 64, 16), (4, 3, 3), (8, 7, 7), (3, 2, 2)]
)
def test_a_cpu_run_trains_in_the_most_processes_that_share_its_worlds_evenly(threads, envs, processes) -> None:
    assert cpu_ranks(threads, envs) == processes


def test_threads_default_to_every_core_in_one_process_a_core(tmp_path, monkeypatch, capsys) -> None:
    """Four usable cores and six worlds: three processes of two worlds and one thread each."""
    launched = []
    monkeypatch.setattr(train_config, "usable_cores", lambda: 4)
    monkeypatch.setattr(train_cli, "usable_cores", lambda: 4)
    monkeypatch.setattr(train_cli, "launch", lambda args, processes: launched.append((args, processes)) or 0)
    monkeypatch.setattr(train_cli, "build_env", lambda *a, **k: pytest.fail("the launcher built a scene"))
    six = [*UNPINNED[: UNPINNED.index("--envs")], "--envs", "6", *UNPINNED[UNPINNED.index("--envs") + 2 :]]
    assert main(["train", *six, "--iterations", "1", "--out", str(tmp_path / "run")]) == 0
    ((args, processes),) = launched
    assert processes == 3 and args.envs == 6 and args.threads is None  # the ranks resolve them as this did
    assert "threads: 4 of 4 usable cores, in 3 processes of 2 worlds each" in capsys.readouterr().out
    assert not (tmp_path / "run").exists()  # rank 0 writes it


def test_ranks_left_waiting_on_a_failed_one_are_ended(monkeypatch) -> None:
    """A collective never returns once a rank has died: the launcher ends the others after a grace."""
    monkeypatch.setattr(ranks, "FAILED_RANK_GRACE_S", 0.5)
    fork = multiprocessing.get_context("fork")  # the targets need nothing of this process
    failed, waiting = fork.Process(target=sys.exit, args=(3,)), fork.Process(target=time.sleep, args=(600,))
    for p in (failed, waiting):
        p.start()
    start = time.monotonic()
    ranks._wait([failed, waiting])
    assert time.monotonic() - start < 60
    assert (failed.exitcode, waiting.exitcode) == (3, -signal.SIGKILL)
    assert (ranks._exit_status(failed.exitcode), ranks._exit_status(waiting.exitcode)) == (3, 137)


def test_a_run_in_several_processes_is_refused_in_one_line_before_its_ranks_start(tmp_path, monkeypatch, capsys):
    """The launcher claims the run directory (the ranks train under its lock): a refusal is its own."""
    monkeypatch.setattr(train_config, "usable_cores", lambda: 2)
    monkeypatch.setattr(train_cli, "usable_cores", lambda: 2)
    monkeypatch.setattr(train_cli, "launch", lambda *a: pytest.fail("the ranks started"))
    run = tmp_path / "run"
    with RunLock(run):
        assert main(["train", *UNPINNED, "--iterations", "1", "--out", str(run)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "is in use by another `m2oe train`" in lines[0], lines


def test_threads_are_kept_on_resume_and_old_runs_resume_on_one(tmp_path, monkeypatch) -> None:
    built = []

    def env_on(*args, threads=None, **kwargs):
        built.append(threads)
        return small_env_of(*args, **kwargs)

    monkeypatch.setattr(train_cli, "build_env", env_on)
    monkeypatch.setattr(train_cli, "launch", lambda *a: pytest.fail("a run of one thread started processes"))
    one = tmp_path / "one"
    assert main(["train", *UNPINNED, "--iterations", "1", "--threads", "1", "--out", str(one)]) == 0
    assert _threads(one) == built[-1] == torch.get_num_threads() == 1

    torch.set_num_threads(usable_cores())
    assert main(["train", "--resume", str(one), "--iterations", "2"]) == 0
    assert _threads(one) == built[-1] == torch.get_num_threads() == 1  # the run's own, not the default

    config = json.loads((one / "config.json").read_text())
    del config["runner"]["threads"]  # a run from before the setting
    (one / "config.json").write_text(json.dumps(config))
    torch.set_num_threads(usable_cores())
    assert main(["train", "--resume", str(one), "--iterations", "3"]) == 0
    assert _threads(one) == built[-1] == torch.get_num_threads() == 1


def test_a_run_of_torchrun_ranks_is_not_resumed_as_one_process(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(train_cli, "build_env", small_env_of)
    run = tmp_path / "run"
    assert main(["train", *SMALL, "--iterations", "1", "--out", str(run)]) == 0
    config = json.loads((run / "config.json").read_text())
    config["world_size"] = 2  # as torchrun --nproc-per-node 2 writes it
    (run / "config.json").write_text(json.dumps(config))
    assert main(["train", "--resume", str(run), "--iterations", "2"]) == 2
    assert "trained under torchrun in 2 processes; resume it the same way" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--threads", "0"], "--threads 0 is invalid; expected 1 to {cores}"),
        (["--threads", "-2"], "--threads -2 is invalid; expected 1 to {cores}"),
        (["--threads", "{more}"], "--threads {more} is invalid; expected 1 to {cores} (the CPU cores"),
        (["--set", "runner.threads={more}"], "runner.threads {more} is invalid; expected 1 to {cores}"),
        (["--set", "runner.threads=0"], "RunnerConfig.threads = 0 is invalid; expected a positive integer"),
    ],
)
def test_a_thread_count_this_process_cannot_run_is_one_line(argv, expected, monkeypatch, capsys) -> None:
    monkeypatch.setattr(train_cli, "build_env", lambda *a, **k: pytest.fail("a scene was built before the refusal"))
    cores = usable_cores()
    argv = [a.format(more=cores + 1) for a in argv]
    assert main(["train", *SMALL, *argv]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and expected.format(cores=cores, more=cores + 1) in lines[0], lines


def test_a_resumed_run_with_more_threads_than_cores_names_its_config(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(train_cli, "build_env", small_env_of)
    run = tmp_path / "run"
    assert main(["train", *SMALL, "--iterations", "1", "--out", str(run)]) == 0
    config = json.loads((run / "config.json").read_text())
    config["runner"]["threads"] = usable_cores() + 1  # trained on a larger machine
    (run / "config.json").write_text(json.dumps(config))
    assert main(["train", "--resume", str(run), "--iterations", "2"]) == 2
    err = capsys.readouterr().err
    assert f"runner.threads {usable_cores() + 1} (--set, --config or {str(run / 'config.json')!r}) is invalid" in err
    assert main(["train", "--resume", str(run), "--iterations", "2", "--threads", "1"]) == 0


@pytest.mark.slow
@pytest.mark.sim
@pytest.mark.subprocess
@pytest.mark.skipif(usable_cores() < 2, reason="needs two usable cores")
def test_two_runs_of_one_seed_in_two_processes_are_the_same_and_resume_and_stop_together(tmp_path, capfd) -> None:
    """Two threads on the MuJoCo plugin: two processes of 4 worlds each.  Two runs of one seed have
    equal progress rows and weights; a resume continues in two processes, and SIGTERM to the
    launcher stops both after the same iteration, with a checkpoint of both ranks."""
    pytest.importorskip("m2oe_mujoco")
    args = ["train", "--backend", "mujoco", "--device", "cpu", "--envs", "8", "--threads", "2"]
    args += ["--set", "runner.num_steps_per_env=8"]  # 4 x 3 x 8 transitions a rank: 4 minibatches of 24
    for name in ("a", "b"):
        assert main([*args, "--iterations", "2", "--seed", "5", "--out", str(tmp_path / name)]) == 0
    assert "threads: 2 of 2 usable cores, in 2 processes of 4 worlds each" in capfd.readouterr().out
    rows_a, rows_b = (read_csv(tmp_path / name / "progress.csv") for name in ("a", "b"))
    assert len(rows_a) == len(rows_b) == 2
    for a, b in zip(rows_a, rows_b):
        assert {k: v for k, v in a.items() if not k.startswith("perf/")} == {
            k: v for k, v in b.items() if not k.startswith("perf/")
        }
    model_a, model_b = (load_checkpoint(checkpoint_path(tmp_path / name, 2))["model"] for name in ("a", "b"))
    for name, weight in model_a.items():
        assert torch.equal(weight, model_b[name]), name
    assert not torch.allclose(model_a["log_std"].exp(), torch.tensor(0.3))  # the updates moved it
    config = json.loads((tmp_path / "a" / "config.json").read_text())
    assert (config["world_size"], config["num_worlds"], config["runner"]["threads"]) == (2, 8, 2)

    run = tmp_path / "a"
    command = [sys.executable, "-m", "m2oe.cli", "train", "--resume", str(run), "--iterations", "10000"]
    resumed = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    while len(read_csv(run / "progress.csv")) < 4 and time.monotonic() < deadline and resumed.poll() is None:
        time.sleep(0.5)
    resumed.send_signal(signal.SIGTERM)
    assert resumed.wait(timeout=120) == 143, resumed.stderr.read()
    rows = read_csv(run / "progress.csv")
    assert [int(r["iteration"]) for r in rows] == list(range(1, len(rows) + 1)) and len(rows) >= 4
    checkpoint = load_checkpoint(checkpoint_path(run, len(rows)))  # the iteration both ranks stopped after
    assert checkpoint["world_size"] == 2 and len(checkpoint["local_states"]) == 2


@pytest.mark.subprocess
def test_the_command_line_has_torch_threads_sleep_at_barriers_unless_the_user_chose() -> None:
    """Set before torch (hence libgomp) loads, or it has no effect."""
    code = "import os, sys, m2oe.cli; print(os.environ['OMP_WAIT_POLICY'], 'torch' in sys.modules)"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    assert subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True).stdout.split() == [
        "PASSIVE",
        "False",
    ]
    env["OMP_WAIT_POLICY"] = "ACTIVE"
    ran = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert ran.stdout.split()[0] == "ACTIVE"
