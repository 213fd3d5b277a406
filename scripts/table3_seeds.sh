#!/usr/bin/env bash
# The three-seed CPU reproduction of Table III (docs/results.md): M2oE, Transformer and JointMLP,
# seeds 0, 1 and 2, each `m2oe train --policy P --envs 64 --seed S --iterations 1500` with the CPU
# training defaults on the fastest CPU backend, on one thread, then polished for 400 iterations
# (scripts/lane.sh), in results/table3-seeds/P-sS.  The runs train from the fixed commit f3b7aa4
# in a git worktree, with this script and scripts/lane.sh copied in: that commit's trainer has no
# --threads (it uses one), and its reward settings have the names of its reward layout
# (task.rewards.lin_vel_sigma, which later commits read back from config.json as
# task.rewards.track_lin_vel_xy.params.sigma).  The nine runs are split into two lanes of about
# equal CPU time, one a core (scripts/lane.sh).  Every run keeps one checkpoint (its latest),
# config.json, progress.csv and report.md: what a resume needs.
#
# usage: scripts/table3_seeds.sh 0|1 MINUTES     (pin a lane to a core: taskset -c 0 ...)
cd "$(dirname "$0")/.."
runs_dir=results/table3-seeds
iterations=1500
polish_iterations=400
polish=(ppo.noise_anneal_start=0.0 ppo.min_learning_rate=2e-4 task.rewards.lin_vel_sigma=0.25 task.rewards.ang_vel_sigma=0.25)
lanes=("m2oe-s0 transformer-s1 m2oe-s2 jointmlp-s0" "transformer-s0 m2oe-s1 transformer-s2 jointmlp-s1 jointmlp-s2")
start_run() {
  local policy=${1%-s*} seed=${1##*-s}
  .venv/bin/m2oe train --policy "$policy" --envs 64 --seed "$seed" --iterations "$iterations" \
    --max-minutes "$3" --out "$2" --set runner.keep_checkpoints=1 runner.save_interval=25
}
source scripts/lane.sh "$@"
