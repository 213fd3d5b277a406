"""Shaded 3D frames of simulated robots, rendered by MuJoCo's OpenGL renderer without a GPU or display.

Works for every backend, because it needs only what the backend contract gives: the pose of
every body (:attr:`m2oe.backends.base.RobotGroup.body_pose_w`).  Each morphology becomes one
small MuJoCo model (``mujoco.MjSpec``), not simulated, only drawn: one mocap body per rigid body
carrying that body's collision shapes (:mod:`m2oe.morph.shapes`, the shapes both backends
simulate), a checkered ground plane (drawn flat, also under the wave terrain) and a light.  A
frame sets the mocap poses and renders one panel per morphology from a camera that follows its
root; the panels are tiled side by side.  The camera stands far enough back that the robot's
widest pose in the whole clip fits, so nothing is clipped.

The first renderer chooses MuJoCo's OpenGL backend on a headless machine (:mod:`m2oe.viz.gl`:
EGL, else OSMesa).  :func:`open_renderer` says in one line why it cannot render, where it cannot.
"""

from __future__ import annotations

import os
from typing import Iterator, Mapping, Sequence

import mujoco
import numpy as np

from m2oe.morph import Morphology
from m2oe.morph.shapes import collision_shapes
from m2oe.viz.gl import choose_gl

PANEL_WIDTH, PANEL_HEIGHT = 320, 240
MODULE_COLOURS = ((0.90, 0.45, 0.15), (0.20, 0.50, 0.85), (0.30, 0.70, 0.35), (0.80, 0.30, 0.60))
WHEEL_COLOUR, HUB_COLOUR = (0.15, 0.15, 0.17), (0.55, 0.55, 0.58)
_GEOM_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
}


class RenderUnavailable(RuntimeError):
    """No OpenGL context could be opened; the message says why in one line."""


def _colours(morphology: Morphology) -> dict[str, tuple[float, float, float]]:
    """A colour per body: each module its own, wheels dark, the hub grey."""
    colours = {morphology.hub_body: HUB_COLOUR} if morphology.hub_body else {}
    for k, module in enumerate(morphology.modules):
        colours.update({b: MODULE_COLOURS[k % len(MODULE_COLOURS)] for b in (module.base_body, *module.link_bodies)})
        colours.update({w: WHEEL_COLOUR for w in module.wheel_bodies})
    return colours


def _shape_reach(size: tuple[float, ...]) -> float:
    """The farthest a shape's surface reaches from its centre."""
    return float(np.linalg.norm(size)) if len(size) == 3 else sum(size)


def scene_model(morphology: Morphology, width: int = PANEL_WIDTH, height: int = PANEL_HEIGHT) -> mujoco.MjModel:
    """The drawing model of ``morphology``: a mocap body per rigid body, in ``body_paths`` order,
    with its collision shapes, over a ground plane."""
    spec = mujoco.MjSpec()
    spec.modelname = morphology.name
    spec.visual.global_.offwidth, spec.visual.global_.offheight = width, height
    spec.visual.headlight.ambient, spec.visual.headlight.diffuse = [0.35] * 3, [0.45] * 3
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.68, 0.85],
        rgb2=[0.95, 0.95, 0.97],
        width=64,
        height=384,
    )
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.82, 0.82, 0.80],
        rgb2=[0.62, 0.63, 0.62],
        width=256,
        height=256,
    )
    ground = spec.add_material(name="grid", texrepeat=[1.0, 1.0], texuniform=True)
    ground.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05], material="grid")
    spec.worldbody.add_light(
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[0.0, 0.0, 4.0], dir=[0.3, 0.4, -1.0], castshadow=False
    )
    colours = _colours(morphology)
    bodies = {path: spec.worldbody.add_body(name=path, mocap=True) for path in morphology.body_paths}
    for shape in collision_shapes(morphology.stage, morphology.root_prim):
        pos, rot = shape.pose[:3, 3], shape.pose[:3, :3]
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rot.flatten())
        bodies[shape.body].add_geom(
            type=_GEOM_TYPES[shape.kind],
            size=list(shape.size) + [0.0] * (3 - len(shape.size)),
            pos=pos.tolist(),
            quat=quat.tolist(),
            rgba=[*colours.get(shape.body, HUB_COLOUR), 1.0],
            contype=0,
            conaffinity=0,
        )
    return spec.compile()


class FrameRenderer:
    """Rendered frames of ``morphologies``: one ``PANEL_WIDTH`` × ``PANEL_HEIGHT`` panel each, side by side."""

    def __init__(self, morphologies: Sequence[Morphology]) -> None:
        why = choose_gl()
        if why is not None:
            raise RenderUnavailable(why)
        self.morphologies = list(morphologies)
        self._models = [scene_model(m) for m in self.morphologies]
        self._data = [mujoco.MjData(model) for model in self._models]
        try:
            self._renderers = [mujoco.Renderer(model, PANEL_HEIGHT, PANEL_WIDTH) for model in self._models]
        except Exception as error:  # no display, no EGL device, a broken driver: all end up here
            first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            raise RenderUnavailable(
                f"MuJoCo could not open an OpenGL context (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {first_line}"
            ) from None
        self._reach = [
            max(_shape_reach(s.size) for s in collision_shapes(m.stage, m.root_prim)) for m in self.morphologies
        ]

    def close(self) -> None:
        for renderer in self._renderers:
            renderer.close()

    def frames(self, clip: Sequence[Mapping[str, np.ndarray]]) -> Iterator[np.ndarray]:
        """The frames ``[H, W, 3]`` (uint8) of ``clip``: per frame, every morphology's body poses
        ``[B, 7]`` (position, quaternion xyzw) by name.  Rendered one at a time, as they are read."""
        cameras = [self._camera(k, [frame[m.name] for frame in clip]) for k, m in enumerate(self.morphologies)]
        for frame in clip:
            panels = []
            for k, m in enumerate(self.morphologies):
                model, data, camera = self._models[k], self._data[k], cameras[k]
                pose = np.asarray(frame[m.name], dtype=np.float64)
                data.mocap_pos[:] = pose[:, :3]
                data.mocap_quat[:] = pose[:, [6, 3, 4, 5]]  # xyzw -> MuJoCo's wxyz
                mujoco.mj_kinematics(model, data)
                camera.lookat[:] = pose[0, :3]  # the first body is the root (the hub, or module 0's base)
                self._renderers[k].update_scene(data, camera)
                panels.append(self._renderers[k].render())
            yield np.concatenate(panels, axis=1)

    def _camera(self, k: int, poses: Sequence[np.ndarray]) -> mujoco.MjvCamera:
        """A free camera looking at the root from far enough that the widest pose of ``poses`` fits."""
        radius = max(float(np.linalg.norm(p[:, :3] - p[:1, :3], axis=1).max()) for p in poses) + self._reach[k]
        fovy = np.radians(self._models[k].vis.global_.fovy)
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.distance = 1.15 * radius / np.sin(fovy / 2)  # the bounding sphere fits the narrower (vertical) view
        camera.azimuth, camera.elevation = 135.0, -20.0
        return camera


def open_renderer(morphologies: Sequence[Morphology]) -> tuple[FrameRenderer | None, str | None]:
    """A renderer of ``morphologies``, or ``(None, why)`` where OpenGL is not available."""
    try:
        return FrameRenderer(morphologies), None
    except RenderUnavailable as why:
        return None, str(why)
