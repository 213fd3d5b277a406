#!/usr/bin/env bash
# Table III of the three-seed runs (scripts/table3_seeds.sh) at the paper's size, 64 worlds x 3000
# control steps, each run's checkpoint at ITERATION (1900: polished; 1500: stage 1, kept in
# results/table3-seeds/stage1/) evaluated on its own (about 25 minutes a
# policy on Newton's CPU path), with the paper's command (0.8, 0) m/s along world X, deterministic
# actions and no randomization.  A run already evaluated at that size on that backend is skipped,
# so two of these can share the runs between them (one a core: taskset -c 0 ...).  Then:
#
#   python scripts/results_table.py results/table3-seeds/eval/*.model_001900-*_64x3000_g1.62_newton.csv --paper --seeds
#
# usage: scripts/table3_seeds_eval.sh ITERATION newton|mujoco [RUN ...]   (default: all nine runs)
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: scripts/table3_seeds_eval.sh ITERATION newton|mujoco [RUN ...]"
iteration=${1:?$usage}
backend=${2:?$usage}
shift 2
[[ $backend == newton || $backend == mujoco ]] || { echo "$usage" >&2; exit 2; }
out=results/table3-seeds/eval
runs=("$@")
[ ${#runs[@]} -gt 0 ] || runs=(m2oe-s0 m2oe-s1 m2oe-s2 transformer-s0 transformer-s1 transformer-s2 jointmlp-s0 jointmlp-s1 jointmlp-s2)
model=$(printf 'model_%06d' "$iteration")
for run in "${runs[@]}"; do
  checkpoint=results/table3-seeds/$run/$model.pt
  [ -f "$checkpoint" ] || checkpoint=results/table3-seeds/stage1/$run/$model.pt
  [ -f "$checkpoint" ] || { echo "$run: no $model.pt yet, skipped"; continue; }
  compgen -G "$out/*_$run.$model-*_64x3000_*_$backend.csv" > /dev/null && { echo "$run: evaluated"; continue; }
  .venv/bin/m2oe eval "$checkpoint" --backend "$backend" --envs 64 --steps 3000 --device cpu --out "$out"
done
