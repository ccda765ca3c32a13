"""Where the phase comes from: each sample's frame index in training, the step count since reset() when acting."""

from __future__ import annotations

import math

import pytest
import torch
from conftest import PhaseRecorder, fake_meta, tiny_batch, tiny_config
from lerobot_policy_pact import PACTPolicy
from lerobot_policy_pact.modeling_pact import fourier_features


def features(phases: list[float], n_freq: int = 3) -> torch.Tensor:
    return fourier_features(torch.tensor(phases, dtype=torch.float32), n_freq)


def test_fourier_features_are_interleaved_sin_cos_of_k_pi_phase():
    f = features([0.0, 0.5, 0.25])
    assert f.shape == (3, 6)
    assert torch.equal(f[0], torch.tensor([0.0, 1.0, 0.0, 1.0, 0.0, 1.0]))
    want = [v for k in (1, 2, 3) for v in (math.sin(k * math.pi * 0.25), math.cos(k * math.pi * 0.25))]
    assert torch.allclose(f[2], torch.tensor(want), atol=1e-6)
    assert abs(f[1, 0].item() - 1.0) < 1e-6 and abs(f[1, 1].item()) < 1e-6


def test_training_phase_is_the_frame_index_over_the_longest_episode():
    policy = PACTPolicy(tiny_config(), dataset_meta=fake_meta([50, 70]))
    assert policy.config.max_episode_length == 70 and policy.config.fps == 30
    rec = PhaseRecorder(policy)
    policy.train()
    batch = tiny_batch(3)
    # What LeRobot's preprocessor leaves: the global index and the episode index (no frame_index).
    batch["index"] = torch.tensor([3, 55, 119])
    batch["episode_index"] = torch.tensor([0, 1, 1])
    loss, parts = policy.forward(batch)
    assert torch.isfinite(loss) and set(parts) == {"l1_loss", "kld_loss"}
    assert torch.equal(rec.inputs[-1], features([3 / 70, 5 / 70, 69 / 70]))
    # A batch straight from the dataset carries frame_index; it is used as is.
    batch["frame_index"] = torch.tensor([0, 35, 140])
    policy.forward(batch)
    assert torch.equal(rec.inputs[-1], features([0.0, 0.5, 1.0]))  # 140/70 clamps to 1


def test_training_phase_changes_the_loss():
    torch.manual_seed(0)
    policy = PACTPolicy(tiny_config(use_vae=False), dataset_meta=fake_meta([40]))
    policy.train()
    batch = tiny_batch(2)
    losses = []
    for frames in ([0, 0], [39, 39]):
        batch["frame_index"] = torch.tensor(frames)
        losses.append(policy.forward(batch)[0].item())
    assert abs(losses[0] - losses[1]) > 1e-4


def test_phase_length_is_given_else_the_sessions_maximum_and_at_least_the_longest_episode():
    meta = fake_meta([50, 70])
    assert PACTPolicy(tiny_config(max_episode_length=900), dataset_meta=meta).config.max_episode_length == 900
    assert PACTPolicy(tiny_config(max_episode_length=10), dataset_meta=meta).config.max_episode_length == 70
    # `pact record` notes episode_time_s x fps in info.json; demonstrations that end early are shorter.
    session = fake_meta([50, 70], max_episode_frames=300)
    assert PACTPolicy(tiny_config(), dataset_meta=session).config.max_episode_length == 300
    assert PACTPolicy(tiny_config(max_episode_length=120), dataset_meta=session).config.max_episode_length == 120
    assert (
        PACTPolicy(tiny_config(), dataset_meta=fake_meta([50, 70], max_episode_frames=60)).config.max_episode_length
        == 70
    )


def test_training_without_a_frame_index_says_what_is_missing():
    policy = PACTPolicy(tiny_config(max_episode_length=70))
    policy.train()
    batch = tiny_batch(2)
    with pytest.raises(ValueError, match="frame_index"):
        policy.forward(batch)
    batch["index"], batch["episode_index"] = torch.tensor([1, 2]), torch.tensor([0, 0])
    with pytest.raises(ValueError, match="dataset metadata"):
        policy.forward(batch)


def observation(seed: int) -> dict[str, torch.Tensor]:
    b = tiny_batch(1, seed)
    return {k: v for k, v in b.items() if k.startswith("observation.")}


def test_select_action_phase_counts_steps_since_reset_one_step_per_chunk():
    policy = PACTPolicy(tiny_config(max_episode_length=10, n_action_steps=1))
    rec = PhaseRecorder(policy)
    policy.reset()
    for t in range(3):
        policy.select_action(observation(t))
    policy.reset()
    policy.select_action(observation(9))
    assert [torch.equal(r, features([p])) for r, p in zip(rec.inputs, [0.0, 0.1, 0.2, 0.0], strict=True)] == [True] * 4


def test_select_action_phase_with_an_action_queue_is_the_step_of_each_new_chunk():
    policy = PACTPolicy(tiny_config(max_episode_length=20, n_action_steps=4))
    rec = PhaseRecorder(policy)
    policy.reset()
    actions = [policy.select_action(observation(t)) for t in range(9)]
    assert len(rec.inputs) == 3  # chunks at steps 0, 4, 8
    for r, p in zip(rec.inputs, [0.0, 0.2, 0.4], strict=True):
        assert torch.equal(r, features([p]))
    assert all(a.shape == (1, 2) for a in actions)


def test_select_action_with_temporal_ensembling_runs_every_step_at_its_phase():
    cfg = tiny_config(max_episode_length=4, n_action_steps=1, temporal_ensemble_coeff=0.01)
    policy = PACTPolicy(cfg)
    rec = PhaseRecorder(policy)
    policy.reset()
    for t in range(6):
        policy.select_action(observation(t))
    for r, p in zip(rec.inputs, [0.0, 0.25, 0.5, 0.75, 1.0, 1.0], strict=True):
        assert torch.equal(r, features([p]))


def test_explicit_phase_overrides_the_step_count_and_matters():
    policy = PACTPolicy(tiny_config(max_episode_length=10))
    obs = observation(3)
    a0 = policy.predict_action_chunk(obs, phase=0.0)
    a1 = policy.predict_action_chunk(obs, phase=1.0)
    assert torch.equal(policy.predict_action_chunk(obs), a0)  # step 0 after construction
    assert (a0 - a1).abs().max().item() > 1e-3


def test_acting_without_a_phase_length_says_how_to_fix_it():
    policy = PACTPolicy(tiny_config())
    with pytest.raises(ValueError, match="max_episode_length"):
        policy.select_action(observation(0))
