"""A Newton scene: ``E`` homogeneous worlds, each holding one robot of every morphology on its layer.

Build: each morphology's USD stage is imported once (:func:`import_robot`), the robots are stacked
into one world builder at their layer heights, the world is replicated at the env origins of
:class:`TerrainLayers`, and the global terrain is added once.  Step: ``decimation`` MuJoCo substeps,
the overflow monitor and the contact sensors, captured as one CUDA graph on GPU devices; then a
batched health check and a refresh of every group's tensors.
"""

from __future__ import annotations

import warnings

import newton
import numpy as np
import torch
import warp as wp
from newton.sensors import SensorContact

from m2oe.backends.base import PhysicsRandomization, Scene, SceneSpec
from m2oe.backends.newton.group import NewtonRobotGroup, StateViews
from m2oe.backends.newton.robot import RobotIndices, import_robot
from m2oe.backends.newton.solver import OverflowMonitor, make_solver
from m2oe.backends.newton.terrain import TerrainLayers

# Control steps between two reads of the overflow bits (each read waits for the device).
_OVERFLOW_CHECK_INTERVAL = 50


class NewtonScene(Scene):
    """A built Newton model with its MuJoCo-Warp solver, states and per-morphology groups."""

    def __init__(self, spec: SceneSpec):
        self.spec = spec
        self.wp_device = wp.get_device(spec.device)
        self.torch_device = torch.device(str(self.wp_device))
        e, g = spec.num_worlds, len(spec.morphologies)
        self.terrain = TerrainLayers(spec.terrain, num_layers=g, num_worlds=e)

        self.model, world_indices, counts = self._build_model()
        self._check_layout(counts)
        if spec.randomization is not None:
            self._randomize(spec.randomization, world_indices, counts[2])
        self.solver = make_solver(self.model, e, spec.solver, spec.terrain.heightfield_cell)
        kinds = self.solver.ObservableKind
        self.collision = self._make_collision_pipeline()
        self.contacts = (
            self.collision.contacts()
            if self.collision is not None
            else newton.Contacts(self.solver.get_max_contact_count(), 0, device=self.wp_device)
        )
        # MuJoCo C (use_mujoco_cpu) has no overflow bits: its arena grows instead of dropping rows.
        overflow = {kinds.OVERFLOW} & self.solver.supported_observables
        self._obs_substep = self.solver.observables(kinds=overflow)
        self._obs_last = self.solver.observables(
            contacts=self.contacts, kinds=overflow | {kinds.QFRC_ACTUATOR, kinds.CONTACT_F}
        )
        self.overflow = OverflowMonitor(e, self.wp_device)
        self.overflow_seen = np.zeros(e, dtype=np.int32)  # OR of every check since the build
        self._steps_taken = 0
        self._steps_since_check = 0
        self._overflow_reported = False

        self.states = (self.model.state(), self.model.state())
        self.control = self.model.control()
        newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self.states[0])
        self._views = self._make_views(counts)
        self._sensors = [self._make_sensor(idx, counts[2]) for idx in world_indices]
        self._world_mask = torch.zeros(e + 1, dtype=torch.bool, device=self.torch_device)
        self._articulation_mask = torch.zeros(e * g, dtype=torch.bool, device=self.torch_device)
        self._initial_target_q = self._views.target_q.clone()
        self._initial_target_qd = self._views.target_qd.clone()

        origins = torch.as_tensor(self.terrain.env_origins(), dtype=torch.float32, device=self.torch_device)
        self.env_origins = origins  # [L, E, 3]
        self.groups = [
            NewtonRobotGroup(
                morphology=m,
                indices=idx,
                origins=origins[k],
                views=self._views,
                contact_force=wp.to_torch(self._sensors[k].total_force).view(e, len(idx.undesired_bodies), 3),
                scene=self,
                index=k,
            )
            for k, (m, idx) in enumerate(zip(spec.morphologies, world_indices))
        ]
        self.graph = self._capture() if self.wp_device.is_cuda else None
        self._no_worlds = torch.zeros(e, dtype=torch.bool, device=self.torch_device)
        self._refresh(self._no_worlds)

    # --- building -------------------------------------------------------------------------
    def _build_model(self) -> tuple[newton.Model, list[RobotIndices], tuple[int, int, int]]:
        """Model, world-local indices of each robot, and ``(coords, dofs, bodies)`` per world."""
        world = newton.ModelBuilder()
        newton.solvers.SolverMuJoCo.register_custom_attributes(world)
        indices = []
        for layer, (morphology, z) in enumerate(zip(self.spec.morphologies, self.terrain.layer_z)):
            robot, idx = import_robot(morphology, layer)
            indices.append(idx.shifted(world.joint_coord_count, world.joint_dof_count, world.body_count))
            world.add_builder(robot, xform=wp.transform((0.0, 0.0, float(z)), wp.quat_identity()))
        counts = (world.joint_coord_count, world.joint_dof_count, world.body_count)

        scene = newton.ModelBuilder()
        newton.solvers.SolverMuJoCo.register_custom_attributes(scene)
        self.terrain_shapes = self.terrain.add_to(scene)  # one per layer
        origin_xy = self.terrain.env_xy
        origin_z = self.terrain.spec.height(origin_xy[:, 0], origin_xy[:, 1])
        xforms = [
            wp.transform((float(x), float(y), float(z)), wp.quat_identity()) for (x, y), z in zip(origin_xy, origin_z)
        ]
        scene.replicate(world, copy_count=len(xforms), xforms=xforms)
        model = scene.finalize(device=self.wp_device)
        model.set_gravity((0.0, 0.0, -self.spec.gravity))
        return model, indices, counts

    def _randomize(self, r: PhysicsRandomization, indices: list[RobotIndices], bodies_per_world: int) -> None:
        """Draw every wheel's friction and scale every root body's mass and inertia, per world and
        robot, in the model arrays the solver is then built from (MuJoCo-Warp keeps them per world)."""
        e, m = self.spec.num_worlds, self.model
        world_offset = np.arange(e)[:, None] * bodies_per_world
        shape_body = m.shape_body.numpy()
        mu = m.shape_material_mu.numpy()
        mass, inv_mass = m.body_mass.numpy(), m.body_inv_mass.numpy()
        inertia, inv_inertia = m.body_inertia.numpy(), m.body_inv_inertia.numpy()
        draws = r.draw(self.spec.seed, e, self.spec.morphologies)
        for morphology, idx, (wheel_friction, scale) in zip(self.spec.morphologies, indices, draws):
            wheel_paths = {w for module in morphology.modules for w in module.wheel_bodies}
            wheels = [b for b, path in zip(idx.bodies, morphology.body_paths) if path in wheel_paths]
            wheel_bodies = (world_offset + np.asarray(wheels)[None, :]).ravel()
            friction = np.zeros(len(mass))  # by body
            friction[wheel_bodies] = wheel_friction.ravel()
            on_wheel = np.isin(shape_body, wheel_bodies)
            mu[on_wheel] = friction[shape_body[on_wheel]]
            roots = world_offset[:, 0] + idx.root_body
            mass[roots] *= scale
            inv_mass[roots] /= scale
            inertia[roots] *= scale[:, None, None]
            inv_inertia[roots] /= scale[:, None, None]
        for array, values in (
            (m.shape_material_mu, mu),
            (m.body_mass, mass),
            (m.body_inv_mass, inv_mass),
            (m.body_inertia, inertia),
            (m.body_inv_inertia, inv_inertia),
        ):
            array.assign(values)

    def _check_layout(self, counts: tuple[int, int, int]) -> None:
        """The views below assume contiguous homogeneous worlds and no global bodies or joints."""
        e = self.spec.num_worlds
        got = (self.model.joint_coord_count, self.model.joint_dof_count, self.model.body_count)
        want = tuple(e * c for c in counts)
        if got != want or self.model.world_count != e:
            raise RuntimeError(
                f"model has {self.model.world_count} worlds and (coords, dofs, bodies) = {got}; "
                f"expected {e} worlds and {want}"
            )
        labels = self.model.articulation_label
        roots = [m.root_prim for m in self.spec.morphologies]
        if [labels[i] for i in range(len(roots))] != roots:
            raise RuntimeError(f"articulations of world 0 are {labels[: len(roots)]}; expected {roots}")

    def _make_collision_pipeline(self) -> newton.CollisionPipeline | None:
        """Newton's collision pipeline, sized like the solver's contact buffer; ``None`` when the
        solver was asked to detect contacts itself (``use_mujoco_contacts=True``)."""
        options = self.spec.solver
        if options.get("use_mujoco_contacts", False) or options.get("use_mujoco_cpu", False):
            return None
        capacity = self.solver.mjw_data.naconmax
        return newton.CollisionPipeline(self.model, rigid_contact_max=capacity, soft_contact_max=0)

    def _make_views(self, counts: tuple[int, int, int]) -> StateViews:
        e, (nq, nd, nb) = self.spec.num_worlds, counts
        s = self.states[0]
        return StateViews(
            joint_q=wp.to_torch(s.joint_q).view(e, nq),
            joint_qd=wp.to_torch(s.joint_qd).view(e, nd),
            body_q=wp.to_torch(s.body_q).view(e, nb, 7),
            body_qd=wp.to_torch(s.body_qd).view(e, nb, 6),
            actuator_force=wp.to_torch(self._obs_last.qfrc_actuator).view(e, nd),
            target_q=wp.to_torch(self.control.joint_target_q).view(e, nq),
            target_qd=wp.to_torch(self.control.joint_target_qd).view(e, nd),
        )

    def _make_sensor(self, idx: RobotIndices, bodies_per_world: int) -> SensorContact:
        """Total contact force on each undesired body, rows env-major: ``[E * B_u]``."""
        worlds = np.arange(self.spec.num_worlds)[:, None] * bodies_per_world
        bodies = (worlds + idx.undesired_bodies[None, :]).reshape(-1)
        return SensorContact(self.model, sensing_bodies=bodies.tolist(), request_contact_attributes=False)

    # --- stepping -------------------------------------------------------------------------
    def _simulate(self) -> None:
        """One control step: ``decimation`` substeps; ``states[0]`` holds the result."""
        n = self.spec.decimation
        for i in range(n):
            last = i == n - 1
            obs = self._obs_last if last else self._obs_substep
            src, dst = self.states[i % 2], self.states[(i + 1) % 2]
            if self.collision is not None:
                self.collision.collide(src, self.contacts)
            self.solver.step(
                src, dst, self.control, self.contacts if last or self.collision else None, self.spec.dt, observables=obs
            )
            if obs.overflow is not None:
                self.overflow.collect(obs.overflow)
        if n % 2 == 1:
            self.states[0].assign(self.states[1])
        for sensor in self._sensors:
            sensor.update(None, self.contacts, observables=self._obs_last)

    def _capture(self) -> wp.Graph:
        with wp.ScopedCapture(device=self.wp_device) as capture:
            self._simulate()
        return capture.graph

    def step(self) -> None:
        if self.graph is not None:
            wp.capture_launch(self.graph)
        else:
            self._simulate()
        self._refresh(self._quarantine_nonfinite())
        self._steps_taken += 1
        self._steps_since_check += 1
        if self._steps_taken == 1 or self._steps_since_check >= _OVERFLOW_CHECK_INTERVAL:
            self.check_overflow()

    def _refresh(self, nonfinite_worlds: torch.Tensor) -> None:
        for group in self.groups:
            group.refresh(nonfinite_worlds)

    def _quarantine_nonfinite(self) -> torch.Tensor:
        """Find worlds whose state is not finite and put them back to the initial state.

        Batched and without a host sync: the masked reset runs every step, on no worlds mostly.
        The groups report these worlds through ``nonfinite`` (reading zeros) until reset.
        """
        v = self._views
        finite = (
            torch.isfinite(v.joint_q).all(1)
            & torch.isfinite(v.joint_qd).all(1)
            & torch.isfinite(v.body_q).flatten(1).all(1)
            & torch.isfinite(v.body_qd).flatten(1).all(1)
        )
        bad = ~finite
        self._world_mask[:-1] = bad
        self.solver.reset(self.states[0], world_mask=wp.from_torch(self._world_mask))
        self._articulation_mask.copy_(bad.repeat_interleave(len(self.groups)))
        newton.eval_fk(
            self.model,
            self.states[0].joint_q,
            self.states[0].joint_qd,
            self.states[0],
            mask=wp.from_torch(self._articulation_mask),
        )
        keep = ~bad[:, None]
        v.target_q.copy_(torch.where(keep, v.target_q, self._initial_target_q))
        v.target_qd.copy_(torch.where(keep, v.target_qd, self._initial_target_qd))
        v.actuator_force.masked_fill_(bad[:, None], 0.0)
        return bad

    def reset(
        self,
        mask: torch.Tensor,
        root_pos: torch.Tensor | None = None,
        root_quat: torch.Tensor | None = None,
        joint_pos: torch.Tensor | None = None,
        joint_vel: torch.Tensor | None = None,
        root_vel: torch.Tensor | None = None,
    ) -> None:
        """Every group writes its masked robots' state; then one clear of MuJoCo-Warp's per-world
        buffers (warm start, applied forces) for the worlds holding a reset robot, and one forward
        kinematics pass over the reset robots' articulations (index ``world · G + group``)."""
        state = self.resolve_reset(mask, root_pos, root_quat, joint_pos, joint_vel, root_vel)
        mask = mask.to(self.torch_device)
        for group in self.groups:
            group.write_reset(mask, state)
        self._world_mask[:-1] = mask.any(0)
        self.solver.reset(self.states[0], world_mask=wp.from_torch(self._world_mask), flags=0)
        self._articulation_mask.copy_(mask.T.reshape(-1))
        s = self.states[0]
        newton.eval_fk(self.model, s.joint_q, s.joint_qd, s, mask=wp.from_torch(self._articulation_mask))
        self._refresh(self._no_worlds)

    def check_overflow(self) -> np.ndarray:
        """Worlds whose MuJoCo-Warp buffers overflowed since the last check, as ``[E]`` bitmasks.

        Warns on the first overflow: MuJoCo-Warp then drops contacts or constraint rows silently.
        """
        self._steps_since_check = 0
        bits = self.overflow.bits.numpy().copy()
        self.overflow.clear()
        self.overflow_seen |= bits
        if bits.any() and not self._overflow_reported:
            self._overflow_reported = True
            flags = newton.solvers.SolverMuJoCo.OverflowBits
            warnings.warn(
                f"MuJoCo-Warp buffers overflowed in {int((bits != 0).sum())} of {bits.size} worlds "
                f"(bits {sorted({str(flags(int(b))) for b in bits[bits != 0]})}) with nconmax="
                f"{self.solver.mjw_data.naconmax // self.spec.num_worlds}, njmax={self.solver.mjw_data.njmax}; "
                "raise them through SceneSpec.solver={'nconmax': ..., 'njmax': ...}",
                RuntimeWarning,
                stacklevel=2,
            )
        return bits

    def close(self) -> None:
        self.graph = None
        self.groups = []
        self.solver = None
