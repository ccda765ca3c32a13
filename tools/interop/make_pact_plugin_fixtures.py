#!/usr/bin/env python3
"""Build tests/fixtures/pact_plugin/: PACT checkpoints that cross between pact and LeRobot + the plugin.

Run with a Python that has lerobot 0.4.4 and ``lerobot_policy_pact`` installed (tools/interop/pact_plugin.sh makes
one) and a pact binary:

    python tools/interop/make_pact_plugin_fixtures.py --pact target/debug/pact --out tests/fixtures/pact_plugin

It records a small sim dataset with ``pact record`` (3 episodes of 3 s, one 48x64 camera), then

- ``lerobot_small_1cam/``: trains PACT with ``lerobot-train --policy.type=pact`` (pact's small CNN, D 32) for 30
  steps and keeps LeRobot's policy files; ``expected_<k>`` is the plugin's output (pact must reproduce it:
  tests/policy_pact_plugin.rs);
- ``pact_small_1cam/``: trains PACT with ``pact train`` (D 32, 20 steps) and keeps its checkpoint files;
  ``expected_<k>`` is ``pact policy infer``'s output (the plugin must reproduce it: the plugin's pytest).

Inputs ``inputs_<k>`` (k = 0..4) are dataset frames 0, 47 and 179 with their own phase, then frame 47 again at
phase 0 and 1. The generator checks that pact and the plugin agree (<= 1e-4) on both checkpoints and that the
phase moves each model's chunk by more than 1e-2 (so a port that ignored the phase token would fail).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pact_plugin_check import dataset_observations, load_plugin_policy, predict, short_session  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
FRAMES = [0, 47, 179]
POLICY_FILES = [
    "config.json",
    "model.safetensors",
    "policy_preprocessor.json",
    "policy_preprocessor_step_3_normalizer_processor.safetensors",
    "policy_postprocessor.json",
    "policy_postprocessor_step_0_unnormalizer_processor.safetensors",
]
LEROBOT_TRAIN_ARGS = [
    "--policy.type=pact",
    "--policy.vision_backbone=pact_small",
    "--policy.small_backbone_channels=[8,16,32]",
    "--policy.dim_model=32",
    "--policy.n_heads=4",
    "--policy.dim_feedforward=64",
    "--policy.n_encoder_layers=2",
    "--policy.n_vae_encoder_layers=1",
    "--policy.chunk_size=10",
    "--policy.n_action_steps=10",
    "--policy.optimizer_lr=0.001",
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--batch_size=4",
    "--num_workers=0",
    "--eval_freq=0",
    "--log_freq=10",
    "--wandb.enable=false",
    "--seed=7",
]


def run(cmd: list[str]) -> None:
    print("+", " ".join(str(c) for c in cmd), flush=True)
    subprocess.run([str(c) for c in cmd], check=True)


def inputs_for(root: Path, checkpoint: Path) -> list[dict[str, torch.Tensor]]:
    obs = dataset_observations(root, checkpoint, FRAMES)
    for phase in (0.0, 1.0):
        extra = dict(obs[1])
        extra["phase"] = torch.tensor([phase], dtype=torch.float32)
        obs.append(extra)
    return obs


def pact_infer(pact: Path, checkpoint: Path, obs_path: Path, out_path: Path) -> torch.Tensor:
    run([pact, "policy", "infer", "--checkpoint", checkpoint, "--obs", obs_path, "--out", out_path])
    return load_file(str(out_path))["action"]


def check_case(case: Path, pact: Path, scratch: Path, owner: str) -> None:
    """Write pact's and the plugin's chunks, compare them, check the phase matters; keep `owner`'s output."""
    policy, pre, post = load_plugin_policy(case)
    worst = 0.0
    chunks = []
    for k in range(len(FRAMES) + 2):
        obs_path = case / f"inputs_{k}.safetensors"
        plugin = predict(policy, pre, post, load_file(str(obs_path)))
        pact_action = pact_infer(pact, case, obs_path, scratch / f"{case.name}_{k}.safetensors")
        worst = max(worst, (plugin["action"] - pact_action).abs().max().item())
        chunks.append(plugin["action"])
        expected = plugin if owner == "plugin" else {"action": pact_action.contiguous()}
        save_file(expected, str(case / f"expected_{k}.safetensors"))
    phase_effect = (chunks[3] - chunks[4]).abs().max().item()
    print(f"{case.name}: max |pact - plugin| = {worst:.3g}; phase 0 vs 1 moves the chunk by {phase_effect:.3g}")
    if worst > 1e-4:
        raise SystemExit(f"{case.name}: pact and the plugin disagree by {worst}")
    if phase_effect < 1e-2:
        raise SystemExit(f"{case.name}: the phase hardly changes the output ({phase_effect}); the case is weak")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pact", type=Path, required=True, help="pact binary")
    parser.add_argument("--out", type=Path, default=REPO / "tests/fixtures/pact_plugin")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(prefix="pact-plugin-fixture-") as tmp:
        work = Path(tmp)
        session = work / "session.toml"
        session.write_text(short_session((REPO / "sessions/sim-feeding.toml").read_text(), 3.0))
        root = work / "ds"
        run([args.pact, "record", "--session", session, "--episodes", "3", "--root", root])

        lerobot_case = args.out / "lerobot_small_1cam"
        train_dir = work / "lerobot-train"
        run(
            [sys.executable, "-m", "lerobot.scripts.lerobot_train", *LEROBOT_TRAIN_ARGS]
            + ["--steps=30", "--save_freq=30", "--dataset.repo_id=local/sim-feeding", f"--dataset.root={root}"]
            + [f"--output_dir={train_dir}"]
        )
        trained = train_dir / "checkpoints" / "last" / "pretrained_model"
        pact_case = args.out / "pact_small_1cam"
        pact_train = work / "pact-train"
        run(
            [args.pact, "train", "--root", root, "--arch", "pact", "--dim", "32", "--steps", "20", "--batch", "4"]
            + ["--chunk", "10", "--encoder-layers", "1", "--save-every", "0", "--seed", "7", "--out", pact_train]
        )
        for case, source in ((lerobot_case, trained), (pact_case, pact_train)):
            if case.exists():
                shutil.rmtree(case)
            case.mkdir(parents=True)
            for name in POLICY_FILES:
                shutil.copy2(source / name, case / name)
            for k, obs in enumerate(inputs_for(root, case)):
                save_file(obs, str(case / f"inputs_{k}.safetensors"))
        check_case(lerobot_case, args.pact, work, owner="plugin")
        check_case(pact_case, args.pact, work, owner="pact")
    return 0


if __name__ == "__main__":
    sys.exit(main())
