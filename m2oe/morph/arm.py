"""The Moonbot HERO ``arm`` module: every number of the robot lives in :class:`ArmSpec`.

A module is a 7-DoF limb standing on a two-wheel module.  At zero joint angles the limb points
straight up from the top of the wheel-module body; the module frame has its origin on the wheel
axle, x forward, y along the axle (left wheel at +y), z up.  Pitch joints turn about y, roll/yaw
joints about the limb's long axis z.  Each link's frame sits on its proximal joint, so forward
kinematics is a chain of translations along z and joint rotations.

``write_arm_asset`` turns the spec into ``assets/usd/arm.usda`` with UsdPhysics schemas.  The asset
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
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

ARM_JOINTS = tuple(f"arm_joint{i}" for i in range(1, 8))
WHEEL_JOINTS = ("wheel_left_joint", "wheel_right_joint")
JOINT_NAMES = ARM_JOINTS + WHEEL_JOINTS
"""The nine actuated joints of a module, in action and observation order."""

ARM_EFFORT_LIMIT_REAL = 36.0
BASE_TO_TIP, TIP_TO_BASE = "baseToTip", "tipToBase"
PORT_LIMB_END, PORT_OUT = "limb_end", "out_port"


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
class ArmSpec:
    links: tuple[LinkSpec, ...] = (
        LinkSpec("link1", "Z", 0.12, 4.8, 0.06, math.pi),
        LinkSpec("link2", "Y", 0.07, 1.9, 0.05, 2.0),
        LinkSpec("link3", "Z", 0.43, 4.0, 0.05, math.pi),
        LinkSpec("link4", "Y", 0.07, 1.9, 0.05, 2.6),
        LinkSpec("link5", "Z", 0.43, 4.0, 0.045, math.pi),
        LinkSpec("link6", "Y", 0.10, 2.5, 0.045, 2.0),
        LinkSpec("link7", "Z", 0.17, 2.9, 0.04, math.pi),
    )
    body_size: tuple[float, float, float] = (0.30, 0.40, 0.20)  # wheel-module body box, m
    body_mass: float = 10.6
    wheel_radius: float = 0.25
    wheel_width: float = 0.10
    wheel_mass: float = 5.7
    wheel_offset: float = 0.286  # |y| of each wheel centre
    arm_stiffness: float = 800.0  # N·m/rad, position drive (original's "arm"/"leg" actuator)
    arm_damping: float = 80.0  # N·m·s/rad
    arm_effort_limit: float = 150.0  # N·m (the real HERO's config: 36, enough under lunar gravity)
    arm_velocity_limit: float = 1.0  # rad/s
    wheel_damping: float = 100.0  # N·m·s/rad, velocity drive (original's "wheel" actuator, kp 0)
    wheel_effort_limit: float = 200.0  # N·m
    wheel_velocity_limit: float = 5.0  # rad/s
    friction: float = 1.0

    @property
    def mount_height(self) -> float:
        """Height of the first arm joint above the axle: the top face of the body."""
        return self.body_size[2] / 2

    def joint_offsets(self) -> np.ndarray:
        """z of each arm joint (7) and of the limb end (8th) above the axle at zero angles."""
        return self.mount_height + np.concatenate([[0.0], np.cumsum([link.length for link in self.links])])


ARM = ArmSpec()


def box_inertia(mass: float, size: tuple[float, float, float]) -> Gf.Vec3f:
    x, y, z = size
    return Gf.Vec3f(mass / 12 * (y * y + z * z), mass / 12 * (x * x + z * z), mass / 12 * (x * x + y * y))


def _rod_inertia(mass: float, radius: float, length: float, axis: str) -> Gf.Vec3f:
    """Solid cylinder about its centre, long axis ``axis``."""
    along = 0.5 * mass * radius * radius
    across = mass * (3 * radius * radius + length * length) / 12
    return Gf.Vec3f(*(along if a == axis else across for a in "XYZ"))


def define_body(
    stage: Usd.Stage,
    path: str,
    pos: tuple[float, float, float],
    mass: float,
    inertia: Gf.Vec3f,
    com: tuple[float, float, float],
) -> Usd.Prim:
    xform = UsdGeom.Xform.Define(stage, path)
    xform.AddTranslateOp().Set(Gf.Vec3d(*pos))
    xform.AddOrientOp().Set(Gf.Quatf(1.0))
    prim = xform.GetPrim()
    UsdPhysics.RigidBodyAPI.Apply(prim)
    mass_api = UsdPhysics.MassAPI.Apply(prim)
    mass_api.CreateMassAttr(float(mass))
    mass_api.CreateDiagonalInertiaAttr(inertia)
    mass_api.CreateCenterOfMassAttr(Gf.Vec3f(*com))
    mass_api.CreatePrincipalAxesAttr(Gf.Quatf(1.0))
    return prim


def collide(gprim: UsdGeom.Gprim, friction_material: Sdf.Path) -> None:
    prim = gprim.GetPrim()
    UsdPhysics.CollisionAPI.Apply(prim)
    from pxr import UsdShade

    UsdShade.MaterialBindingAPI.Apply(prim).Bind(
        UsdShade.Material(prim.GetStage().GetPrimAtPath(friction_material)),
        UsdShade.Tokens.weakerThanDescendants,
        "physics",
    )


def port_rotation(outward: tuple[float, float, float]) -> Gf.Quatf:
    """Orientation of a horizontal docking frame: +z along ``outward``, +x down.

    With this convention a limb end whose own +z points along the limb docks with zero roll: the
    dock joint holds the limb end's frame turned half a revolution about x onto the port's.
    """
    z = Gf.Vec3d(*outward).GetNormalized()
    x = Gf.Vec3d(0, 0, -1)
    y = Gf.Cross(z, x)
    matrix = Gf.Matrix3d(x[0], x[1], x[2], y[0], y[1], y[2], z[0], z[1], z[2])  # rows: USD row vectors
    return Gf.Quatf(matrix.ExtractRotation().GetQuat())


def define_port(stage: Usd.Stage, path: str, pos: tuple[float, float, float], rot: Gf.Quatf) -> None:
    """A docking frame: its +z points out of the body it belongs to."""
    port = UsdGeom.Xform.Define(stage, path)
    port.AddTranslateOp().Set(Gf.Vec3d(*pos))
    port.AddOrientOp().Set(rot)


def _revolute(
    stage: Usd.Stage, path: str, body0: str, body1: str, pos0, pos1, rot: Gf.Quatf, axis: str, limit: float | None
) -> UsdPhysics.RevoluteJoint:
    joint = UsdPhysics.RevoluteJoint.Define(stage, path)
    joint.CreateBody0Rel().SetTargets([body0])
    joint.CreateBody1Rel().SetTargets([body1])
    joint.CreateLocalPos0Attr(Gf.Vec3f(*pos0))
    joint.CreateLocalPos1Attr(Gf.Vec3f(*pos1))
    joint.CreateLocalRot0Attr(rot)
    joint.CreateLocalRot1Attr(rot)
    joint.CreateAxisAttr(axis)
    if limit is not None:
        joint.CreateLowerLimitAttr(-math.degrees(limit))
        joint.CreateUpperLimitAttr(math.degrees(limit))
    return joint


def velocity_limit(joint: UsdPhysics.RevoluteJoint, limit: float) -> None:
    """Author the joint's velocity limit (rad/s; USD wants deg/s) for simulators that enforce it."""
    joint.GetPrim().CreateAttribute("newton:velocityLimit", Sdf.ValueTypeNames.Float).Set(math.degrees(limit))


