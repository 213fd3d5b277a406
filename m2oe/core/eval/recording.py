"""Rollouts as time-sampled USD, for usdview or any USD viewer.

The recording is one self-contained stage: under ``/World`` it holds a copy of every morphology's
own (flattened) stage, so bodies keep their paths, shapes and materials, and each morphology's
root prim is moved sideways by ``spacing`` so the robots do not overlap (in the simulation each
lives on its own terrain layer, at the same xy).  Every body prim gets one ``xformOp:translate``
and one ``xformOp:orient`` time sample per recorded frame.  The bodies of a composed morphology
are siblings under untransformed module prims, so a body's local transform is its pose relative
to the morphology's root prim, which is what :attr:`RobotGroup.body_pose_w` reports (relative to
the env origin, in ``morphology.body_paths`` order).  Time codes are control steps, played at
the control rate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import torch
from pxr import Gf, Sdf, Usd, UsdGeom

from m2oe.core.io import atomic_write_text
from m2oe.morph import Morphology

RECORDING_ROOT = "/World"


def check_recording_path(path: Path | str) -> Path:
    """``path`` if it names a USD text layer (``.usd`` or ``.usda``), else a ``ValueError``."""
    path = Path(path)
    if path.suffix not in (".usd", ".usda"):
        raise ValueError(f"recording path {str(path)!r} must end in .usd or .usda")
    return path


class UsdRecording:
    """Body poses of ``morphologies`` frame by frame; :meth:`save` writes the stage."""

    def __init__(self, morphologies: Sequence[Morphology], frames_per_second: float, spacing: float = 3.0) -> None:
        if not frames_per_second > 0:
            raise ValueError(f"frames_per_second must be > 0, got {frames_per_second!r}")
        self.stage = Usd.Stage.CreateInMemory()
        UsdGeom.SetStageUpAxis(self.stage, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(self.stage, 1.0)
        self.stage.SetTimeCodesPerSecond(frames_per_second)
        self.stage.SetFramesPerSecond(frames_per_second)
        world = UsdGeom.Xform.Define(self.stage, RECORDING_ROOT).GetPrim()
        self.stage.SetDefaultPrim(world)
        self.frames = 0
        self._bodies: dict[str, list[tuple[Usd.Attribute, Usd.Attribute]]] = {}
        layer = self.stage.GetRootLayer()
        for i, morph in enumerate(morphologies):
            root = RECORDING_ROOT + morph.root_prim
            if not Sdf.CopySpec(morph.stage.Flatten(), morph.root_prim, layer, root):
                raise ValueError(f"could not copy morphology {morph.name!r} ({morph.root_prim}) into the recording")
            UsdGeom.Xformable(self.stage.GetPrimAtPath(root)).AddTranslateOp().Set(Gf.Vec3d(0.0, i * spacing, 0.0))
            bodies = [root + body[len(morph.root_prim) :] for body in morph.body_paths]
            self._bodies[morph.name] = [self._pose_attributes(body) for body in bodies]

    def _pose_attributes(self, path: str) -> tuple[Usd.Attribute, Usd.Attribute]:
        ops = {op.GetOpName(): op for op in UsdGeom.Xformable(self.stage.GetPrimAtPath(path)).GetOrderedXformOps()}
        if "xformOp:translate" not in ops or "xformOp:orient" not in ops:
            raise ValueError(f"body {path} has xform ops {sorted(ops)}; expected xformOp:translate and xformOp:orient")
        return ops["xformOp:translate"].GetAttr(), ops["xformOp:orient"].GetAttr()

    @property
    def morph_names(self) -> list[str]:
        return list(self._bodies)

    def body_prims(self, morph_name: str) -> list[str]:
        """The recording's prim path of every body of ``morph_name``, in ``body_paths`` order."""
        return [str(t.GetPrim().GetPath()) for t, _ in self._bodies[morph_name]]

    def add_frame(self, poses: Mapping[str, torch.Tensor | np.ndarray]) -> None:
        """One time sample per body: ``poses[name]`` ``[B, 7]`` (position, quaternion xyzw) of every
        morphology, bodies in ``morphology.body_paths`` order."""
        if set(poses) != set(self._bodies):
            raise ValueError(f"a frame needs poses of {sorted(self._bodies)}, got {sorted(poses)}")
        time = Usd.TimeCode(self.frames)
        with Sdf.ChangeBlock():
            for name, attributes in self._bodies.items():
                pose = np.asarray(
                    poses[name].detach().cpu() if isinstance(poses[name], torch.Tensor) else poses[name],
                    dtype=np.float64,
                )
                if pose.shape != (len(attributes), 7):
                    raise ValueError(f"poses of {name!r} have shape {pose.shape}; expected ({len(attributes)}, 7)")
                for (translate, orient), (x, y, z, qx, qy, qz, qw) in zip(attributes, pose):
                    translate.Set(Gf.Vec3d(x, y, z), time)
                    orient.Set(Gf.Quatf(qw, qx, qy, qz), time)
        self.frames += 1

    def save(self, path: Path | str) -> Path:
        """Write the recording as a USD text layer (``.usda``, or ``.usd`` which USD reads in either
        encoding), atomically."""
        path = check_recording_path(path)
        if self.frames == 0:
            raise ValueError("the recording has no frame; add at least one before saving")
        self.stage.SetStartTimeCode(0)
        self.stage.SetEndTimeCode(self.frames - 1)
        atomic_write_text(path, self.stage.GetRootLayer().ExportToString())
        return path
