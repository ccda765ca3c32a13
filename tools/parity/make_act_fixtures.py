#!/usr/bin/env python3
"""Build LeRobot ACT parity fixtures for the Rust/candle port.

Every fixture is a checkpoint directory written by LeRobot itself (``ACTPolicy.save_pretrained`` plus the
pre/post-processor pipelines of ``make_act_pre_post_processors``), together with observations and the actions
LeRobot computes for them:

    postprocessor(policy.predict_action_chunk(preprocessor(observation)))

The weights are random but seeded, and every parameter LeRobot initialises to a constant (biases, LayerNorm and
FrozenBatchNorm affine parameters and statistics) is perturbed so that a port that forgets one of them fails.

Size budget: ResNet18 alone is ~45 MB in float32 (its conv weights are rounded to 16 levels per tensor so that git
compresses the file to ~9 MB, see ``quantize_backbone_convs``) and LeRobot only accepts torchvision ResNets as ACT
backbones, so exactly one ResNet18 weight file is written. The image cases share it: LeRobot's ACT has the same
state dict for any number and size of cameras (the backbone and the 1x1 projection are shared by all cameras), so
the image cases differ only in ``config.json`` and the processor statistics, and their ``model.safetensors`` is a
relative symlink to the first image case's file (checked byte-for-byte before it is replaced by the link).
Transformer variations (pre-norm, gelu, two decoder layers, MIN_MAX normalisation, temporal ensembling) use image-
less checkpoints whose only extra token is ``observation.environment_state``; LeRobot builds no backbone for those,
so they are tiny.

Files written per case directory (``tests/fixtures/act/<case>/``):

* LeRobot's own: ``config.json``, ``model.safetensors``, ``policy_preprocessor.json``,
  ``policy_preprocessor_step_3_normalizer_processor.safetensors``, ``policy_postprocessor.json``,
  ``policy_postprocessor_step_0_unnormalizer_processor.safetensors``.
* ``inputs_<k>.safetensors``: one unbatched observation: ``observation.state`` f32 [S],
  ``observation.images.<cam>`` f32 [3,H,W] in [0,1], ``observation.environment_state`` f32 [E] (when used).
* ``expected_<k>.safetensors``: ``action`` f32 [chunk_size, A] (unnormalised, the parity target),
  ``action_normalized`` f32 [chunk_size, A] (model output before the postprocessor), and debugging
  intermediates captured with forward hooks: ``debug.backbone.<cam>`` [512,h,w] (ResNet layer4 output),
  ``debug.encoder_out`` [S_enc, D] and ``debug.decoder_out`` [chunk_size, D] (after ``decoder.norm``).
* ``te_trace.safetensors`` (cases whose config enables temporal ensembling): a sequence of T observations stacked
  on a leading time axis (same keys as the inputs, shapes [T, ...]) and ``action`` [T, A] = what LeRobot's
  ``select_action`` returned at each step after the postprocessor, starting from ``policy.reset()``.
* ``train_0.safetensors`` (cases with ``train_batch``): LeRobot's training forward with the VAE encoder, made
  deterministic (latent = mu, dropout off): the raw batch (``observation.*`` [B, ...], ``action`` [B, C, A]
  unnormalised, ``action_is_pad`` u8 [B, C]) and ``expected.*``: ``action_normalized``, ``actions_hat`` [B,C,A]
  (normalised), ``mu`` / ``log_sigma_x2`` [B, latent], scalar ``l1_loss_v044`` (LeRobot 0.4.4: mean over all
  elements), ``l1_loss_v06`` (LeRobot >= 0.6: divided by the valid elements), ``kld_loss`` and
  ``loss = l1_loss_v044 + kl_weight * kld_loss``.
* ``normalization.json``: the normalisation mode per feature type and the exact statistics given to LeRobot.

Usage (regenerates everything; deterministic for a given seed and LeRobot/torch version):

    /work/venv/bin/python tools/parity/make_act_fixtures.py --out tests/fixtures/act --seed 20261213
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import torch
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.act.processor_act import make_act_pre_post_processors
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.converters import (
    batch_to_transition,
    policy_action_to_transition,
    transition_to_batch,
    transition_to_policy_action,
)
from safetensors.torch import save_file

STATE_KEY = "observation.state"
ENV_KEY = "observation.environment_state"
ACTION_KEY = "action"
IMAGE_PREFIX = "observation.images."

# ImageNet statistics, which LeRobot training writes for every camera by default (use_imagenet_stats=True).
IMAGENET_MEAN = [0.485, 0.456, 0.406]
IMAGENET_STD = [0.229, 0.224, 0.225]


@dataclass
class Case:
    """One fixture directory: an ACT configuration plus the observations to run through it."""

    name: str
    description: str
    # Weight group: cases in the same group must have identical state dicts and share one model.safetensors.
    group: str
    state_dim: int | None = 6
    env_dim: int | None = None
    action_dim: int = 6
    # Ordered (camera name, (H, W)); the order is the config's input_features order.
    cameras: list[tuple[str, tuple[int, int]]] = field(default_factory=list)
    imagenet_image_stats: bool = True
    config: dict = field(default_factory=dict)
    norm_map: dict[str, str] = field(
        default_factory=lambda: {"VISUAL": "MEAN_STD", "STATE": "MEAN_STD", "ACTION": "MEAN_STD"}
    )
    n_inputs: int = 2
    te_steps: int = 0
    # Batch size of the training-path fixture (train_0.safetensors); 0 = none.
    train_batch: int = 0


# Shared transformer settings of the image (ResNet18) group; all cases of a group must agree on them.
R18_CONFIG = dict(
    dim_model=64,
    n_heads=8,
    dim_feedforward=96,
    n_encoder_layers=2,
    n_decoder_layers=1,
    n_vae_encoder_layers=1,
    latent_dim=8,
    chunk_size=12,
    n_action_steps=12,
)

ENV_BASE = dict(
    dim_model=32,
    n_heads=4,
    dim_feedforward=48,
    n_encoder_layers=2,
    n_decoder_layers=1,
    n_vae_encoder_layers=1,
    latent_dim=8,
    chunk_size=10,
    n_action_steps=10,
)

ENV_NORM = {"STATE": "MEAN_STD", "ENV": "MEAN_STD", "ACTION": "MEAN_STD"}

CASES: list[Case] = [
    Case(
        name="r18_post_2cam",
        description="ResNet18, post-norm, relu, state 6 + two 64x80 cameras (front, wrist), no env state",
        group="r18",
        cameras=[("front", (64, 80)), ("wrist", (64, 80))],
        config=dict(R18_CONFIG),
        train_batch=2,
    ),
    Case(
        name="r18_post_1cam",
        description="same weights as r18_post_2cam; one 72x96 camera (front)",
        group="r18",
        cameras=[("front", (72, 96))],
        config=dict(R18_CONFIG),
    ),
    Case(
        name="r18_post_2cam_mixed",
        description=(
            "same weights as r18_post_2cam; cameras listed wrist (48x64) before front (64x80), so the token "
            "order follows the config, and per-channel dataset image statistics instead of ImageNet ones"
        ),
        group="r18",
        cameras=[("wrist", (48, 64)), ("front", (64, 80))],
        imagenet_image_stats=False,
        config=dict(R18_CONFIG),
    ),
    Case(
        name="env_post_te",
        description=(
            "no camera, post-norm, relu, state 6 + env state 4 (ENV normalised MEAN_STD), temporal ensembling "
            "(coeff 0.01, n_action_steps 1) with a select_action trace"
        ),
        group="env_post_te",
        env_dim=4,
        config=dict(ENV_BASE, n_action_steps=1, temporal_ensemble_coeff=0.01),
        norm_map=dict(ENV_NORM),
        te_steps=14,
    ),
    Case(
        name="env_pre_norm",
        description="no camera, pre-norm (adds encoder.norm), relu, state 6 + env state 4",
        group="env_pre_norm",
        env_dim=4,
        config=dict(ENV_BASE, pre_norm=True),
        norm_map=dict(ENV_NORM),
        train_batch=3,
    ),
    Case(
        name="env_post_gelu",
        description="no camera, post-norm, gelu feed-forward, state 6 + env state 4",
        group="env_post_gelu",
        env_dim=4,
        config=dict(ENV_BASE, feedforward_activation="gelu"),
        norm_map=dict(ENV_NORM),
    ),
    Case(
        name="env_post_dec2",
        description="no camera, post-norm, relu, n_decoder_layers=2 (both layers used, then decoder.norm)",
        group="env_post_dec2",
        env_dim=4,
        config=dict(ENV_BASE, n_decoder_layers=2),
        norm_map=dict(ENV_NORM),
    ),
    Case(
        name="env_minmax_pre_gelu_dec2",
        description=(
            "no camera, state 6 + env state 5, action 4, pre-norm, gelu, 2 decoder layers, 3 heads of 8, "
            "MIN_MAX normalisation for STATE, ENV and ACTION"
        ),
        group="env_minmax_pre_gelu_dec2",
        env_dim=5,
        action_dim=4,
        config=dict(
            ENV_BASE,
            dim_model=24,
            n_heads=3,
            pre_norm=True,
            feedforward_activation="gelu",
            n_decoder_layers=2,
            chunk_size=8,
            n_action_steps=8,
        ),
        norm_map={"STATE": "MIN_MAX", "ENV": "MIN_MAX", "ACTION": "MIN_MAX"},
    ),
]


def build_config(case: Case) -> ACTConfig:
    """The ACTConfig of a case, with input features in the case's order."""
    input_features: dict[str, PolicyFeature] = {}
    if case.state_dim is not None:
        input_features[STATE_KEY] = PolicyFeature(type=FeatureType.STATE, shape=(case.state_dim,))
    if case.env_dim is not None:
        input_features[ENV_KEY] = PolicyFeature(type=FeatureType.ENV, shape=(case.env_dim,))
    for cam, (h, w) in case.cameras:
        input_features[IMAGE_PREFIX + cam] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, h, w))
    output_features = {ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(case.action_dim,))}
    return ACTConfig(
        input_features=input_features,
        output_features=output_features,
        normalization_mapping={k: NormalizationMode(v) for k, v in case.norm_map.items()},
        pretrained_backbone_weights=None,  # random init; no download
        device="cpu",
        push_to_hub=False,
        **case.config,
    )


