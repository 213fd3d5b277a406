"""Learning configuration: PPO and the runner, as validated dataclasses.

Each policy kind owns its config, beside its actor (:mod:`m2oe.core.learn.policies`).  Defaults
are the paper's where it gives them and rsl_rl's locomotion defaults otherwise (5 epochs, 4
minibatches, clip 0.2, γ 0.99, λ 0.95, lr 1e-3, adaptive schedule at a desired KL of 0.01, 24
steps per env).  A bad value raises ``ValueError``
at construction, naming the field, the value and what was expected, so a typo on the command line
fails before a scene is built.

Task configuration (commands, rewards, terminations) lives in :mod:`m2oe.core.task.config`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from m2oe.core.validation import (
    check,
    finite,
    from_fields,
    integer,
    non_negative,
    positive,
    positive_at_most,
    positive_int,
    unit_interval,
    valid_seed,
)

LOGGERS = ("tensorboard", "wandb")
"""Where training metrics go besides progress.csv: TensorBoard alone, or TensorBoard and Weights & Biases."""
MAX_LEARNING_RATE = 1.0
"""Adam's step moves every weight by about the learning rate: above 1 a single step leaves the
policy's unit-scale initialization behind (1e30 once took every weight to 1e30 and the std to inf)."""


@dataclass
class PPOConfig:
    """PPO with the M2oE load-balancing term (Eq. 8–10); rsl_rl's locomotion defaults.

    ``load_balance_coef`` is λ_lb of Eq. 9; the paper gives no value, its code uses 0.1 (and an
    entropy coefficient of 0.001).  It only acts on policies that have gates (M2oE).

    ``noise_std_final``: over the last ``1 − noise_anneal_start`` of the run's iterations the
    action std is capped by a line falling from the policy's initial std to this value (None: the
    std is learned freely, as in rsl_rl).  Evaluation takes the mean action, so a policy must be
    trained, in the end, under little noise: exploration noise on the wheels' velocity targets
    makes the wheels slip and drags the robot, and a policy trained only under it learns to ask
    for more speed than it wants, which the noise-free test then gets (``docs/fidelity.md``).
    """

    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.001
    load_balance_coef: float = 0.1
    learning_rate: float = 1e-3
    max_grad_norm: float = 1.0
    use_clipped_value_loss: bool = True
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    min_learning_rate: float = 1e-5
    max_learning_rate: float = 1e-2
    noise_std_final: float | None = 0.05
    noise_anneal_start: float = 0.6

    def __post_init__(self) -> None:
        o = "PPOConfig"
        positive_int(o, "num_learning_epochs", self.num_learning_epochs)
        positive_int(o, "num_mini_batches", self.num_mini_batches)
        positive(o, "clip_param", self.clip_param)
        unit_interval(o, "gamma", self.gamma)
        unit_interval(o, "lam", self.lam)
        non_negative(o, "value_loss_coef", self.value_loss_coef)
        non_negative(o, "entropy_coef", self.entropy_coef)
        non_negative(o, "load_balance_coef", self.load_balance_coef)
        positive_at_most(o, "learning_rate", self.learning_rate, MAX_LEARNING_RATE)
        positive(o, "max_grad_norm", self.max_grad_norm)
        check(
            o,
            "use_clipped_value_loss",
            self.use_clipped_value_loss,
            isinstance(self.use_clipped_value_loss, bool),
            "True or False",
        )
        check(o, "schedule", self.schedule, self.schedule in ("adaptive", "fixed"), "'adaptive' or 'fixed'")
        positive(o, "desired_kl", self.desired_kl)
        positive_at_most(o, "min_learning_rate", self.min_learning_rate, MAX_LEARNING_RATE)
        check(
            o,
            "max_learning_rate",
            self.max_learning_rate,
            finite(self.max_learning_rate) and self.min_learning_rate <= self.max_learning_rate <= MAX_LEARNING_RATE,
            f"a finite number in [min_learning_rate = {self.min_learning_rate}, {MAX_LEARNING_RATE:g}]",
        )
        if self.noise_std_final is not None:
            positive(o, "noise_std_final", self.noise_std_final)
        start = self.noise_anneal_start
        ok = isinstance(start, (int, float)) and not isinstance(start, bool) and 0.0 <= start < 1.0
        check(o, "noise_anneal_start", start, ok, "a number in [0, 1): the share of the run before the std falls")


@dataclass
class RunnerConfig:
    """The training loop: how long, how often to save, how episode statistics are smoothed.

    ``empirical_normalization`` keeps running statistics of the observations and normalizes the
    policy's inputs with them (saved in checkpoints); ``episode_window`` is how many recent
    episodes of each morphology the logged episode metrics average over; ``keep_checkpoints``
    keeps only that many of the newest checkpoints (0: keep every one).

    ``logger`` is where metrics go besides ``progress.csv`` and TensorBoard: nowhere else
    (``"tensorboard"``) or also Weights & Biases (``"wandb"``, project ``wandb_project``).  Every
    ``video_interval`` iterations (0: never) a clip of env 0's next ``video_steps`` control steps
    is rendered into ``videos/`` and logged: ``m2oe train`` then gives the runner the callback
    :class:`m2oe.viz.clips.TrainingClips`.

    ``threads`` is how many CPU threads this run uses, shared by its processes (None: leave
    torch's setting); ``m2oe train`` resolves None to every usable core, records the number, and on
    the CPU trains in as many processes as share the worlds evenly (:mod:`m2oe.cli.ranks`), each
    stepping its simulator and torch on its share of the threads.  One seed and one thread count
    give the same run, bit for bit on a CPU.
    """

    num_steps_per_env: int = 24
    max_iterations: int = 10_000  # the paper trains every model for 10k iterations
    save_interval: int = 100
    seed: int = 0
    empirical_normalization: bool = True
    episode_window: int = 100
    keep_checkpoints: int = 0
    logger: str = "tensorboard"
    wandb_project: str = "m2oe"
    video_interval: int = 0
    video_steps: int = 100  # 2 s at the 50 Hz control rate
    threads: int | None = None

    def __post_init__(self) -> None:
        o = "RunnerConfig"
        positive_int(o, "num_steps_per_env", self.num_steps_per_env)
        positive_int(o, "max_iterations", self.max_iterations)
        positive_int(o, "save_interval", self.save_interval)
        valid_seed(o, "seed", self.seed)
        check(
            o,
            "empirical_normalization",
            self.empirical_normalization,
            isinstance(self.empirical_normalization, bool),
            "True or False",
        )
        positive_int(o, "episode_window", self.episode_window)
        integer(o, "keep_checkpoints", self.keep_checkpoints)
        check(o, "keep_checkpoints", self.keep_checkpoints, self.keep_checkpoints >= 0, "an integer >= 0")
        check(o, "logger", self.logger, self.logger in LOGGERS, f"one of {list(LOGGERS)}")
        check(
            o,
            "wandb_project",
            self.wandb_project,
            isinstance(self.wandb_project, str) and bool(self.wandb_project),
            "a W&B project name",
        )
        integer(o, "video_interval", self.video_interval)
        check(o, "video_interval", self.video_interval, self.video_interval >= 0, "an integer >= 0 (0: no videos)")
        positive_int(o, "video_steps", self.video_steps)
        if self.threads is not None:
            positive_int(o, "threads", self.threads)


def to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-ready dict of a config dataclass (tuples become lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(cfg).items()}


def from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a config dataclass from :func:`to_dict`'s output, refusing unknown fields."""
    return from_fields(cls, data)
