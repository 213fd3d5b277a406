"""The MuJoCo scene: for each morphology one compiled model, and every env a row of a state array.

Stepping is :func:`mujoco.rollout`: one call per morphology advances all its envs ``decimation``
physics steps on a C++ thread pool of ``SceneSpec.threads`` threads (default: one per core).
Measured (``bench/stepping.py``, the plugin's README), it was the fastest way, 5–15 % less CPU per
env step than a Python loop of ``mj_step`` over one ``MjData`` per env, and each env's state is
then a row of one array (``mjSTATE_FULLPHYSICS``), so reading, resetting and health checks are
array operations; the pool's ``MjData`` are scratch.  Envs never meet: each is simulated alone on
its own copy of the terrain.  Results do not depend on the thread count.
With physics randomization every env has its own copy of the model (:mod:`m2oe_mujoco.randomize`),
which the rollout and every look at that env use; without, all envs share the compiled one.

Readings come from that state (root pose and velocities, joints: exact at the returned state) and
from sensors (torques, module positions, body poses, contact forces), which MuJoCo evaluates at the start of
each physics step, so the latter describe the state one physics step (``dt``) before the returned
one, as they do in any ``mj_step`` loop.  Joint torques are averaged over the control step.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch
from mujoco import rollout

from m2oe.backends.base import ResetState, RobotGroup, Scene, SceneSpec, usable_cores
from m2oe.backends.readings import (
    quat_rotate,
    quat_rotate_inverse,
    root_frame_readings,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
    zero_where,
)
from m2oe.morph import Morphology
from m2oe_mujoco.build import build_model
from m2oe_mujoco.model import default_qpos
from m2oe_mujoco.randomize import randomized_models
from m2oe_mujoco.terrain import env_origins

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
_MAX_VALUE = 1e10  # MuJoCo's mjMAXVAL: larger positions, velocities or accelerations mean a blow-up


class MujocoRobotGroup(RobotGroup):
    """All envs of one morphology: one ``MjModel`` (one per env when randomized), a state row, a
    control row and readings per env."""

    def __init__(
        self, morphology: Morphology, spec: SceneSpec, pool: rollout.Rollout, nthread: int, scene: Scene, index: int
    ):
        """``index`` is this group's position in ``scene.groups``; the scene resets every env once
        the groups are built."""
        self.morphology = morphology
        self.scene = scene
        self.index = index
        self.num_worlds = spec.num_worlds
        self.device = torch.device("cpu")
        self.model, self._sensors = build_model(morphology, spec)
        """The compiled model, with the authored physics."""
        self.models = [self.model] * spec.num_worlds
        """Each env's model: ``model`` itself, or with physics randomization the env's own copy."""
        self._stepped = self.model  # what the rollout gets: the one model, or one per env
        if spec.randomization is not None:
            draw = spec.randomization.draw(spec.seed, spec.num_worlds, spec.morphologies)[index]
            self.models = self._stepped = randomized_models(self.model, morphology, *draw)
        self._pool = pool
        self._decimation = spec.decimation
        self._data = [mujoco.MjData(self.model) for _ in range(max(nthread, 1))]
        self._origins = env_origins(spec.terrain, spec.num_worlds)
        self.origins = torch.from_numpy(self._origins.astype(np.float32))
        """Each env's origin in this model's world, ``[E, 3]`` (m)."""

        m = self.model
        qpos_at = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        qvel_at = qpos_at + m.nq
        root = m.joint(f"{morphology.root_body}/root")
        joints = [m.joint(p) for p in morphology.joint_paths]
        self._root_q = qpos_at + root.qposadr[0] + np.arange(7)  # position, quaternion wxyz
        self._root_v = qvel_at + root.dofadr[0] + np.arange(6)  # world linear, local angular
        self._joint_q = qpos_at + np.array([j.qposadr[0] for j in joints])
        self._joint_v = qvel_at + np.array([j.dofadr[0] for j in joints])
        limb, wheel = self.joint_masks()
        self._slots = np.flatnonzero(limb | wheel)  # each actuated joint's slot in the flat [M·J] row
        self._limb = limb.ravel()[self._slots]  # per actuated joint: a position drive

        data = self._data[0]
        data.qpos[:] = default_qpos(m, morphology)
        self._default_state = np.empty(mujoco.mj_stateSize(m, _STATE))
        mujoco.mj_getState(m, data, self._default_state, _STATE)
        shape = (self.num_worlds, len(self._default_state))
        self._state = np.broadcast_to(self._default_state, shape).copy()
        self._ctrl = np.zeros((self.num_worlds, m.nu))
        self._sensordata = np.zeros((self.num_worlds, m.nsensordata))
        self._torque = np.zeros((self.num_worlds, m.nu))
        self._nonfinite = np.zeros(self.num_worlds, dtype=bool)

    # --- stepping ------------------------------------------------------------------------------
    def advance(self) -> None:
        """Step every env ``decimation`` physics steps with the held targets."""
        ctrl = np.repeat(self._ctrl[:, None, :], self._decimation, axis=1)
        states, sensordata = self._pool.rollout(self._stepped, self._data, self._state, ctrl, nstep=self._decimation)
        self._state[:] = states[:, -1]
        self._sensordata[:] = sensordata[:, -1]
        self._torque[:] = sensordata[:, :, self._sensors.torque].mean(axis=1)
        # Finite but beyond mjMAXVAL is what MuJoCo itself calls unstable: as broken as a NaN.
        broken = ~((np.abs(states) < _MAX_VALUE).all(axis=(1, 2)) & (np.abs(sensordata) < _MAX_VALUE).all(axis=(1, 2)))
        self._nonfinite |= broken
        # A broken env idles at the default state until it is reset; its readings stay zero.
        self._state[self._nonfinite] = self._default_state
        self._refresh()

    def mjdata(self, env: int) -> mujoco.MjData:
        """A fresh ``MjData`` holding env ``env``'s state and controls, forward-evaluated: for looking
        at one env with MuJoCo's own tools (``mj_contactForce``, ``mujoco.viewer``)."""
        data = mujoco.MjData(self.models[env])
        self._load(data, env)
        return data

    def _load(self, data: mujoco.MjData, env: int) -> None:
        model = self.models[env]
        mujoco.mj_setState(model, data, self._state[env], _STATE)
        data.ctrl[:] = self._ctrl[env]
        mujoco.mj_forward(model, data)

    def _evaluate(self, env_ids: np.ndarray) -> None:
        """Sensor readings of ``env_ids`` at their current state (after a reset)."""
        data = self._data[0]
        for e in env_ids:
            self._load(data, e)
            self._sensordata[e] = data.sensordata
            self._torque[e] = data.sensordata[self._sensors.torque]

    def _refresh(self) -> None:
        """Rebuild the torch readings from the state and sensor arrays (float64 until cast)."""
        s, d = self._state, self._sensordata
        quat = wxyz_to_xyzw(torch.from_numpy(s[:, self._root_q[3:]]))
        lin_w = torch.from_numpy(s[:, self._root_v[:3]])
        ang_w = quat_rotate(quat, torch.from_numpy(s[:, self._root_v[3:]]))  # MuJoCo's free joint: local angular
        lin_b, ang_b, gravity_b = root_frame_readings(quat, lin_w, ang_w)
        readings = {
            "joint_pos": self._padded(s[:, self._joint_q]),
            "joint_vel": self._padded(s[:, self._joint_v]),
            "joint_torque": self._padded(self._torque),
            "module_base_pos_b": d[:, self._sensors.base_pos],
            "ee_pos_b": d[:, self._sensors.ee_pos],
            "root_pos_w": s[:, self._root_q[:3]] - self._origins,
            "root_quat_w": quat,
            "root_lin_vel_w": lin_w,
            "root_ang_vel_w": ang_w,
            "root_lin_vel_b": lin_b,
            "root_ang_vel_b": ang_b,
            "projected_gravity_b": gravity_b,
            "undesired_contact_force": np.linalg.norm(d[:, self._sensors.contact_force], axis=-1),
            "body_pose_w": torch.cat(
                [
                    torch.from_numpy(d[:, self._sensors.body_pos] - self._origins[:, None]),
                    wxyz_to_xyzw(torch.from_numpy(d[:, self._sensors.body_quat])),
                ],
                dim=-1,
            ),
        }
        bad = torch.from_numpy(self._nonfinite)
        self._readings = {name: zero_where(bad, torch.as_tensor(v).float()) for name, v in readings.items()}

    def _padded(self, values: np.ndarray) -> np.ndarray:
        """``[E, actuated joints]`` → ``[E, M, J]``, zeros on padding."""
        out = np.zeros((self.num_worlds, self.num_modules * self.num_joints))
        out[:, self._slots] = values
        return out.reshape(self.num_worlds, self.num_modules, self.num_joints)

    # --- the RobotGroup contract ----------------------------------------------------------------
    joint_pos = property(lambda self: self._readings["joint_pos"])
    joint_vel = property(lambda self: self._readings["joint_vel"])
    joint_torque = property(lambda self: self._readings["joint_torque"])
    module_base_pos_b = property(lambda self: self._readings["module_base_pos_b"])
    ee_pos_b = property(lambda self: self._readings["ee_pos_b"])
    root_pos_w = property(lambda self: self._readings["root_pos_w"])
    root_quat_w = property(lambda self: self._readings["root_quat_w"])
    root_lin_vel_w = property(lambda self: self._readings["root_lin_vel_w"])
    root_ang_vel_w = property(lambda self: self._readings["root_ang_vel_w"])
    root_lin_vel_b = property(lambda self: self._readings["root_lin_vel_b"])
    root_ang_vel_b = property(lambda self: self._readings["root_ang_vel_b"])
    projected_gravity_b = property(lambda self: self._readings["projected_gravity_b"])
    undesired_contact_force = property(lambda self: self._readings["undesired_contact_force"])
    body_pose_w = property(lambda self: self._readings["body_pose_w"])

    @property
    def nonfinite(self) -> torch.Tensor:
        """``[E]``: the env went non-finite in a step since its last reset."""
        return torch.from_numpy(self._nonfinite.copy())

    def set_targets(self, targets: torch.Tensor) -> None:
        expected = (self.num_worlds, self.num_modules, self.num_joints)
        if tuple(targets.shape) != expected:
            raise ValueError(
                f"targets of {self.morphology.name!r} have shape {tuple(targets.shape)}; expected {expected}"
            )
        self._ctrl[:] = targets.detach().to("cpu", torch.float64).reshape(self.num_worlds, -1).numpy()[:, self._slots]

    def write_reset(self, ids: np.ndarray, state: ResetState) -> None:
        """Put envs ``ids`` into this group's rows of ``state`` (see :meth:`MujocoScene.reset`)."""
        n, m = len(ids), self.num_modules

        def rows(value: torch.Tensor) -> np.ndarray:
            return value[self.index].numpy()[ids].astype(np.float64)

        quat = torch.from_numpy(rows(state.root_quat))
        quat /= torch.linalg.vector_norm(quat, dim=1, keepdim=True)  # unit again in MuJoCo's float64
        q = rows(state.joint_pos)[:, :m].reshape(n, -1)[:, self._slots]
        vel = rows(state.root_vel)
        full = np.broadcast_to(self._default_state, (n, len(self._default_state))).copy()
        full[:, self._root_q] = np.concatenate(
            [rows(state.root_pos) + self._origins[ids], xyzw_to_wxyz(quat).numpy()], axis=1
        )
        full[:, self._joint_q] = q
        full[:, self._joint_v] = rows(state.joint_vel)[:, :m].reshape(n, -1)[:, self._slots]
        # MuJoCo's free joint: linear velocity in the world frame, angular in the body's
        full[:, self._root_v[:3]] = vel[:, :3]
        full[:, self._root_v[3:]] = quat_rotate_inverse(quat, torch.from_numpy(vel[:, 3:])).numpy()
        self._state[ids] = full
        self._ctrl[ids] = np.where(self._limb, q, 0.0)
        self._nonfinite[ids] = False
        self._evaluate(ids)
        self._refresh()

    def push(self, env_ids: torch.Tensor, lin_vel_w: torch.Tensor) -> None:
        ids = torch.as_tensor(env_ids, dtype=torch.long).cpu().numpy().reshape(-1)
        self._state[ids[:, None], self._root_v[:3]] += lin_vel_w.detach().to("cpu", torch.float64).numpy()