def perturb_constants(policy: ACTPolicy, gen: torch.Generator) -> None:
    """Replace LeRobot's constant initialisations with seeded random values.

    torch initialises biases (MHA, projections), LayerNorm affine parameters and FrozenBatchNorm buffers to
    0/1 constants; a port that skipped any of them would still match. Linear/conv weights keep LeRobot's own
    random init (xavier / kaiming), drawn from the seeded global generator.
    """
    with torch.no_grad():
        for name, tensor in list(policy.named_parameters()) + list(policy.named_buffers()):
            if not tensor.is_floating_point() or name.endswith("vae_encoder_pos_enc"):
                continue
            is_backbone = name.startswith("model.backbone.")
            if is_backbone:
                # FrozenBatchNorm2d buffers: weight, bias, running_mean, running_var (all 1-D).
                if tensor.dim() != 1:
                    continue
                n = tensor.numel()
                if name.endswith("running_var"):
                    tensor.copy_(0.5 + 1.5 * torch.rand(n, generator=gen))
                elif name.endswith("running_mean"):
                    tensor.copy_(0.1 * torch.randn(n, generator=gen))
                elif name.endswith("weight"):
                    tensor.copy_(0.6 + 0.5 * torch.rand(n, generator=gen))
                elif name.endswith("bias"):
                    tensor.copy_(0.1 * torch.randn(n, generator=gen))
                continue
            if name.endswith("bias"):
                tensor.copy_(0.2 * torch.randn(tensor.shape, generator=gen))
            elif ".norm" in name and name.endswith("weight"):
                tensor.copy_(1.0 + 0.2 * torch.randn(tensor.shape, generator=gen))


