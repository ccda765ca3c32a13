#!/usr/bin/env python3
"""Re-run LeRobot on the committed ACT parity fixtures and check they still hold.

For every case directory under the fixture root (see ``make_act_fixtures.py``), loads the checkpoint with
``ACTPolicy.from_pretrained`` and the processors with ``PolicyProcessorPipeline.from_pretrained``, runs
preprocessor -> predict_action_chunk -> postprocessor on each ``inputs_<k>.safetensors`` and compares with
``expected_<k>.safetensors["action"]``; for ``te_trace.safetensors`` it replays ``select_action`` from
``reset()``; for ``train_0.safetensors`` it reruns the deterministic VAE training forward. Prints max |delta|;
exit code 1 if any exceeds ``--tol``.

Use it after upgrading torch/LeRobot, or to verify a checkout (symlinks resolved, files intact):

    /work/venv/bin/python tools/parity/check_act_fixtures.py --root tests/fixtures/act
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.converters import (
    batch_to_transition,
    policy_action_to_transition,
    transition_to_batch,
    transition_to_policy_action,
)
from safetensors.torch import load_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_act_fixtures import lerobot_training_forward  # noqa: E402


def check_case(case_dir: Path, tol: float) -> list[str]:
    """Return failure messages for one case directory (empty when everything matches)."""
    policy = ACTPolicy.from_pretrained(case_dir)
    policy.eval()
    pre = PolicyProcessorPipeline.from_pretrained(
        case_dir, "policy_preprocessor.json", to_transition=batch_to_transition, to_output=transition_to_batch
    )
    post = PolicyProcessorPipeline.from_pretrained(
        case_dir,
        "policy_postprocessor.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    failures = []
    inputs = sorted(case_dir.glob("inputs_*.safetensors"))
    if not inputs:
        failures.append(f"{case_dir}: no inputs_*.safetensors")
    for inp in inputs:
        k = inp.stem.split("_", 1)[1]
        expected = load_file(str(case_dir / f"expected_{k}.safetensors"))["action"]
        with torch.inference_mode():
            got = post(policy.predict_action_chunk(pre(load_file(str(inp)))))[0]
        delta = (got - expected).abs().max().item()
        print(f"{case_dir.name}/{inp.name}: max |delta| = {delta:.3g}")
        if delta > tol:
            failures.append(f"{case_dir.name}/{inp.name}: max |delta| {delta:.3g} > {tol}")
    trace_file = case_dir / "te_trace.safetensors"
    if trace_file.is_file():
        trace = load_file(str(trace_file))
        obs_keys = [key for key in trace if key != "action"]
        policy.reset()
        worst = 0.0
        with torch.inference_mode():
            for t in range(trace["action"].shape[0]):
                action = post(policy.select_action(pre({key: trace[key][t] for key in obs_keys})))[0]
                worst = max(worst, (action - trace["action"][t]).abs().max().item())
        print(f"{case_dir.name}/te_trace.safetensors: max |delta| = {worst:.3g}")
        if worst > tol:
            failures.append(f"{case_dir.name}/te_trace.safetensors: max |delta| {worst:.3g} > {tol}")
    train_file = case_dir / "train_0.safetensors"
    if train_file.is_file():
        stored = load_file(str(train_file))
        raw = {k: v for k, v in stored.items() if not k.startswith("expected.")}
        raw["action_is_pad"] = raw["action_is_pad"].bool()
        got = lerobot_training_forward(policy, pre, raw)
        for key, value in got.items():
            delta = (value - stored[key]).abs().max().item()
            print(f"{case_dir.name}/train_0.safetensors {key}: max |delta| = {delta:.3g}")
            if delta > tol * max(1.0, stored[key].abs().max().item()):
                failures.append(f"{case_dir.name}/train_0.safetensors {key}: max |delta| {delta:.3g}")
    return failures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=Path("tests/fixtures/act"), help="fixture root directory")
    parser.add_argument("--tol", type=float, default=1e-5, help="max allowed |delta| on the unnormalised actions")
    args = parser.parse_args()
    cases = sorted(p.parent for p in args.root.glob("*/config.json"))
    if not cases:
        print(f"error: no case directories (*/config.json) under {args.root}")
        return 2
    failures = []
    for case_dir in cases:
        failures += check_case(case_dir, args.tol)
    for line in failures:
        print(f"FAIL {line}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
