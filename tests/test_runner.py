"""The runner on a small pure-torch control problem: learning, exact resume, refusals, two ranks."""

from __future__ import annotations

import csv
import json
import math
import signal
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from test_policies import single_thread  # noqa: F401 (autouse fixture)

import m2oe.cli.train as train_cli
from m2oe.cli import main
from m2oe.core.io import atomic_torch_save
from m2oe.core.learn.callbacks import RunnerCallback
from m2oe.core.learn.checkpoint import checkpoint_path, load_checkpoint, nonfinite_entry
from m2oe.core.learn.config import PPOConfig, RunnerConfig
from m2oe.core.learn.distributed import Distributed
from m2oe.core.learn.log import training_report
from m2oe.core.learn.policies import PolicyConfig, policy_config
from m2oe.core.learn.ppo import noise_cap
from m2oe.core.learn.runner import Runner
from m2oe.core.learn.statistics import MorphologyStatistics
from m2oe.core.learn.stop import NONFINITE_STOP
from m2oe.morph import morphology_from_string


@dataclass
class Observations:
    tokens: torch.Tensor
    general: torch.Tensor
    mask: torch.Tensor
    critic: torch.Tensor | None = None


class ReachTargetsEnv:
    """Every module steers a point on a line towards its own random target in [-1, 1].

    A module's point moves by ``0.1 ×`` the mean of its nine (clipped) action entries each step, so
    the best policy is per module (push all entries against the module's error) and must read each
    module's own token, which holds its error, position, target and last action.  The reward is
    ``1 − mean |error| − 0.01·mean a²``.  Morphologies ``one``/``two``/``three`` have 1, 2 and 3
    modules, padded to 3.  Episodes end by timeout after ``episode_length`` steps, or terminally
    when a point leaves [-3, 3].
    """

    module_obs_dim, general_obs_dim, module_action_dim = 33, 12, 9

    def __init__(
        self, worlds: int = 8, episode_length: int = 16, seed: int = 0, names=("one", "two", "three"), device="cpu"
    ):
        self.morph_names = list(names)
        self.max_modules = 3
        self.num_robots = e = worlds * len(names)
        self.device = d = torch.device(device)
        self.morph_ids = torch.arange(e, device=d) % len(names)
        self.mask = torch.arange(3, device=d).unsqueeze(0) < (self.morph_ids + 1).unsqueeze(1)
        self.episode_length = episode_length
        self.generator = torch.Generator(device=d).manual_seed(seed)
        self.x, self.target, self.last_action = (
            torch.zeros(e, 3, device=d),
            torch.zeros(e, 3, device=d),
            torch.zeros(e, 3, 9, device=d),
        )
        self.t = torch.zeros(e, dtype=torch.long, device=d)
        self.sums = torch.zeros(e, 4, device=d)  # return, |error|, |mean action|, effort

    def _reset(self, ids: torch.Tensor) -> None:
        self.x[ids] = 0.0
        self.target[ids] = torch.rand(len(ids), 3, generator=self.generator, device=self.device) * 2 - 1
        self.last_action[ids] = 0.0
        self.t[ids] = 0
        self.sums[ids] = 0.0

    def _obs(self) -> Observations:
        state = torch.stack([self.x - self.target, self.x, self.target], -1)
        tokens = torch.cat([state, self.last_action, torch.zeros(self.num_robots, 3, 21, device=self.device)], -1)
        general = torch.zeros(self.num_robots, 12, device=self.device)
        general[:, 0] = self.t / self.episode_length
        return Observations(tokens * self.mask.unsqueeze(-1), general, self.mask.clone())

    def step(self, actions: torch.Tensor):
        m = self.mask.float()
        n = m.sum(1)
        a = actions.clamp(-3, 3) * m.unsqueeze(-1)
        push = a.mean(-1)
        self.x += 0.1 * push
        self.last_action = a
        err = (self.x - self.target).abs() * m
        effort = -0.01 * (a**2).mean(-1).sum(1) / n
        reward = 1 - err.sum(1) / n + effort
        self.t += 1
        self.sums += torch.stack([reward, err.sum(1) / n, push.abs().sum(1) / n, effort], 1)
        time_outs = self.t >= self.episode_length
        dones = time_outs | (self.x.abs() > 3).any(1)
        length = self.t.float()
        finished = {
            "mask": dones,
            "return": self.sums[:, 0].clone(),
            "length": length,
            "lin_vel_mae": self.sums[:, 1] / length,  # this env's tracking errors
            "ang_vel_mae": self.sums[:, 2] / length,
            "reward/effort": self.sums[:, 3].clone(),
        }
        self._reset(dones.nonzero().flatten())
        return self._obs(), reward, dones, {"time_outs": time_outs, "finished": finished, "nonfinite_resets": 0}

    def reset(self) -> Observations:
        self._reset(torch.arange(self.num_robots, device=self.device))
        return self._obs()

    def close(self) -> None:
        """Nothing to release: no simulator behind this env."""

    def state_dict(self) -> dict:
        keys = ("x", "target", "last_action", "t", "sums")
        return {"generator": self.generator.get_state(), **{k: getattr(self, k).clone() for k in keys}}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])
        for k in ("x", "target", "last_action", "t", "sums"):
            setattr(self, k, state[k].to(self.device, copy=True))


