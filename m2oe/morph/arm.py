"""The Moonbot modules: every number of the robot lives in :class:`WheelSpec` and :class:`LimbSpec`.

The HERO ``arm`` module (:class:`ArmSpec`, both at once) is a 7-DoF limb standing on a two-wheel
module; the ``wheel`` module and the ``limb`` are the same two parts as assets of their own, which
``compose`` mounts together (the limb's first joint binds to the wheel module's ``top_port``).  At zero joint angles the limb points
straight up from the top of the wheel-module body; the module frame has its origin on the wheel
axle, x forward, y along the axle (left wheel at +y), z up.  Pitch joints turn about y, roll/yaw
joints about the limb's long axis z.  Each link's frame sits on its proximal joint, so forward
kinematics is a chain of translations along z and joint rotations.

``write_assets`` turns the specs into ``assets/usd/{arm,wheel,limb}.usda`` with UsdPhysics schemas.  The asset
carries a variant set ``jointDirection``: ``baseToTip`` (body0 is the link nearer the wheels) and
``tipToBase`` (body0 is the link nearer the limb end), because Newton's importer accepts no
reversed joints and a module docked by its limb end (chain followers, star spokes) is entered
from its tip.  The ``tipToBase`` joint frames are turned half a revolution about x, which flips
the joint axis, so a joint angle means the same motion in both variants.

Figures are the real robot's (Moonbot HERO): limb ≈ 22 kg with links of 1.9–4.8 kg, two long
links of 0.43 m and short offsets of 0.07–0.17 m, a 10.6 kg wheel-module body with two 5.7 kg
wheels of radius 0.25 m at ±0.286 m.

Drives follow the paper's own code (``RyukiKinuya/moonbot`` at 664810d4,
``source/moonbot_envs/.../assets/moonbot.py``, implicit PD actuators): arm joints stiffness
800 N·m/rad, damping 80 N·m·s/rad, effort 150 N·m, velocity 1 rad/s; wheels a pure velocity drive
(damping 100 N·m·s/rad) of 200 N·m at most 5 rad/s.  The robot is simulated under lunar gravity
(:attr:`m2oe.backends.SceneSpec.gravity`), where holding the default poses takes at most ~18 N·m
(``tests/test_morph_physics.py`` measures it): even the real HERO's 36 N·m
(``ARM_EFFORT_LIMIT_REAL``) would hold them.  Velocity limits are authored
(``newton:velocityLimit``); MuJoCo does not enforce them, so the task limits the drive targets'
rate instead (:mod:`m2oe.core.task.actions`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom

from m2oe.morph.usd_build import (
    box_inertia,
    collide,
    define_body,
    define_material,
    define_port,
    drive,
    new_stage,
    port_rotation,
    revolute,
    rod_inertia,
    velocity_limit,
)

ARM_JOINTS = tuple(f"arm_joint{i}" for i in range(1, 8))
WHEEL_JOINTS = ("wheel_left_joint", "wheel_right_joint")
JOINT_NAMES = ARM_JOINTS + WHEEL_JOINTS
"""The nine actuated joints of an ``arm`` module, in action and observation order."""

ARM_EFFORT_LIMIT_REAL = 36.0
BASE_TO_TIP, TIP_TO_BASE = "baseToTip", "tipToBase"
PORT_LIMB_END, PORT_OUT, PORT_FRONT, PORT_TOP = "limb_end", "out_port", "front_port", "top_port"


@dataclass(frozen=True)
class LinkSpec:
    """One limb link: its name, the joint at its proximal end, and its body."""

    name: str
    joint_axis: str  # "Y" (pitch) or "Z" (roll/yaw about the limb)
    length: float  # distance from this link's joint to the next joint (or the limb end), m
    mass: float  # kg
    radius: float  # collision capsule radius, m
    limit: float  # symmetric joint limit, rad


@dataclass(frozen=True)
class LimbSpec:
    """The 7-DoF limb: its links and its position drives."""

    links: tuple[LinkSpec, ...] = (
        LinkSpec("link1", "Z", 0.12, 4.8, 0.06, math.pi),
        LinkSpec("link2", "Y", 0.07, 1.9, 0.05, 2.0),
        LinkSpec("link3", "Z", 0.43, 4.0, 0.05, math.pi),
        LinkSpec("link4", "Y", 0.07, 1.9, 0.05, 2.6),
        LinkSpec("link5", "Z", 0.43, 4.0, 0.045, math.pi),
        LinkSpec("link6", "Y", 0.10, 2.5, 0.045, 2.0),
        LinkSpec("link7", "Z", 0.17, 2.9, 0.04, math.pi),
    )
    arm_stiffness: float = 800.0  # N·m/rad, position drive (original's "arm"/"leg" actuator)
    arm_damping: float = 80.0  # N·m·s/rad
    arm_effort_limit: float = 150.0  # N·m (the real HERO's config: 36, enough under lunar gravity)
    arm_velocity_limit: float = 1.0  # rad/s
    friction: float = 1.0

    def joint_offsets(self, base: float = 0.0) -> np.ndarray:
        """z of each arm joint (7) and of the limb end (8th) at zero angles, the first at ``base``."""
        return base + np.concatenate([[0.0], np.cumsum([link.length for link in self.links])])


@dataclass(frozen=True)
class WheelSpec:
    """The two-wheel module: its body, its wheels and their velocity drives."""

    body_size: tuple[float, float, float] = (0.30, 0.40, 0.20)  # wheel-module body box, m
    body_mass: float = 10.6
    wheel_radius: float = 0.25
    wheel_width: float = 0.10
    wheel_mass: float = 5.7
    wheel_offset: float = 0.286  # |y| of each wheel centre
    wheel_damping: float = 100.0  # N·m·s/rad, velocity drive (original's "wheel" actuator, kp 0)
    wheel_effort_limit: float = 200.0  # N·m
    wheel_velocity_limit: float = 5.0  # rad/s
    friction: float = 1.0

    @property
    def mount_height(self) -> float:
        """Height of the top face, where a limb mounts, above the axle."""
        return self.body_size[2] / 2


@dataclass(frozen=True)
class ArmSpec(WheelSpec, LimbSpec):
    """The HERO ``arm``: a limb mounted on a wheel module, every number of both."""

    def joint_offsets(self, base: float | None = None) -> np.ndarray:
        """z of each arm joint (7) and of the limb end (8th) above the axle at zero angles."""
        return LimbSpec.joint_offsets(self, self.mount_height if base is None else base)

    @property
    def wheel(self) -> WheelSpec:
        return WheelSpec(**{f.name: getattr(self, f.name) for f in fields(WheelSpec)})

    @property
    def limb(self) -> LimbSpec:
        return LimbSpec(**{f.name: getattr(self, f.name) for f in fields(LimbSpec)})


ARM = ArmSpec()
WHEEL, LIMB = ARM.wheel, ARM.limb


def add_wheel_part(stage: Usd.Stage, root: str, spec: WheelSpec, material: Sdf.Path, own_asset: bool) -> str:
    """The wheel-module body and its two wheels under ``root``; returns the body's path.  As an
    asset of its own (``own_asset``) the body also gets a front port and a top port for a limb."""
    body = f"{root}/wheel_body"
    define_body(stage, body, (0, 0, 0), spec.body_mass, box_inertia(spec.body_mass, spec.body_size), (0, 0, 0))
    box = UsdGeom.Cube.Define(stage, f"{body}/collision")
    box.CreateSizeAttr(1.0)
    box.AddScaleOp().Set(Gf.Vec3f(*spec.body_size))
    collide(box, material)
    define_port(stage, f"{body}/{PORT_OUT}", (-spec.body_size[0] / 2, 0, 0), port_rotation((-1.0, 0.0, 0.0)))
    if own_asset:
        define_port(stage, f"{body}/{PORT_FRONT}", (spec.body_size[0] / 2, 0, 0), port_rotation((1.0, 0.0, 0.0)))
        define_port(stage, f"{body}/{PORT_TOP}", (0, 0, spec.mount_height), Gf.Quatf(1.0))

    wheel_inertia = rod_inertia(spec.wheel_mass, spec.wheel_radius, spec.wheel_width, "Y")
    joints = f"{root}/joints"
    UsdGeom.Scope.Define(stage, joints)
    for side, sign in (("left", 1), ("right", -1)):
        path = f"{root}/wheel_{side}"
        y = sign * spec.wheel_offset
        define_body(stage, path, (0, y, 0), spec.wheel_mass, wheel_inertia, (0, 0, 0))
        cyl = UsdGeom.Cylinder.Define(stage, f"{path}/collision")
        cyl.CreateRadiusAttr(spec.wheel_radius)
        cyl.CreateHeightAttr(spec.wheel_width)
        cyl.CreateAxisAttr("Y")
        collide(cyl, material)
        joint = revolute(
            stage, f"{joints}/wheel_{side}_joint", body, path, (0, y, 0), (0, 0, 0), Gf.Quatf(1.0), "Y", None
        )
        drive(joint, 0.0, spec.wheel_damping, spec.wheel_effort_limit)
        velocity_limit(joint, spec.wheel_velocity_limit)
    return body


def add_limb_part(
    stage: Usd.Stage, root: str, spec: LimbSpec, material: Sdf.Path, carrier: str | None, base: float
) -> None:
    """The limb's links under ``root``, its first joint at height ``base`` of ``carrier`` (``None``:
    left for ``compose`` to bind), and its joints once per ``jointDirection`` variant."""
    z = spec.joint_offsets(base)
    for i, link in enumerate(spec.links):
        path = f"{root}/{link.name}"
        com = (0, 0, link.length / 2)
        define_body(stage, path, (0, 0, z[i]), link.mass, rod_inertia(link.mass, link.radius, link.length, "Z"), com)
        if link.length > 2 * link.radius:
            shape = UsdGeom.Capsule.Define(stage, f"{path}/collision")
            shape.CreateRadiusAttr(link.radius)
            shape.CreateHeightAttr(link.length - 2 * link.radius)
            shape.CreateAxisAttr("Z")
        else:
            shape = UsdGeom.Sphere.Define(stage, f"{path}/collision")
            shape.CreateRadiusAttr(link.length / 2)
        shape.AddTranslateOp().Set(Gf.Vec3d(*com))
        collide(shape, material)
    define_port(stage, f"{root}/{spec.links[-1].name}/{PORT_LIMB_END}", (0, 0, spec.links[-1].length), Gf.Quatf(1.0))

    joints = f"{root}/joints"
    UsdGeom.Scope.Define(stage, joints)
    vset = stage.GetPrimAtPath(root).GetVariantSets().AddVariantSet("jointDirection")
    flip = Gf.Quatf(0.0, 1.0, 0.0, 0.0)  # half a turn about x: joint axis y or z reversed
    parents = [carrier] + [f"{root}/{link.name}" for link in spec.links[:-1]]
    parent_z = [0.0 if carrier is not None else base] + list(z[:-2])
    for direction in (BASE_TO_TIP, TIP_TO_BASE):
        vset.AddVariant(direction)
        vset.SetVariantSelection(direction)
        with vset.GetVariantEditContext():
            for i, link in enumerate(spec.links):
                inner, outer = parents[i], f"{root}/{link.name}"
                inner_pos, outer_pos = (0, 0, z[i] - parent_z[i]), (0, 0, 0)
                if direction == BASE_TO_TIP:
                    args = (inner, outer, inner_pos, outer_pos, Gf.Quatf(1.0))
                else:
                    args = (outer, inner, outer_pos, inner_pos, flip)
                joint = revolute(stage, f"{joints}/{ARM_JOINTS[i]}", *args[:4], args[4], link.joint_axis, link.limit)
                drive(joint, spec.arm_stiffness, spec.arm_damping, spec.arm_effort_limit)
                velocity_limit(joint, spec.arm_velocity_limit)
    vset.SetVariantSelection(BASE_TO_TIP)


def build_arm_stage(spec: ArmSpec = ARM) -> Usd.Stage:
    """The HERO module as an in-memory stage rooted at ``/Arm``."""
    stage, _ = new_stage("/Arm")
    material = define_material(stage, "/Arm/rubber", spec.friction)
    body = add_wheel_part(stage, "/Arm", spec, material, own_asset=False)
    add_limb_part(stage, "/Arm", spec, material, body, spec.mount_height)
    return stage


def build_wheel_stage(spec: WheelSpec = WHEEL) -> Usd.Stage:
    """The wheel module alone, rooted at ``/Wheel``."""
    stage, _ = new_stage("/Wheel")
    add_wheel_part(stage, "/Wheel", spec, define_material(stage, "/Wheel/rubber", spec.friction), own_asset=True)
    return stage


def build_limb_stage(spec: LimbSpec = LIMB) -> Usd.Stage:
    """The limb alone, rooted at ``/Limb``; its first joint's carrier side is unbound."""
    stage, _ = new_stage("/Limb")
    add_limb_part(stage, "/Limb", spec, define_material(stage, "/Limb/rubber", spec.friction), None, 0.0)
    return stage


# The assets ship inside the package (m2oe/morph/<name>.usda, found wherever m2oe is installed).
# In a source checkout those files are links to assets/usd/<name>.usda, the design card's place, so
# the paths resolve there and the generator writes the files the links point to.
BUILDERS = {"arm": build_arm_stage, "wheel": build_wheel_stage, "limb": build_limb_stage}


def asset_path(name: str) -> Path:
    return Path(str(resources.files("m2oe.morph") / f"{name}.usda")).resolve()


ASSET_PATH = asset_path("arm")


def asset_text(name: str) -> str:
    """The asset file's exact text (what ``assets/usd/<name>.usda`` must hold)."""
    stage = BUILDERS[name]()  # keep the stage alive while its layer is read
    return stage.GetRootLayer().ExportToString()


def write_assets() -> list[Path]:
    written = []
    for name in BUILDERS:
        path = asset_path(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(asset_text(name))
        tmp.replace(path)
        written.append(path)
    return written


if __name__ == "__main__":
    print(*write_assets(), sep="\n")
