"""The USD recorder on synthetic poses: every body of every morphology gets its time samples."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdGeom

from m2oe.core.eval.recording import UsdRecording


def poses(morph, frame: int) -> np.ndarray:
    """Body b of frame f at (f, b, 0.1·b), turned by f·0.1 rad about z (quaternion xyzw)."""
    n = len(morph.body_paths)
    angle = 0.1 * frame
    out = np.zeros((n, 7))
    out[:, 0], out[:, 1], out[:, 2] = frame, np.arange(n), 0.1 * np.arange(n)
    out[:, 5], out[:, 6] = np.sin(angle / 2), np.cos(angle / 2)
    return out


@pytest.fixture(scope="module")
def recorded(presets, tmp_path_factory):
    recording = UsdRecording(presets, frames_per_second=50.0, spacing=4.0)
    for frame in range(3):
        recording.add_frame({m.name: poses(m, frame) for m in presets})
    path = recording.save(tmp_path_factory.mktemp("rec") / "rollout.usda")
    return recording, Usd.Stage.Open(str(path))


def test_every_body_of_every_morphology_has_its_time_samples(presets, recorded):
    recording, stage = recorded
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode(), stage.GetTimeCodesPerSecond()) == (0.0, 2.0, 50.0)
    for morph in presets:
        prims = recording.body_prims(morph.name)
        assert len(prims) == len(morph.body_paths) > 0
        for b, path in enumerate(prims):
            prim = stage.GetPrimAtPath(path)
            translate, orient = prim.GetAttribute("xformOp:translate"), prim.GetAttribute("xformOp:orient")
            assert translate.GetTimeSamples() == orient.GetTimeSamples() == [0.0, 1.0, 2.0]
            assert tuple(translate.Get(2.0)) == pytest.approx((2.0, b, 0.1 * b))
            q = orient.Get(2.0)
            assert (q.GetReal(), *q.GetImaginary()) == pytest.approx((np.cos(0.1), 0.0, 0.0, np.sin(0.1)), abs=1e-6)


def test_morphologies_sit_side_by_side_with_their_geometry(presets, recorded):
    recording, stage = recorded
    for i, morph in enumerate(presets):
        root_body = recording.body_prims(morph.name)[0]
        world = UsdGeom.Xformable(stage.GetPrimAtPath(root_body)).ComputeLocalToWorldTransform(1.0)
        assert tuple(world.ExtractTranslation()) == pytest.approx((1.0, 4.0 * i, 0.0))
        meshes = [p for p in Usd.PrimRange(stage.GetPrimAtPath(root_body)) if p.IsA(UsdGeom.Gprim)]
        assert meshes, f"{root_body} lost its shapes"
    assert stage.GetDefaultPrim().GetPath() == "/World"


def test_bad_frames_and_paths_are_refused(presets, tmp_path):
    recording = UsdRecording(presets[:1], frames_per_second=50.0)
    with pytest.raises(ValueError, match="no frame"):
        recording.save(tmp_path / "empty.usd")
    with pytest.raises(ValueError, match=r"expected \(10, 7\)"):
        recording.add_frame({presets[0].name: np.zeros((3, 7))})
    with pytest.raises(ValueError, match="a frame needs poses of"):
        recording.add_frame({"other": np.zeros((10, 7))})
    with pytest.raises(ValueError, match="must end in .usd or .usda"):
        recording.save(tmp_path / "rollout.abc")
