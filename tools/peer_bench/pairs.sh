#!/bin/bash
# Side-by-side inference timing, pact vs LeRobot 0.4.4, on LeRobot's own checkpoints:
# for every configuration one pact measurement then one LeRobot measurement, both pinned to
# the same cores with the same thread count, so each ratio compares numbers taken in the same
# minute.
#   tools/peer_bench/pairs.sh PACT_BINARY CHECKPOINTS_DIR OUT.jsonl [REPS]
# CHECKPOINTS_DIR comes from `python tools/peer_bench/bench_lerobot_act.py --save-checkpoints DIR`.
# PYTHON (default: python3) must have lerobot==0.4.4. By default both sides run one thread on
# core 1; THREADS=2 CORES=0,1 runs both with two threads on both cores.
# BASE_PACT, if set, is an older pact binary measured first in each slot (side "pact-base"),
# so a change is seen against both its predecessor and LeRobot in the same minutes.
set -euo pipefail
pact=$1 ck=$2 out=$3 reps=${4:-1}
py=${PYTHON:-python3} core=${CORES:-${CORE:-1}} t=${THREADS:-1} base=${BASE_PACT:-}
here=$(cd "$(dirname "$0")" && pwd)
export RAYON_NUM_THREADS=$t OMP_NUM_THREADS=$t
line() { echo "{\"side\":\"$1\",\"rep\":$rep,\"load\":\"$(cut -d' ' -f1 /proc/loadavg)\",\"r\":$2}" >>"$out"; }
for rep in $(seq 1 "$reps"); do
  for d in 32 64 128 256 512; do
    [ -n "$base" ] && line pact-base "$(taskset -c "$core" "$base" policy latency --checkpoint "$ck/sim_d$d" --steps 50 --threads "$t" --json | tail -1)"
    line pact "$(taskset -c "$core" "$pact" policy latency --checkpoint "$ck/sim_d$d" --steps 50 --threads "$t" --json | tail -1)"
    line lerobot "$(taskset -c "$core" "$py" "$here/bench_lerobot_act.py" --threads "$t" --dims "$d" --steps 50 --skip default train 2>/dev/null | grep select_action | tail -1)"
  done
  [ -n "$base" ] && line pact-base "$(taskset -c "$core" "$base" policy latency --checkpoint "$ck/default_d512" --steps 7 --threads "$t" --json | tail -1)"
  line pact "$(taskset -c "$core" "$pact" policy latency --checkpoint "$ck/default_d512" --steps 7 --threads "$t" --json | tail -1)"
  line lerobot "$(taskset -c "$core" "$py" "$here/bench_lerobot_act.py" --threads "$t" --default-steps 7 --skip sim train 2>/dev/null | grep select_action | tail -1)"
done