def small_policy(kind: str) -> PolicyConfig:
    """A small config of ``kind``, for speed: every width of the paper's sizes cut down."""
    own = {
        "m2oe": dict(gate_dim=16, gate_heads=2, gate_ff_dim=32, expert_hidden=(32,)),
        "transformer": dict(transformer_dim=16, transformer_layers=1, transformer_heads=2, transformer_ff_dim=32),
        "jointmlp": dict(mlp_hidden=(64,)),
    }[kind]
    critic = {} if kind == "jointmlp" else dict(critic_dim=16, critic_heads=2, critic_ff_dim=32)
    return policy_config(kind, **own, **critic, critic_hidden=(64,))


def make_runner(
    run_dir: Path | None, kind: str = "m2oe", env: ReachTargetsEnv | None = None, quick: bool = True
) -> Runner:
    """A runner on the small env; ``quick`` shortens rollouts and updates for tests of plumbing."""
    ppo = PPOConfig(num_learning_epochs=2, num_mini_batches=2) if quick else PPOConfig()
    cfg = RunnerConfig(num_steps_per_env=8 if quick else 16, save_interval=2)
    return Runner(env or ReachTargetsEnv(), small_policy(kind), ppo, cfg, run_dir)


def test_the_action_std_falls_to_its_final_cap_over_the_last_part_of_the_run() -> None:
    cfg = PPOConfig(noise_std_final=0.05, noise_anneal_start=0.5)
    assert noise_cap(cfg, 0.3, 0.5) is None
    assert noise_cap(cfg, 0.3, 0.75) == pytest.approx(0.175)
    assert noise_cap(cfg, 0.3, 1.0) == pytest.approx(0.05)
    assert noise_cap(PPOConfig(noise_std_final=None), 0.3, 1.0) is None
    ppo = PPOConfig(num_learning_epochs=2, num_mini_batches=2, noise_std_final=0.05, noise_anneal_start=0.5)
    runner = Runner(ReachTargetsEnv(), small_policy("m2oe"), ppo, RunnerConfig(num_steps_per_env=8, max_iterations=4))
    stds = [row["policy/action_std"] for row in runner.learn()]
    # iterations 1-2 roll out under the initial std 1.0; iteration 4 under at most 1 + (0.05 - 1) / 2
    assert stds[0] > 0.95 and stds[1] > 0.95
    assert stds[3] < 0.55 and float(runner.policy.std.detach().max()) < 0.55


def evaluation_returns(runner: Runner) -> torch.Tensor:
    """Mean return per morphology of the deterministic policy over one episode of fixed targets."""
    env = ReachTargetsEnv(worlds=16, seed=123)
    obs, total = env.reset(), torch.zeros(env.num_robots)
    with torch.no_grad():
        for _ in range(env.episode_length):
            normalized = runner.normalizer(obs)
            obs, reward, _, _ = env.step(
                runner.policy.actor(normalized.tokens, normalized.general, normalized.mask).mean
            )
            total += reward
    return torch.stack([total[env.morph_ids == i].mean() for i in range(3)])


def test_ppo_raises_the_return_of_every_morphology() -> None:
    runner = make_runner(None, "m2oe", quick=False)
    before = evaluation_returns(runner)
    rows = runner.learn(6)
    after = evaluation_returns(runner)
    assert torch.all(after > before + 1.0), (before, after)  # returns are at most 16; about +2 in practice
    assert all(0 < rows[-1][f"gate/entropy/{m}"] < math.log(6) for m in runner.morph_names)


