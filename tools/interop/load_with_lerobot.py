#!/usr/bin/env python3
"""Check that LeRobot 0.4.4 can load a dataset directory and decode every item.

Loads ``LeRobotDataset(repo_id, root=DIR)`` (local only, the Hub is never contacted), compares the number of
episodes and frames with the expected values when they are given, then decodes every item (``ds[i]`` for all i,
which reads the parquet rows and decodes the PNG or video frames) and checks, for every camera, that the image is
a float32 CHW tensor in [0, 1] whose size is the one declared in ``meta/info.json`` (or ``--image-size``).
It also checks that ``index``, ``episode_index``, ``frame_index`` and ``timestamp = frame_index / fps`` are
consistent with the episode table.

With ``--train-steps N`` it then trains a tiny ACT for N steps with LeRobot's own training setup (features from
the dataset, action chunks via delta timestamps, stats.json), which must produce finite losses.

Prints one summary per camera (size and number of frames decoded) and one line per failure; the exit code is
0 when everything passed, 1 when a check failed, 2 when the dataset could not be loaded at all.

Usage:

    /work/venv/bin/python tools/interop/load_with_lerobot.py DIR [--episodes N] [--frames N]
        [--fps F] [--image-size KEY=HxW ...] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import traceback
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # local datasets only


def parse_size(text: str) -> tuple[str, tuple[int, int]]:
    """Parse ``observation.images.front=480x640`` into (key, (H, W))."""
    try:
        key, size = text.split("=", 1)
        h, w = size.lower().split("x", 1)
        return key, (int(h), int(w))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected KEY=HxW, got {text!r}") from err


def train_tiny_act(root: Path, repo_id: str, ds, steps: int, video_backend: str | None) -> list[float]:
    """Train a tiny LeRobot ACT on the dataset for a few steps, the way ``lerobot-train`` sets it up.

    Policy features come from ``dataset_to_policy_features`` (outputs = ACTION-typed features, inputs = the
    rest), action chunks from ``resolve_delta_timestamps`` (padding past episode ends), statistics from
    ``meta/stats.json`` with LeRobot's ImageNet override for cameras. Returns the loss of every step.
    """
    import torch
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.factory import IMAGENET_STATS, resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.utils import dataset_to_policy_features
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.act.processor_act import make_act_pre_post_processors

    features = dataset_to_policy_features(ds.meta.features)
    outputs = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
    inputs = {k: f for k, f in features.items() if k not in outputs}
    shortest = min(int(ds.meta.episodes[i]["length"]) for i in range(ds.meta.total_episodes))
    chunk = max(1, min(10, shortest))
    cfg = ACTConfig(
        input_features=inputs,
        output_features=outputs,
        dim_model=32,
        n_heads=4,
        dim_feedforward=64,
        n_encoder_layers=1,
        n_vae_encoder_layers=1,
        latent_dim=8,
        chunk_size=chunk,
        n_action_steps=chunk,
        pretrained_backbone_weights=None,
        device="cpu",
        push_to_hub=False,
    )
    stats = {k: dict(v) for k, v in ds.meta.stats.items()}
    for key in ds.meta.camera_keys:
        for stat, values in IMAGENET_STATS.items():
            stats.setdefault(key, {})[stat] = torch.tensor(values, dtype=torch.float32)
    torch.manual_seed(0)
    policy = ACTPolicy(cfg)
    policy.train()
    pre, _post = make_act_pre_post_processors(cfg, dataset_stats=stats)
    train_ds = LeRobotDataset(
        repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, ds.meta), video_backend=video_backend
    )
    loader = torch.utils.data.DataLoader(train_ds, batch_size=min(4, len(train_ds)), shuffle=True, drop_last=True)
    optimizer = cfg.get_optimizer_preset().build(policy.get_optim_params())
    losses: list[float] = []
    while len(losses) < steps:
        for batch in loader:
            loss, _ = policy.forward(pre(batch))
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
            optimizer.step()
            losses.append(loss.item())
            if len(losses) >= steps:
                break
    return losses


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", type=Path, help="dataset directory (the one holding meta/, data/, videos/)")
    parser.add_argument("--repo-id", default=None, help="repo id to pass to LeRobot (default: local/<dir name>)")
    parser.add_argument("--episodes", type=int, default=None, help="expected number of episodes")
    parser.add_argument("--frames", type=int, default=None, help="expected number of frames")
    parser.add_argument("--fps", type=int, default=None, help="expected fps")
    parser.add_argument(
        "--image-size",
        type=parse_size,
        action="append",
        default=[],
        metavar="KEY=HxW",
        help="expected decoded size of a camera (repeatable); default: the shape in meta/info.json",
    )
    parser.add_argument("--video-backend", default=None, help="LeRobot video backend (default: LeRobot's choice)")
    parser.add_argument(
        "--train-steps",
        type=int,
        default=0,
        metavar="N",
        help="also train a tiny LeRobot ACT for N optimizer steps on the dataset (proves LeRobot can train on it)",
    )
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    args = parser.parse_args()

    if not (args.root / "meta" / "info.json").is_file():
        print(f"error: {args.root / 'meta' / 'info.json'} not found; is {args.root} a LeRobot dataset?")
        return 2

    import torch  # imported late so that --help is fast
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    repo_id = args.repo_id or f"local/{args.root.resolve().name}"
    try:
        ds = LeRobotDataset(repo_id, root=args.root, video_backend=args.video_backend)
    except Exception:  # noqa: BLE001 - report any loader failure and exit non-zero
        print(f"error: LeRobotDataset({repo_id!r}, root={str(args.root)!r}) failed:")
        traceback.print_exc(file=sys.stdout)
        return 2

    failures: list[str] = []

    def expect(name: str, got, want) -> None:
        if want is not None and got != want:
            failures.append(f"{name}: LeRobot reports {got}, expected {want}")

    expect("episodes", ds.num_episodes, args.episodes)
    expect("frames", ds.num_frames, args.frames)
    expect("fps", ds.fps, args.fps)
    expect("meta.total_frames vs rows", ds.meta.total_frames, ds.num_frames)

    # Expected image sizes: from info.json (shape is [H, W, C] for image/video features), overridden by args.
    sizes: dict[str, tuple[int, int]] = {}
    for key in ds.meta.camera_keys:
        shape = ds.features[key]["shape"]
        names = ds.features[key].get("names") or []
        if list(names)[:1] == ["channels"]:
            sizes[key] = (int(shape[1]), int(shape[2]))
        else:
            sizes[key] = (int(shape[0]), int(shape[1]))
    for key, hw in args.image_size:
        if key not in sizes:
            failures.append(f"--image-size {key}: no such camera (cameras: {', '.join(sizes) or 'none'})")
        sizes[key] = hw

    # Episode table: global row ranges, used to check the per-item indices.
    episode_ranges = {}
    for i in range(ds.meta.total_episodes):
        ep = ds.meta.episodes[i]
        episode_ranges[int(ep["episode_index"])] = (int(ep["dataset_from_index"]), int(ep["dataset_to_index"]))

    decoded = {key: 0 for key in ds.meta.camera_keys}
    seen_sizes: dict[str, set] = {key: set() for key in ds.meta.camera_keys}
    for i in range(len(ds)):
        try:
            item = ds[i]
        except Exception as err:  # noqa: BLE001 - a decode failure is a test failure, keep going
            failures.append(f"item {i}: decoding failed: {type(err).__name__}: {err}")
            continue
        ep_idx = int(item["episode_index"])
        frame_idx = int(item["frame_index"])
        if int(item["index"]) != i:
            failures.append(f"item {i}: index column is {int(item['index'])}")
        if ep_idx not in episode_ranges:
            failures.append(f"item {i}: episode_index {ep_idx} not in meta/episodes")
        else:
            start, end = episode_ranges[ep_idx]
            if not (start <= i < end) or frame_idx != i - start:
                failures.append(f"item {i}: episode {ep_idx} frame {frame_idx} outside rows [{start}, {end})")
        ts = float(item["timestamp"])
        if abs(ts - frame_idx / ds.fps) > 1e-4:
            failures.append(f"item {i}: timestamp {ts} != frame_index/fps = {frame_idx / ds.fps}")
        if not isinstance(item.get("task"), str):
            failures.append(f"item {i}: task is {item.get('task')!r}, not a string")
        for key in ds.meta.camera_keys:
            img = item[key]
            if not isinstance(img, torch.Tensor) or img.dim() != 3 or img.shape[0] != 3:
                failures.append(f"item {i} {key}: not a 3xHxW tensor ({getattr(img, 'shape', type(img))})")
                continue
            hw = (int(img.shape[1]), int(img.shape[2]))
            seen_sizes[key].add(hw)
            if hw != sizes[key]:
                failures.append(f"item {i} {key}: decoded {hw[0]}x{hw[1]}, expected {sizes[key][0]}x{sizes[key][1]}")
            if img.dtype != torch.float32 or float(img.min()) < 0.0 or float(img.max()) > 1.0:
                failures.append(f"item {i} {key}: dtype {img.dtype}, range [{float(img.min())}, {float(img.max())}]")
            decoded[key] += 1

    train_losses: list[float] = []
    if args.train_steps > 0 and not failures:
        try:
            train_losses = train_tiny_act(args.root, repo_id, ds, args.train_steps, args.video_backend)
        except Exception as err:  # noqa: BLE001 - report and fail
            traceback.print_exc(file=sys.stdout)
            failures.append(f"training a tiny ACT failed: {type(err).__name__}: {err}")
        if train_losses and not all(math.isfinite(v) for v in train_losses):
            failures.append(f"training produced non-finite losses: {train_losses}")

    summary = {
        "root": str(args.root),
        "episodes": ds.num_episodes,
        "frames": ds.num_frames,
        "fps": ds.fps,
        "tasks": [str(t) for t in ds.meta.tasks.index],
        "cameras": {
            key: {
                "sizes": sorted(f"{h}x{w}" for h, w in seen_sizes[key]),
                "decoded": decoded[key],
                "video": key in ds.meta.video_keys,
            }
            for key in ds.meta.camera_keys
        },
        "train_losses": [round(v, 5) for v in train_losses],
        "failures": len(failures),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{args.root}: {ds.num_episodes} episodes, {ds.num_frames} frames at {ds.fps} fps")
        for key, cam in summary["cameras"].items():
            kind = "video" if cam["video"] else "image"
            print(f"  {key} ({kind}): {', '.join(cam['sizes']) or '-'}, {cam['decoded']} frames decoded")
        if train_losses:
            print(f"  trained a tiny ACT for {len(train_losses)} steps, losses {[round(v, 4) for v in train_losses]}")
    for line in failures:
        print(f"FAIL {line}")
    if not failures and not args.json:
        print("OK")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
