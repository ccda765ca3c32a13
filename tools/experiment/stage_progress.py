#!/usr/bin/env python3
"""Sub-task progress of every evaluated cell of a `pact experiment table` run.

Success is all-or-nothing; the sim also logs which sub-task stages each trial reached
(`stages_reached` in OUT/rollouts/<cell>.trials.jsonl). This prints, per task, a markdown table
with rows = dims and columns ACT, ACT+TE, PACT, PACT+TE, each cell "mean stages reached /
stages in the task (trials reaching stage 1)".

    python3 tools/experiment/stage_progress.py results > results/stage_progress.md
"""

import json
import sys
from pathlib import Path

STAGES = {
    "feeding": ["scoop_1", "feed_1", "scoop_2", "feed_2", "rest"],
    "wiping": ["contact", "half_clean", "clean", "rest"],
    "fetching": ["reach", "grasp", "lift", "place", "rest"],
}
COLUMNS = [("act", "raw", "ACT"), ("act", "te", "ACT+TE"), ("pact", "raw", "PACT"), ("pact", "te", "PACT+TE")]


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "results")
    cells = {}
    for f in sorted((out / "rollouts").glob("*.trials.jsonl")):
        task, arch, dim, te = f.name.removesuffix(".trials.jsonl").split("-")
        trials = [json.loads(line) for line in f.read_text().splitlines() if line.strip()]
        reached = [len(t["stages_reached"]) for t in trials]
        cells[(task, arch, int(dim), te)] = reached
    print("# Sub-task progress of the table run\n")
    print(f"Made by `python3 tools/experiment/stage_progress.py {out}` from the rollouts' trial logs.")
    print("Cell: mean number of stages reached per trial / stages in the task, and in brackets how")
    print("many trials completed at least the first stage.\n")
    for task, stages in STAGES.items():
        dims = sorted({d for (t, _, d, _) in cells if t == task})
        if not dims:
            continue
        print(f"### {task.capitalize()} ({' → '.join(stages)})\n")
        print("| Dim | " + " | ".join(c[2] for c in COLUMNS) + " |")
        print("|---:|" + "---:|" * len(COLUMNS))
        for d in dims:
            row = []
            for arch, te, _ in COLUMNS:
                r = cells.get((task, arch, d, te))
                if not r:
                    row.append("—")
                    continue
                mean = sum(r) / len(r)
                first = sum(1 for x in r if x >= 1)
                row.append(f"{mean:.1f}/{len(stages)} ({first}/{len(r)})")
            print(f"| {d} | " + " | ".join(row) + " |")
        print()


if __name__ == "__main__":
    main()