@pytest.mark.parametrize("kind", ("jointmlp", "transformer"))
def test_ppo_raises_the_return_of_the_baselines(kind: str) -> None:
    """The baselines learn this task more slowly (as in the paper); their mean return still rises."""
    runner = make_runner(None, kind, quick=False)
    before = evaluation_returns(runner)
    runner.learn(6)
    assert evaluation_returns(runner).mean() > before.mean() + 0.2


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_resume_repeats_the_uninterrupted_run_bitwise(tmp_path: Path) -> None:
    straight = make_runner(tmp_path / "a")
    straight.learn(4)  # checkpoints at 2 and 4
    assert sorted(p.name for p in (tmp_path / "a").glob("model_*.pt")) == ["model_000002.pt", "model_000004.pt"]
    assert not list((tmp_path / "a").glob(".*.tmp")), "temporary checkpoint files left behind"

    resumed = make_runner(tmp_path / "b")
    resumed.load(checkpoint_path(tmp_path / "a", 2))
    assert resumed.iteration == 2
    resumed.learn(4)
    for (name, a), b in zip(straight.policy.state_dict().items(), resumed.policy.state_dict().values()):
        assert torch.equal(a, b), name
    assert resumed.ppo.learning_rate == straight.ppo.learning_rate
    for field in ("tokens", "general", "mask"):
        assert torch.equal(getattr(straight.obs, field), getattr(resumed.obs, field))
    rows_a, rows_b = read_csv(tmp_path / "a" / "progress.csv"), read_csv(tmp_path / "b" / "progress.csv")
    assert [r["iteration"] for r in rows_b] == ["3", "4"]
    for a, b in zip(rows_a[2:], rows_b):
        assert {k: v for k, v in a.items() if not k.startswith("perf/")} == {
            k: v for k, v in b.items() if not k.startswith("perf/")
        }

    # the run directory: config, per-morphology CSV columns, TensorBoard events, report
    config = json.loads((tmp_path / "a" / "config.json").read_text())
    assert config["policy"]["kind"] == "m2oe" and config["morph_names"] == ["one", "two", "three"]
    columns = rows_a[0].keys()
    for morph in ("one", "two", "three"):
        for metric in ("return", "length", "lin_vel_mae", "ang_vel_mae", "reward/effort"):
            assert f"episode/{metric}/{morph}" in columns
        assert f"gate/entropy/{morph}" in columns
    assert list((tmp_path / "a").glob("events.out.tfevents.*"))
    report = (tmp_path / "a" / "report.md").read_text()
    assert "| three | reward per step |" in report and "| three | fall share |" in report


