#!/usr/bin/env bash
# MuJoCo Warp on one GPU, ready for the device tool (each MODE fits one call, < 10 min):
#   bench        bench_rollout at the gpu preset's batch (16,136 robots), episode (500
#                ticks) and physics step, network in the loop, with MJX's jax physics
#                and with Warp side by side in one process: OUT/rollout_gpu_warp_vs_jax.json
#                (rows of both, "ratios": warp / jax robot-s/s; randomisation none and
#                obstacle, the heights the preset draws per robot).
#   evolve [MIN] the gpu preset's evolution with --physics warp, wall-clock budget MIN
#                (default 7.5: compile included, within the 10-minute target; with the
#                run's closing reports it fits one 10-minute device call), no tuning stage,
#                then the C MuJoCo speed protocol (aibo_walk.py's own report), through
#                benchmarks/gpu_session.sh (run folder packed to OUT/gpu_run.tgz); then
#                run_throughput.py: the run's live robot-s/s against BENCH_JSON (the bench
#                call's file, if carried; default OUT/rollout_gpu_warp_vs_jax.json).
#                The run's summary.json and speed.json are in OUT/gpu_run.tgz.
#   profile      warp_profile.py --trace (Warp's step alone, stage by stage, and its
#                options) and warp_overhead.py's rollout with those options beside jax's:
#                OUT/warp_profile.json, OUT/warp_options.json.
# First, the wheels that the GPU machine lacks are installed from .whl/ (mujoco,
# mujoco-mjx, and warp-lang: .whl/warp_lang-*.whl or WARP_WHEEL=path) into $SITE (default: a folder under TMPDIR), as
# the device-wheels tool prepares them; a machine that has them installed skips this.
# Usage: benchmarks/gpu_warp.sh OUT_DIR bench|evolve|profile [BUDGET_MIN]
set -u
OUT=${1:?out dir}; MODE=${2:?bench, evolve or profile}; BUDGET=${3:-7.5}
mkdir -p "$OUT"
SITE=${SITE:-${TMPDIR:-/var/tmp}/neuroevo-site}
export BENCH_OUT="$OUT"
if ! python3 -c "import mujoco.mjx, warp" 2>/dev/null; then
  whl=$(ls .whl/*.whl 2>/dev/null); warp_whl=${WARP_WHEEL:-}
  [ -n "$whl$warp_whl" ] || { echo "no mujoco / warp-lang installed and no wheels in .whl/" >&2; exit 2; }
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target "$SITE" $whl $warp_whl || exit 2
  export PYTHONPATH=$SITE:$PWD
fi
export PYTHONPATH=${PYTHONPATH:-$PWD}
python3 -c "import jax, mujoco, warp; print('jax', jax.__version__, jax.devices()[0].device_kind, 'mujoco', mujoco.__version__, 'warp', warp.__version__)" \
  > "$OUT/versions.txt" 2>&1 || { cat "$OUT/versions.txt" >&2; exit 2; }
nvidia-smi --query-gpu=name,memory.total --format=csv >> "$OUT/versions.txt" 2>&1
# the gpu preset's batch (static rows), episode and physics step
read -r POP TICKS DT < <(python3 -c "
import sys; sys.path.insert(0, 'benchmarks')
from common import static_rows
from neuroevo.run import config
c = config.from_preset('gpu'); print(static_rows(c), c.n_ticks, c.timestep or 0.002)")
case "$MODE" in
  bench)
    python3 benchmarks/bench_rollout.py --physics jax,warp --pops "$POP" --ticks "$TICKS" \
      --timestep "$DT" --repeats 1 --randomization none obstacle \
      --name rollout_gpu_warp_vs_jax > "$OUT/bench.txt" 2>&1
    echo "bench rc=$? $(date +%T)" >> "$OUT/versions.txt" ;;
  evolve)
    EVO_FLAGS="--physics warp ${EVO_FLAGS:-}" BENCH_POPS=0 \
      bash benchmarks/gpu_session.sh "$OUT" "$BUDGET"
    RUN=${GPU_RUN_DIR:-runs/gpu_session/gpu_run}
    python3 benchmarks/run_throughput.py "$RUN" ${BENCH_JSON:-$(ls "$OUT"/rollout_gpu_warp_vs_jax.json 2>/dev/null)} \
      > "$OUT/throughput.txt" 2>&1
    echo "evolve done $(date +%T)" >> "$OUT/versions.txt" ;;
  profile)
    python3 benchmarks/warp_profile.py --pops "$POP" --timestep "$DT" --trace \
      --name warp_profile > "$OUT/profile.txt" 2>&1
    echo "profile rc=$? $(date +%T)" >> "$OUT/versions.txt"
    python3 benchmarks/warp_overhead.py --pops "$POP" --ticks "$TICKS" --timestep "$DT" \
      --modes rollout,rollout-sorted,rollout-maxmatch64 --name warp_options > "$OUT/options.txt" 2>&1
    echo "options rc=$? $(date +%T)" >> "$OUT/versions.txt" ;;
  *) echo "MODE must be bench, evolve or profile, got $MODE" >&2; exit 2 ;;
esac
