#!/usr/bin/env python3
"""Train LeRobot 0.4.4's ACT on a dataset with pact's default training settings and log every step's loss.

The point is to compare the first few hundred steps with ``pact train --arch act --backbone resnet18`` on the same
recording. Settings follow pact's ``TrainOptions::default()`` / ``config_for()`` (``src/policy/train/trainer.rs``)
and the ``pact train`` defaults (``src/cli/train.rs``):

* model: ``dim_model`` = ``--dim`` (pact default 128), heads as pact's ``heads_for`` (8 if it divides and leaves
  head size >= 4, else 4, 2, 1), ``dim_feedforward`` = 4 * dim, 4 encoder / 1 decoder / 4 VAE-encoder layers,
  latent 32, post-norm, relu, ``use_vae``, ``chunk_size`` = ``n_action_steps`` = ``--chunk`` (50), dropout 0.1,
  ``kl_weight`` 10, ResNet18 with random (torchvision) init, ``pretrained_backbone_weights=None``. pact's default
  backbone is its own small CNN, which LeRobot does not have: compare with pact's ``--backbone resnet18``.
* optimiser: LeRobot's ACT preset (AdamW, betas 0.9/0.999, eps 1e-8, no scheduler) with lr = lr_backbone
  = ``--lr`` (1e-4) and weight decay 1e-4 (pact: the same, decoupled, on every trainable tensor), gradient-norm clip
  10 (LeRobot's ``grad_clip_norm`` default and pact's ``grad_clip``).
* data: ``--batch`` (8) samples per step drawn uniformly **with replacement** from every frame of the training
  episodes (as pact's ``draw``); action chunks from ``resolve_delta_timestamps`` (LeRobot pads past an episode's
  end, pact repeats the last action and masks it: both give the same masked loss). Statistics as pact computes
  them: mean / population std of ``observation.state`` and ``action`` over the training episodes, ImageNet
  mean/std for every camera (LeRobot's default ``use_imagenet_stats``), MEAN_STD everywhere.
* split: pact holds out ``round(n * val_frac)`` episodes (at least one when n >= 2) chosen by its own seeded
  shuffle; this script holds out the same *number* (``--val-frac``, default 0.1), the last episodes, unless
  ``--train-episodes`` lists them. Validation is not run (early-loss comparison only).
* randomness: ``torch.manual_seed(--seed)`` before building the policy (init), then the same generator drives the
  sampler, dropout and the VAE noise. Nothing is bit-comparable with pact; the curves are.

Each step records LeRobot's own terms (``l1`` = 0.4.4's masked L1 averaged over all chunk elements, ``kl``,
``loss = l1 + kl_weight * kl``, the quantity optimised by default) and pact's (``l1_valid`` = masked L1 over the
valid elements, ``loss_valid = l1_valid + kl_weight * kl``, what pact's trainer optimises and reports), plus the
gradient norm before clipping. ``--l1-denominator valid`` makes LeRobot optimise pact's ``loss_valid`` instead.

    /work/venv/bin/python tools/parity/lerobot_train_curve.py --root DATASET --steps 300 --dim 64 --batch 8 \
        --seed 0 --json OUT.json [--chunk 50 --lr 1e-4 --threads 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # local datasets only

IMAGENET_MEAN = [0.485, 0.456, 0.406]
IMAGENET_STD = [0.229, 0.224, 0.225]


def heads_for(dim: int) -> int:
    """pact's heads_for: 8 when it divides with head size >= 4, else the largest such power of two."""
    for h in (8, 4, 2, 1):
        if dim % h == 0 and dim // h >= 4:
            return h
    return 1


