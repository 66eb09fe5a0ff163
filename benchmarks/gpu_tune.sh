#!/usr/bin/env bash
# Robust tuning on one GPU (MJX rollouts, MuJoCo Warp physics), ready for the device tool.
#   benchmarks/gpu_tune.sh OUT WAIT_S [VARIANT ...]
# With VARIANTs: starts them one after another in the background (experiments/tune.py,
# each into $WORK/NAME.*, its log $WORK/NAME.log). Without: the queue already started on
# this machine goes on. Either way the call waits up to WAIT_S seconds for the queue,
# then copies what is done (controllers, C++, histories, logs) to OUT: a device call is
# at most 10 minutes, so a long queue spans calls made back to back on the warm machine.
# Every variant: domain randomisation of every episode (DEFAULT_RANGES, the first robot
# nominal), 16 robots per candidate (common random numbers), 256 candidates, 150 ES
# iterations, sigma 0.04 -> lr 0.02 cosine to 0.005, drift weight 3 (the showcase's own
# tuning settings, experiments/results/ers7_tuned.history.json), ES seed 0.
#   tuned-k1   from experiments/results/ers7_tuned.json, score mean - 1 std
#   cpu-k1     from experiments/results/ers7_cpu_tuned.json, score mean - 1 std
#   tuned-k05  from experiments/results/ers7_tuned.json, score mean - 0.5 std
# The wheels (mujoco, mujoco-mjx, warp-lang) must be installed first (device-wheels).
set -u
OUT=${1:?out dir}; WAIT=${2:?seconds to wait}; shift 2
WORK=${WORK:-/tmp/gpu_tune}
mkdir -p "$OUT" "$WORK"
COMMON="--tune-pop 256 --episodes 16 --dr --dr-nominal --tune-iterations 150 --tune-sigma 0.04
  --tune-lr 0.02 --lr-final 0.005 --drift-weight 3.0 --seed 0 --backend mjx --physics warp
  --trials 10"
args_of() {
  case "$1" in
    tuned-k1)  echo "experiments/results/ers7_tuned.json --score-k 1" ;;
    cpu-k1)    echo "experiments/results/ers7_cpu_tuned.json --score-k 1" ;;
    tuned-k05) echo "experiments/results/ers7_tuned.json --score-k 0.5" ;;
    *) echo "unknown variant $1" >&2; return 1 ;;
  esac
}
if [ $# -gt 0 ]; then
  for v in "$@"; do args_of "$v" > /dev/null || exit 2; done
  ( for v in "$@"; do
      python3 experiments/tune.py $(args_of "$v") --out "$WORK/$v.json" $COMMON \
        > "$WORK/$v.log" 2>&1
      echo "$v rc=$? $(date +%T)" >> "$WORK/queue.txt"
    done; echo "queue done $(date +%T)" >> "$WORK/queue.txt" ) &
  disown
fi
t0=$(date +%s)
while [ $(( $(date +%s) - t0 )) -lt "$WAIT" ] && ! grep -q "queue done" "$WORK/queue.txt" 2>/dev/null; do
  sleep 5
done
nvidia-smi --query-gpu=name,memory.total,utilization.gpu --format=csv > "$OUT/gpu.csv" 2>&1
cp "$WORK"/*.json "$WORK"/*.cpp "$WORK"/*.h "$WORK"/*.png "$WORK"/*.log "$WORK"/queue.txt "$OUT"/ 2>/dev/null
tail -3 "$WORK"/*.log
exit 0
