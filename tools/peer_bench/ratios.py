#!/usr/bin/env python3
"""Per-slot ratios of a pairs.sh output: pact / LeRobot (and pact / pact-base when present).

python3 tools/peer_bench/ratios.py OUT.jsonl
"""

import json
import os
import sys


def config_of(side, r):
    if side == "lerobot":
        return f"{r['config']} d{r['dim']}"
    name = os.path.basename(r["checkpoint"].rstrip("/"))  # sim_d512 / default_d512
    kind, dim = name.split("_d")
    return f"{kind} d{dim}"


def main(path):
    slots = {}
    with open(path) as f:
        for line in f:
            row = json.loads(line)
            r = row["r"]
            key = (row["rep"], config_of(row["side"], r))
            slots.setdefault(key, {})[row["side"]] = r["median_ms"]
    print(
        f"{'rep':>3} {'config':<13} {'base ms':>9} {'pact ms':>9} {'LeRobot ms':>10} "
        f"{'pact/base':>9} {'pact/LeRobot':>12}"
    )

    def order(kv):
        return (kv[0][0], kv[0][1].startswith("default"), int(kv[0][1].split(" d")[1]))

    for (rep, cfg), s in sorted(slots.items(), key=order):
        base, pact, lr = s.get("pact-base"), s.get("pact"), s.get("lerobot")

        def fmt(v, w=9):
            return f"{v:{w}.1f}" if v is not None else f"{'-':>{w}}"

        rb = f"{pact / base:9.2f}" if base and pact else f"{'-':>9}"
        rl = f"{pact / lr:12.2f}" if lr and pact else f"{'-':>12}"
        print(f"{rep:>3} {cfg:<13} {fmt(base)} {fmt(pact)} {fmt(lr, 10)} {rb} {rl}")


if __name__ == "__main__":
    main(sys.argv[1])