def held_out_count(n: int, val_frac: float) -> int:
    """pact's split_episodes: round(n * val_frac) validation episodes, >= 1 when val_frac > 0 and n >= 2, < n."""
    k = round(n * min(max(val_frac, 0.0), 0.9))
    if val_frac > 0 and n >= 2:
        k = max(k, 1)
    return min(k, max(n - 1, 0))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, required=True, help="LeRobotDataset directory (a pact recording)")
    parser.add_argument("--repo-id", default=None, help="repo id given to LeRobot (default local/<dir name>)")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--dim", type=int, default=128, help="dim_model (pact default 128)")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--chunk", type=int, default=50)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--weight-decay", type=float, default=1e-4)
    parser.add_argument("--kl-weight", type=float, default=10.0)
    parser.add_argument("--dropout", type=float, default=0.1)
    parser.add_argument("--grad-clip", type=float, default=10.0)
    parser.add_argument("--encoder-layers", type=int, default=4, help="encoder and VAE-encoder layers (pact: 4)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--val-frac", type=float, default=0.1, help="episodes held out, as pact (the last ones)")
    parser.add_argument("--train-episodes", type=int, nargs="+", default=None, help="explicit training episodes")
    parser.add_argument(
        "--l1-denominator",
        choices=["all", "valid"],
        default="all",
        help="optimise LeRobot 0.4.4's L1 (all elements) or pact's (valid elements)",
    )
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--workers", type=int, default=0, help="DataLoader workers (0: decode in the main process)")
    parser.add_argument("--json", type=Path, default=None, help="write the config and per-step records here")
    parser.add_argument(
        "--save", type=Path, default=None, help="also save the trained policy + processors (LeRobot checkpoint dir)"
    )
    parser.add_argument("--print-every", type=int, default=10)
    args = parser.parse_args()

    if not (args.root / "meta" / "info.json").is_file():
        print(f"error: {args.root / 'meta' / 'info.json'} not found; is {args.root} a LeRobot dataset?")
        return 2

    import lerobot
    import torch
    import torch.nn.functional as F
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.datasets.utils import dataset_to_policy_features
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.act.processor_act import make_act_pre_post_processors
    from lerobot.utils.constants import ACTION, OBS_IMAGES

    torch.set_num_threads(args.threads)
    repo_id = args.repo_id or f"local/{args.root.resolve().name}"
    meta = LeRobotDatasetMetadata(repo_id, root=args.root)
    n_eps = meta.total_episodes
    if args.train_episodes is not None:
        train_eps = sorted(set(args.train_episodes))
        if any(not 0 <= e < n_eps for e in train_eps):
            print(f"error: --train-episodes {train_eps} outside the dataset's {n_eps} episodes")
            return 2
    else:
        train_eps = list(range(n_eps - held_out_count(n_eps, args.val_frac)))

    # As pact's config_for: observation.state and the cameras in, action out. A pact recording also holds
    # `action.leader` and `observation.stage`, which LeRobot's dataset_to_policy_features would type as ACTION and
    # STATE; they are not policy features for pact.
    features = dataset_to_policy_features(meta.features)
    if ACTION not in features:
        print(f"error: {args.root} has no `action` feature")
        return 2
    outputs = {ACTION: features[ACTION]}
    inputs = {k: f for k, f in features.items() if k == "observation.state" or f.type is FeatureType.VISUAL}
    cfg = ACTConfig(
        input_features=inputs,
        output_features=outputs,
        chunk_size=args.chunk,
        n_action_steps=args.chunk,
        vision_backbone="resnet18",
        pretrained_backbone_weights=None,
        pre_norm=False,
        dim_model=args.dim,
        n_heads=heads_for(args.dim),
        dim_feedforward=4 * args.dim,
        feedforward_activation="relu",
        n_encoder_layers=args.encoder_layers,
        n_decoder_layers=1,
        use_vae=True,
        latent_dim=32,
        n_vae_encoder_layers=args.encoder_layers,
        dropout=args.dropout,
        kl_weight=args.kl_weight,
        optimizer_lr=args.lr,
        optimizer_weight_decay=args.weight_decay,
        optimizer_lr_backbone=args.lr,
        device="cpu",
        push_to_hub=False,
    )

    ds = LeRobotDataset(repo_id, root=args.root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    rows: list[int] = []
    for e in train_eps:
        ep = meta.episodes[e]
        rows.extend(range(int(ep["dataset_from_index"]), int(ep["dataset_to_index"])))

    # pact's statistics: training episodes only, population std; ImageNet for cameras.
    vector_keys = [k for k in ("observation.state", ACTION) if k in cfg.input_features or k == ACTION]
    table = ds.hf_dataset.select_columns(vector_keys).select(rows).with_format("numpy")[:]
    stats: dict[str, dict] = {}
    for key in vector_keys:
        x = torch.from_numpy(table[key]).to(torch.float64)
        stats[key] = {
            "mean": x.mean(0).float(),
            "std": x.std(0, unbiased=False).float(),
            "min": x.min(0).values.float(),
            "max": x.max(0).values.float(),
        }
    for key in cfg.image_features:
        stats[key] = {
            "mean": torch.tensor(IMAGENET_MEAN).view(3, 1, 1),
            "std": torch.tensor(IMAGENET_STD).view(3, 1, 1),
        }
    pre, post = make_act_pre_post_processors(cfg, dataset_stats=stats)

    torch.manual_seed(args.seed)
    policy = ACTPolicy(cfg)
    policy.train()
    optimizer = cfg.get_optimizer_preset().build(policy.get_optim_params())
    params = [p for p in policy.parameters() if p.requires_grad]
    n_params = sum(p.numel() for p in params)
    sampler = torch.utils.data.RandomSampler(
        torch.utils.data.Subset(ds, rows), replacement=True, num_samples=args.steps * args.batch
    )
    loader = torch.utils.data.DataLoader(
        torch.utils.data.Subset(ds, rows), batch_size=args.batch, sampler=sampler, num_workers=args.workers
    )
    print(
        f"LeRobot {getattr(lerobot, '__version__', '0.4.4')} ACT d={cfg.dim_model} heads={cfg.n_heads} "
        f"ffn={cfg.dim_feedforward} chunk={cfg.chunk_size} | {len(train_eps)} train episodes ({len(rows)} frames) "
        f"of {n_eps} | cameras {', '.join(cfg.image_features) or '-'} | {n_params} parameters"
    )

    records = []
    started = time.perf_counter()
    for step, batch in enumerate(loader, start=1):
        batch = pre(batch)
        model_batch = dict(batch)
        if cfg.image_features:
            model_batch[OBS_IMAGES] = [batch[k] for k in cfg.image_features]
        actions_hat, (mu, log_sigma_x2) = policy.model(model_batch)
        target = batch[ACTION]
        valid = (~batch["action_is_pad"]).unsqueeze(-1).to(target.dtype)
        err = F.l1_loss(target, actions_hat, reduction="none") * valid
        l1 = err.mean()  # LeRobot 0.4.4's ACTPolicy.forward
        n_valid = valid.sum() * target.shape[-1]
        l1_valid = err.sum() / n_valid.clamp(min=1)
        kl = (-0.5 * (1 + log_sigma_x2 - mu.pow(2) - log_sigma_x2.exp())).sum(-1).mean()
        loss = (l1 if args.l1_denominator == "all" else l1_valid) + cfg.kl_weight * kl
        optimizer.zero_grad()
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(params, args.grad_clip)
        optimizer.step()
        rec = {
            "step": step,
            "loss": l1.item() + cfg.kl_weight * kl.item(),
            "l1": l1.item(),
            "kl": kl.item(),
            "l1_valid": l1_valid.item(),
            "loss_valid": l1_valid.item() + cfg.kl_weight * kl.item(),
            "grad_norm": float(grad_norm),
            "valid_fraction": float(n_valid) / target.numel(),
        }
        if not all(v == v and abs(v) != float("inf") for v in rec.values()):
            print(f"error: non-finite values at step {step}: {rec}")
            return 1
        records.append(rec)
        if args.print_every and (step % args.print_every == 0 or step == 1 or step == args.steps):
            sps = step * args.batch / (time.perf_counter() - started)
            print(
                f"step {step:5d} loss {rec['loss']:.4f} (l1 {rec['l1']:.4f} kl {rec['kl']:.4f}) "
                f"| pact terms: l1 {rec['l1_valid']:.4f} loss {rec['loss_valid']:.4f} "
                f"| grad {rec['grad_norm']:.3f} | {sps:.1f} samples/s",
                flush=True,
            )
    secs = time.perf_counter() - started
    if args.save is not None:
        policy.save_pretrained(args.save)
        pre.save_pretrained(args.save)
        post.save_pretrained(args.save)
        print(f"saved the trained policy and its processors in {args.save}")

    if args.json is not None:
        doc = {
            "generator": "tools/parity/lerobot_train_curve.py",
            "lerobot": getattr(lerobot, "__version__", "0.4.4"),
            "torch": torch.__version__,
            "root": str(args.root),
            "train_episodes": train_eps,
            "train_frames": len(rows),
            "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
            "optimised": "l1 + kl_weight*kl" if args.l1_denominator == "all" else "l1_valid + kl_weight*kl",
            "parameters": n_params,
            "seconds": secs,
            "config": {
                "dim_model": cfg.dim_model,
                "n_heads": cfg.n_heads,
                "dim_feedforward": cfg.dim_feedforward,
                "n_encoder_layers": cfg.n_encoder_layers,
                "n_decoder_layers": cfg.n_decoder_layers,
                "n_vae_encoder_layers": cfg.n_vae_encoder_layers,
                "latent_dim": cfg.latent_dim,
                "chunk_size": cfg.chunk_size,
                "dropout": cfg.dropout,
                "kl_weight": cfg.kl_weight,
                "optimizer_lr": cfg.optimizer_lr,
                "optimizer_lr_backbone": cfg.optimizer_lr_backbone,
                "optimizer_weight_decay": cfg.optimizer_weight_decay,
                "vision_backbone": cfg.vision_backbone,
                "pretrained_backbone_weights": cfg.pretrained_backbone_weights,
                "input_features": {k: list(f.shape) for k, f in cfg.input_features.items()},
                "output_features": {k: list(f.shape) for k, f in cfg.output_features.items()},
            },
            "steps": records,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {args.json} ({len(records)} steps, {secs:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
