#!/usr/bin/env bash
# The evaluations of docs/results.md for the CPU Table III runs (scripts/table3_cpu.sh), at one
# iteration of every run: Table III on Newton and on the MuJoCo plugin, then the zero-shot tests
# (the wave terrain of Fig. 8; unseen 4- and 5-module stars and a 4-module chain) on the plugin.
# Every policy is evaluated on one scene per test, from the same initial state, with the
# paper's command (0.8, 0) m/s along world X, deterministic actions and no randomization.
#   scripts/table3_cpu_eval.sh ITERATION newton|mujoco|zeroshot [OUT_DIR]
# Sizes: Newton's CPU path steps 16 worlds x 1000 control steps (one 20 s episode each) in about
# 3 minutes a policy; the paper's 64 x 3000 would take about 25 minutes a policy there.  The
# plugin runs the paper's 64 x 3000 for Table III, 16 x 1000 for the zero-shot tests.
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: scripts/table3_cpu_eval.sh ITERATION newton|mujoco|zeroshot [OUT_DIR]"
iteration=${1:?$usage}
which=${2:?$usage}
out=${3:-results/table3-cpu/eval}
checkpoints=()
for policy in m2oe transformer jointmlp; do
  checkpoints+=("results/table3-cpu/$policy/$(printf 'model_%06d.pt' "$iteration")")
done
eval_() { .venv/bin/m2oe eval "${checkpoints[@]}" --out "$out" "$@"; }
case $which in
  newton) eval_ --backend newton --envs 16 --steps 1000 ;;
  mujoco) eval_ --backend mujoco --envs 64 --steps 3000 ;;
  zeroshot)
    for test in "--terrain wave" "--morphs arm,arm,arm,arm" "--morphs arm,arm,arm,arm,arm" "--morphs arm,arm,arm,arm:chain"; do
      # shellcheck disable=SC2086  # $test holds options
      eval_ --backend mujoco --envs 16 --steps 1000 $test
    done ;;
  *) echo "$usage" >&2; exit 2 ;;
esac
