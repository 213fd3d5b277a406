"""The built-in module types of the Moonbot family, registered through ``m2oe.modules``.

``wheel`` (the two-wheel module, 2 joints) and ``limb`` (the 7-DoF arm, 7 joints) are the parts of
the HERO ``arm`` (9 joints: the limb's, then the wheels'); ``compose(["limb", "wheel"], "cart")``
mounts them into what ``compose(["arm"])`` is (``tests/test_module_types.py`` checks it).
"""

from __future__ import annotations

from m2oe.morph.arm import (
    ARM,
    ARM_JOINTS,
    LIMB,
    PORT_FRONT,
    PORT_LIMB_END,
    PORT_OUT,
    PORT_TOP,
    WHEEL,
    WHEEL_JOINTS,
    LimbSpec,
    WheelSpec,
    asset_path,
)
from m2oe.morph.modules import JointSpec, ModuleType


def limb_joints(spec: LimbSpec) -> tuple[JointSpec, ...]:
    return tuple(
        JointSpec(
            name,
            "limb",
            link.joint_axis,
            link.limit,
            spec.arm_stiffness,
            spec.arm_damping,
            spec.arm_effort_limit,
            spec.arm_velocity_limit,
        )
        for name, link in zip(ARM_JOINTS, spec.links)
    )


def wheel_joints(spec: WheelSpec) -> tuple[JointSpec, ...]:
    return tuple(
        JointSpec(name, "wheel", "Y", None, 0.0, spec.wheel_damping, spec.wheel_effort_limit, spec.wheel_velocity_limit)
        for name in WHEEL_JOINTS
    )


_LINKS = tuple(link.name for link in LIMB.links)
_WHEELS = ("wheel_left", "wheel_right")

ARM_TYPE = ModuleType(
    name="arm",
    joints=limb_joints(ARM) + wheel_joints(ARM),
    base_body="wheel_body",
    ee_body=_LINKS[-1],
    wheel_bodies=_WHEELS,
    link_bodies=_LINKS,
    ports=(PORT_OUT, PORT_LIMB_END),
    asset_path=asset_path("arm"),
    wheel=ARM.wheel,
    limb=ARM.limb,
    description="Moonbot HERO: 7-DoF limb on a two-wheel module",
)
WHEEL_TYPE = ModuleType(
    name="wheel",
    joints=wheel_joints(WHEEL),
    base_body="wheel_body",
    ee_body="wheel_body",
    wheel_bodies=_WHEELS,
    link_bodies=(),
    ports=(PORT_OUT, PORT_FRONT, PORT_TOP),
    asset_path=asset_path("wheel"),
    wheel=WHEEL,
    description="Moonbot wheel module: a body on two driven wheels",
)
LIMB_TYPE = ModuleType(
    name="limb",
    joints=limb_joints(LIMB),
    base_body=_LINKS[0],
    ee_body=_LINKS[-1],
    wheel_bodies=(),
    link_bodies=_LINKS,
    ports=(PORT_LIMB_END,),
    asset_path=asset_path("limb"),
    limb=LIMB,
    description="Moonbot limb: 7-DoF arm, mounted by its first joint",
)
