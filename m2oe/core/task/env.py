"""The multi-morphology locomotion env: every morphology group of one scene as one batch.

Rows ``[g·N, (g+1)·N)`` of every tensor are the ``N`` envs of the scene's group ``g``, so a
Minimal env and a Tricycle env are rows of the same ``[E_total, M_max, …]`` tensors, told apart by
the module mask and ``morph_ids`` (the paper's group-based training).  Each step gathers the
groups into one padded :class:`~m2oe.core.task.state.TaskState`; observations, rewards and
terminations are batched functions of it, with no per-env Python loop.

Module order: at every reset each env draws a permutation of its real modules (padding stays at
the end).  Token ``k`` of an env is the observation of module ``module_order[e, k]``, and the
action in row ``k`` drives that same module's joints, so a policy cannot rely on a module's
position in the sequence (Sec. III: "module ordering is randomized and modules are treated
independently without fixed positional binding").

Step order follows Isaac Lab's manager-based RL env: apply actions and simulate; compute
terminations and rewards (under the command the action was taken for); reset the finished envs;
advance commands; observe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch

from m2oe.backends.base import Scene
from m2oe.backends.readings import quat_from_yaw, quat_mul, yaw_from_quat
from m2oe.core.task.actions import drive_targets, sanitize
from m2oe.core.task.batch import drive_limits, morphology_batch
from m2oe.core.task.commands import VelocityCommand
from m2oe.core.task.config import TaskConfig
from m2oe.core.task.layout import TokenLayout, token_layout
from m2oe.core.task.observations import (
    GENERAL_OBS_DIM,
    critic_observation,
    general_observation,
    module_observation,
)
from m2oe.core.task.rewards import compute_rewards
from m2oe.core.task.state import RobotState, TaskState
from m2oe.core.task.terminations import Terminations, compute_terminations

_JOINT_FIELDS = ("joint_pos", "joint_vel", "joint_torque")
_BODY_FIELDS = ("module_base_pos_b", "ee_pos_b")
_ROOT_FIELDS = {"root_pos_w": 3, "root_quat_w": 4, "root_lin_vel_b": 3, "root_ang_vel_b": 3, "projected_gravity_b": 3}
_RANDOM_STREAMS = ("commands", "resets", "noise", "module_order", "episode_length", "pushes")


@dataclass
class Observations:
    """What the policy sees: module tokens in this episode's module order, with their mask."""

    tokens: torch.Tensor  # [E, M_max, layout.module_obs_dim] (33 for arm modules)
    general: torch.Tensor  # [E, 12]
    mask: torch.Tensor  # [E, M_max] bool, True for real modules
    critic: torch.Tensor | None  # [E, 13] privileged critic observation, if configured


