"""PACT in LeRobot: ACT plus one encoder token carrying the episode phase.

The network is LeRobot's ACT (its encoder, decoder, VAE encoder and sine position classes are imported, and every
parameter keeps ACT's name), with what pact adds (src/policy/phase.rs):

- φ = frame / ``max_episode_length`` clamped to [0, 1]; ``[sin(kπφ), cos(kπφ)]`` for k = 1..F, interleaved;
- ``model.encoder_phase_input_proj`` (Linear 2F → D) makes the phase token;
- ``model.encoder_1d_feature_pos_embed`` has one more row, the phase's, after latent, state and env;
- encoder tokens: latent, [state], [env], phase, camera pixels (cameras in config order, row-major).

Where φ comes from:

- training (``forward``): the frame index of each sample in its episode: the batch's ``frame_index`` when present,
  else ``index`` minus the first index of ``episode_index``'s episode (LeRobot's preprocessor keeps only
  ``index`` / ``episode_index``; the episode table comes from the dataset metadata ``make_policy`` passes in);
- ``select_action``: the number of ``select_action`` calls since ``reset()`` (frame 0 right after a reset);
- ``predict_action_chunk(batch, phase=...)``: an explicit phase per batch row (``pact policy infer``'s ``phase``).
"""

from __future__ import annotations

import logging
import math
from itertools import chain

import einops
import torch
import torch.nn.functional as F  # noqa: N812
import torchvision
from lerobot.policies.act.modeling_act import (
    ACTDecoder,
    ACTEncoder,
    ACTPolicy,
    ACTSinusoidalPositionEmbedding2d,
    ACTTemporalEnsembler,
    create_sinusoidal_pos_embedding,
)
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE
from torch import Tensor, nn
from torchvision.models._utils import IntermediateLayerGetter
from torchvision.ops.misc import FrozenBatchNorm2d

from lerobot_policy_pact.configuration_pact import PACTConfig

# Private batch key the policy uses to hand the phase (B,) to the network.
PHASE_KEY = "pact.phase"


def fourier_features(phase: Tensor, n_freq: int) -> Tensor:
    """(B,) phases → (B, 2·n_freq) as ``[sin(πφ), cos(πφ), sin(2πφ), …]``, computed in float32 as pact does
    ((k·π)·φ per element)."""
    phase = phase.to(torch.float32)
    freqs = torch.arange(1, n_freq + 1, dtype=torch.float32, device=phase.device) * torch.tensor(
        math.pi, dtype=torch.float32, device=phase.device
    )
    angles = phase.reshape(-1, 1) * freqs.reshape(1, -1)
    return torch.stack([angles.sin(), angles.cos()], dim=2).reshape(phase.shape[0], 2 * n_freq)


def phase_of_frames(frames: Tensor, max_episode_length: int) -> Tensor:
    """frame / max_episode_length clamped to [0, 1] in float32 (all zeros when the length is 0)."""
    if max_episode_length <= 0:
        return torch.zeros(frames.shape, dtype=torch.float32, device=frames.device)
    return (frames.to(torch.float32) / float(max_episode_length)).clamp(0.0, 1.0)


class PactSmallBackbone(nn.Module):
    """pact's ``pact_small`` CNN: 3×3 stride-2 padding-1 convolutions with bias, each followed by ReLU
    (src/policy/act/small_backbone.rs); weights under ``model.backbone.layers.{i}``."""

    def __init__(self, channels: list[int]):
        super().__init__()
        cins = [3, *channels[:-1]]
        self.layers = nn.ModuleList(
            nn.Conv2d(cin, c, kernel_size=3, stride=2, padding=1) for cin, c in zip(cins, channels, strict=True)
        )
        self.out_channels = channels[-1]

    def forward(self, x: Tensor) -> dict[str, Tensor]:
        for conv in self.layers:
            x = F.relu(conv(x))
        return {"feature_map": x}


