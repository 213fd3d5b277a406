"""Configuration of the locomotion task (Sec. IV-A): commands, observations, rewards, terminations,
resets and action scaling, as validated dataclasses.

Defaults are the paper's where it gives them (Table II's weights, 20 s episodes, module order
randomized in training) and its own code's otherwise (``RyukiKinuya/moonbot`` at 664810d4,
``source/moonbot_envs/.../Integration_env_cfgs.py``: command ranges, standing share, action
scales 0.1 and 10, the pose reward's free joint, base-contact terminations, reset ranges and
pushes); ``docs/fidelity.md`` lists every setting with its source and where we differ.  A bad value raises ``ValueError`` at
construction, naming the field, the value and what was expected.  Sub-configs may be given as
dicts (as read back from ``config.json``); lists become tuples.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from m2oe.backends.base import PhysicsRandomization
from m2oe.core.task.legacy import reward_terms_from_old_layout, terminations_from_old_layout
from m2oe.core.task.rewards import table_ii
from m2oe.core.task.terminations import default_terminations
from m2oe.core.task.terms import RewardTerm, TerminationTerm, named_terms
from m2oe.core.validation import check, finite, from_fields, non_negative, positive, unit_interval, valid_seed

COMMAND_MODES: tuple[str, ...] = ("heading", "yaw_rate")


class FixedCommand(NamedTuple):
    """A command held by every env: ``(v_x, v_y)`` m/s in the root frame, and in ``mode``
    ``"heading"`` a world yaw ``yaw`` (rad) to turn towards (the yaw-rate command follows from the
    heading every step, as in training's heading envs), in ``mode`` ``"yaw_rate"`` the yaw rate
    ω_z = ``yaw`` (rad/s) itself.  A tuple, so it reads and writes as a JSON list; a saved 3-list
    ``(v_x, v_y, heading)`` is heading mode."""

    v_x: float
    v_y: float = 0.0
    yaw: float = 0.0
    mode: str = "heading"

    @classmethod
    def of(cls, value: Any) -> FixedCommand:
        """``value`` (a FixedCommand, or a 3- or 4-sequence as read back from JSON) as a checked
        FixedCommand; a ValueError naming the value otherwise."""
        items = tuple(value) if isinstance(value, (list, tuple)) else (value,)
        numbers, mode = (items[:3], items[3]) if len(items) == 4 else (items, "heading")
        if len(numbers) != 3 or not all(finite(v) for v in numbers) or mode not in COMMAND_MODES:
            raise ValueError(
                f"{value!r} is not a fixed command; expected finite (v_x, v_y, yaw) and optionally a mode in "
                f"{COMMAND_MODES} (yaw: the heading in rad, or the yaw rate in rad/s)"
            )
        return cls(*(float(v) for v in numbers), mode)

    def describe(self) -> str:
        """``v_x 0.8, v_y 0 m/s, heading 0 rad`` or ``…, ω_z 0.3 rad/s``."""
        turn = f"heading {self.yaw:g} rad" if self.mode == "heading" else f"ω_z {self.yaw:g} rad/s"
        return f"v_x {self.v_x:g}, v_y {self.v_y:g} m/s, {turn}"


def _range(owner: str, name: str, value: Any, positive: bool = False) -> tuple[float, float]:
    """A ``(low, high)`` pair of finite numbers with ``low <= high`` (and ``low > 0`` if ``positive``)."""
    if isinstance(value, list):
        value = tuple(value)
    ok = (
        isinstance(value, tuple)
        and len(value) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        and value[0] <= value[1]
        and (not positive or value[0] > 0)
    )
    expected = "a (low, high) pair of finite numbers with low <= high" + (", low > 0" if positive else "")
    check(owner, name, value, ok, expected)
    return (float(value[0]), float(value[1]))


def _half_widths(owner: str, name: str, value: Any, n: int) -> tuple[float, ...]:
    """``n`` finite numbers >= 0 (half-widths of uniform noise)."""
    if isinstance(value, list):
        value = tuple(value)
    ok = (
        isinstance(value, tuple)
        and len(value) == n
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0 for v in value)
    )
    check(owner, name, value, ok, f"{n} finite numbers >= 0")
    return tuple(float(v) for v in value)


def _bool(owner: str, name: str, value: Any) -> None:
    check(owner, name, value, isinstance(value, bool), "True or False")


def _sub(cls: type, value: Any) -> Any:
    """A sub-config from itself or from a dict of its fields."""
    if isinstance(value, dict):
        return from_fields(cls, value)
    if not isinstance(value, cls):
        raise ValueError(f"expected a {cls.__name__} or a dict of its fields, got {value!r}")
    return value


MORPH_RANGE_FIELDS = ("lin_vel_x", "lin_vel_y", "ang_vel_z")  # the ranges a morphology may have of its own


@dataclass
class CommandsConfig:
    """Velocity commands ``(v_x, v_y, ω_z)``: v in the root frame (m/s), ω about z (rad/s).

    Each env draws a command from the ranges every ``resampling_time_s`` seconds (uniform in the
    range; Isaac Lab's 10 s, so twice per 20 s episode) and at reset.  A share
    ``rel_heading_envs`` of envs instead draw a heading target (world yaw, rad) and get
    ``ω_z = clip(heading_stiffness · wrap(heading − yaw), ang_vel_z)`` every step (Isaac Lab's
    heading mode; the paper evaluates at (0.8, 0) m/s with the heading along world X).  A share
    ``rel_standing_envs`` get the zero command.

    ``lin_vel_y`` defaults to zero: every module's wheels roll along the root's x axis, so a
    wheeled Moonbot can only move sideways by first turning; widen it to train lateral commands.

    ``morph_ranges`` gives named morphologies their own ranges, e.g. ``{"tricycle": {"ang_vel_z":
    (0, 0)}}`` asks Tricycle never to turn (its heading envs' ``ω_z`` is clipped to the range too);
    the others keep the ranges above.  Evaluation commands every morphology alike and ignores it.

    ``fixed_command`` (a :class:`FixedCommand`, heading or yaw-rate mode; a ``(v_x, v_y, heading)``
    triple is heading mode) replaces sampling for evaluation.
    """

    lin_vel_x: tuple[float, float] = (-1.2, 1.2)
    lin_vel_y: tuple[float, float] = (0.0, 0.0)
    ang_vel_z: tuple[float, float] = (-math.pi / 3, math.pi / 3)
    heading: tuple[float, float] = (-math.pi, math.pi)
    rel_heading_envs: float = 1.0
    heading_stiffness: float = 0.5
    rel_standing_envs: float = 0.1
    resampling_time_s: tuple[float, float] = (10.0, 10.0)
    morph_ranges: dict[str, dict[str, tuple[float, float]]] = field(default_factory=dict)
    fixed_command: FixedCommand | None = None

    def __post_init__(self) -> None:
        o = "CommandsConfig"
        for name in ("lin_vel_x", "lin_vel_y", "ang_vel_z", "heading"):
            setattr(self, name, _range(o, name, getattr(self, name)))
        check(o, "morph_ranges", self.morph_ranges, isinstance(self.morph_ranges, dict), "a dict of morphology names")
        ranges = {}
        for morph, fields in self.morph_ranges.items():
            where = f"morph_ranges[{morph!r}]"
            check(
                o, where, fields, isinstance(fields, dict) and bool(fields), f"a dict of some of {MORPH_RANGE_FIELDS}"
            )
            for name in fields:
                check(o, f"{where} key", name, name in MORPH_RANGE_FIELDS, f"one of {MORPH_RANGE_FIELDS}")
            ranges[str(morph)] = {name: _range(o, f"{where}[{name!r}]", v) for name, v in fields.items()}
        self.morph_ranges = ranges
        self.resampling_time_s = _range(o, "resampling_time_s", self.resampling_time_s, positive=True)
        unit_interval(o, "rel_heading_envs", self.rel_heading_envs)
        unit_interval(o, "rel_standing_envs", self.rel_standing_envs)
        non_negative(o, "heading_stiffness", self.heading_stiffness)
        if self.fixed_command is not None:
            try:
                self.fixed_command = FixedCommand.of(self.fixed_command)
            except ValueError as exc:
                raise ValueError(f"{o}.fixed_command: {exc}") from exc


@dataclass
class ObservationNoiseConfig:
    """Half-widths of the uniform noise added to each actor observation term (Isaac Lab's
    velocity-task values; 1 cm on the kinematic positions).  Commands and last actions are exact."""

    joint_pos: float = 0.01
    joint_vel: float = 1.5
    module_base_pos: float = 0.01
    ee_pos: float = 0.01
    base_lin_vel: float = 0.1
    base_ang_vel: float = 0.2
    projected_gravity: float = 0.05

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            non_negative("ObservationNoiseConfig", f.name, getattr(self, f.name))


@dataclass
class ObservationsConfig:
    """Table I observations; noise and a privileged critic observation are off unless asked for.

    ``privileged_critic`` gives the critic the noise-free general observation and the root height
    relative to the morphology's standing height (13 values, :func:`m2oe.core.task.observations.critic_observation`).
    ``rolling_direction`` adds to each module token the direction its wheels roll the robot
    (:func:`m2oe.core.task.observations.rolling_direction`, 2 values), which Table I's tokens lack.
    """

    add_noise: bool = False
    noise: ObservationNoiseConfig = field(default_factory=ObservationNoiseConfig)
    privileged_critic: bool = False
    rolling_direction: bool = False

    def __post_init__(self) -> None:
        o = "ObservationsConfig"
        _bool(o, "add_noise", self.add_noise)
        _bool(o, "privileged_critic", self.privileged_critic)
        _bool(o, "rolling_direction", self.rolling_direction)
        self.noise = _sub(ObservationNoiseConfig, self.noise)


@dataclass
class TerminationsConfig:
    """When an episode ends: after ``episode_length_s`` (a time-out, which the trainer bootstraps;
    20 s), or when a term of ``terms`` fires (a name mapped to a
    :class:`~m2oe.core.task.terms.TerminationTerm`; by default the original's base contact and a
    fall, and an undesired contact switched off: :func:`m2oe.core.task.terminations.default_terminations`).
    A non-finite simulator state always ends the episode; it is counted, never raised.
    """

    episode_length_s: float = 20.0
    terms: dict[str, TerminationTerm] = field(default_factory=default_terminations)

    def __post_init__(self) -> None:
        positive("TerminationsConfig", "episode_length_s", self.episode_length_s)
        self.terms = named_terms("TerminationsConfig.terms", TerminationTerm, self.terms)


@dataclass
class ResetsConfig:
    """How a terminated env restarts (the original's reset events): the morphology's standing pose,
    arm joints offset by uniform noise of ``±joint_pos_noise`` rad, the root turned by a yaw from
    ``yaw_range`` and given a uniform random velocity of ``±root_lin_vel_noise`` (x, y, z; m/s) and
    ``±root_ang_vel_noise`` (roll, pitch, yaw; rad/s).  Under lunar gravity a robot whose offset
    lifts a wheel settles back gently.

    ``random_initial_episode_length`` starts the first episodes at random lengths (rsl_rl's
    ``init_at_random_ep_len``) so that time-outs do not all fall on the same step.
    """

    joint_pos_noise: float = 0.3
    yaw_range: tuple[float, float] = (-math.pi, math.pi)
    root_lin_vel_noise: tuple[float, float, float] = (0.05, 0.05, 0.02)
    root_ang_vel_noise: tuple[float, float, float] = (0.1, 0.1, 0.1)
    random_initial_episode_length: bool = True

    def __post_init__(self) -> None:
        o = "ResetsConfig"
        non_negative(o, "joint_pos_noise", self.joint_pos_noise)
        self.yaw_range = _range(o, "yaw_range", self.yaw_range)
        for name in ("root_lin_vel_noise", "root_ang_vel_noise"):
            setattr(self, name, _half_widths(o, name, getattr(self, name), 3))
        _bool(o, "random_initial_episode_length", self.random_initial_episode_length)


@dataclass
class ActionsConfig:
    """Policy action ``a`` → drive targets, as in the original code: arm position target = default
    pose + ``arm_scale``·a (rad), wheel velocity target = ``wheel_scale``·a (rad/s).

    ``limit_targets``: targets stay within the drives' limits before they reach a backend — arm
    targets inside the joint range and moving at most the joint's velocity limit per second
    (MuJoCo does not enforce velocity limits; PhysX, which the original ran on, does), wheel
    targets within the wheel's velocity limit (:mod:`m2oe.core.task.actions`).
    """

    arm_scale: float = 0.1
    wheel_scale: float = 10.0
    limit_targets: bool = True

    def __post_init__(self) -> None:
        positive("ActionsConfig", "arm_scale", self.arm_scale)
        positive("ActionsConfig", "wheel_scale", self.wheel_scale)
        _bool("ActionsConfig", "limit_targets", self.limit_targets)


@dataclass
class PushConfig:
    """Pushes (the original's ``push_robot`` interval event): every ``interval_s`` seconds (drawn
    per env) the root's planar velocity changes by a uniform ``±velocity`` m/s in x and y."""

    enabled: bool = True
    interval_s: tuple[float, float] = (3.0, 7.0)
    velocity: float = 0.5

    def __post_init__(self) -> None:
        _bool("PushConfig", "enabled", self.enabled)
        self.interval_s = _range("PushConfig", "interval_s", self.interval_s, positive=True)
        non_negative("PushConfig", "velocity", self.velocity)


@dataclass
class TaskConfig:
    """The whole locomotion task.  ``rewards`` maps a name to a
    :class:`~m2oe.core.task.terms.RewardTerm` (function, weight, parameters; Table II's twelve by
    default, :func:`m2oe.core.task.rewards.table_ii`); every term is multiplied by the control dt, as
    Isaac Lab's reward manager does, so weights mean "per second".  ``randomize_module_order`` shuffles the module order of every
    env at every reset (Sec. III: "module ordering is randomized"); ``randomization`` is the
    physics drawn per world when the training scene is built (None: none; evaluation builds its
    scene without it); ``terrain`` is the training scene's ground, a terrain kind of
    :mod:`m2oe.terrains` as text (``flat``, ``wave``, ``rough:amplitude=0.1``; resolved when the
    training scene is built, so that a checkpoint trained on a plugin's kind loads without it;
    evaluation builds its scene on its own protocol's); ``seed`` seeds the task's own random streams (commands,
    resets, noise, module order, pushes)."""

    commands: CommandsConfig = field(default_factory=CommandsConfig)
    observations: ObservationsConfig = field(default_factory=ObservationsConfig)
    rewards: dict[str, RewardTerm] = field(default_factory=table_ii)
    terminations: TerminationsConfig = field(default_factory=TerminationsConfig)
    resets: ResetsConfig = field(default_factory=ResetsConfig)
    actions: ActionsConfig = field(default_factory=ActionsConfig)
    pushes: PushConfig = field(default_factory=PushConfig)
    randomization: PhysicsRandomization | None = field(default_factory=PhysicsRandomization)
    randomize_module_order: bool = True
    terrain: str = "flat"
    seed: int = 0

    def __post_init__(self) -> None:
        self.terminations = terminations_from_old_layout(self.terminations)
        for name, cls in (
            ("commands", CommandsConfig),
            ("observations", ObservationsConfig),
            ("terminations", TerminationsConfig),
            ("resets", ResetsConfig),
            ("actions", ActionsConfig),
            ("pushes", PushConfig),
        ):
            setattr(self, name, _sub(cls, getattr(self, name)))
        self.rewards = named_terms("TaskConfig.rewards", RewardTerm, reward_terms_from_old_layout(self.rewards))
        if self.randomization is not None:
            self.randomization = _sub(PhysicsRandomization, self.randomization)
        _bool("TaskConfig", "randomize_module_order", self.randomize_module_order)
        ok = isinstance(self.terrain, str) and bool(self.terrain.strip())
        check(
            "TaskConfig", "terrain", self.terrain, ok, "a terrain kind's text such as 'flat' or 'rough:amplitude=0.1'"
        )
        valid_seed("TaskConfig", "seed", self.seed)
