#!/usr/bin/env bash
# One device call of a GPU training campaign: resume the named run from what the last call brought
# back (or start it), train for the minutes this call has left, and leave under $OUT what the next
# call needs.  A call that dies loses only its own minutes: the run it was given is untouched here.
#
# Here (the developer's machine), before each call: put what the last call returned (its files
# under the device tool's files_at) into campaign/<RUN>/ — model_*.pt, config.json, progress.csv,
# and warp-cache.tar if it came — and carry campaign/<RUN> and .gpu-stage/install.sh.
# There, after the wheels are installed (../shared/tools/gpu/README.md):
#   bash .gpu-stage/install.sh && bash scripts/gpu_campaign.sh RUN MINUTES [m2oe train options]
# e.g. bash scripts/gpu_campaign.sh m2oe-paper 8 --policy m2oe --envs 2048 --iterations 2000
# $OUT/RUN/ then holds the latest checkpoint, config.json, progress.csv, TensorBoard events,
# report.md, train.log and warp-cache.tar (the compiled kernels: the next call skips the compile).
set -uo pipefail
cd "$(dirname "$0")/.."
run=${1:?usage: gpu_campaign.sh RUN MINUTES [m2oe train options]}
minutes=${2:?usage: gpu_campaign.sh RUN MINUTES [m2oe train options]}
shift 2
top=${OUT:?OUT must name the folder the results go to}/$run
out=$top/run
mkdir -p "$top"
site=${M2OE_SITE:-/root/site}
export PYTHONPATH=$site:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/root/warp-cache

# m2oe from this tree, not installed: give it the entry point the backend registry looks for.
info=$site/m2oe-0.1.0.dist-info
if [ ! -f "$info/entry_points.txt" ]; then
  mkdir -p "$info"
  printf 'Metadata-Version: 2.1\nName: m2oe\nVersion: 0.1.0\n' > "$info/METADATA"
  printf '[m2oe.backends]\nnewton = m2oe.backends.newton:NewtonBackend\n' > "$info/entry_points.txt"
fi

given=campaign/$run
mkdir -p "$WARP_CACHE_PATH"
[ -f "$given/warp-cache.tar" ] && tar xf "$given/warp-cache.tar" -C "$WARP_CACHE_PATH"
log=$top/train.log
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$log"
git log -1 --format='commit %H' 2>/dev/null | tee -a "$log"

# The run lives in $OUT itself, one checkpoint kept, so that a call cut short still returns its
# last checkpoint; a damaged copy is never the only one, since the given run stays in campaign/.
if ls "$given"/model_*.pt > /dev/null 2>&1; then
  cp "$given"/model_*.pt "$given"/config.json "$given"/progress.csv "$out"/
  set -- --resume "$out" "$@"
else
  set -- --out "$out" "$@"
fi
python3 -m m2oe.cli train "$@" --keep-checkpoints 1 --max-minutes "$minutes" 2>&1 | tee -a "$log"
rm -f "$out"/events.out.tfevents.*  # progress.csv is the record; one events file a call would crowd $OUT
echo "train exited with ${PIPESTATUS[0]}" | tee -a "$log"
tar cf /tmp/warp-cache.tar -C "$WARP_CACHE_PATH" .
if [ "$(stat -c %s /tmp/warp-cache.tar)" -le 16000000 ]; then mv /tmp/warp-cache.tar "$top"/
else echo "warp cache over 16 MB: not sent back" | tee -a "$log"; fi
ls -la "$out" | tee -a "$log"
