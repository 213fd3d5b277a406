"""Rollouts as an animated GIF that needs no GPU and no display: one panel per morphology, each
robot drawn as a stick figure of its bodies (the limb's links in a chain from the wheel-module
body to the limb end, the wheels on their axle, the docks between modules) by matplotlib's 3D
axes and written with its Pillow writer.  It follows each robot's root, so a robot that drives
away stays in view; the ground grid moves under it.

Same interface as :class:`m2oe.core.eval.recording.UsdRecording`: ``add_frame`` with every
morphology's body poses ``[B, 7]`` (in ``morphology.body_paths`` order), then ``save``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import torch
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.figure import Figure

from m2oe.morph import Morphology

VIDEO_SUFFIXES = (".gif",)


def check_video_path(path: Path | str) -> Path:
    """``path`` if it names a GIF, else a ``ValueError`` (GIF needs nothing beyond matplotlib)."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"video path {str(path)!r} must end in .gif")
    return path


def skeleton(morphology: Morphology) -> list[tuple[int, int]]:
    """Pairs of body indices (into ``body_paths``) to draw as segments: each module's wheel body to
    its first link and on along the limb, the wheel body to both wheels, and the docks (a chain
    follower's limb end to the wheel body ahead; a spoke's limb end to the hub)."""
    index = {path: i for i, path in enumerate(morphology.body_paths)}
    pairs = []
    for m in morphology.modules:
        chain = (m.base_body, *m.link_bodies)
        pairs += [(index[a], index[b]) for a, b in zip(chain[:-1], chain[1:])]
        pairs += [(index[m.base_body], index[w]) for w in m.wheel_bodies]
    if morphology.topology == "chain":
        pairs += [(index[a.base_body], index[f.ee_body]) for a, f in zip(morphology.modules, morphology.modules[1:])]
    if morphology.hub_body is not None:
        pairs += [(index[morphology.hub_body], index[m.ee_body]) for m in morphology.modules]
    return pairs


class GifRecording:
    """Body positions of ``morphologies`` frame by frame, every ``stride``-th frame kept; ``save``
    draws and writes the GIF at ``frames_per_second / stride`` frames per second."""

    def __init__(
        self, morphologies: Sequence[Morphology], frames_per_second: float, stride: int = 5, size: float = 3.2
    ) -> None:
        if not frames_per_second > 0 or stride < 1:
            raise ValueError(f"frames_per_second must be > 0 and stride >= 1, got {frames_per_second!r}, {stride!r}")
        self.morphologies = list(morphologies)
        self.fps, self.stride, self.size = frames_per_second / stride, stride, size
        self.frames = 0
        self._positions: dict[str, list[np.ndarray]] = {m.name: [] for m in self.morphologies}
        self._skeletons = {m.name: skeleton(m) for m in self.morphologies}

    def add_frame(self, poses: Mapping[str, torch.Tensor]) -> None:
        if self.frames % self.stride == 0:
            for m in self.morphologies:
                self._positions[m.name].append(poses[m.name][:, :3].detach().cpu().numpy().copy())
        self.frames += 1

    def save(self, path: Path | str) -> Path:
        path = check_video_path(path)
        if self.frames == 0:
            raise ValueError("the recording holds no frame; run a rollout first")
        figure = Figure(figsize=(self.size * len(self.morphologies), self.size), dpi=80)
        axes = [
            figure.add_subplot(1, len(self.morphologies), k + 1, projection="3d") for k in range(len(self.morphologies))
        ]
        count = len(next(iter(self._positions.values())))

        def draw(frame: int) -> list:
            for ax, m in zip(axes, self.morphologies):
                ax.cla()
                p = self._positions[m.name][frame]
                centre = p.mean(axis=0)
                for a, b in self._skeletons[m.name]:
                    ax.plot(*zip(p[a], p[b]), color="tab:blue", linewidth=2)
                ax.scatter(*p.T, s=8, color="tab:orange")
                ax.set_xlim(centre[0] - 0.8, centre[0] + 0.8)
                ax.set_ylim(centre[1] - 0.8, centre[1] + 0.8)
                ax.set_zlim(0, 1.2)
                ax.set_title(f"{m.name}  t = {frame / self.fps:.1f} s", fontsize=8)
                ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
                ax.view_init(elev=20, azim=-60)
            return []

        FuncAnimation(figure, draw, frames=count).save(str(path), writer=PillowWriter(fps=self.fps))
        return path
