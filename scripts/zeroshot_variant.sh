# Sourced by zeroshot_runs.sh and zeroshot_eval.sh: which variant of the procedural runs the
# environment names, as `runs_dir` and the `--set` values (`variant`) a new run starts with.
#
#   ROLLING=speed (Table III's wheel term, the default) or velocity (signed by where each wheel
#   rolls the robot, docs/fidelity.md)
#   ROLLING_DIRECTION=0 (Table I's tokens, the default) or 1 (each token also holds the direction
#   its module's wheels roll the robot, task.observations.rolling_direction)
#   YAWS unset (the training distribution's own yaws, morphs.yaws) or a list of degrees in its
#   place, e.g. 0,90,180,270 (the held-out suite stays excluded by structure)
rolling=${ROLLING:-speed}
direction=${ROLLING_DIRECTION:-0}
yaws=${YAWS:-}
[[ $rolling == speed || $rolling == velocity ]] || { echo "ROLLING=$rolling: expected speed or velocity" >&2; exit 2; }
[[ $direction == 0 || $direction == 1 ]] || { echo "ROLLING_DIRECTION=$direction: expected 0 or 1" >&2; exit 2; }
[[ -z $yaws || $yaws =~ ^[0-9]+(,[0-9]+)*$ ]] || { echo "YAWS=$yaws: expected degrees separated by commas, e.g. 0,90,180,270" >&2; exit 2; }
runs_dir=results/zeroshot$([ "$rolling" = speed ] || echo "-$rolling")$([ "$direction" = 0 ] || echo "-direction")
[ -z "$yaws" ] || runs_dir+="-yaws${yaws//,/-}"
variant=("task.rewards.wheel_rolling.params.mode=$rolling")
[ "$direction" = 0 ] || variant+=("task.observations.rolling_direction=true")
[ -z "$yaws" ] || variant+=("morphs.yaws=[$yaws]")