def quantize_backbone_convs(policy: ACTPolicy) -> None:
    """Round every ResNet conv weight to 16 levels on a per-tensor power-of-two grid.

    Keeps LeRobot's kaiming-initialised values up to rounding (step = 2^round(log2(std/2.5)), integers -8..7),
    so the weights are still generic float32 numbers to a port, but each float has at most 4 significant bits:
    git's zlib packs the 45 MB ResNet18 file into ~9 MB instead of ~42 MB. The file itself is unchanged in
    format and size (LeRobot's own float32 safetensors).
    """
    with torch.no_grad():
        for name, tensor in policy.named_parameters():
            if name.startswith("model.backbone.") and tensor.dim() == 4:
                step = 2.0 ** round(math.log2(tensor.std().item() / 2.5))
                tensor.copy_(torch.clamp(torch.round(tensor / step), -8, 7) * step)


def calibrate_frozen_bn(policy: ACTPolicy, gen: torch.Generator, size: tuple[int, int]) -> None:
    """Set every FrozenBatchNorm2d's statistics from the activations it sees on random images.

    With torch's default 0/1 statistics a random ResNet's layer4 output hardly depends on its input, which would
    make the image part of a parity test weak. Like a data-dependent initialisation, each frozen BN gets the
    per-channel mean/variance of its actual input (measured in a pre-hook, so layers are calibrated in order
    during one pass), then seeded jitter so that the statistics are not exactly those of the batch.
    """
    backbone = policy.model.backbone
    bns = [m for m in backbone.modules() if type(m).__name__ == "FrozenBatchNorm2d"]

    def pre_hook(module, inputs):
        x = inputs[0]
        c = x.shape[1]
        mean = x.mean(dim=(0, 2, 3))
        var = x.var(dim=(0, 2, 3), unbiased=False)
        module.running_mean.copy_(mean + 0.05 * var.sqrt() * torch.randn(c, generator=gen))
        module.running_var.copy_(var * (0.8 + 0.4 * torch.rand(c, generator=gen)) + 1e-3)

    hooks = [bn.register_forward_pre_hook(pre_hook) for bn in bns]
    h, w = size
    coarse = torch.rand(8, 3, (h + 7) // 8, (w + 7) // 8, generator=gen)
    images = torch.nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)
    images = (images - torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)) / torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    try:
        with torch.no_grad():
            backbone(images)
    finally:
        for hk in hooks:
            hk.remove()


