"""Morphology as a value (content equality, a one-line repr) and Morphology.save as a user meets it:
files that open elsewhere, normal file modes, and one clear error for every bad target."""

import os
import shutil
import stat
import subprocess
import sys

import pytest
from pxr import Sdf, Usd, UsdPhysics

from m2oe.morph import DRAGON, MINIMAL, TRICYCLE, compose


def test_a_composed_morphology_equals_its_preset():
    assert compose(["arm"] * 3) == TRICYCLE
    assert compose(["arm"]) == MINIMAL and hash(compose(["arm"])) == hash(MINIMAL)
    assert compose(["arm"] * 3, topology="chain") != TRICYCLE
    assert compose(["arm"] * 3, name="other") != TRICYCLE
    assert TRICYCLE != DRAGON and TRICYCLE in [DRAGON, compose(["arm"] * 3)]


def test_repr_is_one_short_line():
    text = repr(TRICYCLE)
    assert "\n" not in text and len(text) < 160
    assert text.startswith("Morphology('tricycle'") and "action_dim=27" in text


def _references(path):
    layer = Sdf.Layer.FindOrOpen(str(path))
    found = []
    layer.Traverse(
        "/",
        lambda p: (
            found.extend(ref.assetPath for ref in layer.GetPrimAtPath(p).referenceList.GetAddedOrExplicitItems())
            if p.IsPrimPath() and layer.GetPrimAtPath(p)
            else None
        ),
    )
    return found


def _bodies(path):
    stage = Usd.Stage.Open(str(path))
    return {str(p.GetPath()) for p in stage.Traverse() if p.HasAPI(UsdPhysics.RigidBodyAPI)}


def test_saved_stage_references_its_asset_relatively_and_moves_with_it(tmp_path):
    saved = TRICYCLE.save(tmp_path / "tricycle.usda")
    refs = _references(saved)
    assert len(refs) == 3 and all(not os.path.isabs(r) and r.endswith("arm.usda") for r in refs)
    # the file and its asset, copied together to another place (the original asset out of reach), still compose
    moved = tmp_path / "elsewhere" / "deep"
    moved.mkdir(parents=True)
    shutil.copy(saved, moved / "tricycle.usda")
    asset_copy = (moved / refs[0]).resolve()
    asset_copy.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy((tmp_path / refs[0]).resolve(), asset_copy)
    assert _bodies(moved / "tricycle.usda") == set(TRICYCLE.body_paths)
    stage = Usd.Stage.Open(str(moved / "tricycle.usda"))
    assert stage.GetPrimAtPath("/Tricycle/module_0").GetPrimStack()[-1].layer.realPath == str(asset_copy)


def test_flattened_stage_is_self_contained(tmp_path):
    path = TRICYCLE.save(tmp_path / "flat.usdc", flatten=True)
    assert _references(path) == []
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(path, alone / "flat.usdc")
    assert _bodies(alone / "flat.usdc") == set(TRICYCLE.body_paths)


def test_saved_files_get_the_umask_mode(tmp_path):
    old = os.umask(0o022)
    try:
        path = MINIMAL.save(tmp_path / "m.usda")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


@pytest.mark.parametrize(
    "name, fragment",
    [
        ("m.txt", "must end in one of .usda, .usd, .usdc"),
        ("noext", "must end in one of"),
        ("m.usdz", "must end in one of"),
        ("missing/m.usda", "does not exist"),
        ("adir.usda", "is a directory"),
        ("readonly.usda", "is read-only"),
    ],
)
def test_bad_targets_are_refused_before_writing(tmp_path, name, fragment):
    (tmp_path / "adir.usda").mkdir()
    readonly = tmp_path / "readonly.usda"
    readonly.write_text("keep me")
    readonly.chmod(0o444)
    with pytest.raises(ValueError, match=fragment):
        MINIMAL.save(tmp_path / name)
    assert readonly.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir.usda", "readonly.usda"]  # no temp file left


def test_cli_flattens_and_refuses_a_bad_output_in_one_line(tmp_path):
    def compose_cli(*args):
        return subprocess.run(
            [sys.executable, "-m", "m2oe.cli", "compose", "arm", *args], capture_output=True, text=True, cwd=tmp_path
        )

    ok = compose_cli("-o", "m.usda", "--flatten")
    assert ok.returncode == 0, ok.stderr
    assert _references(tmp_path / "m.usda") == [] and ok.stdout.rstrip().endswith("-> m.usda")
    for bad in ("", "m.txt", "nowhere/m.usda"):
        run = compose_cli("-o", bad)
        assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1, run.stderr
        assert f"{bad!r}" in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "minimal.usda").exists()