class MujocoScene(Scene):
    """``num_worlds`` worlds of every morphology in ``spec``, simulated by MuJoCo on the CPU."""

    def __init__(self, spec: SceneSpec):
        """Steps on ``spec.threads`` threads (None: every usable core); one steps on the calling thread."""
        if torch.device(spec.device).type != "cpu":
            raise ValueError(f"the mujoco backend runs on the CPU only; got device {spec.device!r}, expected 'cpu'")
        self.spec = spec
        nthread = spec.threads if spec.threads is not None else usable_cores()
        nthread = min(nthread, spec.num_worlds) if nthread > 1 else 0  # 0: run on the calling thread
        self._pool = rollout.Rollout(nthread=nthread)
        self.groups = [MujocoRobotGroup(m, spec, self._pool, nthread, self, k) for k, m in enumerate(spec.morphologies)]
        self.reset(torch.ones(len(self.groups), spec.num_worlds, dtype=torch.bool))

    def step(self) -> None:
        for group in self.groups:
            group.advance()

    def reset(
        self,
        mask: torch.Tensor,
        root_pos: torch.Tensor | None = None,
        root_quat: torch.Tensor | None = None,
        joint_pos: torch.Tensor | None = None,
        joint_vel: torch.Tensor | None = None,
        root_vel: torch.Tensor | None = None,
    ) -> None:
        """The scene runs on the CPU, where reading the mask costs no sync: each group resets the
        envs its row selects, and a group with none is not touched."""
        state = self.resolve_reset(mask, root_pos, root_quat, joint_pos, joint_vel, root_vel)
        rows = mask.numpy()
        for group in self.groups:
            ids = np.flatnonzero(rows[group.index])
            if ids.size:
                group.write_reset(ids, state)

    def close(self) -> None:
        self._pool.close()
        self.groups = []
