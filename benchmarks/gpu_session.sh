#!/usr/bin/env bash
# One GPU session, as run through the device tool (one call, < 10 min):
#   1. bench_rollout at the gpu preset's batch (16,136 robots, 4 s = 500 ticks, obstacle
#      scene, dt 2 ms): the throughput the evolution run is compared with;
#   2. the gpu preset's evolution alone (no tuning stage), wall-clock budget BUDGET_MIN,
#      with the GPU's utilisation sampled every 2 s; run on CPU cores 0-1; then the same
#      bench with the obstacle heights drawn per robot, as the run draws them
#      (--randomization obstacle; a resumed call: dr, what --dr would cost);
#   3. meanwhile, on the other CPU cores: the cpu-preset sweep variants, 2 cores each
#      (C MuJoCo; the same generations as the 2-core main job, so the same result).
#   The run folder (GPU_RUN_DIR, default runs/gpu_session/gpu_run) comes back as ONE file,
#   OUT_DIR/gpu_run.tgz: everything but the checkpoints, plus the newest checkpoint,
#   packed every 20 s while the run goes on and once at its end, so that a call cut off
#   at its limit still returns the run so far (the device returns at most 8 files, 2
#   folders down: the run folder itself has more). A call that finds
#   GPU_RUN_DIR/checkpoints (unpacked from the previous call's gpu_run.tgz) skips the
#   bench and resumes that run for another BUDGET_MIN: one device call is at most 10
#   minutes, so a 10-minute evolution is two calls.
# Usage: benchmarks/gpu_session.sh OUT_DIR [BUDGET_MIN] [SWEEP_VARIANTS...]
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
RUN=${GPU_RUN_DIR:-runs/gpu_session/gpu_run}
case "$RUN" in   # a run folder under OUT would not come back (too many files): pack it
  "$OUT"/*) echo "GPU_RUN_DIR under OUT: running in runs/gpu_session/gpu_run instead" >> "$OUT/gpu.csv"
            RUN=runs/gpu_session/gpu_run ;;
esac
pack() {  # RUN -> OUT/gpu_run.tgz (atomic rename), without all but the newest checkpoint
  [ -d "$RUN" ] || return 0
  local parent base list latest
  parent=$(dirname "$RUN"); base=$(basename "$RUN"); list=$(mktemp)
  (cd "$parent" && find "$base" -path "$base/checkpoints" -prune -o -type f -print) > "$list"
  latest=$(ls "$RUN/checkpoints" 2>/dev/null | grep -E '^[0-9]+$' | sort -n | tail -1)
  if [ -n "$latest" ]; then
    (cd "$parent" && find "$base/checkpoints" -maxdepth 1 -type f -print
     find "$base/checkpoints/$latest" -type f -print) >> "$list"
  fi
  tar czf "$OUT/gpu_run.tgz.part$BASHPID" -C "$parent" -T "$list" 2>/dev/null \
    && mv -f "$OUT/gpu_run.tgz.part$BASHPID" "$OUT/gpu_run.tgz"
  rm -f "$list"
}
# BENCH_POPS=0 skips the benches (tests/test_benchmarks.py runs this script on a CPU)
BENCH_POPS=${BENCH_POPS:-16136}
# the physics step the gpu preset evolves at (its timestep field; empty: the model's own)
BENCH_DT=$(python3 -c "from neuroevo.run import config; print(config.from_preset('gpu').timestep or '')")
bench() {  # MODE NAME: bench_rollout at the run's batch and episode, appended to bench.txt
  [ "$BENCH_POPS" != 0 ] || return 0
  taskset -c 0-1 python3 benchmarks/bench_rollout.py --pops "$BENCH_POPS" --ticks 500 \
    ${BENCH_DT:+--timestep "$BENCH_DT"} --repeats 1 --randomization "$1" --name "$2" >> "$OUT/bench.txt" 2>&1
  echo "bench $1 done $(date +%T)" >> "$OUT/gpu.csv"
}
RESUME=
if [ -d "$RUN/checkpoints" ]; then
  RESUME=--resume
  echo "resuming $RUN $(date +%T)" >> "$OUT/gpu.csv"
  AFTER="dr rollout_gpu_evo_batch_dr"        # what --dr would cost (after the run)
else
  bench none rollout_gpu_evo_batch            # the bench of the throughput target
  AFTER="obstacle rollout_gpu_evo_batch_obstacle"   # the run's own per-robot obstacle draws
fi
# EVO_FLAGS: flags added to the gpu preset (none by default; e.g. EVO_FLAGS=--dr)
EVO_FLAGS=${EVO_FLAGS-}
STOP=$(mktemp -u)   # a flag file: the packer finishes its pack, then stops
(while [ ! -e "$STOP" ]; do
   pack
   for _ in $(seq "${PACK_EVERY:-20}"); do [ -e "$STOP" ] && break; sleep 1; done
 done) &
PACKER=$!
taskset -c 0-1 python3 experiments/aibo_walk.py --preset gpu --run-dir "$RUN" $RESUME \
  --time-budget-min "$BUDGET" --tune-iterations 0 --no-progress $EVO_FLAGS > "$OUT/run.txt" 2>&1
echo "run done $(date +%T)" >> "$OUT/gpu.csv"
touch "$STOP"; wait $PACKER; rm -f "$STOP"
pack
# after the run, so that a call cut off at its limit loses this bench, not the run
bench $AFTER
kill $UTIL 2>/dev/null
# the run's live robot-s/s (compiling generations left out) against this call's benches
python3 benchmarks/run_throughput.py "$RUN" $(ls "$OUT"/rollout_gpu_evo_batch*.json 2>/dev/null) \
  >> "$OUT/gpu.csv" 2>&1 || true
if [ -n "${SWEEP:-}" ]; then wait $SWEEP; fi
echo "all done $(date +%T)" >> "$OUT/gpu.csv"