class Tally(RunnerCallback):
    """Counts the hooks it is called through, and what the runner showed it."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self.iterations: list[int] = []

    def on_learn_start(self, runner) -> None:
        self.calls.append("start")
        assert runner.writer is not None  # the logs are open

    def on_step(self, runner) -> None:
        self.calls.append("step")

    def on_iteration_end(self, runner, metrics) -> None:
        self.calls.append("iteration")
        self.iterations.append(runner.iteration)
        assert metrics["iteration"] == runner.iteration

    def on_learn_end(self, runner) -> None:
        self.calls.append("end")


def test_callbacks_see_every_step_and_iteration_and_leave_training_unchanged(tmp_path: Path) -> None:
    plain = make_runner(tmp_path / "plain")  # each runner seeds the global RNGs as it is made
    plain.learn(2)
    hooked, tally = make_runner(tmp_path / "hooked"), Tally()
    hooked.callbacks.append(tally)
    hooked.learn(2)
    steps = ["step"] * hooked.cfg.num_steps_per_env
    assert tally.calls == ["start", *steps, "iteration", *steps, "iteration", "end"]
    assert tally.iterations == [1, 2]
    for (name, a), b in zip(plain.policy.state_dict().items(), hooked.policy.state_dict().values()):
        assert torch.equal(a, b), name

    library = make_runner(None)  # no run directory, no logs: the hooks are not called
    library.callbacks.append(Tally())
    library.learn(1)
    assert library.callbacks[0].calls == []


def test_finished_episodes_join_the_windows_in_order_and_only_where_masked() -> None:
    """The env's mask-based ``finished`` waits on the device and is read at ``state_dict``: rows
    outside the mask (9s here) are ignored, and each window keeps its latest episodes in order."""
    stats = MorphologyStatistics(["a", "b"], torch.tensor([0, 0, 1, 1]), window=2)
    for mask, ret in (([True, False, False, True], [1.0, 9, 9, 2]), ([True, True, False, True], [3.0, 4, 9, 5])):
        stats.add_finished({"mask": torch.tensor(mask), "return": torch.tensor(ret)})
    assert stats.state_dict() == {"a": {"return": [3.0, 4.0]}, "b": {"return": [2.0, 5.0]}}


def test_resume_through_the_run_dir_truncates_later_rows(tmp_path: Path) -> None:
    make_runner(tmp_path).learn(4)
    again = make_runner(tmp_path)
    again.load(checkpoint_path(tmp_path, 2))
    again.learn(3)
    assert [r["iteration"] for r in read_csv(tmp_path / "progress.csv")] == ["1", "2", "3"]


def test_mismatched_checkpoints_are_refused(tmp_path: Path) -> None:
    make_runner(tmp_path).learn(2)
    path = checkpoint_path(tmp_path, 2)
    with pytest.raises(ValueError, match=r"holds a 'm2oe' policy, but this run trains a 'jointmlp' policy"):
        make_runner(None, "jointmlp").load(path)
    other_morphs = ReachTargetsEnv(names=("one", "two", "tri"))
    with pytest.raises(ValueError, match=r"\['one', 'two', 'three'\].*\['one', 'two', 'tri'\]"):
        make_runner(None, env=other_morphs).load(path)
    wider = Runner(ReachTargetsEnv(), policy_config("m2oe"), PPOConfig(), RunnerConfig())
    with pytest.raises(ValueError, match=r"gate_dim: checkpoint 16 vs this run 64"):
        wider.load(path)


def test_a_failed_checkpoint_write_keeps_the_previous_file(tmp_path: Path) -> None:
    path = tmp_path / "model_000001.pt"
    atomic_torch_save({"iteration": 1}, path)
    with pytest.raises(Exception):
        atomic_torch_save({"iteration": 2, "unpicklable": lambda: None}, path)
    assert load_checkpoint(path) == {"iteration": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["model_000001.pt"]


@pytest.mark.slow
@pytest.mark.subprocess
def test_train_command_writes_a_run_dir_and_resumes_it(tmp_path: Path, monkeypatch, capsys) -> None:
    """``m2oe train`` end to end, with the scene-building glue swapped for the small env."""
    built = []

    def build_env(morphs, num_worlds, backend, device, task_cfg, gravity, threads=None):
        built.append((morphs, num_worlds, backend, device, task_cfg.seed, gravity))
        names = tuple(morphology_from_string(m).name for m in morphs)  # the resume check compares names
        return ReachTargetsEnv(worlds=num_worlds, seed=task_cfg.seed, names=names)

    monkeypatch.setattr(train_cli, "build_env", build_env)
    run = tmp_path / "run"
    common = ["--iterations", "2", "--save-every", "1", "--device", "cpu", "--threads", "1"]
    args = ["train", "--policy", "jointmlp", "--morphs", "minimal", "arm,arm", "--envs", "2", "--seed", "3"]
    assert main([*args, *common, "--out", str(run), "--gravity", "earth"]) == 0
    assert built[-1] == (["minimal", "arm,arm"], 2, "mujoco", "cpu", 3, 9.81)  # the fastest declared on a CPU
    out = capsys.readouterr().out
    assert "backend: mujoco, the fastest declared on cpu (worlds/s: mujoco 2,800, newton 130)" in out
    assert "actor parameters (M_max=3): m2oe " in out and "# Training report: jointmlp" in out
    assert out.rstrip().endswith(f"report: {run / 'report.md'}")  # where the report went, last
    config = json.loads((run / "config.json").read_text())
    assert config["policy"]["kind"] == "jointmlp" and config["runner"]["seed"] == 3
    assert config["train"]["morphs"] == ["minimal", "arm,arm"] and config["train"]["task"]["seed"] == 3
    assert config["train"]["gravity"] == 9.81 and config["train"]["backend"] == "mujoco"

    assert main(["train", "--resume", str(run), "--iterations", "3", "--device", "cpu"]) == 0
    assert built[-1] == (["minimal", "arm,arm"], 2, "mujoco", "cpu", 3, 9.81)  # the run's own options
    assert [r["iteration"] for r in read_csv(run / "progress.csv")] == ["1", "2", "3"]
    assert (run / "report.md").exists() and checkpoint_path(run, 3).exists()

    assert main(["train", "--resume", str(run), "--policy", "m2oe", "--device", "cpu"]) == 2
    assert "holds a 'jointmlp' policy, but this run trains a 'm2oe' policy" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path), "--device", "cpu"]) == 2
    assert "is not a run directory" in capsys.readouterr().err


def test_a_library_runner_keeps_stdout_free_of_the_report_and_refuses_another_runs_dir(tmp_path: Path, capsys) -> None:
    make_runner(tmp_path).learn(2)
    assert (tmp_path / "report.md").read_text().startswith("# Training report: m2oe")
    assert "Training report" not in capsys.readouterr().out
    progress = (tmp_path / "progress.csv").read_text()
    with pytest.raises(ValueError, match=f"run directory '{tmp_path}' already holds a run; give a new or empty"):
        make_runner(tmp_path).learn(2)
    assert (tmp_path / "progress.csv").read_text() == progress  # the old run is untouched


def test_the_report_says_where_no_episode_ended_instead_of_nan() -> None:
    def row(iteration: int, episodes: int, falls: int) -> dict:
        metrics = {"reward": 0.1 * iteration, "lin_vel_error": 0.5, "ang_vel_error": 0.2}
        row = {f"rollout/{k}/a": v for k, v in metrics.items()}
        return {"iteration": iteration, **row, "rollout/episodes/a": episodes, "rollout/falls/a": falls}

    report = training_report([row(1, 4, 3), row(2, 0, 0), row(3, 0, 0)], ["a"], "T", window=1)
    assert "nan" not in report.lower()
    assert "| a | fall share | 0.75 | – | – |" in report and "(–: no episode ended in that window)" in report
    assert "fall share did not rise (0.75 → –)" in report


def test_a_window_without_rollout_metrics_reports_without_a_warning() -> None:
    """Iterations whose rollout columns are empty (no robot of a morphology stepped) give "–", not
    numpy's "Mean of empty slice"."""
    rows = [{"iteration": i, "rollout/episodes/a": 0, "rollout/falls/a": 0} for i in (1, 2)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report = training_report(rows, ["a"], "T", window=1)
    assert "nan" not in report.lower()


def test_save_every_help_names_the_real_default(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert f"checkpoint every N iterations (default: {RunnerConfig().save_interval})" in help_text


def test_bad_runner_config_names_the_field() -> None:
    with pytest.raises(ValueError, match=r"RunnerConfig.num_steps_per_env = 0 is invalid; expected a positive"):
        RunnerConfig(num_steps_per_env=0)


def _rank_main(rank: int, world_size: int, store: str, out: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{store}", rank=rank, world_size=world_size)
    try:
        ctx = Distributed(rank=rank, world_size=world_size)
        cfg = RunnerConfig(num_steps_per_env=8, save_interval=2, seed=0)
        ppo = PPOConfig(num_learning_epochs=2, num_mini_batches=2)
        runner = Runner(ReachTargetsEnv(worlds=4, seed=100 + rank), small_policy("m2oe"), ppo, cfg, None, ctx)
        runner.learn(2)
        runner.save(Path(out) / "model_000002.pt")  # collective: gathers every rank's RNG and env state
        torch.save(
            {
                "params": runner.policy.state_dict(),
                "normalizer": runner.normalizer.state_dict(),
                "lr": runner.ppo.learning_rate,
                "tokens": runner.obs.tokens,
            },
            Path(out) / f"rank{rank}.pt",
        )
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
@pytest.mark.subprocess
def test_two_ranks_share_one_policy_and_all_reduce_gradients(tmp_path: Path) -> None:
    mp.spawn(_rank_main, args=(2, str(tmp_path / "store"), str(tmp_path)), nprocs=2, join=True)
    r0, r1 = torch.load(tmp_path / "rank0.pt"), torch.load(tmp_path / "rank1.pt")
    assert not torch.equal(r0["tokens"], r1["tokens"])  # each rank ran its own envs
    for key in r0["params"]:
        assert torch.equal(r0["params"][key], r1["params"][key]), key
    for key in r0["normalizer"]:
        assert torch.equal(r0["normalizer"][key], r1["normalizer"][key]), key
    assert r0["lr"] == r1["lr"]
    ckpt = load_checkpoint(tmp_path / "model_000002.pt")
    assert ckpt["world_size"] == 2 and len(ckpt["local_states"]) == 2
    assert not torch.equal(ckpt["local_states"][0]["obs"]["tokens"], ckpt["local_states"][1]["obs"]["tokens"])
    # the policy moved away from rank 0's initialization in both ranks identically
    init = Runner(ReachTargetsEnv(worlds=4), small_policy("m2oe"), PPOConfig(), RunnerConfig(seed=0)).policy
    assert any(not torch.equal(a, r0["params"][k]) for k, a in init.state_dict().items())


def test_max_minutes_stops_cleanly_after_the_crossing_iteration(tmp_path: Path) -> None:
    runner = make_runner(tmp_path)
    rows = runner.learn(max_iterations=1000, max_minutes=1e-6)  # crossed during the first iteration
    assert len(rows) == 1 and runner.stop_reason == "--max-minutes 1e-06 reached"
    assert checkpoint_path(tmp_path, 1).exists() and (tmp_path / "report.md").exists()
    resumed = make_runner(tmp_path)
    resumed.load(checkpoint_path(tmp_path, 1))
    resumed.learn(max_iterations=3)
    assert [r["iteration"] for r in read_csv(tmp_path / "progress.csv")] == ["1", "2", "3"]  # no gap, no duplicate


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_training_after_the_current_iteration(tmp_path: Path, signum: int) -> None:
    runner = make_runner(tmp_path)
    iterate = runner.iterate

    def iterate_then_signal() -> dict:
        metrics = iterate()
        if runner.iteration == 2:
            signal.raise_signal(signum)  # as Ctrl-C or a scheduler would, mid-run
        return metrics

    runner.iterate = iterate_then_signal
    before = signal.getsignal(signum)
    rows = runner.learn(max_iterations=1000)
    assert len(rows) == 2 and runner.stop_reason == f"{signal.Signals(signum).name} received"
    assert checkpoint_path(tmp_path, 2).exists() and (tmp_path / "report.md").exists()
    assert signal.getsignal(signum) is before  # the previous handler is back


class NanRewardEnv(ReachTargetsEnv):
    """Rewards turn non-finite from the third step on, as a broken reward term would make them."""

    def __init__(self) -> None:
        super().__init__(worlds=4)
        self.steps = 0

    def step(self, actions: torch.Tensor):
        obs, reward, dones, extras = super().step(actions)
        self.steps += 1
        return obs, reward + (float("nan") if self.steps > 2 else 0.0), dones, extras


def test_nonfinite_updates_stop_the_run_with_finite_weights(tmp_path: Path) -> None:
    runner = make_runner(tmp_path, env=NanRewardEnv())
    rows = runner.learn(max_iterations=50)
    assert [r["policy/nonfinite_steps"] for r in rows] == [4.0, 4.0, 4.0]  # every step refused, 3 in a row
    assert runner.stop_reason.startswith(NONFINITE_STOP)
    assert "checked finite in full (weights, optimizer state, learning rate, normalizer, env" in runner.stop_reason
    saved = torch.load(checkpoint_path(tmp_path, 3), weights_only=True)
    assert nonfinite_entry(saved, "") is None  # every entry, not the weights alone


@pytest.mark.slow
@pytest.mark.subprocess
def test_the_fastest_backend_is_chosen_by_what_backends_declare(tmp_path: Path, monkeypatch) -> None:
    """No name is written into the choice: the backend that declares the most on the device wins,
    one that declares nothing there is never picked, one that fails to import is left out and
    named.  Only these backends are registered, so the test holds whatever else is installed."""
    from test_backend_choice import register_plugins

    from m2oe.backends import registry

    plugins = {
        "quick": ('{"cpu": 1e9}', ""),
        "slow": ('{"cpu": 130.0, "cuda": 5.0}', ""),
        "gpuonly": ('{"cuda": 1e12}', ""),
        "broken": ('{"cpu": 1e12}', "raise ImportError('no')"),
    }
    register_plugins(tmp_path, monkeypatch, plugins)
    probed = registry.describe()  # each plugin loaded once, in a subprocess of its own
    monkeypatch.setattr(registry, "describe", lambda timeout: probed)  # what every device's choice reads
    name, rates, notes = registry.fastest("cpu")
    assert (name, rates) == ("quick", {"quick": 1e9, "slow": 130.0})
    assert (
        len(notes) == 1 and notes[0].startswith("left out 'broken': backend 'broken'") and "ImportError: no" in notes[0]
    )
    assert registry.fastest("cuda:0")[0] == "gpuonly"
    with pytest.raises(registry.BackendNotFoundError, match="no installed backend declares a throughput on 'mps'"):
        registry.fastest("mps")
