#!/usr/bin/env python3
"""Run LeRobot's ACT on one observation file: the Python twin of ``pact policy infer``.

Loads any ACT checkpoint directory (one written by LeRobot, or one written by pact's trainer, which must load in
LeRobot unchanged) with ``ACTPolicy.from_pretrained`` and its processors, reads an observation safetensors file
with the same layout as ``pact policy infer --obs`` (``observation.state`` f32 [S], ``observation.images.<cam>``
f32 [3,H,W] in [0,1], optional ``observation.environment_state`` f32 [E]; no batch dimension), runs
preprocessor -> ``predict_action_chunk`` -> postprocessor in eval mode, and writes ``action`` f32
[chunk_size, A] (unnormalised) and ``action_normalized`` to the output safetensors file.

With ``--compare FILE`` it also loads ``action`` from FILE (for example what ``pact policy infer`` wrote for the
same observation), prints max |delta| and exits 1 when it exceeds ``--tol``.

    /work/venv/bin/python tools/parity/run_lerobot_act.py --checkpoint DIR --obs IN.safetensors \
        --out OUT.safetensors [--compare RUST_OUT.safetensors --tol 1e-4]
"""

from __future__ import annotations

import argparse
import json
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
from safetensors.torch import load_file, save_file


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, required=True, help="checkpoint directory (config.json, ...)")
    parser.add_argument("--obs", type=Path, required=True, help="observation safetensors (unbatched)")
    parser.add_argument("--out", type=Path, default=None, help="where to write action / action_normalized")
    parser.add_argument("--compare", type=Path, default=None, help="safetensors with an `action` to compare with")
    parser.add_argument("--tol", type=float, default=1e-4, help="max |delta| accepted by --compare")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()

    for path, what in ((args.checkpoint / "config.json", "checkpoint config"), (args.obs, "observation file")):
        if not path.is_file():
            print(f"error: {what} {path} not found")
            return 2
    config = json.loads((args.checkpoint / "config.json").read_text())
    if config.get("type") != "act":
        kind = config.get("type")
        print(f"error: {args.checkpoint / 'config.json'} has type {kind!r}; LeRobot can run only 'act' checkpoints")
        return 2

    torch.set_num_threads(args.threads)
    policy = ACTPolicy.from_pretrained(args.checkpoint)
    policy.eval()
    pre = PolicyProcessorPipeline.from_pretrained(
        args.checkpoint, "policy_preprocessor.json", to_transition=batch_to_transition, to_output=transition_to_batch
    )
    post = PolicyProcessorPipeline.from_pretrained(
        args.checkpoint,
        "policy_postprocessor.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    obs = load_file(str(args.obs))
    missing = [k for k in config.get("input_features", {}) if k not in obs]
    if missing:
        print(f"error: {args.obs} lacks {', '.join(missing)} (required by {args.checkpoint / 'config.json'})")
        return 2
    with torch.inference_mode():
        normalized = policy.predict_action_chunk(pre(obs))
        action = post(normalized.clone())
    result = {"action": action[0].contiguous(), "action_normalized": normalized[0].contiguous()}
    if args.out is not None:
        save_file(result, str(args.out))
    print(f"action {tuple(result['action'].shape)}, range [{action.min().item():.4f}, {action.max().item():.4f}]")

    if args.compare is not None:
        other = load_file(str(args.compare)).get("action")
        if other is None or tuple(other.shape) != tuple(result["action"].shape):
            shape = None if other is None else tuple(other.shape)
            print(f"FAIL {args.compare}: `action` shape {shape}, expected {tuple(result['action'].shape)}")
            return 1
        delta = (other.float() - result["action"]).abs().max().item()
        print(f"max |delta| vs {args.compare} = {delta:.3g} (tol {args.tol})")
        if delta > args.tol:
            print("FAIL")
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
