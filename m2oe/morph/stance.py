"""Standing poses: the default joint angles of a module in its role (tripod, head, bridge, spoke).

Limb poses are solved in the limb's plane (its pitch joints ``arm_joint2/4/6``) by two-link
inverse kinematics from the shoulder to the wrist, the hand held along a given direction.
"""

from __future__ import annotations

import math

import numpy as np

from m2oe.morph.arm import LimbSpec, WheelSpec
from m2oe.morph.modules import ModuleType

STAR_PORT_HEIGHT = 0.30  # hub ports above the spoke modules' axles, m
REACH = 0.85  # shoulder (arm_joint2) to wrist (arm_joint6) distance of a docked limb, m
TRIPOD_FOOT_X = -0.70  # where Minimal's limb end touches the ground, behind the axle, m
HEAD_PITCH = (0.5, 1.0, 0.8)  # arm_joint2/4/6 of a free, raised limb, rad


def limb_pitch(
    limb: LimbSpec, mount_height: float, foot: tuple[float, float], tip_angle: float
) -> tuple[float, float, float]:
    """arm_joint2/4/6 angles that put the limb end at ``foot`` (x, z in the module's limb plane,
    relative to the axle) pointing along ``tip_angle`` (from +z towards +x), elbow arched up."""
    links = limb.links
    shoulder_z = mount_height + links[0].length
    upper, fore = links[1].length + links[2].length, links[3].length + links[4].length
    hand = links[5].length + links[6].length
    wx, wz = foot[0] - hand * math.sin(tip_angle), foot[1] - hand * math.cos(tip_angle) - shoulder_z
    dist = math.hypot(wx, wz)
    if not abs(upper - fore) < dist < upper + fore:
        raise ValueError(f"limb cannot reach {foot}: wrist {dist:.3f} m from the shoulder")
    best = None
    for sign in (1, -1):
        elbow = sign * math.acos((dist * dist - upper * upper - fore * fore) / (2 * upper * fore))
        shoulder = math.atan2(wx, wz) - math.atan2(fore * math.sin(elbow), upper + fore * math.cos(elbow))
        elbow_height = upper * math.cos(shoulder)
        if best is None or elbow_height > best[0]:
            best = (elbow_height, shoulder, elbow, tip_angle - shoulder - elbow)
    return best[1:]


def module_angles(mtype: ModuleType, yaw: float = 0.0, pitch: tuple[float, float, float] | None = None) -> np.ndarray:
    """The module's joint angles in its joint order: its first limb joint turned by ``yaw``, its
    pitch joints at ``pitch``, everything else (wheels, roll joints) at zero."""
    q = np.zeros(len(mtype.joints))
    limb = [i for i, kind in enumerate(mtype.joint_kinds) if kind == "limb"]
    if pitch is not None:
        q[limb[0]], q[limb[1]], q[limb[3]], q[limb[5]] = yaw, *pitch
    return q


def wrap(angle: float) -> float:
    """``angle`` in [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def tripod_pitch(limb: LimbSpec, carrier: WheelSpec) -> tuple[float, float, float]:
    """A limb on a lone wheel module, its end on the ground behind the axle: the third foot."""
    return limb_pitch(limb, carrier.mount_height, (TRIPOD_FOOT_X, -carrier.wheel_radius), -math.pi)


def bridge_pitch(ahead: ModuleType, t: ModuleType) -> tuple[float, float, float]:
    """A follower's limb, from its wheels up to the out-port of the module ``ahead``."""
    shoulder_z = t.wheel.mount_height + t.limb.links[0].length
    hand = t.limb.links[5].length + t.limb.links[6].length
    rise = ahead.wheel_radius - t.wheel_radius - shoulder_z
    gap = math.sqrt(REACH * REACH - rise * rise) + hand  # shoulder to the port, along x
    return limb_pitch(t.limb, t.wheel.mount_height, (gap, ahead.wheel_radius - t.wheel_radius), math.pi / 2)


def spoke_pitch(t: ModuleType, port_z: float) -> tuple[float, float, float]:
    """A spoke's limb, from its wheels up to a hub port ``port_z`` above its axle."""
    shoulder_z = t.wheel.mount_height + t.limb.links[0].length
    hand = t.limb.links[5].length + t.limb.links[6].length
    gap = math.sqrt(REACH * REACH - (port_z - shoulder_z) ** 2) + hand
    return limb_pitch(t.limb, t.wheel.mount_height, (gap, port_z), math.pi / 2)
