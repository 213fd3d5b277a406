"""Rendered clips of a training run (``m2oe train --video-every N``), as Isaac Lab and mjlab record them.

:class:`TrainingClips` is a runner callback (:mod:`m2oe.core.learn.callbacks`): after each env
step it keeps env 0's body poses while a clip is on.  It only reads poses, so a run trains (and
resumes) the same with or without videos: the clip shows the policy as it trains, sampled
actions and all.  A clip starts after every ``interval``-th iteration (and before a new run's
first), takes the next ``steps`` control steps, and is written at the end of the iteration that
completes it, as ``videos/iteration_NNNNNN.gif`` (that iteration) in the run directory, the
format TensorBoard shows and W&B takes, and logged to both.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from m2oe.core.learn.callbacks import RunnerCallback
from m2oe.viz.video import VideoRecording, first_env_poses


class TrainingClips(RunnerCallback):
    """A clip of env 0 of every morphology, ``steps`` control steps long, every ``interval`` iterations."""

    def __init__(self, interval: int, steps: int) -> None:
        if interval < 1 or steps < 1:
            raise ValueError(f"clip interval and steps must be integers >= 1, got {interval!r} and {steps!r}")
        self.interval, self.steps = interval, steps
        self.video: VideoRecording | None = None
        self.recording = False

    def on_learn_start(self, runner: Any) -> None:
        self.directory = Path(runner.run_dir) / "videos"
        self.video = VideoRecording([g.morphology for g in runner.env.groups], 1.0 / runner.env.dt)
        if runner.iteration % self.interval == 0:
            self.start()

    def on_step(self, runner: Any) -> None:
        if self.recording and self.video.steps < self.steps:
            self.video.add_frame(first_env_poses(runner.env))

    def on_iteration_end(self, runner: Any, metrics: dict[str, float]) -> None:
        """Write and log the clip that this iteration completed, if it did; start the next one
        every ``interval`` iterations."""
        clip = self.finished_clip(runner.iteration)
        if clip is not None:
            runner.writer.file_writer.add_summary(gif_summary("video", clip), runner.iteration)
            if runner.wandb is not None:
                runner.wandb.log_video("video", clip, runner.iteration)
        if runner.iteration % self.interval == 0:
            self.start()

    def on_learn_end(self, runner: Any) -> None:
        self.video.close()  # the renderer lets go of its OpenGL contexts
        self.video, self.recording = None, False

    def start(self) -> None:
        """Record the next ``steps`` steps, unless a clip is being recorded already."""
        if not self.recording:
            self.video.clear()
            self.recording = True

    def finished_clip(self, iteration: int) -> Path | None:
        """Once the clip being recorded is complete: write it, named by ``iteration``, and return
        its path (None before)."""
        if not self.recording or self.video.steps < self.steps:
            return None
        self.recording = False
        return self.video.save(self.directory / f"iteration_{iteration:06d}.gif")


def gif_summary(tag: str, path: Path) -> Any:
    """A TensorBoard summary showing the GIF at ``path`` as an animated image, as
    ``SummaryWriter.add_video`` logs videos (which needs moviepy 1 to encode its own GIF)."""
    from PIL import Image
    from tensorboard.compat.proto.summary_pb2 import Summary

    with Image.open(path) as gif:
        width, height = gif.size
    image = Summary.Image(height=height, width=width, colorspace=3, encoded_image_string=path.read_bytes())
    return Summary(value=[Summary.Value(tag=tag, image=image)])
