"""Videos of rollouts: rendered shaded frames (MuJoCo, headless EGL), the stick-figure fallback,
frame counts that are the file's, atomic writes.  No simulation: the poses are the presets'
standing poses read from their stages, moved by hand."""

from __future__ import annotations

import os
import subprocess
import sys

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

import m2oe.viz.render
from m2oe.morph import MINIMAL, TRICYCLE
from m2oe.morph.kinematics import matrix_to_quat
from m2oe.morph.shapes import world_matrix
from m2oe.viz.gl import choose_gl
from m2oe.viz.video import StickFigures, VideoRecording, check_video_path, write_video

pytestmark = [pytest.mark.slow, pytest.mark.subprocess]

needs_opengl = pytest.mark.skipif(choose_gl() is not None, reason=f"no OpenGL: {choose_gl()}")


def standing_poses(morphology) -> np.ndarray:
    """Every body's authored pose ``[B, 7]`` (position, quaternion xyzw), as ``body_pose_w`` gives it."""
    poses = []
    for body in morphology.body_paths:
        t = np.array(world_matrix(morphology.stage.GetPrimAtPath(body))).T
        w, x, y, z = matrix_to_quat(t[:3, :3])
        poses.append([*t[:3, 3], x, y, z, w])
    return np.array(poses)


def driving_clip(morphologies, steps: int) -> list[dict[str, np.ndarray]]:
    """The robots rolled along x by 0.1 m a step, each frame its poses by name."""
    clip = []
    for k in range(steps):
        frame = {m.name: standing_poses(m) for m in morphologies}
        for pose in frame.values():
            pose[:, 0] += 0.1 * k
        clip.append(frame)
    return clip


def robot_pixels(image: np.ndarray) -> np.ndarray:
    """Where the first module's orange shows: red well above blue (the ground is grey, the sky blue)."""
    rgb = image.astype(int)
    return (rgb[..., 0] - rgb[..., 2] > 60) & (rgb[..., 0] > rgb[..., 1])


@needs_opengl
@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_a_rendered_video_holds_the_frames_it_reports_with_every_robot_in_its_panel(tmp_path, suffix):
    morphologies = [MINIMAL, TRICYCLE]
    video = VideoRecording(morphologies, control_rate=50.0, stride=2)
    try:
        assert video.fallback is None and video.fps == 25.0
        for frame in driving_clip(morphologies, 5):
            video.add_frame(frame)
        assert video.frames == 3  # steps 0, 2 and 4
        path = video.save(tmp_path / f"rollout{suffix}")
    finally:
        video.close()
    if suffix == ".gif":
        gif = Image.open(path)
        assert gif.n_frames == 3
        gif.seek(2)
        last = np.asarray(gif.convert("RGB"))
    else:
        assert imageio_ffmpeg.count_frames_and_secs(str(path))[0] == 3
        reader = imageio_ffmpeg.read_frames(str(path))
        meta = next(reader)
        last = np.frombuffer(list(reader)[-1], np.uint8).reshape(meta["size"][1], meta["size"][0], 3)
    assert last.shape == (240, 2 * 320, 3)  # one 320 × 240 panel per morphology, side by side
    for panel in (last[:, :320], last[:, 320:]):
        robot = robot_pixels(panel)
        assert robot.sum() > 200  # the shaded robot is there, followed by its camera as it drives
        edge = np.ones_like(robot)
        edge[3:-3, 3:-3] = False
        assert not (robot & edge).any()  # and nothing of it is clipped at the panel's edge


@needs_opengl
def test_rendered_frames_follow_the_poses_they_are_given():
    from m2oe.viz.render import FrameRenderer

    standing = {MINIMAL.name: standing_poses(MINIMAL)}
    raised = {MINIMAL.name: standing[MINIMAL.name].copy()}
    raised[MINIMAL.name][3:, 2] += 0.3  # every limb link lifted by 0.3 m
    renderer = FrameRenderer([MINIMAL])
    try:
        a, b = renderer.frames([standing, raised])
    finally:
        renderer.close()
    rows_a, rows_b = np.nonzero(robot_pixels(a))[0], np.nonzero(robot_pixels(b))[0]
    assert rows_b.min() < rows_a.min() - 5  # the limb's top is drawn higher in the image


def test_without_opengl_it_says_why_in_one_line_and_draws_stick_figures(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(m2oe.viz.render, "choose_gl", lambda: "no headless OpenGL: (test)")
    video = VideoRecording([MINIMAL, TRICYCLE], control_rate=50.0, stride=1)
    assert isinstance(video.painter, StickFigures)
    assert capsys.readouterr().err.strip().splitlines() == [
        "video: drawing stick figures, not rendered frames: no headless OpenGL: (test)"
    ]
    for frame in driving_clip([MINIMAL, TRICYCLE], 2):
        video.add_frame(frame)
    gif = Image.open(video.save(tmp_path / "sticks.gif"))
    assert gif.n_frames == video.frames == 2 and gif.size == (640, 240)


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "clip.mp4"
    path.write_bytes(b"the user's old video")

    def frames():
        yield np.zeros((16, 16, 3), np.uint8)
        raise RuntimeError("renderer died")

    with pytest.raises(RuntimeError, match="renderer died"):
        write_video(path, frames(), 25.0)
    assert path.read_bytes() == b"the user's old video"
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]
    with pytest.raises(ValueError, match=r"'clip.avi' must end in .mp4 or .gif"):
        check_video_path("clip.avi")


HEADLESS = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="headless OpenGL selection is Linux's")
def test_the_first_renderer_chooses_a_headless_opengl_after_a_backend_imported_mujoco():
    """MuJoCo fixes its OpenGL backend on import; the plugin imports it long before a video is made."""
    code = (
        "import os, m2oe_mujoco, mujoco\n"
        "assert 'MUJOCO_GL' not in os.environ\n"
        "from m2oe.morph import MINIMAL\n"
        "from m2oe.viz.render import open_renderer\n"
        "renderer, why = open_renderer([MINIMAL])\n"
        "print(os.environ.get('MUJOCO_GL'), why if renderer is None else 'rendered')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=HEADLESS, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    backend, why = out.stdout.split(maxsplit=1)
    assert (backend in ("egl", "osmesa") and why.strip() == "rendered") or why.startswith("no headless OpenGL"), (
        out.stdout
    )


def test_a_users_mujoco_gl_is_kept_and_a_failing_one_is_named_in_one_line():
    code = (
        "import os\n"
        "from m2oe.morph import MINIMAL\n"
        "from m2oe.viz.render import open_renderer\n"
        "renderer, why = open_renderer([MINIMAL])\n"
        "assert renderer is None and os.environ['MUJOCO_GL'] == 'disable', (renderer, os.environ['MUJOCO_GL'])\n"
        "print(why)\n"
    )
    env = {**HEADLESS, "MUJOCO_GL": "disable"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    (line,) = out.stdout.strip().splitlines()
    assert line.startswith("MuJoCo could not open an OpenGL context (MUJOCO_GL='disable')"), line
