#!/usr/bin/env bash
# The three-seed CPU reproduction of Table III (docs/results.md): M2oE, Transformer and JointMLP,
# seeds 0, 1 and 2, each `m2oe train --policy P --envs 64 --seed S --iterations 1500` with the CPU
# training defaults on the fastest CPU backend, one thread (--threads 1), in results/table3-seeds/P-sS.
# The nine runs are split into two lanes of about equal CPU time, one lane a core: a lane trains
# its runs in turn, each to its end, resuming a started run from its last checkpoint, until its
# MINUTES are spent; the next sitting of the lane picks up where it stopped.  Every run keeps one
# checkpoint (its latest), config.json, progress.csv and report.md: what a resume needs.
#
# usage: scripts/table3_seeds.sh 0|1 MINUTES     (pin a lane to a core: taskset -c 0 ...)
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: scripts/table3_seeds.sh 0|1 MINUTES"
lane=${1:?$usage}
minutes=${2:?$usage}
iterations=1500
case $lane in
  0) runs="m2oe-s0 transformer-s1 m2oe-s2 jointmlp-s0" ;;
  1) runs="transformer-s0 m2oe-s1 transformer-s2 jointmlp-s1 jointmlp-s2" ;;
  *) echo "$usage" >&2; exit 2 ;;
esac
end=$((SECONDS + 60 * minutes))
for name in $runs; do
  policy=${name%-s*}
  seed=${name##*-s}
  run=results/table3-seeds/$name
  [ -f "$run/$(printf 'model_%06d.pt' "$iterations")" ] && continue
  left=$(((end - SECONDS) / 60))
  [ "$left" -lt 2 ] && break
  if [ -f "$run/config.json" ]; then
    .venv/bin/m2oe train --resume "$run" --threads 1 --iterations "$iterations" --max-minutes "$left"
  else
    .venv/bin/m2oe train --policy "$policy" --envs 64 --seed "$seed" --threads 1 --iterations "$iterations" \
      --max-minutes "$left" --out "$run" --set runner.keep_checkpoints=1 runner.save_interval=25
  fi
done
