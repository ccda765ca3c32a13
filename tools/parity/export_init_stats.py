#!/usr/bin/env python3
"""Export the initialisation statistics of a freshly built LeRobot 0.4.4 ``ACTPolicy`` (no pretrained weights).

pact's trainer initialises its variables itself (``init_vars`` in ``src/policy/train/trainer.rs``). This script
writes what LeRobot does instead, as a fixture the Rust tests can check against: for every tensor of the state
dict (LeRobot's names, ``model.`` prefix as in ``model.safetensors``) its shape, numel, the measured mean / std /
min / max, and the init rule LeRobot (via torch and torchvision) applies, with that rule's theoretical mean, std and
bound. The rule of each tensor is derived from the module that owns it (see ``RULES`` for the sources read) and
then checked against the measured values: the script exits 1 if any tensor disagrees with its rule.

Where the rules come from (lerobot 0.4.4 ``policies/act/modeling_act.py``, torch ``nn/modules``, torchvision
``models/resnet.py`` and ``ops/misc.py``):

* ``ACT._reset_parameters`` applies ``xavier_uniform_`` to every parameter with ``dim() > 1`` of ``self.encoder``
  and ``self.decoder`` only. ``self.vae_encoder`` is an ``ACTEncoder`` too but is *not* in that loop, so it keeps
  torch's defaults. Biases (``dim() == 1``) keep their defaults everywhere.
* ``nn.MultiheadAttention._reset_parameters``: ``xavier_uniform_(in_proj_weight)``, ``in_proj_bias = 0``,
  ``out_proj.bias = 0``; ``out_proj`` (a ``NonDynamicallyQuantizableLinear``) keeps ``nn.Linear``'s weight init.
* ``nn.Linear`` / ``nn.Conv2d`` (``reset_parameters``): ``kaiming_uniform_(w, a=sqrt(5))``, i.e.
  U(-1/sqrt(fan_in), 1/sqrt(fan_in)); bias U(-1/sqrt(fan_in), 1/sqrt(fan_in)) with the weight's fan_in.
* ``nn.Embedding``: N(0, 1). ``nn.LayerNorm``: weight 1, bias 0.
* torchvision ``ResNet.__init__``: every ``nn.Conv2d`` ``kaiming_normal_(mode="fan_out", nonlinearity="relu")``.
  Its BatchNorm branch does not apply: LeRobot passes ``norm_layer=FrozenBatchNorm2d``, whose four tensors are
  *buffers* created as weight 1, bias 0, running_mean 0, running_var 1. ``fc`` is dropped by
  ``IntermediateLayerGetter``.
* ``model.vae_encoder_pos_enc``: a buffer, LeRobot's 1-D sinusoid table (``create_sinusoidal_pos_embedding``);
  deterministic, so its expected statistics are computed from an independent implementation of the formula.

Statistics are pooled over ``--seeds`` seeds (the same tensor built with ``torch.manual_seed(s)`` for each s):
``mean``/``std`` are over all seeds' values together (steadier for small tensors such as a 6-element bias),
``min``/``max`` over all seeds, ``std_seed_range`` the smallest and largest single-seed std, and
``std_rel_se_1seed`` the relative standard error of a single seed's sample std for the rule's distribution
(sqrt((kurtosis - 1) / (4 n))), which a test can use to set its tolerance.

    /work/venv/bin/python tools/parity/export_init_stats.py --out tests/fixtures/act/init_stats.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

# The configuration pact's trainer builds by default (TrainOptions::default() and config_for() in
# src/policy/train/trainer.rs, `pact train` defaults in src/cli/train.rs): dim 128, heads_for(128) = 8,
# dim_feedforward = ffn_mult 4 * dim, 4 encoder / 1 decoder / 4 VAE-encoder layers, chunk 50, latent 32,
# post-norm, relu, use_vae, dropout 0.1, kl_weight 10, lr = lr_backbone 1e-4, weight decay 1e-4. LeRobot only
# accepts torchvision ResNets, so the backbone is resnet18 (`pact train --backbone resnet18`). Cameras as in
# sessions/sim-feeding.toml (top, side, 96x128); the state dict does not depend on the cameras' number or size.
PACT_DEFAULTS = {
    "state_dim": 6,
    "action_dim": 6,
    "cameras": ["top", "side"],
    "image_hw": [96, 128],
    "dim_model": 128,
    "n_heads": 8,
    "ffn_mult": 4,
    "n_encoder_layers": 4,
    "n_decoder_layers": 1,
    "n_vae_encoder_layers": 4,
    "chunk_size": 50,
    "latent_dim": 32,
    "dropout": 0.1,
    "kl_weight": 10.0,
    "lr": 1e-4,
    "weight_decay": 1e-4,
}

RULES = {
    "xavier_uniform": {
        "dist": "U(-b, b), b = sqrt(6 / (fan_in + fan_out))",
        "std": "sqrt(2 / (fan_in + fan_out))",
        "source": "ACT._reset_parameters (encoder, decoder; dim > 1) and nn.MultiheadAttention._reset_parameters "
        "(in_proj_weight, every MHA incl. the VAE encoder's)",
    },
    "kaiming_uniform_a_sqrt5": {
        "dist": "U(-b, b), b = gain * sqrt(3 / fan_in) = 1 / sqrt(fan_in), gain = sqrt(2 / (1 + 5))",
        "std": "1 / sqrt(3 * fan_in)",
        "source": "nn.Linear.reset_parameters / nn.Conv2d (_ConvNd.reset_parameters) weight, where not overridden",
    },
    "linear_bias_uniform": {
        "dist": "U(-b, b), b = 1 / sqrt(fan_in) (fan_in of the layer's weight)",
        "std": "1 / sqrt(3 * fan_in)",
        "source": "nn.Linear.reset_parameters / _ConvNd.reset_parameters bias",
    },
    "normal_0_1": {"dist": "N(0, 1)", "std": "1", "source": "nn.Embedding.reset_parameters"},
    "kaiming_normal_fan_out": {
        "dist": "N(0, s^2), s = sqrt(2) / sqrt(fan_out), fan_out = out_channels * kh * kw",
        "std": "sqrt(2 / fan_out)",
        "source": "torchvision ResNet.__init__ (nn.Conv2d, mode='fan_out', nonlinearity='relu')",
    },
    "ones": {
        "dist": "constant 1",
        "std": "0",
        "source": "nn.LayerNorm weight; FrozenBatchNorm2d weight / running_var buffers",
    },
    "zeros": {
        "dist": "constant 0",
        "std": "0",
        "source": "nn.LayerNorm bias; MHA in_proj_bias / out_proj.bias; FrozenBatchNorm2d bias / running_mean buffers",
    },
    "buffer": {
        "dist": "deterministic table: LeRobot create_sinusoidal_pos_embedding(n, D): angle(p, j) = "
        "p / 10000^(2 * floor(j / 2) / D), sin on even j, cos on odd j",
        "std": "that of the table (computed in float64 from the formula)",
        "source": "ACT.__init__ register_buffer('vae_encoder_pos_enc', ...)",
    },
}

# Excess kurtosis + 3 of each random distribution (for the standard error of a sample std).
KURTOSIS = {"uniform": 1.8, "normal": 3.0}


def sig(x: float, digits: int = 7) -> float:
    """Round to `digits` significant digits (keeps the JSON small; exact zeros stay 0)."""
    if x == 0 or not math.isfinite(x):
        return float(x)
    return float(f"{x:.{digits}g}")


def fans(shape: list[int]) -> tuple[int, int]:
    """torch.nn.init._calculate_fan_in_and_fan_out."""
    receptive = math.prod(shape[2:]) if len(shape) > 2 else 1
    return shape[1] * receptive, shape[0] * receptive


def sinusoid_table(n: int, d: int) -> list[list[float]]:
    """LeRobot's 1-D sinusoid table, written from the formula (float64)."""
    rows = []
    for p in range(n):
        row = []
        for j in range(d):
            angle = p / (10000.0 ** (2 * (j // 2) / d))
            row.append(math.sin(angle) if j % 2 == 0 else math.cos(angle))
        rows.append(row)
    return rows


def owner_rules(policy) -> dict[str, tuple[str, int | None]]:
    """Map every state-dict name to (rule, fan_in used by the rule) from the module that owns it."""
    import torch.nn as nn
    from torchvision.ops.misc import FrozenBatchNorm2d

    rules: dict[str, tuple[str, int | None]] = {}
    for mod_name, module in policy.named_modules():
        prefix = f"{mod_name}." if mod_name else ""
        in_backbone = mod_name.startswith("model.backbone")
        # ACT._reset_parameters: xavier on encoder/decoder tensors with dim > 1 (not the VAE encoder).
        in_xavier = mod_name.startswith(("model.encoder.", "model.decoder.")) or mod_name in (
            "model.encoder",
            "model.decoder",
        )
        for pname, p in module.named_parameters(recurse=False):
            name = prefix + pname
            shape = list(p.shape)
            if in_xavier and p.dim() > 1:
                rules[name] = ("xavier_uniform", None)
            elif isinstance(module, nn.MultiheadAttention):
                rules[name] = ("xavier_uniform", None) if pname == "in_proj_weight" else ("zeros", None)
            elif isinstance(module, nn.Linear) and mod_name.endswith(".out_proj") and pname == "bias":
                rules[name] = ("zeros", None)  # MHA._reset_parameters: constant_(out_proj.bias, 0)
            elif isinstance(module, nn.Conv2d) and in_backbone:
                rules[name] = ("kaiming_normal_fan_out", None)
            elif isinstance(module, (nn.Linear, nn.Conv2d)):
                fan_in = fans(list(module.weight.shape))[0]
                rules[name] = ("kaiming_uniform_a_sqrt5" if pname == "weight" else "linear_bias_uniform", fan_in)
            elif isinstance(module, nn.Embedding):
                rules[name] = ("normal_0_1", None)
            elif isinstance(module, nn.LayerNorm):
                rules[name] = ("ones" if pname == "weight" else "zeros", None)
            else:
                raise SystemExit(f"no init rule known for parameter {name} {shape} of {type(module).__name__}")
        for bname, _b in module.named_buffers(recurse=False):
            name = prefix + bname
            if isinstance(module, FrozenBatchNorm2d):
                rules[name] = ("ones" if bname in ("weight", "running_var") else "zeros", None)
            elif name == "model.vae_encoder_pos_enc":
                rules[name] = ("buffer", None)
            else:
                raise SystemExit(f"no init rule known for buffer {name} of {type(module).__name__}")
    return rules


def theory(rule: str, shape: list[int], fan_in_override: int | None, table_stats) -> dict:
    """Expected mean / std / bound of a rule for a tensor shape (fans as torch computes them)."""
    out: dict = {"expected_mean": 0.0}
    if rule in ("xavier_uniform", "kaiming_uniform_a_sqrt5", "linear_bias_uniform", "kaiming_normal_fan_out"):
        fan_in, fan_out = fans(shape) if len(shape) > 1 else (fan_in_override, None)
        if rule == "xavier_uniform":
            bound = math.sqrt(6.0 / (fan_in + fan_out))
            out.update(fan_in=fan_in, fan_out=fan_out, bound=bound, expected_std=bound / math.sqrt(3.0))
        elif rule in ("kaiming_uniform_a_sqrt5", "linear_bias_uniform"):
            fan_in = fan_in_override if fan_in_override is not None else fan_in
            bound = 1.0 / math.sqrt(fan_in)
            out.update(fan_in=fan_in, bound=bound, expected_std=bound / math.sqrt(3.0))
        else:
            out.update(fan_out=fan_out, expected_std=math.sqrt(2.0 / fan_out))
        out["dist"] = "normal" if rule == "kaiming_normal_fan_out" else "uniform"
    elif rule == "normal_0_1":
        out.update(expected_std=1.0, dist="normal")
    elif rule in ("ones", "zeros"):
        out.update(expected_mean=1.0 if rule == "ones" else 0.0, expected_std=0.0, dist="constant")
    elif rule == "buffer":
        mean, std, lo, hi = table_stats
        out.update(expected_mean=mean, expected_std=std, expected_min=lo, expected_max=hi, dist="deterministic")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("tests/fixtures/act/init_stats.json"))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(8)), help="seeds to pool over")
    parser.add_argument("--dim", type=int, default=PACT_DEFAULTS["dim_model"], help="dim_model (pact default 128)")
    parser.add_argument("--chunk", type=int, default=PACT_DEFAULTS["chunk_size"])
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()

    import lerobot
    import torch
    import torchvision
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy

    torch.set_num_threads(args.threads)
    d = PACT_DEFAULTS
    h, w = d["image_hw"]
    inputs = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(d["state_dim"],))}
    for cam in d["cameras"]:
        inputs[f"observation.images.{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, h, w))
    cfg = ACTConfig(
        input_features=inputs,
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(d["action_dim"],))},
        chunk_size=args.chunk,
        n_action_steps=args.chunk,
        vision_backbone="resnet18",
        pretrained_backbone_weights=None,
        pre_norm=False,
        dim_model=args.dim,
        n_heads=d["n_heads"],
        dim_feedforward=d["ffn_mult"] * args.dim,
        feedforward_activation="relu",
        n_encoder_layers=d["n_encoder_layers"],
        n_decoder_layers=d["n_decoder_layers"],
        use_vae=True,
        latent_dim=d["latent_dim"],
        n_vae_encoder_layers=d["n_vae_encoder_layers"],
        dropout=d["dropout"],
        kl_weight=d["kl_weight"],
        optimizer_lr=d["lr"],
        optimizer_weight_decay=d["weight_decay"],
        optimizer_lr_backbone=d["lr"],
        device="cpu",
        push_to_hub=False,
    )

    acc: dict[str, dict] = {}
    rules = None
    buffers: set[str] = set()
    for seed in args.seeds:
        torch.manual_seed(seed)
        policy = ACTPolicy(cfg)
        if rules is None:
            rules = owner_rules(policy)
            buffers = {n for n, _ in policy.named_buffers()}
            with tempfile.TemporaryDirectory() as tmp:
                cfg._save_pretrained(Path(tmp))
                lerobot_config = json.loads((Path(tmp) / "config.json").read_text())
        for name, t in policy.state_dict().items():
            x = t.detach().to(torch.float64).flatten()
            a = acc.setdefault(
                name,
                {"shape": list(t.shape), "n": 0, "s": 0.0, "ss": 0.0, "min": math.inf, "max": -math.inf, "stds": []},
            )
            a["n"] += x.numel()
            a["s"] += x.sum().item()
            a["ss"] += (x * x).sum().item()
            a["min"] = min(a["min"], x.min().item())
            a["max"] = max(a["max"], x.max().item())
            a["stds"].append(x.std(unbiased=False).item())
            if "seed0" not in a:
                a["seed0"] = [x.mean().item(), x.std(unbiased=False).item(), x.min().item(), x.max().item()]
        del policy

    missing = sorted(set(acc) - set(rules))
    if missing:
        print(f"error: no rule for {missing}")
        return 1

    pos_shape = acc["model.vae_encoder_pos_enc"]["shape"]
    table = [v for row in sinusoid_table(pos_shape[1], pos_shape[2]) for v in row]
    t_mean = sum(table) / len(table)
    t_std = math.sqrt(sum((v - t_mean) ** 2 for v in table) / len(table))
    table_stats = (t_mean, t_std, min(table), max(table))

    tensors = []
    problems = []
    for name in sorted(acc):
        a = acc[name]
        rule, fan_in = rules[name]
        n_seed = a["n"] // len(args.seeds)
        mean = a["s"] / a["n"]
        std = math.sqrt(max(a["ss"] / a["n"] - mean * mean, 0.0))
        th = theory(rule, a["shape"], fan_in, table_stats)
        entry = {
            "name": name,
            "shape": a["shape"],
            "numel": n_seed,
            "kind": "buffer" if name in buffers else "parameter",
            "rule": rule,
        }
        for k in ("fan_in", "fan_out", "bound", "expected_mean", "expected_std", "expected_min", "expected_max"):
            if k in th:
                entry[k] = sig(th[k]) if isinstance(th[k], float) else th[k]
        entry.update(mean=sig(mean), std=sig(std), min=sig(a["min"]), max=sig(a["max"]))
        entry["std_seed_range"] = [sig(min(a["stds"])), sig(max(a["stds"]))]
        s0 = a["seed0"]
        entry["seed0"] = {"mean": sig(s0[0]), "std": sig(s0[1]), "min": sig(s0[2]), "max": sig(s0[3])}
        dist = th.get("dist")
        if dist in KURTOSIS:
            entry["std_rel_se_1seed"] = sig(math.sqrt((KURTOSIS[dist] - 1.0) / (4.0 * n_seed)), 4)
        tensors.append(entry)

        # Check the measured values against the rule.
        es = th["expected_std"]
        if dist == "constant" or dist == "deterministic":
            ok = (
                abs(a["min"] - th.get("expected_min", th["expected_mean"])) < 1e-6
                and abs(a["max"] - th.get("expected_max", th["expected_mean"])) < 1e-6
                and abs(std - es) < 1e-6
            )
        else:
            rel_se = math.sqrt((KURTOSIS[dist] - 1.0) / (4.0 * a["n"]))
            ok = abs(std / es - 1.0) < 6 * rel_se + 1e-4 and abs(mean) < 6 * es / math.sqrt(a["n"]) + 1e-6
            if dist == "uniform":
                ok = ok and a["max"] <= th["bound"] * (1 + 1e-6) and a["min"] >= -th["bound"] * (1 + 1e-6)
        if not ok:
            problems.append(f"{name}: rule {rule} expects mean {th['expected_mean']} std {es}, got {mean} {std}")

    by_rule: dict[str, int] = {}
    for e in tensors:
        by_rule[e["rule"]] = by_rule.get(e["rule"], 0) + 1
    doc = {
        "generator": "tools/parity/export_init_stats.py",
        "lerobot": lerobot.__version__ if hasattr(lerobot, "__version__") else "0.4.4",
        "torch": torch.__version__,
        "torchvision": torchvision.__version__,
        "what": "initial tensors of LeRobot's ACTPolicy(config) with pretrained_backbone_weights=None, "
        "state-dict names as in LeRobot's model.safetensors",
        "seeds": args.seeds,
        "averaging": f"mean/std pooled over the values of all {len(args.seeds)} seeds (torch.manual_seed(s) then "
        "ACTPolicy(config)); min/max over all seeds; std_seed_range = [smallest, largest] single-seed std; seed0 = "
        "the first seed's own statistics; std_rel_se_1seed = sqrt((kurtosis - 1) / (4 numel)), the relative "
        "standard error of one seed's sample std (kurtosis 1.8 uniform, 3 normal). std is the population std.",
        "pact_defaults": d,
        "config": lerobot_config,
        "rules": RULES,
        "rule_counts": by_rule,
        "notes": [
            "model.vae_encoder.* is an ACTEncoder but ACT._reset_parameters does not reach it: its linear1/linear2 "
            "and self_attn.out_proj weights are kaiming_uniform_a_sqrt5; only in_proj_weight is xavier (MHA's own "
            "init).",
            "Biases keep torch defaults everywhere (ACT._reset_parameters only touches dim > 1): MHA in_proj_bias "
            "and out_proj.bias are zeros, linear1/linear2 and projection biases are linear_bias_uniform.",
            "encoder_img_feat_input_proj is an nn.Conv2d outside the backbone: kaiming_uniform_a_sqrt5 with "
            "fan_in = in_channels * 1 * 1, bias linear_bias_uniform.",
            "The backbone's FrozenBatchNorm2d tensors are buffers (kind 'buffer'): not trained, not in parameters().",
            "fan_in / fan_out follow torch's _calculate_fan_in_and_fan_out (dim 0 = fan_out, dim 1 = fan_in, "
            "times the kernel size); in_proj_weight (3D, D) is one matrix: fan_in D, fan_out 3D.",
        ],
        "tensors": tensors,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    head = json.dumps({k: v for k, v in doc.items() if k != "tensors"}, indent=1)
    lines = ",\n".join("  " + json.dumps(e, separators=(",", ":")) for e in tensors)
    args.out.write_text(head[:-2] + ',\n "tensors": [\n' + lines + "\n ]\n}\n")
    json.loads(args.out.read_text())  # well-formed
    print(f"wrote {args.out}: {len(tensors)} tensors, rules {by_rule}, {args.out.stat().st_size} bytes")
    for p in problems:
        print(f"FAIL {p}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
