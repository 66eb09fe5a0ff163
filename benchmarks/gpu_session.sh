#!/usr/bin/env bash
# One GPU session of issue 14, as run through the device tool (one call, < 10 min):
#   1. bench_rollout at the gpu preset's batch (16,136 robots, 4 s = 500 ticks, obstacle
#      scene, dt 2 ms): the throughput the evolution run is compared with;
#   2. the gpu preset's evolution alone (no tuning stage), wall-clock budget BUDGET_MIN,
#      with the GPU's utilisation sampled every 2 s; run on CPU cores 0-1;
#   3. meanwhile, on the other CPU cores: the cpu-preset sweep variants, 2 cores each
#      (C MuJoCo; the same generations as the 2-core main job, so the same result).
#   A call that finds runs/gpu_session/gpu_run/checkpoints (carried back from the previous
#   call's gpu_run.tgz) skips the bench and resumes that run for another BUDGET_MIN: one
#   device call is at most 10 minutes, so a 10-minute evolution is two calls.
# Usage: benchmarks/gpu_session.sh OUT_DIR [BUDGET_MIN] [SWEEP_VARIANTS...]
#        GPU_RUN_DIR=OUT_DIR/gpu_run benchmarks/gpu_session.sh OUT_DIR BUDGET_MIN   (one call, no resume)
set -u
command -v taskset >/dev/null || taskset() { shift 2; "$@"; }
OUT=${1:?out dir}; BUDGET=${2:-6.0}; shift 2 || true
VARIANTS=${*:-}
mkdir -p "$OUT"
export BENCH_OUT="$OUT"
nvidia-smi --query-gpu=name,memory.total --format=csv > "$OUT/gpu.csv" 2>&1
ncores=$(nproc)
if [ -n "$VARIANTS" ] && [ "$ncores" -ge 4 ]; then
  JAX_PLATFORMS=cpu taskset -c 2-$((ncores - 1)) python3 benchmarks/sweep_evolution.py \
    --variants $VARIANTS --budget-min 7.2 --runs-dir runs/gpu_session/sweep --name sweep_device_cpu \
    > "$OUT/sweep.txt" 2>&1 &
  SWEEP=$!
fi
nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used --format=csv -l 2 \
  > "$OUT/gpu_util.csv" 2>/dev/null &
UTIL=$!
# GPU_RUN_DIR=$OUT/gpu_run keeps the run folder under OUT, so that its log and best.json
# come back even if the call is cut off at its time limit (no resume tarball then)
RUN=${GPU_RUN_DIR:-runs/gpu_session/gpu_run}
RESUME=
if [ -d "$RUN/checkpoints" ]; then
  RESUME=--resume
  echo "resuming $RUN $(date +%T)" >> "$OUT/gpu.csv"
else
  taskset -c 0-1 python3 benchmarks/bench_rollout.py --pops 16136 --ticks 500 --repeats 1 \
    --name rollout_gpu_evo_batch > "$OUT/bench.txt" 2>&1
  echo "bench done $(date +%T)" >> "$OUT/gpu.csv"
fi
# EVO_FLAGS: flags added to the gpu preset (none by default; e.g. EVO_FLAGS=--dr)
EVO_FLAGS=${EVO_FLAGS-}
taskset -c 0-1 python3 experiments/aibo_walk.py --preset gpu --run-dir "$RUN" $RESUME \
  --time-budget-min "$BUDGET" --tune-iterations 0 --no-progress $EVO_FLAGS > "$OUT/run.txt" 2>&1
echo "run done $(date +%T)" >> "$OUT/gpu.csv"
kill $UTIL 2>/dev/null
case "$RUN" in
  "$OUT"/*) ;;
  *) tar czf "$OUT/gpu_run.tgz" -C "$(dirname "$RUN")" "$(basename "$RUN")" ;;  # checkpoints too: a resume
esac
if [ -n "${SWEEP:-}" ]; then wait $SWEEP; fi
echo "all done $(date +%T)" >> "$OUT/gpu.csv"