def _drive(joint: UsdPhysics.RevoluteJoint, stiffness: float, damping: float, max_force: float) -> None:
    """An angular drive; USD gains are per degree, ours per radian."""
    drive = UsdPhysics.DriveAPI.Apply(joint.GetPrim(), "angular")
    drive.CreateTypeAttr("force")
    drive.CreateStiffnessAttr(stiffness * math.pi / 180)
    drive.CreateDampingAttr(damping * math.pi / 180)
    drive.CreateMaxForceAttr(max_force)
    drive.CreateTargetPositionAttr(0.0)
    drive.CreateTargetVelocityAttr(0.0)


def build_arm_stage(spec: ArmSpec = ARM) -> Usd.Stage:
    """The module as an in-memory stage rooted at ``/Arm``."""
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/Arm").GetPrim()
    stage.SetDefaultPrim(root)

    from pxr import UsdShade

    material = UsdShade.Material.Define(stage, "/Arm/rubber")
    mat_api = UsdPhysics.MaterialAPI.Apply(material.GetPrim())
    mat_api.CreateStaticFrictionAttr(spec.friction)
    mat_api.CreateDynamicFrictionAttr(spec.friction)
    mat_api.CreateRestitutionAttr(0.0)

    # wheel module: body and two wheels
    define_body(
        stage, "/Arm/wheel_body", (0, 0, 0), spec.body_mass, box_inertia(spec.body_mass, spec.body_size), (0, 0, 0)
    )
    box = UsdGeom.Cube.Define(stage, "/Arm/wheel_body/collision")
    box.CreateSizeAttr(1.0)
    box.AddScaleOp().Set(Gf.Vec3f(*spec.body_size))
    collide(box, material.GetPath())
    define_port(stage, f"/Arm/wheel_body/{PORT_OUT}", (-spec.body_size[0] / 2, 0, 0), port_rotation((-1.0, 0.0, 0.0)))

    wheel_inertia = _rod_inertia(spec.wheel_mass, spec.wheel_radius, spec.wheel_width, "Y")
    joints = "/Arm/joints"
    UsdGeom.Scope.Define(stage, joints)
    for side, sign in (("left", 1), ("right", -1)):
        path = f"/Arm/wheel_{side}"
        y = sign * spec.wheel_offset
        define_body(stage, path, (0, y, 0), spec.wheel_mass, wheel_inertia, (0, 0, 0))
        cyl = UsdGeom.Cylinder.Define(stage, f"{path}/collision")
        cyl.CreateRadiusAttr(spec.wheel_radius)
        cyl.CreateHeightAttr(spec.wheel_width)
        cyl.CreateAxisAttr("Y")
        collide(cyl, material.GetPath())
        joint = _revolute(
            stage,
            f"{joints}/wheel_{side}_joint",
            "/Arm/wheel_body",
            path,
            (0, y, 0),
            (0, 0, 0),
            Gf.Quatf(1.0),
            "Y",
            None,
        )
        _drive(joint, 0.0, spec.wheel_damping, spec.wheel_effort_limit)
        velocity_limit(joint, spec.wheel_velocity_limit)

    # limb links, each frame on its proximal joint
    z = spec.joint_offsets()
    for i, link in enumerate(spec.links):
        path = f"/Arm/{link.name}"
        com = (0, 0, link.length / 2)
        define_body(stage, path, (0, 0, z[i]), link.mass, _rod_inertia(link.mass, link.radius, link.length, "Z"), com)
        if link.length > 2 * link.radius:
            shape = UsdGeom.Capsule.Define(stage, f"{path}/collision")
            shape.CreateRadiusAttr(link.radius)
            shape.CreateHeightAttr(link.length - 2 * link.radius)
            shape.CreateAxisAttr("Z")
        else:
            shape = UsdGeom.Sphere.Define(stage, f"{path}/collision")
            shape.CreateRadiusAttr(link.length / 2)
        shape.AddTranslateOp().Set(Gf.Vec3d(*com))
        collide(shape, material.GetPath())
    define_port(stage, f"/Arm/{spec.links[-1].name}/{PORT_LIMB_END}", (0, 0, spec.links[-1].length), Gf.Quatf(1.0))

    # arm joints, once per direction
    vset = root.GetVariantSets().AddVariantSet("jointDirection")
    flip = Gf.Quatf(0.0, 1.0, 0.0, 0.0)  # half a turn about x: joint axis y or z reversed
    parents = ["/Arm/wheel_body"] + [f"/Arm/{link.name}" for link in spec.links[:-1]]
    parent_z = [0.0] + list(z[:-2])
    for direction in (BASE_TO_TIP, TIP_TO_BASE):
        vset.AddVariant(direction)
        vset.SetVariantSelection(direction)
        with vset.GetVariantEditContext():
            for i, link in enumerate(spec.links):
                inner, outer = parents[i], f"/Arm/{link.name}"
                inner_pos, outer_pos = (0, 0, z[i] - parent_z[i]), (0, 0, 0)
                if direction == BASE_TO_TIP:
                    args = (inner, outer, inner_pos, outer_pos, Gf.Quatf(1.0))
                else:
                    args = (outer, inner, outer_pos, inner_pos, flip)
                joint = _revolute(stage, f"{joints}/{ARM_JOINTS[i]}", *args[:4], args[4], link.joint_axis, link.limit)
                _drive(joint, spec.arm_stiffness, spec.arm_damping, spec.arm_effort_limit)
                velocity_limit(joint, spec.arm_velocity_limit)
    vset.SetVariantSelection(BASE_TO_TIP)
    return stage


# The asset ships inside the package (m2oe/morph/arm.usda, found wherever m2oe is installed).
# In a source checkout that file is a link to assets/usd/arm.usda, the design card's place, so the
# path resolves there and the generator writes the file the link points to.
ASSET_PATH = Path(str(resources.files("m2oe.morph") / "arm.usda")).resolve()


def arm_asset_text(spec: ArmSpec = ARM) -> str:
    """The asset file's exact text (what ``assets/usd/arm.usda`` must hold)."""
    stage = build_arm_stage(spec)  # keep the stage alive while its layer is read
    return stage.GetRootLayer().ExportToString()


def write_arm_asset(path: Path = ASSET_PATH, spec: ArmSpec = ARM) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(arm_asset_text(spec))
    tmp.replace(path)
    return path


if __name__ == "__main__":
    print(write_arm_asset())
