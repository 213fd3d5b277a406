#!/usr/bin/env bash
# The three-seed CPU reproduction of Table III (docs/results.md): M2oE, Transformer and JointMLP,
# seeds 0, 1 and 2, each `m2oe train --policy P --envs 64 --seed S --iterations 1500` with the CPU
# training defaults on the fastest CPU backend, one thread (--threads 1), in results/table3-seeds/P-sS.
# The nine runs are split into two lanes of about equal CPU time, one a core (scripts/lane.sh).
# Every run keeps one checkpoint (its latest), config.json, progress.csv and report.md: what a
# resume needs.
#
# usage: scripts/table3_seeds.sh 0|1 MINUTES     (pin a lane to a core: taskset -c 0 ...)
cd "$(dirname "$0")/.."
runs_dir=results/table3-seeds
iterations=1500
lanes=("m2oe-s0 transformer-s1 m2oe-s2 jointmlp-s0" "transformer-s0 m2oe-s1 transformer-s2 jointmlp-s1 jointmlp-s2")
start_run() {
  local policy=${1%-s*} seed=${1##*-s}
  .venv/bin/m2oe train --policy "$policy" --envs 64 --seed "$seed" --iterations "$iterations" --threads 1 \
    --max-minutes "$3" --out "$2" --set runner.keep_checkpoints=1 runner.save_interval=25
}
source scripts/lane.sh "$@"
