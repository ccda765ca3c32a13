"""PACT's configuration is ACT's plus the phase settings, and LeRobot finds the policy by its type name."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json

import pytest
from conftest import tiny_config
from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.factory import get_policy_class, make_policy_config, make_pre_post_processors
from lerobot_policy_pact import PACTConfig, PACTPolicy
from lerobot_policy_pact.modeling_pact import PactSmallBackbone


def test_has_every_act_field_with_acts_defaults_plus_the_phase_settings():
    act = {f.name: f for f in dataclasses.fields(ACTConfig)}
    pact = {f.name: f for f in dataclasses.fields(PACTConfig)}
    assert set(act) <= set(pact)
    for name in ("dim_model", "chunk_size", "n_action_steps", "pretrained_backbone_weights", "kl_weight"):
        assert getattr(PACTConfig(), name) == getattr(ACTConfig(), name), name
    assert set(pact) - set(act) == {"phase_fourier_features", "max_episode_length", "fps", "small_backbone_channels"}
    assert PACTConfig().phase_fourier_features == 8


def test_lerobot_factory_finds_the_pact_type():
    assert "pact" in PreTrainedConfig.get_known_choices()
    cfg = make_policy_config("pact", dim_model=64, n_heads=4)
    assert isinstance(cfg, PACTConfig) and cfg.type == "pact" and cfg.dim_model == 64
    assert get_policy_class("pact") is PACTPolicy
    pre, post = make_pre_post_processors(tiny_config())
    assert [s.__class__.__name__ for s in pre.steps][-1] == "NormalizerProcessorStep"
    assert [s.__class__.__name__ for s in post.steps][0] == "UnnormalizerProcessorStep"


def test_installed_distribution_is_discovered_at_start_up():
    names = [d.metadata.get("Name") for d in importlib.metadata.distributions()]
    if "lerobot_policy_pact" not in names:
        pytest.skip("the plugin is imported from a source tree, not pip-installed")
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    assert "pact" in PreTrainedConfig.get_known_choices()


def test_small_backbone_is_validated_and_resnet_rules_still_apply():
    cfg = PACTConfig(vision_backbone="pact_small")
    assert cfg.vision_backbone == "pact_small" and cfg.small_backbone_channels == [16, 32, 64, 128]
    with pytest.raises(ValueError, match="small_backbone_channels"):
        PACTConfig(vision_backbone="pact_small", small_backbone_channels=[8, 0])
    with pytest.raises(ValueError, match="ResNet"):
        PACTConfig(vision_backbone="vit_b_16")
    with pytest.raises(ValueError, match="phase_fourier_features"):
        PACTConfig(phase_fourier_features=0)
    with pytest.raises(ValueError, match="chunk size"):
        PACTConfig(vision_backbone="pact_small", chunk_size=4, n_action_steps=5)


def test_saved_config_is_what_pact_reads(tmp_path):
    policy = PACTPolicy(tiny_config(max_episode_length=120, fps=30))
    policy.save_pretrained(tmp_path)
    raw = json.loads((tmp_path / "config.json").read_text())
    assert raw["type"] == "pact"
    assert raw["vision_backbone"] == "pact_small" and raw["small_backbone_channels"] == [4, 8]
    assert raw["phase_fourier_features"] == 3 and raw["max_episode_length"] == 120 and raw["fps"] == 30
    again = PACTPolicy.from_pretrained(tmp_path)
    assert again.config.max_episode_length == 120 and isinstance(again.model.backbone, PactSmallBackbone)


def test_state_dict_names_follow_act_plus_the_phase_projection():
    policy = PACTPolicy(tiny_config())
    names = set(policy.state_dict())
    for name in (
        "model.encoder_phase_input_proj.weight",
        "model.encoder_1d_feature_pos_embed.weight",
        "model.backbone.layers.0.weight",
        "model.backbone.layers.1.bias",
        "model.encoder_img_feat_input_proj.weight",
        "model.vae_encoder_latent_output_proj.weight",
    ):
        assert name in names, name
    # latent, state, phase
    assert tuple(policy.model.encoder_1d_feature_pos_embed.weight.shape) == (3, 16)
    assert tuple(policy.model.encoder_phase_input_proj.weight.shape) == (16, 6)
