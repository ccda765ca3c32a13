#!/usr/bin/env python3
"""pact's per-step training log next to LeRobot's on the same data and settings.

Reads pact's ``OUT/train_log.jsonl`` (``pact train``) and one or more JSON files from
``lerobot_train_curve.py`` and prints a Markdown table of loss, L1 and KL at chosen steps and
averaged over windows. LeRobot's terms are taken with pact's L1 denominator (valid action
elements only: ``l1_valid``, ``loss_valid``) so the columns compare like for like.

    python3 tools/parity/compare_train_logs.py --pact OUT/train_log.jsonl \
        --lerobot curve_s0.json curve_s1.json [--steps 1,10,50,100,200,300] [--window 50]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path


def pact_rows(path: Path) -> dict[int, dict]:
    rows = {}
    for line in path.read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            rows[r["step"]] = {"loss": r["loss"], "l1": r["l1"], "kl": r["kl"]}
    return rows


def lerobot_rows(path: Path) -> dict[int, dict]:
    d = json.loads(path.read_text())
    return {
        r["step"]: {"loss": r.get("loss_valid", r["loss"]), "l1": r.get("l1_valid", r["l1"]), "kl": r["kl"]}
        for r in d["steps"]
    }


def cell(rows: dict[int, dict], lo: int, hi: int, key: str) -> str:
    vals = [rows[s][key] for s in range(lo, hi + 1) if s in rows]
    return f"{statistics.fmean(vals):.4g}" if vals else "-"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pact", type=Path, required=True, help="pact's train_log.jsonl")
    ap.add_argument("--lerobot", type=Path, nargs="+", required=True, help="lerobot_train_curve.py JSON files")
    ap.add_argument("--steps", default="1,10,50,100,200,300", help="single steps to show")
    ap.add_argument("--window", type=int, default=50, help="width of the averaged windows")
    args = ap.parse_args()
    runs = [("pact", pact_rows(args.pact))] + [(f"LeRobot {p.stem}", lerobot_rows(p)) for p in args.lerobot]
    last = max(max(r) for _, r in runs)
    spans = [(s, s) for s in (int(x) for x in args.steps.split(","))]
    spans += [(a + 1, min(a + args.window, last)) for a in range(0, last, args.window)]
    header = "| steps | " + " | ".join(f"{name} loss / L1 / KL" for name, _ in runs) + " |"
    print(header)
    print("|---:|" + "---:|" * len(runs))
    for lo, hi in spans:
        label = f"{lo}" if lo == hi else f"{lo}–{hi} (mean)"
        cells = [" / ".join(cell(rows, lo, hi, k) for k in ("loss", "l1", "kl")) for _, rows in runs]
        print(f"| {label} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