class MultiMorphEnv:
    """Locomotion on every morphology of ``scene`` (see the module docstring), with tokens laid
    out as ``layout`` says (default: the layout of the scene's own morphologies; a trained
    policy's, to drive the scene with it)."""

    general_obs_dim = GENERAL_OBS_DIM

    def __init__(self, scene: Scene, cfg: TaskConfig | None = None, layout: TokenLayout | None = None) -> None:
        self.scene = scene
        self.cfg = TaskConfig() if cfg is None else cfg
        self.groups = list(scene.groups)
        morphologies = [g.morphology for g in self.groups]
        rolling = self.cfg.observations.rolling_direction
        self.layout = token_layout(morphologies, rolling) if layout is None else layout
        if self.layout.rolling_direction != rolling:
            raise ValueError(
                f"task.observations.rolling_direction is {rolling}, but the token layout given "
                f"{'has' if self.layout.rolling_direction else 'lacks'} the rolling direction"
            )
        self.layout.check_drives(morphologies)
        self.module_obs_dim = self.layout.module_obs_dim
        self.module_action_dim = self.num_joints = self.layout.joints
        self.device = scene.device
        self.dt = scene.control_dt
        per_group = scene.num_worlds
        self.num_robots = per_group * len(self.groups)
        self.max_modules = max(g.num_modules for g in self.groups)
        self.morph_names = [g.morphology.name for g in self.groups]
        self.morph_ids = torch.arange(len(self.groups), device=self.device).repeat_interleave(per_group)
        self.robot_blocks = tuple((per_group, g.num_modules) for g in self.groups)  # (robots, modules), row order
        self._rows = [slice(i * per_group, (i + 1) * per_group) for i in range(len(self.groups))]
        self._group_rows = tuple(zip(self.groups, self._rows))
        self.max_episode_length = math.ceil(self.cfg.terminations.episode_length_s / self.dt)

        self.morph = morphology_batch(self._group_rows, self.layout, self.device)
        self.limits = drive_limits(self._group_rows, self.morph)
        self._num_contact_bodies = self.morph.base_contact.shape[1]  # the most undesired-contact bodies
        self._default_root_quat = self._default_root_quats()
        self._generators = {}
        for k, stream in enumerate(_RANDOM_STREAMS):
            self._generators[stream] = torch.Generator(device=self.device)
            self._generators[stream].manual_seed(self.cfg.seed * len(_RANDOM_STREAMS) + k)
        robot_morphs = [name for name in self.morph_names for _ in range(per_group)]
        self.commands = VelocityCommand(
            self.num_robots, self.cfg.commands, self.device, self._generators["commands"], robot_morphs
        )

        E, M, J = self.num_robots, self.max_modules, self.num_joints
        self.action = torch.zeros(E, M, J, device=self.device)  # last applied, module order
        self.last_joint_vel = torch.zeros(E, M, J, device=self.device)
        self.module_order = torch.arange(M, device=self.device).repeat(E, 1)
        self.limb_target = self.morph.default_joint_pos.clone()  # the targets last applied (limb slots)
        # each slot's rank among its module's limb joints: reset noise is drawn per limb joint
        self._limb_rank = (self.morph.limb_joint.cumsum(dim=-1) - 1).clamp_min(0)
        self._limbs_per_module = max(1, int(self.morph.limb_joint.sum(dim=-1).max()))
        self.push_time_left = torch.zeros(E, device=self.device)  # s until the next push
        noise = [*self.cfg.resets.root_lin_vel_noise, *self.cfg.resets.root_ang_vel_noise]
        self._reset_vel_noise = torch.tensor(noise, device=self.device)  # half-ranges of the root velocity
        self._all_rows = [torch.arange(g.num_worlds, device=self.device) for g in self.groups]
        self.episode_length = torch.zeros(E, dtype=torch.long, device=self.device)  # drives the time-out
        self._episode: dict[str, torch.Tensor] = {}  # per-episode sums, created on first use

    # --- construction -------------------------------------------------------------------------
    def _default_root_quats(self) -> torch.Tensor:
        quat = torch.zeros(self.num_robots, 4, device=self.device)
        for g, rows in zip(self.groups, self._rows):
            quat[rows] = torch.as_tensor(g.morphology.default_root_quat, dtype=torch.float32, device=self.device)
        return quat

    # --- the interface the trainer uses -------------------------------------------------------
    def reset(self) -> Observations:
        """Reset every env; with ``random_initial_episode_length`` the episode clocks start at
        random points so that time-outs spread out."""
        self._reset_envs(torch.ones(self.num_robots, dtype=torch.bool, device=self.device))
        if self.cfg.resets.random_initial_episode_length:
            self.episode_length = torch.randint(
                self.max_episode_length,
                (self.num_robots,),
                device=self.device,
                generator=self._generators["episode_length"],
            )
        robot = self._gather()
        self.last_joint_vel = robot.joint_vel
        self.commands.update(0.0, yaw_from_quat(robot.root_quat_w))
        return self._observe(robot)

    def step(self, actions: torch.Tensor) -> tuple[Observations, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """Apply ``actions`` ``[E, M_max, J]`` (row ``k`` to module ``module_order[:, k]``; padding
        rows and the slots a module lacks are ignored) for one control step.  Non-finite action entries are taken as zero and
        the drive targets kept within the drives' limits (:mod:`m2oe.core.task.actions`), so a
        broken action cannot reach the simulator or the observations.

        Returns the observation (after resets), rewards ``[E]``, dones ``[E]`` and extras:
        ``time_outs`` ``[E]``; ``finished``, the statistics of episodes that ended at this step,
        ``[E]`` each and valid where its ``mask`` (``done``) is set (``return``, ``length`` in
        steps, ``lin_vel_mae``, ``ang_vel_mae``, ``reward/<term>`` sums, ``termination/<reason>``
        as 0/1); ``nonfinite_resets``, a 0-d tensor: how many
        envs were reset because their state went non-finite; ``tracking_error``, this step's
        ``lin_vel`` (``|v_x − v_x*|``, Table III's Lin. as the original computes it), ``lin_vel_xy``
        (``‖v_xy − v_xy*‖``) and ``ang_vel`` (``|ω_z − ω_z*|``) errors ``[E]``; ``velocity``, this
        step's measured ``lin_vel_x`` (v_x, m/s) and ``ang_vel_z`` (ω_z, rad/s) ``[E]`` in the root
        frame, before resets; ``reward_terms``, this step's weighted reward terms ``[E]`` each
        (they sum to the reward); ``nonfinite_actions``,
        ``[E]`` counts of non-finite action entries replaced by zero; ``limited_targets``, ``[E]``
        counts of drive targets the drive limits changed.  Everything stays on the device: a step
        reads nothing back to the host.
        """
        expected = (self.num_robots, self.max_modules, self.num_joints)
        if tuple(actions.shape) != expected:
            raise ValueError(f"actions have shape {tuple(actions.shape)}; expected {expected} (envs, modules, joints)")
        actions, nonfinite_actions = sanitize(actions.to(device=self.device, dtype=torch.float32))
        action = self._route(actions)
        limited_targets = self._apply(action)
        self._push()
        self.scene.step()
        self.episode_length += 1

        robot = self._gather()
        state = TaskState(
            robot,
            self.morph,
            self.commands.command,
            action,
            self.action,
            self.last_joint_vel,
            self.dt,
            self._group_rows,
        )
        healthy = (~robot.nonfinite).to(torch.float32)
        terms = {name: value * healthy for name, value in compute_rewards(state, self.cfg.rewards).items()}
        rewards = torch.stack(list(terms.values())).sum(dim=0) if terms else torch.zeros_like(healthy)
        terminations = compute_terminations(
            state, self.cfg.terminations.terms, self.episode_length, self.max_episode_length
        )
        errors = self._tracking_errors(state)
        self._accumulate(rewards, terms, errors, healthy)
        self.action = action

        done = terminations.done
        finished = self._finished(done, terminations)
        self._reset_envs(done)  # by mask, at every step: a no-op for envs not done
        robot = self._gather()
        self.last_joint_vel = robot.joint_vel
        self.commands.update(self.dt, yaw_from_quat(robot.root_quat_w))
        extras = {
            "time_outs": terminations.time_out,
            "finished": finished,
            "nonfinite_resets": terminations.nonfinite.sum(),
            "tracking_error": errors,
            "velocity": {"lin_vel_x": state.robot.root_lin_vel_b[:, 0], "ang_vel_z": state.robot.root_ang_vel_b[:, 2]},
            "reward_terms": terms,
            "nonfinite_actions": nonfinite_actions,
            "limited_targets": limited_targets,
        }
        return self._observe(robot), rewards, done, extras

    def state_dict(self) -> dict[str, Any]:
        """The task's random streams and buffers (not the simulator's state)."""
        return {
            "generators": {k: g.get_state() for k, g in self._generators.items()},
            "commands": self.commands.state_dict(),
            "action": self.action.clone(),
            "last_joint_vel": self.last_joint_vel.clone(),
            "module_order": self.module_order.clone(),
            "episode_length": self.episode_length.clone(),
            "limb_target": self.limb_target.clone(),
            "push_time_left": self.push_time_left.clone(),
            "episode": {k: v.clone() for k, v in self._episode.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for k, g in self._generators.items():
            g.set_state(state["generators"][k])
        self.commands.load_state_dict(state["commands"])
        if "arm_target" in state:  # written before module types had their own joints: 7 limb joints of 9
            state = {**state, "limb_target": torch.cat([state["arm_target"], self.limb_target[..., 7:]], dim=-1)}
        for name in ("action", "last_joint_vel", "module_order", "episode_length", "limb_target", "push_time_left"):
            setattr(self, name, state[name].to(self.device))
        self._episode = {k: v.to(self.device) for k, v in state["episode"].items()}

    def close(self) -> None:
        self.scene.close()

    # --- internals ----------------------------------------------------------------------------
    def _route(self, actions: torch.Tensor) -> torch.Tensor:
        """Token-order actions → module order, padding (modules and joint slots) zeroed."""
        index = self.module_order.unsqueeze(-1).expand(-1, -1, self.num_joints)
        routed = torch.zeros_like(actions).scatter_(1, index, actions)
        return routed * self.morph.joint_mask.to(routed.dtype)

    def _apply(self, action: torch.Tensor) -> torch.Tensor:
        """Limb position targets around the standing pose, wheel velocity targets, within limits;
        returns ``[E]`` counts of the targets the limits changed."""
        targets, limited = drive_targets(
            action, self.morph.default_joint_pos, self.limb_target, self.limits, self.cfg.actions, self.dt
        )
        self.limb_target = targets
        for g, rows in zip(self.groups, self._rows):
            g.set_targets(targets[rows, : g.num_modules, : g.num_joints])
        return limited

    def _push(self) -> None:
        """Envs whose push clock ran out get a random planar velocity change and a new interval
        (every env of every group is passed, with zero change for those not pushed: no host sync)."""
        cfg = self.cfg.pushes
        if not cfg.enabled or cfg.velocity == 0.0:
            return
        self.push_time_left -= self.dt
        due = (self.push_time_left <= 0.0).unsqueeze(-1).to(torch.float32)
        gen = self._generators["pushes"]
        delta = torch.zeros(self.num_robots, 3, device=self.device)
        delta[:, :2] = cfg.velocity * (2.0 * torch.rand(self.num_robots, 2, generator=gen, device=self.device) - 1.0)
        for g, rows, ids in zip(self.groups, self._rows, self._all_rows):
            g.push(ids, (delta * due)[rows])
        low, high = cfg.interval_s
        interval = low + (high - low) * torch.rand(self.num_robots, generator=gen, device=self.device)
        self.push_time_left = torch.where(due.squeeze(-1) > 0, interval, self.push_time_left)

    def _gather(self) -> RobotState:
        """Every group's tensors in one padded batch.  Non-finite state is the backend's to catch:
        by the contract (:attr:`m2oe.backends.base.RobotGroup.nonfinite`) such an env reads zeros
        and is flagged, so nothing here scrubs again."""
        E, M = self.num_robots, self.max_modules
        values: dict[str, torch.Tensor] = {}
        for name in _JOINT_FIELDS:
            values[name] = torch.zeros(E, M, self.num_joints, device=self.device)
        for name in _BODY_FIELDS:
            values[name] = torch.zeros(E, M, 3, device=self.device)
        for name, width in _ROOT_FIELDS.items():
            values[name] = torch.zeros(E, width, device=self.device)
        values["undesired_contact_force"] = torch.zeros(E, self._num_contact_bodies, device=self.device)
        nonfinite = torch.zeros(E, dtype=torch.bool, device=self.device)
        for g, rows in zip(self.groups, self._rows):
            for name in _JOINT_FIELDS:
                values[name][rows, : g.num_modules, : g.num_joints] = getattr(g, name)
            for name in _BODY_FIELDS:
                values[name][rows, : g.num_modules] = getattr(g, name)
            for name in _ROOT_FIELDS:
                values[name][rows] = getattr(g, name)
            force = g.undesired_contact_force
            values["undesired_contact_force"][rows, : force.shape[1]] = force
            nonfinite[rows] = g.nonfinite
        return RobotState(**values, nonfinite=nonfinite)

    def _task_state(self, robot: RobotState) -> TaskState:
        """The state at decision time: the last applied action is both ``action`` and ``last_action``."""
        command, action = self.commands.command, self.action
        return TaskState(robot, self.morph, command, action, action, self.last_joint_vel, self.dt, self._group_rows)

    def _observe(self, robot: RobotState) -> Observations:
        s = self._task_state(robot)
        obs_cfg = self.cfg.observations
        noise = obs_cfg.noise if obs_cfg.add_noise else None
        generator = self._generators["noise"]
        tokens = module_observation(s, self.layout, noise, generator)
        index = self.module_order.unsqueeze(-1).expand(-1, -1, self.module_obs_dim)
        return Observations(
            tokens=tokens.gather(1, index),
            general=general_observation(s, noise, generator),
            mask=self.morph.mask.clone(),
            critic=critic_observation(s) if obs_cfg.privileged_critic else None,
        )

    @staticmethod
    def _tracking_errors(s: TaskState) -> dict[str, torch.Tensor]:
        """Tracking errors in the root frame: Table III's Lin. as the original code computes it,
        ``|v_x − v_x*|``; the planar error's norm ``‖v_xy − v_xy*‖`` beside it; Ang. ``|ω_z − ω_z*|``."""
        lin_xy = torch.linalg.vector_norm(s.command[:, :2] - s.robot.root_lin_vel_b[:, :2], dim=-1)
        lin = (s.command[:, 0] - s.robot.root_lin_vel_b[:, 0]).abs()
        ang = (s.command[:, 2] - s.robot.root_ang_vel_b[:, 2]).abs()
        return {"lin_vel": lin, "lin_vel_xy": lin_xy, "ang_vel": ang}

    def _accumulate(
        self,
        rewards: torch.Tensor,
        terms: dict[str, torch.Tensor],
        errors: dict[str, torch.Tensor],
        healthy: torch.Tensor,
    ) -> None:
        step = {
            "return": rewards,
            "steps": torch.ones_like(rewards),
            "healthy_steps": healthy,
            "lin_vel_error": errors["lin_vel"] * healthy,
            "lin_vel_xy_error": errors["lin_vel_xy"] * healthy,
            "ang_vel_error": errors["ang_vel"] * healthy,
            **{f"reward/{name}": value for name, value in terms.items()},
        }
        for key, value in step.items():
            if key not in self._episode:
                self._episode[key] = torch.zeros_like(value)
            self._episode[key] += value

    def _finished(self, done: torch.Tensor, terminations: Terminations) -> dict[str, torch.Tensor]:
        """The statistics of the episodes ending now, full size ``[E]`` and valid where ``done``
        (``mask``) is set: picking the rows out would read ``done`` on the host."""
        ep = self._episode
        healthy_steps = ep["healthy_steps"].clamp_min(1.0)
        out = {
            "mask": done,
            "return": ep["return"],
            "length": ep["steps"],
            "lin_vel_mae": ep["lin_vel_error"] / healthy_steps,
            "lin_vel_xy_mae": ep["lin_vel_xy_error"] / healthy_steps,
            "ang_vel_mae": ep["ang_vel_error"] / healthy_steps,
        }
        out.update({k: v for k, v in ep.items() if k.startswith("reward/")})
        out.update({f"termination/{k}": v.to(torch.float32) for k, v in terminations.as_dict().items()})
        return out

    def _reset_envs(self, mask: torch.Tensor) -> None:
        """Standing pose with limb-joint noise, a random yaw and a small random root velocity for
        the envs ``mask`` ``[E]`` selects; their buffers, targets, module order and command start
        afresh.  Other envs are untouched.  Draws for every env and keeps the draws where ``mask``
        is set, and resets the scene by mask, so nothing is read back to the host."""
        E, M = self.num_robots, self.max_modules
        rs, gen = self.cfg.resets, self._generators["resets"]
        low, high = rs.yaw_range
        yaw = low + (high - low) * torch.rand(E, generator=gen, device=self.device)
        root_quat = quat_mul(quat_from_yaw(yaw), self._default_root_quat)
        default = self.morph.default_joint_pos
        noise = torch.rand(E, M, self._limbs_per_module, generator=gen, device=self.device).gather(-1, self._limb_rank)
        limb = torch.minimum(
            torch.maximum(default + rs.joint_pos_noise * (2.0 * noise - 1.0), self.limits.lower), self.limits.upper
        )
        joint_pos = torch.where(self.morph.limb_joint, limb, default)
        root_vel = self._reset_vel_noise * (2.0 * torch.rand(E, 6, generator=gen, device=self.device) - 1.0)
        G, W = len(self.groups), self.scene.num_worlds
        joints = joint_pos[..., : self.scene.spec.joints_per_module].reshape(G, W, M, -1)
        self.scene.reset(mask.view(G, W), None, root_quat.view(G, W, 4), joints, None, root_vel.view(G, W, 6))

        low, high = self.cfg.pushes.interval_s
        interval = low + (high - low) * torch.rand(E, generator=gen, device=self.device)
        row, cell = mask[:, None], mask[:, None, None]
        self.limb_target = torch.where(cell, joint_pos, self.limb_target)
        self.push_time_left = torch.where(mask, interval, self.push_time_left)
        self.module_order = torch.where(row, self._draw_module_order(), self.module_order)
        self.action = torch.where(cell, 0.0, self.action)
        self.episode_length = torch.where(mask, 0, self.episode_length)
        self._episode = {k: torch.where(mask, 0.0, v) for k, v in self._episode.items()}
        self.commands.resample(mask)

    def _draw_module_order(self) -> torch.Tensor:
        """A random order of each env's real modules, padding after them in index order."""
        E, M = self.num_robots, self.max_modules
        identity = torch.arange(M, device=self.device).expand(E, M)
        if not self.cfg.randomize_module_order:
            return identity
        keys = torch.rand(E, M, generator=self._generators["module_order"], device=self.device)
        keys = torch.where(self.morph.mask, keys, 1.0 + identity.to(keys.dtype))
        return keys.argsort(dim=1)
