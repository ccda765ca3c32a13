#!/usr/bin/env python3
"""How much does an ACT checkpoint use its cameras? LeRobot's loss with real vs zeroed backbone feature maps.

Loads an ACT checkpoint (written by LeRobot, or by pact's trainer, which LeRobot loads unchanged) with
``ACTPolicy.from_pretrained(DIR)`` and its ``policy_preprocessor.json``, reads a LeRobotDataset with
``LeRobotDataset(repo_id, root=DATASET_DIR)`` (action chunks from LeRobot's ``resolve_delta_timestamps``, padded
past episode ends), and evaluates N frames (evenly spaced over the chosen episodes) twice:

* ``real``: as the checkpoint sees them;
* ``zero``: with the ResNet's output (``model.backbone``'s ``feature_map``, before the 1x1 projection) replaced by
  zeros through a forward hook, so every image token is the projection's bias plus its 2-D sine position.

For each it reports LeRobot's training loss terms, computed the way ``ACTPolicy.forward`` does (VAE encoder on,
``l1_loss`` = LeRobot 0.4.4's masked L1 averaged over *all* chunk elements, ``kld_loss``,
``loss = l1 + kl_weight * kld``) but without dropout: every submodule is in eval mode and only the ``ACT`` module's
``training`` flag is set, which is what routes LeRobot through the VAE encoder. The VAE's latent sample uses
``torch.randn_like``; the generator is reseeded with ``--seed`` before each pass so both passes draw the same
noise. Also reported: ``l1_valid`` (the same L1 divided by the valid elements only, pact's and LeRobot >= 0.6's
denominator) and ``l1_infer`` / ``l1_infer_valid`` (the deployed prediction: latent 0, full eval mode);
``l1_infer_pact_val`` is pact's validation-loss definition (each batch's valid-only L1, averaged over samples).
``feature_map_rms`` is the RMS of the backbone's own output, measured before the hook zeroes it (so the same in
both passes): a check that the real maps are not already near zero.

    /work/venv/bin/python tools/parity/feature_map_ablation.py --checkpoint DIR --root DATASET_DIR \
        [--episodes 0 1 ...] [--frames 64] [--batch 8] [--seed 0] [--json]

Exit code 0 on success, 2 when the checkpoint or dataset cannot be used.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # local files only


def pick_frames(ranges: list[tuple[int, int]], n: int) -> list[int]:
    """n dataset rows evenly spaced over the concatenated row ranges (all rows when there are fewer)."""
    rows = [i for a, b in ranges for i in range(a, b)]
    if n <= 0 or n >= len(rows):
        return rows
    return [rows[k * len(rows) // n] for k in range(n)]


def evaluate(policy, pre, ds, indices: list[int], batch_size: int, seed: int, zero_features: bool) -> dict:
    """LeRobot's loss terms (VAE path, no dropout) and the deployed L1 over the given dataset rows."""
    import torch
    import torch.nn.functional as F
    from lerobot.utils.constants import ACTION, OBS_IMAGES

    cfg = policy.config
    handles = []
    fm_sq = [0.0, 0]

    def record_fm(_module, _inputs, output):
        fm = output["feature_map"]
        fm_sq[0] += float(fm.double().pow(2).sum())
        fm_sq[1] += fm.numel()
        if zero_features:
            return {**output, "feature_map": torch.zeros_like(fm)}
        return None

    if getattr(policy.model, "backbone", None) is not None:
        handles.append(policy.model.backbone.register_forward_hook(record_fm))
    sums = {
        "l1": 0.0,
        "kld": 0.0,
        "l1_valid_num": 0.0,
        "valid": 0.0,
        "l1_infer": 0.0,
        "l1_infer_valid_num": 0.0,
        "l1_infer_batch_valid": 0.0,
    }
    elements = 0
    samples = 0
    torch.manual_seed(seed)
    try:
        with torch.no_grad():
            for start in range(0, len(indices), batch_size):
                items = [ds[i] for i in indices[start : start + batch_size]]
                batch = torch.utils.data.default_collate(items)
                batch = pre(batch)
                model_batch = dict(batch)
                if cfg.image_features:
                    model_batch[OBS_IMAGES] = [batch[k] for k in cfg.image_features]
                target = batch[ACTION]
                valid = (~batch["action_is_pad"]).unsqueeze(-1).to(target.dtype).expand_as(target)
                b = target.shape[0]

                # Training path without dropout: submodules in eval, the ACT module "training" (VAE on).
                policy.eval()
                policy.model.training = True
                actions_hat, (mu, log_sigma_x2) = policy.model(model_batch)
                policy.model.training = False
                err = F.l1_loss(target, actions_hat, reduction="none") * valid
                sums["l1"] += float(err.mean()) * b
                sums["l1_valid_num"] += float(err.sum())
                sums["valid"] += float(valid.sum())
                if cfg.use_vae:
                    kld = (-0.5 * (1 + log_sigma_x2 - mu.pow(2) - log_sigma_x2.exp())).sum(-1).mean()
                    sums["kld"] += float(kld) * b

                # Deployed prediction (latent 0).
                pred = policy.model(model_batch)[0]
                err = F.l1_loss(target, pred, reduction="none") * valid
                sums["l1_infer"] += float(err.mean()) * b
                sums["l1_infer_valid_num"] += float(err.sum())
                # pact's validation loss: each batch's valid-only L1, averaged over the samples.
                sums["l1_infer_batch_valid"] += float(err.sum() / valid.sum().clamp(min=1.0)) * b
                elements += target.numel()
                samples += b
    finally:
        for h in handles:
            h.remove()
    out = {
        "l1": sums["l1"] / samples,
        "kld": sums["kld"] / samples if cfg.use_vae else None,
        "l1_valid": sums["l1_valid_num"] / max(sums["valid"], 1.0),
        "l1_infer": sums["l1_infer"] / samples,
        "l1_infer_valid": sums["l1_infer_valid_num"] / max(sums["valid"], 1.0),
        "l1_infer_pact_val": sums["l1_infer_batch_valid"] / samples,
        "valid_fraction": sums["valid"] / max(elements, 1),
        "feature_map_rms": (fm_sq[0] / fm_sq[1]) ** 0.5 if fm_sq[1] else None,
    }
    out["loss"] = out["l1"] + (cfg.kl_weight * out["kld"] if cfg.use_vae else 0.0)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, required=True, help="ACT checkpoint directory")
    parser.add_argument("--root", type=Path, required=True, help="LeRobotDataset directory (meta/, data/, ...)")
    parser.add_argument("--repo-id", default=None, help="repo id given to LeRobot (default local/<dir name>)")
    parser.add_argument("--episodes", type=int, nargs="+", default=None, help="episode indices (default: all)")
    parser.add_argument("--frames", type=int, default=64, help="frames to evaluate (evenly spaced; 0 = all)")
    parser.add_argument("--batch", type=int, default=8, help="frames per forward pass")
    parser.add_argument("--seed", type=int, default=0, help="seed of the VAE latent noise (same for both passes)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    args = parser.parse_args()

    config_path = args.checkpoint / "config.json"
    if not config_path.is_file():
        print(f"error: {config_path} not found")
        return 2
    if json.loads(config_path.read_text()).get("type") != "act":
        print(f"error: {config_path} is not an ACT config")
        return 2
    if not (args.root / "meta" / "info.json").is_file():
        print(f"error: {args.root / 'meta' / 'info.json'} not found; is {args.root} a LeRobot dataset?")
        return 2

    import torch
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.processor import PolicyProcessorPipeline
    from lerobot.processor.converters import batch_to_transition, transition_to_batch

    torch.set_num_threads(args.threads)
    # LeRobot prints "Loading weights ..." on stdout: keep stdout for the result alone.
    with contextlib.redirect_stdout(sys.stderr):
        policy = ACTPolicy.from_pretrained(args.checkpoint)
    policy.eval()
    pre = PolicyProcessorPipeline.from_pretrained(
        args.checkpoint, "policy_preprocessor.json", to_transition=batch_to_transition, to_output=transition_to_batch
    )
    repo_id = args.repo_id or f"local/{args.root.resolve().name}"
    meta = LeRobotDatasetMetadata(repo_id, root=args.root)
    needed = list(policy.config.input_features) + list(policy.config.output_features)
    missing = [k for k in needed if k not in meta.features]
    if missing:
        print(f"error: the dataset lacks {', '.join(missing)} (the checkpoint's features: {', '.join(needed)})")
        return 2
    ds = LeRobotDataset(repo_id, root=args.root, delta_timestamps=resolve_delta_timestamps(policy.config, meta))
    episodes = args.episodes if args.episodes is not None else list(range(meta.total_episodes))
    bad = [e for e in episodes if not 0 <= e < meta.total_episodes]
    if bad:
        print(f"error: episodes {bad} not in the dataset (it has {meta.total_episodes})")
        return 2
    ranges = [
        (int(meta.episodes[e]["dataset_from_index"]), int(meta.episodes[e]["dataset_to_index"])) for e in episodes
    ]
    indices = pick_frames(ranges, args.frames)

    real = evaluate(policy, pre, ds, indices, args.batch, args.seed, zero_features=False)
    zero = evaluate(policy, pre, ds, indices, args.batch, args.seed, zero_features=True)
    cams = list(policy.config.image_features)
    result = {
        "checkpoint": str(args.checkpoint),
        "root": str(args.root),
        "episodes": episodes,
        "frames": len(indices),
        "cameras": cams,
        "chunk_size": policy.config.chunk_size,
        "kl_weight": policy.config.kl_weight,
        "seed": args.seed,
        "real": real,
        "zero": zero,
        "l1_ratio_zero_over_real": zero["l1"] / real["l1"] if real["l1"] else None,
        "l1_infer_ratio_zero_over_real": zero["l1_infer"] / real["l1_infer"] if real["l1_infer"] else None,
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"{args.checkpoint} on {args.root}: {len(indices)} frames of episodes {episodes}, "
        f"cameras {', '.join(cams) or '-'}, chunk {policy.config.chunk_size}"
    )
    for label, r in (("real feature maps", real), ("zero feature maps", zero)):
        kld = "-" if r["kld"] is None else f"{r['kld']:.5f}"
        print(
            f"  {label:17s}: l1 {r['l1']:.5f} (valid-only {r['l1_valid']:.5f}), kld {kld}, loss {r['loss']:.5f}; "
            f"deployed l1 {r['l1_infer']:.5f} (valid-only {r['l1_infer_valid']:.5f}; "
            f"per batch, as pact's val loss: {r['l1_infer_pact_val']:.5f})"
        )
    if result["l1_ratio_zero_over_real"] is not None:
        print(
            f"  zero/real l1 ratio: {result['l1_ratio_zero_over_real']:.4f} (VAE path), "
            f"{result['l1_infer_ratio_zero_over_real']:.4f} (deployed)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
