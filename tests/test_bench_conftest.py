"""The benchmarks' shared helpers work in a process where nothing else has run yet."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.subprocess]

BENCH_CONFTEST = Path(__file__).resolve().parents[1] / "bench" / "conftest.py"


def test_synchronize_works_before_anything_initialised_warp():
    """The first benchmark of a session may touch no scene (policy_act), so its ``synchronize``
    is the process's first Warp call; Warp calls before ``wp.init()`` raise."""
    code = (
        "import importlib.util\n"
        f"spec = importlib.util.spec_from_file_location('bench_conftest', {str(BENCH_CONFTEST)!r})\n"
        "conftest = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(conftest)\n"
        "conftest.synchronize()\n"
    )
    env = {**os.environ, "M2OE_BENCH_DEVICE": "cpu"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
