#!/usr/bin/env bash
# Robust tuning on one GPU (MJX rollouts, MuJoCo Warp physics), ready for the device tool:
#   benchmarks/gpu_tune.sh OUT VARIANT
# runs experiments/tune.py for VARIANT into OUT/VARIANT.{json,cpp,history.json,history.png}
# (log OUT/VARIANT.log) in the foreground: one variant takes about 7 minutes on one H200
# (150 iterations of 2.4 s, the compilation, the speed protocol before / after and the
# plausible changes), so one device call (at most 10 minutes) holds one variant; a
# process left running in the background does not survive the end of a call.
# Every variant: domain randomisation of every episode (DEFAULT_RANGES, the first robot
# nominal), 16 robots per candidate (common random numbers, one rollout of 4,096 rows an
# iteration), 256 candidates, 150 ES iterations, sigma 0.04, lr 0.02 cosine to 0.005,
# drift weight 3 (the showcase's own tuning settings,
# experiments/results/ers7_tuned.history.json), ES seed 0.
#   tuned-k1   from experiments/results/ers7_tuned.json, score mean - 1 std
#   cpu-k1     from experiments/results/ers7_cpu_tuned.json, score mean - 1 std
#   tuned-k05  from experiments/results/ers7_tuned.json, score mean - 0.5 std
#   cpu-k1-wide  as cpu-k1, with the no-load speed drawn x0.8-1.2 and kp x0.5-1.5: the
#              ranges then hold every single change of the robustness report
#   ball       experiments/results/ers7_ball.json on its follow-ball task (nominal robot,
#              no randomisation): 16 episodes of 8 s a candidate, 256 candidates, 150
#              iterations, sigma 0.2, lr 0.1 cosine to 0.02 (the CPU tuning of
#              ers7_ball_tuned.json, with more episodes and candidates)
# The wheels (mujoco, mujoco-mjx, warp-lang) must be installed first (device-wheels).
set -u
OUT=${1:?out dir}; V=${2:?variant}
mkdir -p "$OUT"
case "$V" in
  tuned-k1)  ARGS="experiments/results/ers7_tuned.json --score-k 1" ;;
  cpu-k1)    ARGS="experiments/results/ers7_cpu_tuned.json --score-k 1" ;;
  tuned-k05) ARGS="experiments/results/ers7_tuned.json --score-k 0.5" ;;
  cpu-k1-wide) ARGS="experiments/results/ers7_cpu_tuned.json --score-k 1 --dr-range speed=0.8,1.2 --dr-range kp=0.5,1.5" ;;
  ball) ARGS="experiments/results/ers7_ball.json" ;;
  *) echo "unknown variant $V (tuned-k1, cpu-k1, tuned-k05, cpu-k1-wide, ball)" >&2; exit 2 ;;
esac
if [ "$V" = ball ]; then
  SETTINGS="--tune-episode-s 8 --noise 0.02 --tune-sigma 0.2 --tune-lr 0.1 --lr-final 0.02"
else
  SETTINGS="--dr --dr-nominal --tune-sigma 0.04 --tune-lr 0.02 --lr-final 0.005 --drift-weight 3.0 --trials 10"
fi
nvidia-smi --query-gpu=name,memory.total --format=csv > "$OUT/gpu.csv" 2>&1
python3 experiments/tune.py $ARGS --out "$OUT/$V.json" --tune-pop 256 --episodes 16 \
  --tune-iterations 150 $SETTINGS --seed 0 --backend mjx --physics warp 2>&1 \
  | grep -v "^Module " > "$OUT/$V.log"
rc=${PIPESTATUS[0]}
tail -3 "$OUT/$V.log"
exit "$rc"
