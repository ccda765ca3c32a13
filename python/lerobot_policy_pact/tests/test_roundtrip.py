"""PACT checkpoints both ways between pact and LeRobot + the plugin, each to max |delta| <= 1e-4.

Committed (tests/fixtures/pact_plugin, tools/interop/make_pact_plugin_fixtures.py):
- ``pact_small_1cam`` was trained by ``pact train``; the plugin must give pact's chunks;
- ``lerobot_small_1cam`` was trained by ``lerobot-train --policy.type=pact``; the plugin must still give the
  committed chunks, which pact reproduces (tests/policy_pact_plugin.rs, and here when PACT_BIN is set).

Live (PACT_BIN set; tools/interop/pact_plugin.sh): a dataset from ``pact record``, a PACT trained on it by
``pact train`` and one trained by the plugin, each run by the other side on dataset frames.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import torch
from conftest import FIXTURES
from lerobot_policy_pact import PACTPolicy
from pact_plugin_check import dataset_observations, load_plugin_policy, predict, short_session
from safetensors.torch import load_file, save_file

TOL = 1e-4


def case_pairs(case: Path) -> list[tuple[Path, Path]]:
    pairs = [(case / f"inputs_{k}.safetensors", case / f"expected_{k}.safetensors") for k in range(16)]
    pairs = [(i, o) for i, o in pairs if i.exists()]
    assert len(pairs) == 5, f"{case}: expected inputs_0..4"
    return pairs


def plugin_delta(case: Path) -> float:
    policy, pre, post = load_plugin_policy(case)
    assert isinstance(policy, PACTPolicy)
    worst = 0.0
    for obs, expected in case_pairs(case):
        got = predict(policy, pre, post, load_file(str(obs)))["action"]
        worst = max(worst, (got - load_file(str(expected))["action"]).abs().max().item())
    return worst


def pact_infer(pact: Path, checkpoint: Path, obs: Path, out: Path) -> torch.Tensor:
    subprocess.run(
        [str(pact), "policy", "infer", "--checkpoint", str(checkpoint), "--obs", str(obs), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    return load_file(str(out))["action"]


def test_pact_trained_checkpoint_gives_pacts_actions_in_lerobot():
    case = FIXTURES / "pact_small_1cam"
    policy, _, _ = load_plugin_policy(case)
    # Every tensor pact wrote is one the plugin's network has, and nothing is missing.
    assert set(load_file(str(case / "model.safetensors"))) == set(policy.state_dict())
    assert plugin_delta(case) <= TOL


def test_plugin_trained_checkpoint_still_gives_the_committed_actions():
    assert plugin_delta(FIXTURES / "lerobot_small_1cam") <= 1e-5


def test_plugin_trained_checkpoint_gives_the_same_actions_in_pact(pact_bin, tmp_path):
    case = FIXTURES / "lerobot_small_1cam"
    for k, (obs, expected) in enumerate(case_pairs(case)):
        got = pact_infer(pact_bin, case, obs, tmp_path / f"out_{k}.safetensors")
        assert (got - load_file(str(expected))["action"]).abs().max().item() <= TOL


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, pact_bin) -> Path:
    """A dataset written by ``pact record``: 2 episodes of 2 s, one 48x64 camera."""
    work = tmp_path_factory.mktemp("recorded")
    repo = Path(__file__).resolve().parents[3]
    session = work / "session.toml"
    session.write_text(short_session((repo / "sessions" / "sim-feeding.toml").read_text(), 2.0))
    root = work / "ds"
    cmd = [str(pact_bin), "record", "--session", str(session), "--episodes", "2", "--root", str(root)]
    subprocess.run(cmd, check=True, capture_output=True)
    return root


def compare_on_frames(pact: Path, checkpoint: Path, root: Path, work: Path) -> float:
    policy, pre, post = load_plugin_policy(checkpoint)
    worst = 0.0
    for k, obs in enumerate(dataset_observations(root, checkpoint, [0, 31, 59, 75])):
        path = work / f"obs_{k}.safetensors"
        save_file(obs, str(path))
        theirs = pact_infer(pact, checkpoint, path, work / f"pact_{k}.safetensors")
        worst = max(worst, (predict(policy, pre, post, obs)["action"] - theirs).abs().max().item())
    return worst


@pytest.mark.parametrize("backbone", ["small", "resnet18"])
def test_live_pact_train_checkpoint_loads_in_lerobot(pact_bin, recorded, tmp_path, backbone):
    out = tmp_path / "pact-train"
    cmd = [str(pact_bin), "train", "--root", str(recorded), "--arch", "pact", "--dim", "32", "--steps", "3"]
    cmd += ["--batch", "2", "--chunk", "6", "--encoder-layers", "1", "--save-every", "0", "--out", str(out)]
    cmd += ["--backbone", backbone]
    subprocess.run(cmd, check=True, capture_output=True)
    assert compare_on_frames(pact_bin, out, recorded, tmp_path) <= TOL


@pytest.mark.parametrize("backbone", ["pact_small", "resnet18"])
def test_live_plugin_trained_checkpoint_loads_in_pact(pact_bin, recorded, tmp_path, backbone):
    """Train a few steps the way lerobot-train does (make_policy with the dataset metadata, LeRobot's
    preprocessor, ACT's optimiser preset), save with save_pretrained, run in pact."""
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.datasets.utils import dataset_to_policy_features
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot_policy_pact import PACTConfig

    meta = LeRobotDatasetMetadata("local/sim-feeding", root=recorded)
    features = dataset_to_policy_features(meta.features)
    cfg = PACTConfig(
        vision_backbone=backbone,
        small_backbone_channels=[8, 16] if backbone == "pact_small" else None,
        pretrained_backbone_weights=None,
        dim_model=32,
        n_heads=4,
        dim_feedforward=48,
        n_encoder_layers=1,
        n_vae_encoder_layers=1,
        chunk_size=6,
        n_action_steps=6,
        optimizer_lr=1e-3,
        device="cpu",
        input_features={k: f for k, f in features.items() if f.type is not FeatureType.ACTION},
    )
    torch.manual_seed(0)
    policy = make_policy(cfg, ds_meta=meta)
    assert isinstance(policy, PACTPolicy) and policy.config.max_episode_length == 60
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    ds = LeRobotDataset("local/sim-feeding", root=recorded, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, generator=torch.Generator().manual_seed(0))
    optim = torch.optim.AdamW(policy.get_optim_params(), lr=cfg.optimizer_lr)
    policy.train()
    for _, batch in zip(range(3), loader, strict=False):
        loss, _ = policy.forward(pre(batch))
        optim.zero_grad()
        loss.backward()
        optim.step()
        assert torch.isfinite(loss)
    out = tmp_path / "plugin-trained"
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    assert compare_on_frames(pact_bin, out, recorded, tmp_path) <= TOL
