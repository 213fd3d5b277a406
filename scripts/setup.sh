#!/usr/bin/env bash
# Sets up .venv with m2oe, its test tools and the MuJoCo plugin, from nothing.
# torch 2.13.0 (CPU build) first, so that no multi-GB CUDA build is pulled on CPU machines;
# on a GPU machine, install the torch build you want before running this.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -c "import torch" 2>/dev/null || .venv/bin/python -m pip install -q "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".[test,onnx]"
if [ -f plugins/m2oe-mujoco/pyproject.toml ]; then .venv/bin/python -m pip install -q -e plugins/m2oe-mujoco; fi
