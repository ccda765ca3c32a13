#!/usr/bin/env python3
"""Shares of a profile by the innermost pact frames.

    perf record -F 200 --call-graph dwarf,32768 -o perf.data <command>
    perf script -i perf.data > perf.txt
    python3 tools/profile/frames.py perf.txt 'Trainer::step' [DEPTH]

Keeps the samples whose stack contains ROOT (a substring of a frame), and counts each under
its DEPTH innermost pact frames (closures and the f32-slice helpers skipped), as a
percentage of those samples. With --below PATTERN it instead counts, for the samples whose
innermost pact frame contains PATTERN, the four frames under it (candle's or libc's work).
"""

import collections
import re
import sys


def samples(path):
    cur = []
    for line in open(path, errors="replace"):
        line = line.rstrip("\n")
        if not line.strip():
            if cur:
                yield cur
            cur = []
            continue
        if line.startswith((" ", "\t")):
            parts = line.strip().split(" ", 1)
            if len(parts) == 2:
                cur.append(re.sub(r"\+0x[0-9a-f]+ .*", "", parts[1]))
        else:
            cur = []
    if cur:
        yield cur


def pact_frames(stack):
    return [f for f in stack if "pact::" in f and "closure" not in f and "with_tensor" not in f]


def main(argv):
    below = None
    if "--below" in argv:
        i = argv.index("--below")
        below = argv[i + 1]
        argv = argv[:i] + argv[i + 2 :]
    path, root = argv[1], argv[2]
    depth = int(argv[3]) if len(argv) > 3 else 2
    kept = [s for s in samples(path) if any(root in f for f in s)]
    if not kept:
        sys.exit(f"no sample has a frame containing {root!r}")
    counts = collections.Counter()
    for s in kept:
        p = pact_frames(s)
        if below is None:
            counts[" < ".join(x.replace("pact::policy::act::", "")[:60] for x in p[:depth])] += 1
        elif p and below in p[0]:
            i = s.index(p[0])
            counts[" < ".join(x[:70] for x in s[max(0, i - 4) : i])] += 1
    print(f"{len(kept)} samples under {root}")
    for key, n in counts.most_common(40):
        print(f"{100 * n / len(kept):5.1f} {key}")


if __name__ == "__main__":
    main(sys.argv)
