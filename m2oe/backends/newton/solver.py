"""MuJoCo-Warp for every device, with constraint buffers sized from the robots' own shapes.

Why MuJoCo-Warp on the CPU too: the MuJoCo C library (``use_mujoco_cpu=True``) steps only world 0
of a multi-world model (Newton 1.8: "only the template world is simulated when separate_worlds=True"),
so its speed on a multi-env scene is the speed of simulating one env and dropping the rest.  The
alternative, all envs in one MuJoCo world, needs a different layout and collision filtering per env
and took minutes to compile for 64 three-module robots.  MuJoCo-Warp on the CPU device runs the
same code path as on CUDA, so CPU tests check what the GPU trains on.  Measured on this 2-core
machine (three presets per world, 4 substeps per control step, loaded by other jobs): MuJoCo-Warp
11-18 control steps/s at 4 envs (44-74 env-steps/s), 13 at 1 env; MuJoCo C 53 at 1 env.  Its cost
is mostly kernel launches, so it grows slowly with envs and passes MuJoCo C beyond about 4 envs.
``use_mujoco_cpu=True`` is accepted for a single env, where it is correct; it then uses MuJoCo's
own contacts (Newton's pipeline feeds MuJoCo-Warp only), whose layer filtering is inexact (below).

Contacts come from Newton's collision pipeline (``use_mujoco_contacts=False``), not from MuJoCo's
own collision detection: Newton's collision groups are what keep a robot off the other layers, and
MuJoCo 3.17's conversion of them to ``contype``/``conaffinity`` is exact only when the pair graph
fits 32 mask bits; for three robots per world it falls back to a graph colouring that lets shapes of
different groups collide (measured: the minimal robot and the dragon dropped onto it touched).

Buffer sizing: MuJoCo-Warp's automatic ``nconmax``/``njmax`` overflow for multi-module robots and
then drop constraints silently.  :func:`buffer_sizes` bounds them from what can touch.  The run-time
check is :class:`OverflowMonitor`, which ORs MuJoCo-Warp's per-world overflow bits over every
substep inside the (graph-captured) control step.
"""

from __future__ import annotations

from typing import Any

import newton
import numpy as np
import warp as wp

# Most contact points Newton's collision pipeline produced for one robot shape against a box, by
# geometry type (measured, three presets, robots upright and upside down: sphere 1, capsule 3,
# cylinder 5, box 5; box-box can reach 8).  Unknown convex types get the box's bound.
_CONTACTS_PER_SHAPE = {
    newton.GeoType.SPHERE: 1,
    newton.GeoType.CAPSULE: 3,
    newton.GeoType.CYLINDER: 8,
    newton.GeoType.BOX: 8,
}
_DEFAULT_CONTACTS_PER_SHAPE = 8
# Against a heightfield the pipeline emits points per triangle under the shape: at most 15 per
# shape were measured with cells of 0.1875 m; the bound scales with the cell count under a shape.
_HFIELD_CONTACTS_PER_SHAPE = 16
_HFIELD_REFERENCE_CELL = 0.1875
# Rows per contact in the constraint system: a pyramidal cone of condim 3 has 2 * (3 - 1) facets.
_ROWS_PER_CONTACT = 4


def buffer_sizes(model: newton.Model, heightfield_cell: float | None = None) -> tuple[int, int]:
    """``(nconmax, njmax)`` per world for ``model``, bounded from its shapes and DoFs.

    Contacts: every robot shape lying on the terrain (its per-type bound on a box, or the
    heightfield bound when the terrain is a heightfield of ``heightfield_cell`` metres), plus every
    shape touching one other link with its box bound.  Rows: the box bounds of both again, four
    rows each; a heightfield's extra points are near-duplicates of which MuJoCo keeps few active
    (measured: 160 rows for 328 points), so they are not counted twice.
    """
    world = model.shape_world.numpy()
    body = model.shape_body.numpy()
    groups = model.shape_collision_group.numpy()
    types = model.shape_type.numpy()[(world == 0) & (body >= 0) & (groups != 0)]
    on_box = np.array([_CONTACTS_PER_SHAPE.get(newton.GeoType(t), _DEFAULT_CONTACTS_PER_SHAPE) for t in types])
    if heightfield_cell is None:
        ground = int(on_box.sum())
    else:
        scale = max(1.0, (_HFIELD_REFERENCE_CELL / heightfield_cell) ** 2)
        ground = int(np.ceil(_HFIELD_CONTACTS_PER_SHAPE * scale)) * len(types)
    self_contacts = int(on_box.sum())
    nconmax = ground + self_contacts

    # Each DoF adds at most one active limit row and one friction-loss row.
    dofs_per_world = model.joint_dof_count // model.world_count
    njmax = _ROWS_PER_CONTACT * 2 * int(on_box.sum()) + 2 * dofs_per_world
    return nconmax, njmax


def make_solver(
    model: newton.Model, num_worlds: int, options: dict[str, Any], heightfield_cell: float | None = None
) -> newton.solvers.SolverMuJoCo:
    """Build the MuJoCo solver for ``model``; ``options`` are passed to :class:`SolverMuJoCo` unchanged.

    ``njmax``/``nconmax`` default to :func:`buffer_sizes`; pass them in ``options`` to override.
    The constraint Jacobian defaults to sparse: with three robots (about 75 DoFs) in a world the
    dense one made a CPU step 1.5x slower, and the bounds above leave most rows unused.
    """
    options = dict(options)
    if options.get("use_mujoco_cpu") and num_worlds != 1:
        raise ValueError(
            f"solver option use_mujoco_cpu=True simulates only world 0 of a multi-world model; "
            f"got num_worlds={num_worlds}, expected 1 (or leave use_mujoco_cpu unset for MuJoCo-Warp)"
        )
    nconmax, njmax = buffer_sizes(model, heightfield_cell)
    options.setdefault("nconmax", nconmax)
    options.setdefault("njmax", njmax)
    options.setdefault("jacobian", "sparse")
    options.setdefault("use_mujoco_contacts", bool(options.get("use_mujoco_cpu", False)))
    return newton.solvers.SolverMuJoCo(model, **options)


@wp.kernel
def _or_into(src: wp.array[wp.int32], dst: wp.array[wp.int32]):
    w = wp.tid()
    dst[w] = dst[w] | src[w]


class OverflowMonitor:
    """Per-world OR of MuJoCo-Warp's overflow bits since the last :meth:`clear`.

    :meth:`collect` is a kernel launch, so it can sit inside a captured CUDA graph.
    """

    def __init__(self, world_count: int, device: wp.Device):
        self.bits = wp.zeros(world_count, dtype=wp.int32, device=device)

    def collect(self, overflow: wp.array) -> None:
        wp.launch(_or_into, dim=self.bits.shape[0], inputs=[overflow, self.bits], device=self.bits.device)

    def clear(self) -> None:
        self.bits.zero_()
