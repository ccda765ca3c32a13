#!/usr/bin/env python3
"""Time LeRobot's PyTorch ACT on this machine, as the peer baseline for pact's candle ACT.

Measures, in float32, with ``torch.set_num_threads(T)``, on the CPU (the training part on ``--device`` too):

1. ``select_action`` with temporal ensembling on (``n_action_steps=1``, ``temporal_ensemble_coeff=0.01``, so the
   model runs at every control step), including LeRobot's preprocessor (normalisation) and postprocessor
   (unnormalisation), i.e. what ``lerobot-record`` does per control tick after the camera frames are converted
   to float CHW. Per step: median and p90 in milliseconds, plus the median time spent inside the ResNet18
   backbone (measured with forward hooks) so the transformer-only cost can be derived.
   * ``sim`` configuration: state 6, action 6, two 96x128 cameras, dims 32, 64, 128, 256, 512.
     LeRobot only accepts torchvision ResNets as the ACT backbone, so this is ResNet18 at 96x128 - the
     like-for-like comparison for a pact checkpoint with a ResNet18 backbone. (For a pact checkpoint with the small
     sim backbone, compare with ``median_ms - backbone_median_ms``, LeRobot's cost without any backbone.)
   * ``default`` configuration: LeRobot's ACT defaults (dim 512) with two 480x640 cameras.
2. Training throughput, samples/s, for a batch of 8 on the sim configuration at dims 32 and 512: LeRobot's
   preprocessor, ``ACTPolicy.forward`` (VAE encoder on, L1 + KL loss), ``backward``, gradient clipping at 10 and
   LeRobot's AdamW preset, per optimizer step.

Transformer size per dim (the paper gives only the embedding size): ``n_heads = 8`` and
``dim_feedforward = 6.25 * dim`` (LeRobot's 3200 at 512), 4 encoder layers, 1 decoder layer, 4 VAE encoder
layers, latent 32, chunk 100; all overridable. Weights are random (no download); timings do not depend on them.

``--save-checkpoints DIR`` writes the same models as LeRobot checkpoints (``DIR/sim_d<dim>``, ``DIR/default_d512``)
so that pact's ``policy latency --checkpoint`` can time exactly the same architectures.

Output: JSON lines on stdout (one ``machine`` line first, then one line per measurement), progress on stderr.

    nice /work/venv/bin/python tools/peer_bench/bench_lerobot_act.py > /tmp/lerobot_act.jsonl   # not committed
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import lerobot  # noqa: E402
import torch  # noqa: E402
from lerobot.configs.types import FeatureType, PolicyFeature  # noqa: E402
from lerobot.policies.act.configuration_act import ACTConfig  # noqa: E402
from lerobot.policies.act.modeling_act import ACTPolicy  # noqa: E402
from lerobot.policies.act.processor_act import make_act_pre_post_processors  # noqa: E402

STATE_DIM = 6
ACTION_DIM = 6
CAMERAS = ("front", "wrist")


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def emit(record: dict) -> None:
    """Print one JSON line; every measurement also records the 1-minute load average when it finished."""
    if record.get("kind") != "machine":
        record["loadavg_1m"] = round(os.getloadavg()[0], 2)
    print(json.dumps(record), flush=True)


def machine_record() -> dict:
    """Describe the machine: CPU model, core counts, load, library versions."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "kind": "machine",
        "date_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "cpu": cpu,
        "logical_cpus": os.cpu_count(),
        "loadavg_1m": os.getloadavg()[0],
        "python": platform.python_version(),
        "torch": torch.__version__,
        "lerobot": lerobot.__version__,
        "mkldnn": torch.backends.mkldnn.is_available(),
        "note": "shared 2-core machine; other jobs may run concurrently, numbers are indicative",
    }


def sync(device: str) -> None:
    """Wait for the GPU's queued work, so a timer reads the step's real end."""
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def make_policy(dim: int, h: int, w: int, args, *, te: bool) -> tuple[ACTPolicy, object, object, ACTConfig]:
    """A random-weight LeRobot ACT (+ processors) for state 6, action 6 and two HxW cameras."""
    input_features = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))}
    for cam in CAMERAS:
        input_features[f"observation.images.{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, h, w))
    cfg = ACTConfig(
        input_features=input_features,
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))},
        dim_model=dim,
        n_heads=args.heads,
        dim_feedforward=int(round(args.ff_ratio * dim)),
        n_encoder_layers=args.enc_layers,
        n_decoder_layers=1,
        chunk_size=args.chunk,
        n_action_steps=1 if te else args.chunk,
        temporal_ensemble_coeff=0.01 if te else None,
        pretrained_backbone_weights=None,
        device=args.device,
        push_to_hub=False,
    )
    stats = {
        "observation.state": {"mean": torch.zeros(STATE_DIM), "std": torch.ones(STATE_DIM)},
        "action": {"mean": torch.zeros(ACTION_DIM), "std": torch.ones(ACTION_DIM)},
    }
    for cam in CAMERAS:
        stats[f"observation.images.{cam}"] = {
            "mean": torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1),
            "std": torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1),
        }
    policy = ACTPolicy(cfg).to(args.device)
    pre, post = make_act_pre_post_processors(cfg, dataset_stats=stats)
    return policy, pre, post, cfg


