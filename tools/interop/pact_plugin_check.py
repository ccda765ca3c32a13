#!/usr/bin/env python3
"""Run a PACT checkpoint with the LeRobot plugin (``lerobot_policy_pact``): the Python twin of ``pact policy infer``.

Subcommands; ``obs`` and ``infer`` use the observation layout of ``pact policy infer --obs``
(``observation.state`` f32 [S], ``observation.images.<cam>`` f32 [3,H,W] in [0,1], optional
``observation.environment_state`` f32 [E], and ``phase`` f32 [1]; no batch dimension):

    session --out FILE [--episode-s 3]
          writes a short unpaced sim session for ``pact record``: sessions/sim-feeding.toml with one 48x64
          camera (``top``) and episodes of --episode-s seconds
    obs   --root DATASET --checkpoint DIR --frames I [I ...] --out-prefix P
          writes P<k>.safetensors for dataset frames I (LeRobot's decoded item; phase = the frame's index in its
          episode / the checkpoint's max_episode_length, clamped to [0, 1])
    infer --checkpoint DIR --obs IN [IN ...] [--out OUT ...] [--compare PACT_OUT ...] [--tol 1e-4]
          loads the checkpoint with ``PACTPolicy.from_pretrained`` and its processor files, runs
          preprocessor -> predict_action_chunk(phase) -> postprocessor, writes ``action`` [chunk_size, A] and
          ``action_normalized``; with --compare prints max |delta| against each file's ``action`` and exits 1
          above --tol

Exit codes: 0 ok, 1 a comparison failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file


def load_plugin_policy(checkpoint: Path):
    """(policy, preprocessor, postprocessor) of a PACT checkpoint directory, in eval mode."""
    from lerobot.processor import PolicyProcessorPipeline
    from lerobot.processor.converters import (
        batch_to_transition,
        policy_action_to_transition,
        transition_to_batch,
        transition_to_policy_action,
    )
    from lerobot_policy_pact import PACTPolicy

    policy = PACTPolicy.from_pretrained(checkpoint)
    policy.eval()
    pre = PolicyProcessorPipeline.from_pretrained(
        checkpoint, "policy_preprocessor.json", to_transition=batch_to_transition, to_output=transition_to_batch
    )
    post = PolicyProcessorPipeline.from_pretrained(
        checkpoint,
        "policy_postprocessor.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return policy, pre, post


def predict(policy, pre, post, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """LeRobot's unnormalised chunk [chunk_size, A] (and the normalised one) for one observation with a phase."""
    phase = obs["phase"].reshape(-1)[:1]
    inputs = {k: v for k, v in obs.items() if k != "phase"}
    with torch.inference_mode():
        normalized = policy.predict_action_chunk(pre(inputs), phase=phase)
        action = post(normalized.clone())
    return {"action": action[0].contiguous(), "action_normalized": normalized[0].contiguous()}


def dataset_observations(root: Path, checkpoint: Path, frames: list[int]) -> list[dict[str, torch.Tensor]]:
    """Observations of the given global dataset frames, as ``pact policy infer`` reads them."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    config = json.loads((checkpoint / "config.json").read_text())
    max_len = config.get("max_episode_length") or 0
    info = json.loads((root / "meta" / "info.json").read_text())
    ds = LeRobotDataset(info.get("repo_id", "local/" + root.name), root=root)
    out = []
    for i in frames:
        item = ds[i]
        obs = {k: item[k].to(torch.float32).contiguous() for k in config["input_features"] if k in item}
        frame = int(item["frame_index"])
        phase = min(max(frame / max_len, 0.0), 1.0) if max_len > 0 else 0.0
        obs["phase"] = torch.tensor([phase], dtype=torch.float32)
        out.append(obs)
    return out


def short_session(template: str, episode_s: float) -> str:
    """sessions/sim-feeding.toml unpaced, with short episodes and only its first camera at 48x64."""
    text = template.replace("realtime = true", "realtime = false")
    text = re.sub(r"(?m)^episode_time_s = [0-9.]+", f"episode_time_s = {episode_s}", text)
    head, first, *rest = text.split("[[cameras]]")
    tail = rest[-1][rest[-1].index("\n[") + 1 :] if rest else ""
    first = re.sub(r"(?m)^width = \d+", "width = 64", re.sub(r"(?m)^height = \d+", "height = 48", first))
    return head + "[[cameras]]" + first.rstrip() + "\n\n" + tail


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    p_ses = sub.add_parser("session", help="a short one-camera sim session for pact record")
    p_ses.add_argument("--out", type=Path, required=True)
    p_ses.add_argument("--episode-s", type=float, default=3.0)
    p_obs = sub.add_parser("obs", help="observation files from dataset frames")
    p_obs.add_argument("--root", type=Path, required=True)
    p_obs.add_argument("--checkpoint", type=Path, required=True)
    p_obs.add_argument("--frames", type=int, nargs="+", required=True)
    p_obs.add_argument("--out-prefix", required=True)
    p_inf = sub.add_parser("infer", help="run the plugin on observation files")
    p_inf.add_argument("--checkpoint", type=Path, required=True)
    p_inf.add_argument("--obs", type=Path, nargs="+", required=True)
    p_inf.add_argument("--out", type=Path, nargs="*", default=[])
    p_inf.add_argument("--compare", type=Path, nargs="*", default=[])
    p_inf.add_argument("--tol", type=float, default=1e-4)
    p_inf.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()

    if args.cmd == "session":
        repo = Path(__file__).resolve().parents[2]
        args.out.write_text(short_session((repo / "sessions" / "sim-feeding.toml").read_text(), args.episode_s))
        print(f"wrote {args.out}")
        return 0
    if not (args.checkpoint / "config.json").is_file():
        print(f"error: {args.checkpoint / 'config.json'} not found")
        return 2
    if args.cmd == "obs":
        for k, obs in enumerate(dataset_observations(args.root, args.checkpoint, args.frames)):
            path = f"{args.out_prefix}{k}.safetensors"
            save_file(obs, path)
            print(f"{path}: frame {args.frames[k]}, phase {obs['phase'].item():.4f}")
        return 0

    for extra, name in ((args.out, "--out"), (args.compare, "--compare")):
        if extra and len(extra) != len(args.obs):
            print(f"error: {name} needs one file per --obs file ({len(args.obs)})")
            return 2
    torch.set_num_threads(args.threads)
    policy, pre, post = load_plugin_policy(args.checkpoint)
    worst = 0.0
    for k, path in enumerate(args.obs):
        result = predict(policy, pre, post, load_file(str(path)))
        if args.out:
            save_file(result, str(args.out[k]))
        a = result["action"]
        print(f"{path}: action {tuple(a.shape)}, range [{a.min().item():.4f}, {a.max().item():.4f}]")
        if args.compare:
            other = load_file(str(args.compare[k])).get("action")
            if other is None or tuple(other.shape) != tuple(a.shape):
                print(f"FAIL {args.compare[k]}: `action` shape {None if other is None else tuple(other.shape)}")
                return 1
            delta = (other.float() - a).abs().max().item()
            worst = max(worst, delta)
            print(f"  max |delta| vs {args.compare[k]} = {delta:.3g}")
    if args.compare:
        print(f"max |delta| over {len(args.obs)} observations = {worst:.3g} (tol {args.tol})")
        if worst > args.tol:
            print("FAIL")
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
