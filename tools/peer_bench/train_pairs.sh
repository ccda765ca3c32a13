#!/usr/bin/env bash
# Training throughput side by side: pact's criterion bench and LeRobot's PyTorch ACT on the same
# model (ACT, ResNet18, two 96x128 cameras, batch 8, chunk 100), alternating per dim, ROUNDS
# times. By default one thread on core 1; THREADS=2 CORES=0,1 runs both sides on both cores.
#
#   PYTHON=venv/bin/python tools/peer_bench/train_pairs.sh BENCH_BINARY [ROUNDS] [DIMS...]
#
# BENCH_BINARY is the policy benchmark executable (`cargo bench --bench policy --no-run` prints its
# path). Output: criterion's `time:` line for pact (seconds per step of 8 samples) and LeRobot's
# JSON line (median_step_ms, samples_per_s).
set -euo pipefail
bench=${1:?usage: train_pairs.sh BENCH_BINARY [ROUNDS] [DIMS...]}
rounds=${2:-2}
shift $(( $# > 1 ? 2 : 1 ))
dims=("$@")
[ ${#dims[@]} -eq 0 ] && dims=(32 512)
python=${PYTHON:-python3}
threads=${THREADS:-1} cores=${CORES:-1}
here=$(cd "$(dirname "$0")" && pwd)
for round in $(seq 1 "$rounds"); do
  for dim in "${dims[@]}"; do
    echo "== round $round pact act/$dim"
    RAYON_NUM_THREADS=$threads taskset -c "$cores" "$bench" --bench "train_step/sim_2x96x128_resnet18_batch8/act/$dim\$" 2>&1 \
      | grep -E "time:|thrpt:"
    echo "== round $round lerobot $dim"
    OMP_NUM_THREADS=$threads taskset -c "$cores" "$python" "$here/bench_lerobot_act.py" --threads "$threads" --skip sim default \
      --train-dims "$dim" --train-steps 6 2>&1 | grep -E '^\{' | tail -1
  done
done
