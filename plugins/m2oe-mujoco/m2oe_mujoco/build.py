"""One morphology's compiled MuJoCo model: robot, terrain, solver options and the sensors a group reads.

Envs are stepped with :mod:`mujoco.rollout`, which returns states and sensor data only, so every
quantity of the :class:`~m2oe.backends.base.RobotGroup` contract that is not in the state is a
sensor: joint torques (``jointactuatorfrc``: the actuator force at the joint after the joint's
force limit, MuJoCo's ``qfrc_actuator``), module base and limb-end positions in the root frame
(``framepos`` of body frames relative to the root's), every body's world pose (``framepos`` and
``framequat``, for ``body_pose_w``), and the net contact force on each body that
should not touch the ground (a ``contact`` sensor reducing to the net force, which equals the sum of
``mj_contactForce`` over that body's contacts; the tests check it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from m2oe.backends.base import SceneSpec
from m2oe.morph import Morphology
from m2oe_mujoco.model import add_robot
from m2oe_mujoco.terrain import add_terrain

DEFAULT_OPTIONS: dict[str, Any] = {"integrator": "implicitfast", "ls_tolerance": 0.01}
"""Where these differ from MuJoCo's defaults they follow what Newton's MuJoCo solver sets, so both
backends integrate the same way; ``SceneSpec.solver`` overrides them."""

_ENUMS = {
    "integrator": (mujoco.mjtIntegrator, "mjINT_"),
    "cone": (mujoco.mjtCone, "mjCONE_"),
    "solver": (mujoco.mjtSolver, "mjSOL_"),
    "jacobian": (mujoco.mjtJacobian, "mjJAC_"),
}
_OPTION_NAMES = sorted(n for n in dir(mujoco.MjOption) if not n.startswith("_") and n not in ("timestep",))

# contact sensor intprm: data fields (bit 1 = force), reduction (3 = net force), number of slots
_CONTACT_NET_FORCE = [1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE), 3, 1]


def _set_option(option: mujoco.MjOption, name: str, value: Any) -> None:
    if name not in _OPTION_NAMES:
        raise ValueError(f"solver option {name!r} is not a MuJoCo option; expected one of {_OPTION_NAMES}")
    if name in _ENUMS and isinstance(value, str):
        enum, prefix = _ENUMS[name]
        if not hasattr(enum, prefix + value.upper()):
            choices = [n[len(prefix) :].lower() for n in dir(enum) if n.startswith(prefix)]
            raise ValueError(f"solver option {name}={value!r} is unknown; expected one of {choices}")
        value = getattr(enum, prefix + value.upper())
    setattr(option, name, value)


@dataclass(frozen=True)
class SensorLayout:
    """Where each reading lies in ``sensordata``."""

    torque: np.ndarray  # one per actuated joint, in the morphology's joint order
    base_pos: np.ndarray  # [M, 3]
    ee_pos: np.ndarray  # [M, 3]
    contact_force: np.ndarray  # [B_u, 3]
    body_pos: np.ndarray  # [B, 3] world position of every body of morphology.body_paths
    body_quat: np.ndarray  # [B, 4] its world orientation, w x y z


def _add_sensors(mj: mujoco.MjSpec, morphology: Morphology) -> None:
    xbody = mujoco.mjtObj.mjOBJ_XBODY  # the body's own frame, not its inertial frame
    for path in morphology.joint_paths:
        mj.add_sensor(
            name=f"torque:{path}",
            type=mujoco.mjtSensor.mjSENS_JOINTACTFRC,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname=path,
        )
    for kind, bodies in (
        ("base", [m.base_body for m in morphology.modules]),
        ("ee", [m.ee_body for m in morphology.modules]),
    ):
        for body in bodies:
            mj.add_sensor(
                name=f"{kind}:{body}",
                type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                objtype=xbody,
                objname=body,
                reftype=xbody,
                refname=morphology.root_body,
            )
    for body in morphology.body_paths:
        mj.add_sensor(name=f"pos:{body}", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=xbody, objname=body)
        mj.add_sensor(name=f"quat:{body}", type=mujoco.mjtSensor.mjSENS_FRAMEQUAT, objtype=xbody, objname=body)
    for body in morphology.undesired_contact_bodies:
        mj.add_sensor(
            name=f"contact:{body}",
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            objname=body,
            intprm=_CONTACT_NET_FORCE,
        )


def _sensor_slices(model: mujoco.MjModel, morphology: Morphology) -> SensorLayout:
    def adr(name: str, dim: int) -> np.ndarray:
        sensor = model.sensor(name)
        if sensor.dim[0] != dim:
            raise ValueError(f"sensor {name!r} has {sensor.dim[0]} values; expected {dim}")
        return sensor.adr[0] + np.arange(dim)

    return SensorLayout(
        torque=np.concatenate([adr(f"torque:{p}", 1) for p in morphology.joint_paths]),
        base_pos=np.stack([adr(f"base:{m.base_body}", 3) for m in morphology.modules]),
        ee_pos=np.stack([adr(f"ee:{m.ee_body}", 3) for m in morphology.modules]),
        contact_force=np.array(
            [adr(f"contact:{b}", 3) for b in morphology.undesired_contact_bodies], dtype=np.int64
        ).reshape(-1, 3),
        body_pos=np.stack([adr(f"pos:{b}", 3) for b in morphology.body_paths]),
        body_quat=np.stack([adr(f"quat:{b}", 4) for b in morphology.body_paths]),
    )


def build_model(morphology: Morphology, spec: SceneSpec) -> tuple[mujoco.MjModel, SensorLayout]:
    """Compile ``morphology`` on ``spec``'s terrain with ``spec``'s time step and solver options."""
    mj = mujoco.MjSpec()
    mj.modelname = morphology.name
    mj.compiler.degree = False  # joint ranges are given in radians
    mj.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    mj.option.timestep = spec.dt
    mj.option.gravity = [0.0, 0.0, -spec.gravity]
    # An env that blows up must stay visible as non-finite, not be silently put back at qpos0.
    mj.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    for name, value in {**DEFAULT_OPTIONS, **spec.solver}.items():
        _set_option(mj.option, name, value)
    add_terrain(mj, spec.terrain, spec.num_worlds)
    add_robot(mj, morphology)
    _add_sensors(mj, morphology)
    model = mj.compile()
    return model, _sensor_slices(model, morphology)
