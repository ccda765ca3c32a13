"""PACT's configuration: LeRobot's ``ACTConfig`` (same field names and defaults) plus the phase settings.

The extra fields are the ones pact writes in a PACT ``config.json`` (src/policy/act/config.rs), so a checkpoint
goes both ways without translation:

- ``phase_fourier_features`` (F): the phase φ enters as ``[sin(kπφ), cos(kπφ)]`` for k = 1..F (2F inputs);
- ``max_episode_length``: the frame count that maps to φ = 1 (φ = frame / max_episode_length, clamped to
  [0, 1]); when training, as in ``pact train``: the value given, else the session maximum ``pact record`` notes
  in info.json (``max_episode_frames``), and at least the longest episode of the dataset;
- ``fps``: recorded from the dataset, informative;
- ``small_backbone_channels``: with ``vision_backbone = "pact_small"``, pact's small CNN (3×3 stride-2
  convolutions with bias and ReLU, these output channels) instead of a torchvision ResNet.
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.act.configuration_act import ACTConfig

PACT_SMALL = "pact_small"
DEFAULT_SMALL_CHANNELS = (16, 32, 64, 128)


@PreTrainedConfig.register_subclass("pact")
@dataclass
class PACTConfig(ACTConfig):
    """``ACTConfig`` plus the phase token's settings (``lerobot-train --policy.type=pact``)."""

    phase_fourier_features: int = 8
    max_episode_length: int | None = None
    fps: int | None = None
    small_backbone_channels: list[int] | None = None

    def __post_init__(self):
        # ACTConfig accepts only torchvision ResNets; pact's small CNN is validated here and ACT's other
        # checks still run (on a ResNet name for the duration of the call).
        small = self.vision_backbone == PACT_SMALL
        if small:
            self.vision_backbone = "resnet18"
        try:
            super().__post_init__()
        finally:
            if small:
                self.vision_backbone = PACT_SMALL
        if small:
            if self.small_backbone_channels is None:
                self.small_backbone_channels = list(DEFAULT_SMALL_CHANNELS)
            if not self.small_backbone_channels or any(c <= 0 for c in self.small_backbone_channels):
                raise ValueError(
                    f"small_backbone_channels must be non-empty and positive, got {self.small_backbone_channels}"
                )
        if self.phase_fourier_features < 1:
            raise ValueError(f"phase_fourier_features must be at least 1, got {self.phase_fourier_features}")
        if self.max_episode_length is not None and self.max_episode_length < 0:
            raise ValueError(f"max_episode_length must be >= 0, got {self.max_episode_length}")
        if self.dim_model % self.n_heads != 0:
            raise ValueError(f"n_heads ({self.n_heads}) must divide dim_model ({self.dim_model})")

    @property
    def uses_small_backbone(self) -> bool:
        return self.vision_backbone == PACT_SMALL
