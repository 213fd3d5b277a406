#!/usr/bin/env bash
# One sitting of the CPU reproduction of Table III (issue 22, docs/results.md): a run per policy,
# all with the same seed and sizes, the CPU training defaults (64 worlds of Minimal, Dragon and
# Tricycle on the fastest CPU backend, physics randomization and pushes on), in
# results/table3-cpu/POLICY.  The first sitting starts the run; every later one resumes it from its
# last checkpoint (weights, optimizer, normalizer, RNG states, every world's state), so its
# progress.csv continues without a gap.  The run state is committed between sessions: the newest
# checkpoint (the run keeps only that one), config.json, progress.csv and report.md; TensorBoard's
# events, which hold progress.csv's scalars again, are not (.gitignore).
#
# usage: scripts/table3_cpu.sh POLICY MINUTES [ITERATIONS]   (ITERATIONS: the run's end, default 3000)
# One run a core: `taskset -c N` pins it, and --threads 1 keeps the simulator and torch on one thread
# (the runs were trained so, and one seed and thread count give the same run).
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: scripts/table3_cpu.sh m2oe|transformer|jointmlp MINUTES [ITERATIONS]"
policy=${1:?$usage}
minutes=${2:?$usage}
iterations=${3:-3000}
run=results/table3-cpu/$policy
if [ -f "$run/config.json" ]; then
  exec .venv/bin/m2oe train --resume "$run" --threads 1 --iterations "$iterations" --max-minutes "$minutes" \
    --keep-checkpoints 1
fi
exec .venv/bin/m2oe train --policy "$policy" --envs 64 --seed 0 --threads 1 --iterations "$iterations" \
  --max-minutes "$minutes" --out "$run" --keep-checkpoints 1 --set runner.save_interval=25
