# Sourced, as `source scripts/lane.sh "$@"`, by the background training scripts (table3_seeds.sh,
# zeroshot_runs.sh), with their arguments `LANE MINUTES`: trains the runs of lane LANE in turn,
# each through both stages, resuming a started run from its last checkpoint, until MINUTES are
# spent, so that the next sitting of the lane picks up where it stopped.
#
# Stage 1 trains to `iterations` with the run's own settings, and its result (checkpoint, config,
# log, report) is kept in `runs_dir/stage1/NAME`; stage 2 (the polish,
# docs/fidelity.md, "Why the policy drove too fast") resumes it for `polish_iterations` more with
# the `--set` values of `polish`: a tracking kernel of σ = 0.25 instead of Table II's 0.5 and a
# floor of 2e-4 on the adaptive learning rate, at the final action std, meant to bring the
# policy's speed to the command (docs/fidelity.md has how far it does).
#
# The sourcing script sets `runs_dir`, `iterations`, `polish_iterations`, `polish` (an array) and
# `lanes` (one string of run names per lane) and defines `start_run NAME RUN MINUTES_LEFT`, which
# starts a new run in RUN with --iterations $iterations and --max-minutes MINUTES_LEFT.
set -euo pipefail
usage="usage: $0 LANE MINUTES  (LANE 0 to $((${#lanes[@]} - 1)); pin a lane to a core: taskset -c LANE ...)"
lane=${1:?$usage}
minutes=${2:?$usage}
[[ $lane =~ ^[0-9]+$ && $lane -lt ${#lanes[@]} && $minutes =~ ^[0-9]+$ ]] || { echo "$usage" >&2; exit 2; }
final=$((iterations + polish_iterations))
end=$((SECONDS + 60 * minutes))

latest() {  # the iteration of RUN's latest checkpoint, 0 if it has none
  local path newest=0 n
  for path in "$1"/model_*.pt; do
    [ -e "$path" ] || continue
    n=${path##*/model_}
    n=$((10#${n%.pt}))
    [ "$n" -gt "$newest" ] && newest=$n
  done
  echo "$newest"
}

keep_stage1() {  # stage 1's result, kept beside the run before the polish replaces its checkpoint
  local kept=$runs_dir/stage1/$1 model
  model=$(printf 'model_%06d.pt' "$iterations")
  [ -f "$kept/$model" ] && return
  mkdir -p "$kept"
  cp "$2/config.json" "$2/progress.csv" "$2/report.md" "$kept/"
  cp "$2/$model" "$kept/$model.tmp" && mv "$kept/$model.tmp" "$kept/$model"
}

for name in ${lanes[$lane]}; do
  run=$runs_dir/$name
  while at=$(latest "$run") && [ "$at" -lt "$final" ]; do
    left=$(((end - SECONDS) / 60))
    [ "$left" -lt 2 ] && exit 0
    if [ ! -f "$run/config.json" ]; then
      start_run "$name" "$run" "$left"
    elif [ "$at" -lt "$iterations" ]; then
      .venv/bin/m2oe train --resume "$run" --iterations "$iterations" --max-minutes "$left"
    else
      keep_stage1 "$name" "$run"
      .venv/bin/m2oe train --resume "$run" --iterations "$final" --max-minutes "$left" --set "${polish[@]}"
    fi
    [ "$(latest "$run")" -gt "$at" ] || { echo "$run: no new checkpoint after iteration $at; stopping the lane" >&2; exit 1; }
  done
done
