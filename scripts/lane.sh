# Sourced, as `source scripts/lane.sh "$@"`, by the background training scripts (table3_seeds.sh,
# zeroshot_runs.sh), with their arguments `LANE MINUTES`: trains the runs of lane LANE in turn,
# each to its end, resuming a started run from its last checkpoint, until MINUTES are spent, so
# that the next sitting of the lane picks up where it stopped.
#
# The sourcing script sets `runs_dir`, `iterations` and `lanes` (one string of run names per lane)
# and defines `start_run NAME RUN MINUTES_LEFT`, which starts a new run in RUN with --iterations
# $iterations and --max-minutes MINUTES_LEFT.
set -euo pipefail
usage="usage: $0 LANE MINUTES  (LANE 0 to $((${#lanes[@]} - 1)); pin a lane to a core: taskset -c LANE ...)"
lane=${1:?$usage}
minutes=${2:?$usage}
[[ $lane =~ ^[0-9]+$ && $lane -lt ${#lanes[@]} && $minutes =~ ^[0-9]+$ ]] || { echo "$usage" >&2; exit 2; }
end=$((SECONDS + 60 * minutes))
for name in ${lanes[$lane]}; do
  run=$runs_dir/$name
  [ -f "$run/$(printf 'model_%06d.pt' "$iterations")" ] && continue
  left=$(((end - SECONDS) / 60))
  [ "$left" -lt 2 ] && break
  if [ -f "$run/config.json" ]; then
    .venv/bin/m2oe train --resume "$run" --iterations "$iterations" --max-minutes "$left"
  else
    start_run "$name" "$run" "$left"
  fi
done
