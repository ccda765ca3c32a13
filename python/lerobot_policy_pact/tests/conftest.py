"""Shared pieces of the plugin's tests: repository paths, a tiny PACT, and the pact binary (``PACT_BIN``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_policy_pact import PACTConfig, PACTPolicy

REPO = Path(__file__).resolve().parents[3]
FIXTURES = REPO / "tests" / "fixtures" / "pact_plugin"
sys.path.insert(0, str(REPO / "tools" / "interop"))

torch.set_num_threads(1)


def tiny_config(**overrides) -> PACTConfig:
    """A PACT with pact's small CNN: state 3, one 16x20 camera, action 2, D 16, chunk 4."""
    kwargs = dict(
        input_features={
            "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(3,)),
            "observation.images.top": PolicyFeature(type=FeatureType.VISUAL, shape=(3, 16, 20)),
        },
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(2,))},
        vision_backbone="pact_small",
        small_backbone_channels=[4, 8],
        pretrained_backbone_weights=None,
        dim_model=16,
        n_heads=2,
        dim_feedforward=24,
        n_encoder_layers=1,
        n_vae_encoder_layers=1,
        chunk_size=4,
        n_action_steps=4,
        phase_fourier_features=3,
        dropout=0.0,
        device="cpu",
    )
    kwargs.update(overrides)
    return PACTConfig(**kwargs)


def fake_meta(lengths: list[int], fps: int = 30, max_episode_frames: int | None = None) -> SimpleNamespace:
    """The part of LeRobotDatasetMetadata the policy reads: the episode table, fps and info.json."""
    starts = [sum(lengths[:i]) for i in range(len(lengths))]
    return SimpleNamespace(
        episodes={"episode_index": list(range(len(lengths))), "dataset_from_index": starts, "length": lengths},
        fps=fps,
        info={"fps": fps} if max_episode_frames is None else {"fps": fps, "max_episode_frames": max_episode_frames},
    )


def tiny_batch(n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "observation.state": torch.randn(n, 3, generator=g),
        "observation.images.top": torch.rand(n, 3, 16, 20, generator=g),
        "action": torch.randn(n, 4, 2, generator=g),
        "action_is_pad": torch.zeros(n, 4, dtype=torch.bool),
    }


class PhaseRecorder:
    """Records the Fourier features entering ``model.encoder_phase_input_proj`` on every forward."""

    def __init__(self, policy: PACTPolicy):
        self.inputs: list[torch.Tensor] = []
        policy.model.encoder_phase_input_proj.register_forward_hook(
            lambda _m, args, _out: self.inputs.append(args[0].detach().clone())
        )


@pytest.fixture(scope="session")
def pact_bin() -> Path:
    """The pact binary named by PACT_BIN (tools/interop/pact_plugin.sh sets it); the test is skipped without."""
    value = os.environ.get("PACT_BIN")
    if not value:
        pytest.skip("PACT_BIN is not set (tools/interop/pact_plugin.sh sets it)")
    path = Path(value)
    if not path.is_file():
        pytest.fail(f"PACT_BIN={value} is not a file")
    return path