class PACT(nn.Module):
    """The PACT network (``policy.model``): ACT's modules and names plus the phase projection and position row."""

    def __init__(self, config: PACTConfig):
        super().__init__()
        self.config = config
        d = config.dim_model
        if config.use_vae:
            self.vae_encoder = ACTEncoder(config, is_vae_encoder=True)
            self.vae_encoder_cls_embed = nn.Embedding(1, d)
            if config.robot_state_feature:
                self.vae_encoder_robot_state_input_proj = nn.Linear(config.robot_state_feature.shape[0], d)
            self.vae_encoder_action_input_proj = nn.Linear(config.action_feature.shape[0], d)
            self.vae_encoder_latent_output_proj = nn.Linear(d, config.latent_dim * 2)
            n_vae_tokens = 1 + config.chunk_size + (1 if config.robot_state_feature else 0)
            self.register_buffer("vae_encoder_pos_enc", create_sinusoidal_pos_embedding(n_vae_tokens, d).unsqueeze(0))
        if config.image_features:
            if config.uses_small_backbone:
                self.backbone = PactSmallBackbone(list(config.small_backbone_channels))
                feat_channels = self.backbone.out_channels
            else:
                resnet = getattr(torchvision.models, config.vision_backbone)(
                    replace_stride_with_dilation=[False, False, config.replace_final_stride_with_dilation],
                    weights=config.pretrained_backbone_weights,
                    norm_layer=FrozenBatchNorm2d,
                )
                self.backbone = IntermediateLayerGetter(resnet, return_layers={"layer4": "feature_map"})
                feat_channels = resnet.fc.in_features
        self.encoder = ACTEncoder(config)
        self.decoder = ACTDecoder(config)
        if config.robot_state_feature:
            self.encoder_robot_state_input_proj = nn.Linear(config.robot_state_feature.shape[0], d)
        if config.env_state_feature:
            self.encoder_env_state_input_proj = nn.Linear(config.env_state_feature.shape[0], d)
        self.encoder_latent_input_proj = nn.Linear(config.latent_dim, d)
        self.encoder_phase_input_proj = nn.Linear(2 * config.phase_fourier_features, d)
        if config.image_features:
            self.encoder_img_feat_input_proj = nn.Conv2d(feat_channels, d, kernel_size=1)
        n_1d_tokens = 2 + (1 if config.robot_state_feature else 0) + (1 if config.env_state_feature else 0)
        self.encoder_1d_feature_pos_embed = nn.Embedding(n_1d_tokens, d)
        if config.image_features:
            self.encoder_cam_feat_pos_embed = ACTSinusoidalPositionEmbedding2d(d // 2)
        self.decoder_pos_embed = nn.Embedding(config.chunk_size, d)
        self.action_head = nn.Linear(d, config.action_feature.shape[0])
        # ACT's init of the transformer weights (xavier-uniform on every matrix).
        for p in chain(self.encoder.parameters(), self.decoder.parameters()):
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    def _latent(self, batch: dict[str, Tensor], batch_size: int, device: torch.device):
        """The latent token: sampled from the VAE encoder when training with actions, else zeros."""
        cfg = self.config
        if not (cfg.use_vae and self.training and ACTION in batch):
            if cfg.use_vae and self.training:
                raise ValueError("training PACT with use_vae needs the batch's actions")
            return torch.zeros(batch_size, cfg.latent_dim, dtype=torch.float32, device=device), None, None
        cls = einops.repeat(self.vae_encoder_cls_embed.weight, "1 d -> b 1 d", b=batch_size)
        parts = [cls]
        if cfg.robot_state_feature:
            parts.append(self.vae_encoder_robot_state_input_proj(batch[OBS_STATE]).unsqueeze(1))
        parts.append(self.vae_encoder_action_input_proj(batch[ACTION]))
        tokens = torch.cat(parts, dim=1)
        n_lead = len(parts) - 1
        lead_pad = torch.zeros(batch_size, n_lead, dtype=torch.bool, device=device)
        key_padding_mask = torch.cat([lead_pad, batch["action_is_pad"]], dim=1)
        pos = self.vae_encoder_pos_enc.clone().detach()
        cls_out = self.vae_encoder(
            tokens.permute(1, 0, 2), pos_embed=pos.permute(1, 0, 2), key_padding_mask=key_padding_mask
        )[0]
        params = self.vae_encoder_latent_output_proj(cls_out)
        mu = params[:, : cfg.latent_dim]
        log_sigma_x2 = params[:, cfg.latent_dim :]
        return mu + log_sigma_x2.div(2).exp() * torch.randn_like(mu), mu, log_sigma_x2

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, tuple[Tensor, Tensor] | tuple[None, None]]:
        """``batch``: normalised inputs as ACT takes them (``observation.images`` a list per camera), and
        ``PHASE_KEY`` (B,) phases in [0, 1]. Returns (B, chunk_size, A) normalised actions and (mu, log σ²)."""
        cfg = self.config
        if OBS_IMAGES in batch:
            batch_size, device = batch[OBS_IMAGES][0].shape[0], batch[OBS_IMAGES][0].device
        else:
            batch_size, device = batch[OBS_ENV_STATE].shape[0], batch[OBS_ENV_STATE].device
        phase = batch[PHASE_KEY]
        if tuple(phase.shape) != (batch_size,):
            raise ValueError(f"PACT needs one phase per batch row ({batch_size},), got {tuple(phase.shape)}")
        latent, mu, log_sigma_x2 = self._latent(batch, batch_size, device)
        tokens = [self.encoder_latent_input_proj(latent)]
        pos = list(self.encoder_1d_feature_pos_embed.weight.unsqueeze(1))
        if cfg.robot_state_feature:
            tokens.append(self.encoder_robot_state_input_proj(batch[OBS_STATE]))
        if cfg.env_state_feature:
            tokens.append(self.encoder_env_state_input_proj(batch[OBS_ENV_STATE]))
        features = fourier_features(phase.to(device).clamp(0.0, 1.0), cfg.phase_fourier_features)
        tokens.append(self.encoder_phase_input_proj(features))
        if cfg.image_features:
            for img in batch[OBS_IMAGES]:
                fmap = self.backbone(img)["feature_map"]
                cam_pos = self.encoder_cam_feat_pos_embed(fmap).to(dtype=fmap.dtype)
                fmap = self.encoder_img_feat_input_proj(fmap)
                tokens.extend(einops.rearrange(fmap, "b c h w -> (h w) b c"))
                pos.extend(einops.rearrange(cam_pos, "b c h w -> (h w) b c"))
        tokens = torch.stack(tokens, dim=0)
        pos = torch.stack(pos, dim=0)
        encoder_out = self.encoder(tokens, pos_embed=pos)
        decoder_in = torch.zeros((cfg.chunk_size, batch_size, cfg.dim_model), dtype=pos.dtype, device=pos.device)
        decoder_out = self.decoder(
            decoder_in,
            encoder_out,
            encoder_pos_embed=pos,
            decoder_pos_embed=self.decoder_pos_embed.weight.unsqueeze(1),
        )
        actions = self.action_head(decoder_out.transpose(0, 1))
        return actions, (mu, log_sigma_x2)


