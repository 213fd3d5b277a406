"""Rendered clips of a training run (``m2oe train --video-every N``), as Isaac Lab and mjlab record them.

The runner wraps its env in a :class:`ClipRecorder` on the main rank.  The recorder is the env
itself for everything but :meth:`ClipRecorder.step`, which after stepping also keeps env 0's
body poses while a clip is on.  It only reads poses, so a run trains (and resumes) the same with
or without videos: the clip shows the policy as it trains, sampled actions and all.  A clip
starts after every ``video_interval``-th iteration (and before a new run's first), takes the next
``video_steps`` control steps, and is written at the end of the iteration that completes it, as
``videos/iteration_NNNNNN.gif`` (that iteration), the format TensorBoard shows and W&B takes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from m2oe.core.eval.video import VideoRecording, first_env_poses


class ClipRecorder:
    """``env``, recording env 0 of every morphology for ``video_steps`` steps from each :meth:`start`."""

    def __init__(self, env: Any, video_steps: int, directory: Path | str) -> None:
        self.env = env
        self.video_steps, self.directory = video_steps, Path(directory)
        self.video = VideoRecording([g.morphology for g in env.groups], 1.0 / env.dt)
        self.recording = False

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)  # everything but step() is the env's

    def step(self, actions: torch.Tensor) -> Any:
        result = self.env.step(actions)
        if self.recording and self.video.steps < self.video_steps:
            self.video.add_frame(first_env_poses(self.env))
        return result

    def start(self) -> None:
        """Record the next ``video_steps`` steps, unless a clip is being recorded already."""
        if not self.recording:
            self.video.clear()
            self.recording = True

    def finished_clip(self, iteration: int) -> Path | None:
        """Once the clip being recorded is complete: write it, named by ``iteration``, and return
        its path (None before)."""
        if not self.recording or self.video.steps < self.video_steps:
            return None
        self.recording = False
        return self.video.save(self.directory / f"iteration_{iteration:06d}.gif")

    def close(self) -> None:
        self.video.close()


def gif_summary(tag: str, path: Path) -> Any:
    """A TensorBoard summary showing the GIF at ``path`` as an animated image, as
    ``SummaryWriter.add_video`` logs videos (which needs moviepy 1 to encode its own GIF)."""
    from PIL import Image
    from tensorboard.compat.proto.summary_pb2 import Summary

    with Image.open(path) as gif:
        width, height = gif.size
    image = Summary.Image(height=height, width=width, colorspace=3, encoded_image_string=path.read_bytes())
    return Summary(value=[Summary.Value(tag=tag, image=image)])
