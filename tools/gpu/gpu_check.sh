#!/usr/bin/env bash
# The one short run to make on a machine with an NVIDIA GPU (none was available where this was
# written: the script has only run here with DEVICE=cpu, which exercises every step on the CPU).
#   1. builds pact with --features cuda (the CUDA toolkit's nvcc on PATH; CUDA_COMPUTE_CAP set
#      when nvidia-smi cannot tell it);
#   2. parity: `pact policy infer --device $DEVICE` on every LeRobot fixture case in
#      tests/fixtures/act/ against LeRobot's committed actions (max |Δ| ≤ 1e-3);
#   3. training speed: pact's samples/s (`pact train --device $DEVICE`, ResNet18, two 96x128
#      cameras, batch 8, dims 64 and 512) next to LeRobot 0.4.4's PyTorch step on the same device
#      and model shape (tools/peer_bench/bench_lerobot_act.py --device);
#   4. the sim table's dims 256 and 512 for PACT (`pact experiment table --device $DEVICE`).
# Everything goes to OUT (default /tmp/pact-gpu): parity.json, train_speed.jsonl, table/.
#   tools/gpu/gpu_check.sh [OUT]   env: DEVICE (cuda), PYTHON (a venv with lerobot==0.4.4),
#     STEPS (table training steps, 16000), TRAIN_STEPS (timed steps, 100), DIMS (speed dims,
#     "64 512"), TABLE_DIMS (256,512), PACT (a built binary: skips the build).
# A dry run of every step on the CPU, in minutes:
#   DEVICE=cpu PACT=target/release/pact DIMS=64 TABLE_DIMS=32 STEPS=40 TRAIN_STEPS=5 tools/gpu/gpu_check.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-/tmp/pact-gpu}
device=${DEVICE:-cuda}
py=${PYTHON:-python3}
steps=${STEPS:-16000}
timed=${TRAIN_STEPS:-100}
dims=${DIMS:-64 512}
table_dims=${TABLE_DIMS:-256,512}
mkdir -p "$out"
if [ -n "${PACT:-}" ]; then
    pact=$PACT
else
    features=()
    [ "$device" = cpu ] || features=(--features cuda)
    cargo build --release --locked "${features[@]}"
    pact=target/release/pact
fi

echo "== parity on the LeRobot fixtures ($device)"
"$py" tools/gpu/fixture_parity.py --pact "$pact" --device "$device" --tol 1e-3 \
    --out "$out/parity.json"

echo "== training samples/s, pact and LeRobot ($device)"
sed -e 's/^realtime = true/realtime = false/' -e 's/^episode_time_s = .*/episode_time_s = 6.0/' \
    sessions/sim-feeding.toml > "$out/session.toml"
[ -d "$out/ds" ] || "$pact" record --session "$out/session.toml" --episodes 4 --root "$out/ds"
: > "$out/train_speed.jsonl"
for dim in $dims; do
    # The time of `timed` steps: a run of 10 + timed steps minus a run of 10 (loading and the
    # first steps' set-up cancel out).
    t() {
        local s0 s1
        s0=$(date +%s.%N)
        "$pact" train --root "$out/ds" --arch act --backbone resnet18 --dim "$dim" --batch 8 \
            --steps "$1" --save-every 0 --val-frac 0 --device "$device" --force \
            --out "$out/train-$dim" > /dev/null 2>&1
        s1=$(date +%s.%N)
        awk -v a="$s0" -v b="$s1" 'BEGIN { print b - a }'
    }
    short=$(t 10)
    long=$(t $((10 + timed)))
    awk -v d="$dim" -v n="$timed" -v s="$short" -v l="$long" -v dev="$device" 'BEGIN {
        step = (l - s) / n
        printf "{\"who\": \"pact\", \"device\": \"%s\", \"dim\": %d, \"median_step_ms\": %.1f, \"samples_per_s\": %.2f}\n", dev, d, step * 1000, 8 / step
    }' | tee -a "$out/train_speed.jsonl"
done
# LeRobot with pact train's model shape: heads as pact picks them, feed-forward 4·dim,
# 4 encoder layers, chunk 50.
for dim in $dims; do
    "$py" tools/peer_bench/bench_lerobot_act.py --device "$device" --skip sim default \
        --threads 1 --train-dims "$dim" --train-steps 20 --batch 8 --heads 8 --ff-ratio 4 \
        --chunk 50 | grep '"kind": "train"' | tee -a "$out/train_speed.jsonl"
done

echo "== the sim table's PACT cells at dims $table_dims ($device, $steps steps)"
"$pact" experiment table --dims "$table_dims" --archs pact --steps "$steps" --trials 20 --jobs 1 \
    --device "$device" --out "$out/table"
echo "done: $out/parity.json, $out/train_speed.jsonl, $out/table/table.md"