def make_stats(case: Case, gen: torch.Generator) -> dict[str, dict[str, torch.Tensor]]:
    """Dataset-like statistics (min, max, mean, std) for every feature of a case."""

    def vector_stats(dim: int, scale: float) -> dict[str, torch.Tensor]:
        mean = scale * torch.randn(dim, generator=gen)
        std = 1.0 + 4.0 * torch.rand(dim, generator=gen)
        lo = mean - (1.5 + torch.rand(dim, generator=gen)) * std
        hi = mean + (1.5 + torch.rand(dim, generator=gen)) * std
        return {"mean": mean, "std": std, "min": lo, "max": hi}

    stats: dict[str, dict[str, torch.Tensor]] = {}
    if case.state_dim is not None:
        stats[STATE_KEY] = vector_stats(case.state_dim, 10.0)
    if case.env_dim is not None:
        stats[ENV_KEY] = vector_stats(case.env_dim, 2.0)
    stats[ACTION_KEY] = vector_stats(case.action_dim, 10.0)
    for cam, _ in case.cameras:
        if case.imagenet_image_stats:
            mean, std = torch.tensor(IMAGENET_MEAN), torch.tensor(IMAGENET_STD)
        else:
            mean = 0.3 + 0.4 * torch.rand(3, generator=gen)
            std = 0.1 + 0.2 * torch.rand(3, generator=gen)
        stats[IMAGE_PREFIX + cam] = {
            "mean": mean.reshape(3, 1, 1),
            "std": std.reshape(3, 1, 1),
            "min": torch.zeros(3, 1, 1),
            "max": torch.ones(3, 1, 1),
        }
    return stats


