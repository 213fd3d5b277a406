#!/usr/bin/env bash
# The held-out zero-shot suite (m2oe/morph/zeroshot.py) for the procedural runs of
# scripts/zeroshot_runs.sh: each run's checkpoint at ITERATION (1900: polished; 1500: stage 1,
# kept in results/zeroshot/stage1/) on its own, 16 worlds x 1000 control steps per morphology, on
# BACKEND (mujoco: about 6 minutes a run on one core; newton: the summary rows): its training
# morphologies ("seen") and the 19 held-out trees ("unseen"), then the three presets, which a
# run may not have drawn, for the comparison with the preset-trained M2oE.  A run already
# evaluated at that size on that backend is skipped, so two of these can share the runs between
# them (one a core: taskset -c 0 ...).  Then:
#
#   python scripts/zeroshot_scaling.py results/zeroshot-suite/*_16x1000_mujoco.csv --figure docs/figures/zeroshot_scaling.png
#
# With ROLLING and ROLLING_DIRECTION, the runs of that variant of scripts/zeroshot_runs.sh: e.g.
# ROLLING=velocity from results/zeroshot-velocity/ into results/zeroshot-velocity-suite/.
#
# usage: [ROLLING=speed|velocity] [ROLLING_DIRECTION=0|1] [YAWS=0,90,180,270] scripts/zeroshot_eval.sh ITERATION mujoco|newton [RUN ...]
#        (default: every run started)
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: [ROLLING=speed|velocity] [ROLLING_DIRECTION=0|1] [YAWS=0,90,180,270] scripts/zeroshot_eval.sh ITERATION mujoco|newton [RUN ...]"
source scripts/zeroshot_variant.sh
iteration=${1:?$usage}
backend=${2:?$usage}
shift 2
[[ $backend == newton || $backend == mujoco ]] || { echo "$usage" >&2; exit 2; }
out=$runs_dir-suite
runs=("$@")
[ ${#runs[@]} -gt 0 ] || runs=(m2oe-k3 m2oe-k6 m2oe-k12 m2oe-k24 transformer-k12 transformer-k24)
model=$(printf 'model_%06d' "$iteration")
for run in "${runs[@]}"; do
  checkpoint=$runs_dir/$run/$model.pt
  [ -f "$checkpoint" ] || checkpoint=$runs_dir/stage1/$run/$model.pt
  [ -f "$checkpoint" ] || { echo "$run: no $model.pt yet, skipped"; continue; }
  if [ -f "$out/suite_zeroshot_$run.${model}_16x1000_$backend.csv" ]; then
    echo "$run: suite evaluated"
  else
    .venv/bin/m2oe eval "$checkpoint" --suite zeroshot --backend "$backend" --envs 16 --steps 1000 --device cpu --out "$out"
  fi
  if compgen -G "$out/*_minimal+dragon+tricycle_*_$run.$model-*_16x1000_*_$backend.csv" > /dev/null; then
    echo "$run: presets evaluated"
  else
    .venv/bin/m2oe eval "$checkpoint" --morphs minimal dragon tricycle --backend "$backend" --envs 16 --steps 1000 \
      --device cpu --out "$out"
  fi
done
