"""Build a random-weight LeRobot ACT checkpoint and the reference output of LeRobot's own
preprocessor -> predict_action_chunk -> postprocessor, for the Rust parity test.

usage: python tools/policy_parity_fixture.py OUT_DIR [--pre-norm] [--cams N] [--env] [--dim D]
       [--gelu] [--dec N] [--hw H W] [--seed S]
writes OUT_DIR/checkpoint/ (save_pretrained + processors), OUT_DIR/input.safetensors
(observation.state [S], observation.images.<cam> [3,H,W] in [0,1], observation.environment_state)
and OUT_DIR/output.safetensors (action [chunk, A], unnormalised).
"""

import argparse
import pathlib

import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.factory import make_pre_post_processors
from safetensors.torch import save_file

ap = argparse.ArgumentParser()
ap.add_argument("out")
ap.add_argument("--pre-norm", action="store_true")
ap.add_argument("--cams", type=int, default=1)
ap.add_argument("--env", action="store_true")
ap.add_argument("--dim", type=int, default=64)
ap.add_argument("--gelu", action="store_true")
ap.add_argument("--dec", type=int, default=1)
ap.add_argument("--hw", type=int, nargs=2, default=[96, 128])
ap.add_argument("--seed", type=int, default=0)
a = ap.parse_args()
torch.manual_seed(a.seed)
H, W = a.hw
S, A, E, C = 6, 6, 4, 20
inp = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(S,))}
if a.env:
    inp["observation.environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(E,))
cams = ["top", "wrist", "side"][: a.cams]
for c in cams:
    inp[f"observation.images.{c}"] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, H, W))
cfg = ACTConfig(
    input_features=inp,
    output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(A,))},
    dim_model=a.dim,
    n_heads=8 if a.dim >= 64 else 4,
    dim_feedforward=4 * a.dim,
    chunk_size=C,
    n_action_steps=C,
    pre_norm=a.pre_norm,
    feedforward_activation="gelu" if a.gelu else "relu",
    n_decoder_layers=a.dec,
    n_encoder_layers=2,
    n_vae_encoder_layers=1,
    pretrained_backbone_weights=None,
    device="cpu",
)
pol = ACTPolicy(cfg)
with torch.no_grad():  # non-trivial frozen BN statistics
    for n, b in pol.model.backbone.named_buffers():
        if n.endswith("running_mean"):
            b.copy_(torch.randn_like(b) * 0.1)
        if n.endswith("running_var"):
            b.copy_(torch.rand_like(b) + 0.5)
        if n.endswith("weight"):
            b.copy_(torch.rand_like(b) + 0.5)
        if n.endswith("bias"):
            b.copy_(torch.randn_like(b) * 0.1)
pol.eval()
stats = {
    "observation.state": {
        "mean": torch.randn(S),
        "std": torch.rand(S) + 0.5,
        "min": -torch.rand(S) - 1,
        "max": torch.rand(S) + 1,
    },
    "action": {
        "mean": torch.randn(A) * 10,
        "std": torch.rand(A) * 5 + 1,
        "min": -torch.rand(A) - 1,
        "max": torch.rand(A) + 1,
    },
}
if a.env:
    stats["observation.environment_state"] = {"mean": torch.randn(E), "std": torch.rand(E) + 0.5}
for c in cams:
    stats[f"observation.images.{c}"] = {
        "mean": torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1),
        "std": torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1),
    }
pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
out = pathlib.Path(a.out)
ck = out / "checkpoint"
pol.save_pretrained(ck)
pre.save_pretrained(ck)
post.save_pretrained(ck)
obs = {"observation.state": torch.randn(S) * 2}
if a.env:
    obs["observation.environment_state"] = torch.randn(E)
for c in cams:
    obs[f"observation.images.{c}"] = torch.rand(3, H, W)
with torch.no_grad():
    batch = pre(dict(obs))
    chunk = pol.predict_action_chunk(batch)
    ref = post(chunk)
save_file({k: v.contiguous() for k, v in obs.items()}, str(out / "input.safetensors"))
save_file({"action": ref[0].contiguous()}, str(out / "output.safetensors"))
print(out, tuple(ref.shape), float(ref.abs().max()))
