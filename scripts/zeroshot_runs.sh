#!/usr/bin/env bash
# The procedural-morphology runs of the zero-shot study (docs/results.md, "Zero-shot to unseen
# morphologies"): M2oE and the Transformer on K morphologies drawn with `--morphs random:K` from
# the training distribution (module counts 1-6, chains, stars and trees, arm, wheel and limb
# modules, yaws 0 and 180), which never draws the held-out suite.  Every run has the preset runs'
# robot budget, 192 robots (K morphologies x 192/K worlds), seed 0, 1500 iterations and the
# polish of the Table III runs (400 more, scripts/lane.sh), the CPU training defaults on the
# fastest CPU backend, one thread, in results/zeroshot/P-kK:
#
#   transformer-k12 and m2oe-k12   the comparison (16 worlds x 12 morphologies)
#   m2oe-k3, -k6, -k24             with m2oe-k12, the scaling curve (64, 32 and 8 worlds)
#   transformer-k24                the comparison at K = 24 (8 worlds x 24 morphologies)
#
# The runs are split into two lanes of about equal CPU time, one a core (scripts/lane.sh).  Every
# run keeps one checkpoint (its latest), config.json (the drawn morphologies with it), progress.csv
# and report.md: what a resume needs.
#
# With ROLLING=velocity the runs' wheel_rolling term holds the wheels' mean rolling velocity, sign
# and direction included, to the command (docs/fidelity.md) instead of their speed alone, and they
# go in results/zeroshot-velocity/P-kK; with ROLLING_DIRECTION=1 as well, their tokens hold where
# each module's wheels roll the robot, in results/zeroshot-velocity-direction/P-kK
# (scripts/zeroshot_variant.sh).  With YAWS=0,90,180,270 the draws may also turn a module across the
# heading, in results/zeroshot-...-yaws0-90-180-270/P-kK.
#
# usage: [ROLLING=speed|velocity] [ROLLING_DIRECTION=0|1] [YAWS=0,90,180,270] scripts/zeroshot_runs.sh 0|1 MINUTES
#        (pin a lane to a core: taskset -c 0 ...)
cd "$(dirname "$0")/.."
source scripts/zeroshot_variant.sh
iterations=1500
polish_iterations=400
polish=(ppo.noise_anneal_start=0.0 ppo.min_learning_rate=2e-4 task.rewards.track_lin_vel_xy.params.sigma=0.25
  task.rewards.track_ang_vel_z.params.sigma=0.25)
robots=192
lanes=("m2oe-k12 m2oe-k3 m2oe-k24" "transformer-k12 m2oe-k6 transformer-k24")
start_run() {
  local policy=${1%-k*} morphs=${1##*-k}
  .venv/bin/m2oe train --policy "$policy" --morphs "random:$morphs" --envs $((robots / morphs)) --seed 0 \
    --iterations "$iterations" --threads 1 --max-minutes "$3" --out "$2" \
    --set 'morphs.module_types=[arm,wheel,limb]' runner.keep_checkpoints=1 runner.save_interval=25 \
    "${variant[@]}"
}
source scripts/lane.sh "$@"
