#!/bin/bash
# Two builds of a criterion benchmark binary alternating A B B A, ROUNDS times, on the
# benchmarks FILTER selects; one line per run: binary, then each benchmark's median estimate.
# One thread on core 1 by default; T=2 CORES=0,1 for two threads; MT measurement seconds.
#   tools/peer_bench/ab_criterion.sh FILTER ROUNDS BENCH_A BENCH_B
set -euo pipefail
f=$1 n=$2 a=$3 b=$4
for _ in $(seq 1 "$n"); do
  for x in "$a" "$b" "$b" "$a"; do
    printf "%-16s " "$(basename "$x")"
    RAYON_NUM_THREADS=${T:-1} taskset -c "${CORES:-1}" "$x" --bench "$f" --warm-up-time 0.3 \
      --measurement-time "${MT:-1}" --noplot 2>&1 | grep -E "^ +time:" | grep -v "%" |
      awk '{printf "%s%s ", $4, $5}'
    echo
  done
done