def make_observation(case: Case, stats: dict, gen: torch.Generator) -> dict[str, torch.Tensor]:
    """One unbatched observation, drawn around the statistics; images are smooth-ish noise in [0,1]."""
    obs: dict[str, torch.Tensor] = {}
    for key, dim in ((STATE_KEY, case.state_dim), (ENV_KEY, case.env_dim)):
        if dim is not None:
            s = stats[key]
            obs[key] = s["mean"] + s["std"] * torch.randn(dim, generator=gen)
    for cam, (h, w) in case.cameras:
        # Low-resolution noise upsampled, plus fine noise: spatial structure, values inside [0,1].
        coarse = torch.rand(1, 3, (h + 7) // 8, (w + 7) // 8, generator=gen)
        img = torch.nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)[0]
        img = (0.8 * img + 0.2 * torch.rand(3, h, w, generator=gen)).clamp(0.0, 1.0)
        obs[IMAGE_PREFIX + cam] = img.contiguous()
    return obs


def load_pipelines(ckpt: Path) -> tuple[PolicyProcessorPipeline, PolicyProcessorPipeline]:
    """LeRobot's pre/post-processors, loaded back from the checkpoint directory."""
    pre = PolicyProcessorPipeline.from_pretrained(
        ckpt,
        config_filename="policy_preprocessor.json",
        to_transition=batch_to_transition,
        to_output=transition_to_batch,
    )
    post = PolicyProcessorPipeline.from_pretrained(
        ckpt,
        config_filename="policy_postprocessor.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return pre, post


def run_chunk(policy: ACTPolicy, pre, post, obs: dict, cams: list[str]) -> dict[str, torch.Tensor]:
    """LeRobot's preprocessor -> predict_action_chunk -> postprocessor, with debugging intermediates."""
    captured: dict[str, list[torch.Tensor]] = {"backbone": [], "encoder": [], "decoder": []}
    hooks = [
        policy.model.encoder.register_forward_hook(lambda m, i, o: captured["encoder"].append(o.detach())),
        policy.model.decoder.register_forward_hook(lambda m, i, o: captured["decoder"].append(o.detach())),
    ]
    if cams:
        hooks.append(
            policy.model.backbone.register_forward_hook(
                lambda m, i, o: captured["backbone"].append(o["feature_map"].detach())
            )
        )
    try:
        batch = pre({k: v.clone() for k, v in obs.items()})
        normalized = policy.predict_action_chunk(batch)
        action = post(normalized.clone())
    finally:
        for h in hooks:
            h.remove()
    out = {
        "action": action[0].contiguous(),
        "action_normalized": normalized[0].contiguous(),
        "debug.encoder_out": captured["encoder"][0][:, 0].contiguous(),
        "debug.decoder_out": captured["decoder"][0][:, 0].contiguous(),
    }
    for cam, fm in zip(cams, captured["backbone"], strict=True):
        out[f"debug.backbone.{cam}"] = fm[0].contiguous()
    return out


def make_train_batch(case: Case, stats: dict, gen: torch.Generator) -> dict[str, torch.Tensor]:
    """A raw training batch: observations [B, ...], unnormalised ``action`` [B,C,A], ``action_is_pad`` [B,C]."""
    b, chunk = case.train_batch, case.config["chunk_size"]
    samples = [make_observation(case, stats, gen) for _ in range(b)]
    raw = {key: torch.stack([o[key] for o in samples]) for key in samples[0]}
    a = stats[ACTION_KEY]
    raw[ACTION_KEY] = a["mean"] + a["std"] * torch.randn(b, chunk, case.action_dim, generator=gen)
    pad = torch.zeros(b, chunk, dtype=torch.bool)
    for i in range(b):
        pad[i, chunk - 3 * i :] = True  # sample i has its last 3*i steps padded (sample 0 none)
    raw["action_is_pad"] = pad
    return raw


def lerobot_training_forward(policy: ACTPolicy, pre, raw: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """LeRobot's training forward (VAE encoder on) made deterministic, with its loss terms.

    ``ACTPolicy.forward`` in train mode samples the latent as ``mu + exp(log_sigma_x2 / 2) * randn``; here
    ``torch.randn_like`` is patched to return zeros, so the latent is exactly ``mu``, and every dropout is put
    in eval mode (only ``policy.model`` stays in training mode, which is what selects the VAE branch).
    Returns the ``expected.*`` tensors (see the module docstring).
    """
    captured = {}

    def hook(_m, _i, out):
        captured["actions_hat"] = out[0].detach()
        captured["mu"] = out[1][0].detach()
        captured["log_sigma_x2"] = out[1][1].detach()

    policy.train()
    for name, module in policy.named_modules():
        if name not in ("", "model"):
            module.eval()
    handle = policy.model.register_forward_hook(hook)
    real_randn_like = torch.randn_like
    torch.randn_like = torch.zeros_like  # latent = mu
    try:
        with torch.no_grad():
            batch = pre({k: v.clone() for k, v in raw.items()})
            loss, loss_dict = policy.forward(batch)
    finally:
        torch.randn_like = real_randn_like
        handle.remove()
        policy.eval()

    # LeRobot >= 0.6 divides the masked L1 by the number of valid elements instead of all elements.
    action_dim = batch[ACTION_KEY].shape[-1]
    valid = (~batch["action_is_pad"]).unsqueeze(-1).float()
    err = (batch[ACTION_KEY] - captured["actions_hat"]).abs() * valid
    l1_v06 = err.sum() / torch.clamp(valid.sum() * action_dim, min=1.0)
    return {
        "expected.action_normalized": batch[ACTION_KEY].contiguous(),
        "expected.actions_hat": captured["actions_hat"].contiguous(),
        "expected.mu": captured["mu"].contiguous(),
        "expected.log_sigma_x2": captured["log_sigma_x2"].contiguous(),
        "expected.l1_loss_v044": torch.tensor(loss_dict["l1_loss"], dtype=torch.float32),
        "expected.l1_loss_v06": l1_v06.to(torch.float32),
        "expected.kld_loss": torch.tensor(loss_dict["kld_loss"], dtype=torch.float32),
        "expected.loss": loss.detach().to(torch.float32),
    }


def link_shared_weights(case_dir: Path, primary: Path) -> None:
    """Replace case_dir/model.safetensors by a relative symlink to primary when the bytes are identical."""
    mine = case_dir / "model.safetensors"
    if mine.read_bytes() != primary.read_bytes():
        sys.exit(f"error: {mine} differs from {primary}; cases of one weight group must share a state dict")
    mine.unlink()
    mine.symlink_to(os.path.relpath(primary, case_dir))


def stats_to_json(stats: dict[str, dict[str, torch.Tensor]]) -> dict:
    return {k: {s: v.tolist() for s, v in d.items()} for k, d in stats.items()}


def build_case(case: Case, out_root: Path, seed: int, groups: dict) -> dict:
    """Write one case directory and return its summary for the README/manifest."""
    case_dir = out_root / case.name
    if case_dir.exists():
        shutil.rmtree(case_dir)
    case_dir.mkdir(parents=True)
    seed_offset = sum(map(ord, case.name))
    gen = torch.Generator().manual_seed(seed + seed_offset)

    cfg = build_config(case)
    if case.group in groups:
        # Same weights as the group's first case: LeRobot's state dict does not depend on cameras.
        policy = ACTPolicy(cfg)
        policy.load_state_dict(groups[case.group]["state"], strict=True)
    else:
        torch.manual_seed(seed + sum(map(ord, case.group)))
        policy = ACTPolicy(cfg)
        wgen = torch.Generator().manual_seed(seed + 7 * sum(map(ord, case.group)))
        perturb_constants(policy, wgen)
        if case.cameras:
            quantize_backbone_convs(policy)
            calibrate_frozen_bn(policy, wgen, case.cameras[0][1])
    policy.eval()

    stats = make_stats(case, gen)
    pre, post = make_act_pre_post_processors(cfg, dataset_stats=stats)
    policy.save_pretrained(case_dir)
    pre.save_pretrained(case_dir)
    post.save_pretrained(case_dir)
    if case.group in groups:
        link_shared_weights(case_dir, groups[case.group]["file"])
    else:
        groups[case.group] = {"state": policy.state_dict(), "file": case_dir / "model.safetensors"}

    # Reload everything from disk, exactly as a user would, and run LeRobot's inference path.
    loaded = ACTPolicy.from_pretrained(case_dir)
    loaded.eval()
    pre_l, post_l = load_pipelines(case_dir)
    cams = [IMAGE_PREFIX + c for c, _ in case.cameras]
    cam_names = [c for c, _ in case.cameras]
    ranges = []
    for k in range(case.n_inputs):
        obs = make_observation(case, stats, gen)
        expected = run_chunk(loaded, pre_l, post_l, obs, cam_names)
        save_file(obs, str(case_dir / f"inputs_{k}.safetensors"))
        save_file(expected, str(case_dir / f"expected_{k}.safetensors"))
        ranges.append((expected["action"].min().item(), expected["action"].max().item()))

    if case.te_steps:
        loaded.reset()
        steps = [make_observation(case, stats, gen) for _ in range(case.te_steps)]
        actions = []
        for obs in steps:
            batch = pre_l({k: v.clone() for k, v in obs.items()})
            actions.append(post_l(loaded.select_action(batch))[0])
        trace = {k: torch.stack([o[k] for o in steps]).contiguous() for k in steps[0]}
        trace["action"] = torch.stack(actions).contiguous()
        save_file(trace, str(case_dir / "te_trace.safetensors"))

    if case.train_batch:
        tgen = torch.Generator().manual_seed(seed + seed_offset + 1)
        raw = make_train_batch(case, stats, tgen)
        record = {k: v.contiguous() for k, v in raw.items() if k != "action_is_pad"}
        record["action_is_pad"] = raw["action_is_pad"].to(torch.uint8)
        record.update(lerobot_training_forward(loaded, pre_l, raw))
        save_file(record, str(case_dir / "train_0.safetensors"))

    norm = {
        "normalization_mapping": case.norm_map,
        "eps": 1e-8,
        "imagenet_image_stats": case.imagenet_image_stats if cams else None,
        "stats": stats_to_json(stats),
    }
    (case_dir / "normalization.json").write_text(json.dumps(norm, indent=2) + "\n")
    n_params = sum(p.numel() for p in loaded.parameters())
    owner = groups[case.group]["file"].parent
    return {
        "case": case.name,
        "description": case.description,
        "weights_shared_with": None if owner == case_dir else owner.name,
        "cameras": [f"{c} {h}x{w}" for c, (h, w) in case.cameras],
        "state_dim": case.state_dim,
        "env_dim": case.env_dim,
        "action_dim": case.action_dim,
        "config": case.config,
        "normalization_mapping": case.norm_map,
        "n_inputs": case.n_inputs,
        "te_steps": case.te_steps,
        "train_batch": case.train_batch,
        "parameters": n_params,
        "action_range": [min(r[0] for r in ranges), max(r[1] for r in ranges)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("tests/fixtures/act"), help="fixture root directory")
    parser.add_argument("--seed", type=int, default=20261213, help="base seed for weights, stats and inputs")
    parser.add_argument("--only", nargs="*", default=None, help="build only these case names")
    args = parser.parse_args()

    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    args.out.mkdir(parents=True, exist_ok=True)
    groups: dict = {}
    summary = []
    for case in CASES:
        if args.only and case.name not in args.only:
            continue
        info = build_case(case, args.out, args.seed, groups)
        summary.append(info)
        print(json.dumps({"case": info["case"], "params": info["parameters"], "action_range": info["action_range"]}))
    import lerobot

    manifest = {
        "generator": "tools/parity/make_act_fixtures.py",
        "seed": args.seed,
        "lerobot": lerobot.__version__,
        "torch": torch.__version__,
        "cases": summary,
    }
    (args.out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")


if __name__ == "__main__":
    main()