def save_checkpoints(out_dir: Path, args) -> None:
    """Write the benchmarked models as LeRobot checkpoints, for ``pact policy latency --checkpoint DIR``.

    One directory per configuration (``sim_d<dim>`` and ``default_d512``), TE settings included, written by
    LeRobot's ``save_pretrained`` plus its processors, so pact times exactly the architecture timed here.
    Not committed: each holds a ResNet18 (45 MB) and up to 200 MB in total for dim 512.
    """
    sh, sw = (int(v) for v in args.sim_size.split("x"))
    dh, dw = (int(v) for v in args.default_size.split("x"))
    configs = [(f"sim_d{dim}", dim, sh, sw) for dim in args.dims] + [("default_d512", 512, dh, dw)]
    for name, dim, h, w in configs:
        torch.manual_seed(0)
        policy, pre, post, _cfg = make_policy(dim, h, w, args, te=True)
        target = out_dir / name
        policy.save_pretrained(target)
        pre.save_pretrained(target)
        post.save_pretrained(target)
        log(f"saved {target}")


def percentile(values: list[float], q: float) -> float:
    """Linear-interpolated percentile (q in [0, 100])."""
    s = sorted(values)
    if len(s) == 1:
        return s[0]
    pos = (len(s) - 1) * q / 100.0
    lo = int(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def bench_select_action(config: str, dim: int, h: int, w: int, threads: int, steps: int, args) -> dict:
    """Median/p90 ms per control step of pre -> select_action (TE on) -> post."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    policy, pre, post, cfg = make_policy(dim, h, w, args, te=True)
    policy.eval()
    n_params = sum(p.numel() for p in policy.parameters())

    # Time spent in the backbone, accumulated per step via forward hooks (two cameras -> two calls).
    backbone_time = [0.0]
    started = [0.0]

    def pre_hook(_m, _i):
        started[0] = time.perf_counter()

    def post_hook(_m, _i, _o):
        backbone_time[0] += time.perf_counter() - started[0]

    hooks = [
        policy.model.backbone.register_forward_pre_hook(pre_hook),
        policy.model.backbone.register_forward_hook(post_hook),
    ]
    gen = torch.Generator().manual_seed(1)
    policy.reset()
    totals, backbones = [], []
    with torch.inference_mode():
        for step in range(args.warmup + steps):
            obs = {"observation.state": torch.randn(STATE_DIM, generator=gen)}
            for cam in CAMERAS:
                obs[f"observation.images.{cam}"] = torch.rand(3, h, w, generator=gen)
            backbone_time[0] = 0.0
            t0 = time.perf_counter()
            action = post(policy.select_action(pre(obs)))
            dt = time.perf_counter() - t0
            if action.shape[-1] != ACTION_DIM:
                raise RuntimeError(f"unexpected action shape {tuple(action.shape)}")
            if step >= args.warmup:
                totals.append(dt * 1e3)
                backbones.append(backbone_time[0] * 1e3)
    for hk in hooks:
        hk.remove()
    rest = [t - b for t, b in zip(totals, backbones, strict=True)]
    return {
        "kind": "select_action",
        "config": config,
        "backbone": cfg.vision_backbone,
        "cameras": f"2x{h}x{w}",
        "dim": dim,
        "n_heads": cfg.n_heads,
        "dim_feedforward": cfg.dim_feedforward,
        "n_encoder_layers": cfg.n_encoder_layers,
        "n_decoder_layers": cfg.n_decoder_layers,
        "chunk_size": cfg.chunk_size,
        "temporal_ensemble_coeff": cfg.temporal_ensemble_coeff,
        "n_action_steps": cfg.n_action_steps,
        "params": n_params,
        "threads": threads,
        "steps": steps,
        "warmup": args.warmup,
        "median_ms": round(statistics.median(totals), 3),
        "p90_ms": round(percentile(totals, 90), 3),
        "min_ms": round(min(totals), 3),
        "backbone_median_ms": round(statistics.median(backbones), 3),
        "without_backbone_median_ms": round(statistics.median(rest), 3),
    }


def bench_train(dim: int, h: int, w: int, threads: int, steps: int, batch: int, args) -> dict:
    """Samples/s of LeRobot's training step (preprocess, forward with VAE, backward, clip, AdamW)."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    policy, pre, _post, cfg = make_policy(dim, h, w, args, te=False)
    policy.train()
    optimizer = cfg.get_optimizer_preset().build(policy.get_optim_params())
    gen = torch.Generator().manual_seed(2)
    times, losses = [], []
    for step in range(args.warmup + steps):
        raw = {
            "observation.state": torch.randn(batch, STATE_DIM, generator=gen),
            "action": torch.randn(batch, cfg.chunk_size, ACTION_DIM, generator=gen),
            "action_is_pad": torch.zeros(batch, cfg.chunk_size, dtype=torch.bool),
        }
        raw["action_is_pad"][:, -cfg.chunk_size // 5 :] = True  # some padding, as at episode ends
        for cam in CAMERAS:
            raw[f"observation.images.{cam}"] = torch.rand(batch, 3, h, w, generator=gen)
        sync(args.device)
        t0 = time.perf_counter()
        loss, _ = policy.forward(pre(raw))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
        optimizer.step()
        sync(args.device)
        dt = time.perf_counter() - t0
        if step >= args.warmup:
            times.append(dt)
            losses.append(loss.detach().item())
    step_s = statistics.median(times)
    return {
        "kind": "train",
        "config": "sim",
        "backbone": cfg.vision_backbone,
        "cameras": f"2x{h}x{w}",
        "dim": dim,
        "n_heads": cfg.n_heads,
        "dim_feedforward": cfg.dim_feedforward,
        "chunk_size": cfg.chunk_size,
        "batch": batch,
        "threads": threads,
        "device": args.device,
        "steps": steps,
        "warmup": args.warmup,
        "median_step_ms": round(step_s * 1e3, 1),
        "samples_per_s": round(batch / step_s, 3),
        "last_loss": round(losses[-1], 4),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dims", type=int, nargs="+", default=[32, 64, 128, 256, 512], help="sim dims")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch thread counts")
    parser.add_argument("--steps", type=int, default=50, help="timed control steps per sim measurement")
    parser.add_argument("--default-steps", type=int, default=15, help="timed steps for the 480x640 default config")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps before each measurement")
    parser.add_argument("--train-dims", type=int, nargs="*", default=[32, 512], help="dims for training throughput")
    parser.add_argument("--train-steps", type=int, default=8, help="timed optimizer steps per training measurement")
    parser.add_argument("--batch", type=int, default=8, help="training batch size")
    parser.add_argument("--sim-size", default="96x128", help="sim camera HxW")
    parser.add_argument("--default-size", default="480x640", help="default-config camera HxW")
    parser.add_argument("--heads", type=int, default=8, help="attention heads at every dim")
    parser.add_argument("--device", default="cpu", help="torch device of the training measurement (cpu, cuda)")
    parser.add_argument("--ff-ratio", type=float, default=6.25, help="dim_feedforward / dim_model")
    parser.add_argument("--enc-layers", type=int, default=4, help="encoder layers")
    parser.add_argument("--chunk", type=int, default=100, help="chunk size")
    parser.add_argument("--skip", nargs="*", default=[], choices=["sim", "default", "train"], help="parts to skip")
    parser.add_argument(
        "--save-checkpoints",
        type=Path,
        default=None,
        metavar="DIR",
        help="only write the benchmarked models as LeRobot checkpoints under DIR (for pact policy latency), then exit",
    )
    args = parser.parse_args()
    if args.save_checkpoints is not None:
        save_checkpoints(args.save_checkpoints, args)
        return

    sh, sw = (int(v) for v in args.sim_size.split("x"))
    dh, dw = (int(v) for v in args.default_size.split("x"))
    emit(machine_record())
    for threads in args.threads:
        if "sim" not in args.skip:
            for dim in args.dims:
                log(f"select_action sim dim={dim} threads={threads}")
                emit(bench_select_action("sim", dim, sh, sw, threads, args.steps, args))
        if "default" not in args.skip:
            log(f"select_action default dim=512 threads={threads}")
            emit(bench_select_action("default", 512, dh, dw, threads, args.default_steps, args))
        if "train" not in args.skip:
            for dim in args.train_dims:
                log(f"train sim dim={dim} threads={threads}")
                emit(bench_train(dim, sh, sw, threads, args.train_steps, args.batch, args))


if __name__ == "__main__":
    main()
