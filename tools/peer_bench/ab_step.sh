#!/bin/bash
# Two pact builds alternating A B B A on one `pact policy latency` configuration, ROUNDS times;
# one line per run: build, median ms, min ms. One thread on core 1 by default; T=2 CORES=0,1
# for two threads. STEPS (default 60) control steps per run.
#   tools/peer_bench/ab_step.sh CHECKPOINT_DIR ROUNDS PACT_A PACT_B
set -euo pipefail
ck=$1 n=$2 a=$3 b=$4
t=${T:-1} cores=${CORES:-1} steps=${STEPS:-60}
for _ in $(seq 1 "$n"); do
  for p in "$a" "$b" "$b" "$a"; do
    printf "%-16s " "$(basename "$p")"
    RAYON_NUM_THREADS=$t taskset -c "$cores" "$p" policy latency --checkpoint "$ck" --steps "$steps" \
      --threads "$t" --json | tail -1 |
      python3 -c "import json,sys; d=json.load(sys.stdin); print(round(d['median_ms'],2), round(d['min_ms'],2))"
  done
done
