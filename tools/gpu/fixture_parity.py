#!/usr/bin/env python3
"""``pact policy infer --device D`` on every LeRobot fixture case against LeRobot's actions.

For each case in ``tests/fixtures/act/`` (a LeRobot 0.4.4 checkpoint with ``inputs_<k>`` and
LeRobot's ``expected_<k>`` chunks, see that folder's README), runs pact on each input on the
given device and reports the largest absolute difference of the unnormalised action chunk.
Writes a JSON summary; exit 1 when a case is over ``--tol``, 2 when pact fails.

    python3 tools/gpu/fixture_parity.py --pact target/release/pact --device cuda --tol 1e-3 --out parity.json
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

FIXTURES = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "act"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pact", default="target/release/pact", help="the pact binary")
    parser.add_argument("--device", default="cuda", help="pact's --device")
    parser.add_argument("--tol", type=float, default=1e-3, help="largest allowed |pact - LeRobot|")
    parser.add_argument("--out", type=Path, default=None, help="JSON summary")
    args = parser.parse_args()
    rows = []
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for case in sorted(p for p in FIXTURES.iterdir() if (p / "model.safetensors").exists()):
            for inputs in sorted(case.glob("inputs_*.safetensors")):
                k = inputs.stem.split("_")[-1]
                out = Path(tmp) / f"{case.name}_{k}.safetensors"
                cmd = [args.pact, "policy", "infer", "--checkpoint", str(case), "--obs", str(inputs)]
                cmd += ["--out", str(out), "--device", args.device]
                run = subprocess.run(cmd, capture_output=True, text=True)
                if run.returncode != 0:
                    print(f"{case.name} input {k}: pact failed: {run.stderr.strip()}", file=sys.stderr)
                    return 2
                got = load_file(str(out))["action"].astype(np.float64)
                want = load_file(str(case / f"expected_{k}.safetensors"))["action"].astype(np.float64)
                diff = float(np.abs(got.reshape(want.shape) - want).max())
                worst = max(worst, diff)
                rows.append({"case": case.name, "input": int(k), "max_abs_diff": diff})
                print(f"{case.name} input {k}: max |Δ| = {diff:.2e}")
    summary = {"device": args.device, "tol": args.tol, "worst": worst, "ok": worst <= args.tol, "cases": rows}
    if args.out is not None:
        args.out.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"worst max |Δ| = {worst:.2e} (tolerance {args.tol:g}) on {args.device}")
    return 0 if worst <= args.tol else 1


if __name__ == "__main__":
    sys.exit(main())