def _episode_starts(dataset_meta) -> tuple[dict[int, int], int] | None:
    """{episode_index: first global index} and the longest episode, from LeRobot's dataset metadata."""
    episodes = getattr(dataset_meta, "episodes", None)
    if episodes is None:
        return None
    starts = {int(e): int(s) for e, s in zip(episodes["episode_index"], episodes["dataset_from_index"], strict=True)}
    longest = max((int(n) for n in episodes["length"]), default=0)
    return starts, longest


def _session_max_frames(dataset_meta) -> int | None:
    """``max_episode_frames`` of info.json (episode_time_s × fps of the pact recording session), if any."""
    info = getattr(dataset_meta, "info", None) or {}
    value = info.get("max_episode_frames")
    return int(value) if value else None


class PACTPolicy(ACTPolicy):
    """ACT's policy (loss, optimiser groups, action queue, temporal ensembling) around the PACT network."""

    config_class = PACTConfig
    name = "pact"

    def __init__(self, config: PACTConfig, dataset_meta=None, **kwargs):
        # ACTPolicy.__init__ would build ACT's network; this builds PACT's and otherwise does the same.
        PreTrainedPolicy.__init__(self, config)
        config.validate_features()
        self.config = config
        self._episode_start: Tensor | None = None
        table = _episode_starts(dataset_meta) if dataset_meta is not None else None
        if table is not None:
            starts, longest = table
            start = torch.full((max(starts) + 1,), -1, dtype=torch.long)
            for ep, first in starts.items():
                start[ep] = first
            self._episode_start = start
            # As `pact train`: the phase denominator is the given length, else the recording session's
            # maximum (`max_episode_frames`, which `pact record` writes in info.json), and at least the
            # longest episode.
            given = config.max_episode_length or _session_max_frames(dataset_meta)
            wanted = max(given or 0, longest)
            if wanted != config.max_episode_length:
                logging.info(
                    "PACT: max_episode_length %s -> %d (info.json max_episode_frames %s, longest episode %d)",
                    config.max_episode_length,
                    wanted,
                    _session_max_frames(dataset_meta),
                    longest,
                )
                config.max_episode_length = wanted
            if config.fps is None and getattr(dataset_meta, "fps", None) is not None:
                config.fps = int(dataset_meta.fps)
        self.model = PACT(config)
        if config.temporal_ensemble_coeff is not None:
            self.temporal_ensembler = ACTTemporalEnsembler(config.temporal_ensemble_coeff, config.chunk_size)
        self.reset()

    def reset(self):
        """Call at the start of every episode: the phase restarts at frame 0."""
        super().reset()
        self._step = 0

    def _max_len(self) -> int:
        if self.config.max_episode_length is None:
            raise ValueError(
                "PACT needs config.max_episode_length (the frame count that maps to phase 1): train on a dataset "
                "or set --policy.max_episode_length"
            )
        return self.config.max_episode_length

    def frame_indices(self, batch: dict[str, Tensor]) -> Tensor:
        """Each training sample's frame index in its episode (B,)."""
        if "frame_index" in batch:
            return batch["frame_index"].reshape(-1)
        if "index" in batch and "episode_index" in batch:
            if self._episode_start is None:
                raise ValueError(
                    "PACT training needs each sample's frame index: the batch has no frame_index and the policy "
                    "was built without the dataset metadata (make_policy(cfg, ds_meta=dataset.meta))"
                )
            index = batch["index"].reshape(-1)
            episode = batch["episode_index"].reshape(-1)
            start = self._episode_start.to(index.device)[episode.long()]
            if bool((start < 0).any()):
                raise ValueError("PACT: a sample's episode_index is not in the dataset metadata")
            return index.long() - start
        raise ValueError("PACT training needs frame_index, or index and episode_index, in the batch")

    def _with_phase(self, batch: dict[str, Tensor], phase: Tensor) -> dict[str, Tensor]:
        batch = dict(batch)
        batch[PHASE_KEY] = phase.reshape(-1).to(torch.float32)
        return batch

    def _batch_size(self, batch: dict[str, Tensor]) -> int:
        key = next(iter(self.config.image_features), None) or OBS_ENV_STATE
        return batch[key].shape[0]

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], phase: Tensor | float | None = None) -> Tensor:
        """The normalised chunk. ``phase``: per batch row (or one value for all); default the phase of the
        current step (``select_action`` calls since ``reset()``)."""
        n = self._batch_size(batch)
        if phase is None:
            phase = phase_of_frames(torch.full((n,), self._step), self._max_len())
        phase = torch.as_tensor(phase, dtype=torch.float32).reshape(-1)
        if phase.numel() == 1 and n > 1:
            phase = phase.expand(n)
        return super().predict_action_chunk(self._with_phase(batch, phase))

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor]) -> Tensor:
        """ACT's action queue / temporal ensembling, the phase counted in calls since ``reset()``."""
        action = super().select_action(batch)
        self._step += 1
        return action

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """ACT's loss (masked L1 + kl_weight·KL), the phase from each sample's frame index."""
        phase = phase_of_frames(self.frame_indices(batch), self._max_len())
        return super().forward(self._with_phase(batch, phase))
