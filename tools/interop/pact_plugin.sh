#!/usr/bin/env bash
# PACT in LeRobot 0.4.4 through the lerobot_policy_pact plugin, end to end:
#   1. a venv with lerobot==0.4.4 and the plugin pip-installed from python/lerobot_policy_pact;
#      LeRobot must discover it at start-up (register_third_party_plugins → --policy.type=pact);
#   2. the plugin's pytest, with the pact binary (round trips both ways, committed and live);
#   3. `pact record` → `lerobot-train --policy.type=pact` for a few steps → that checkpoint in
#      pact: `pact policy infer` against the plugin on dataset frames, max |Δ| ≤ 1e-4, and one
#      `pact eval` trial on the sim;
#   4. the same training as 2 processes under `accelerate launch --multi_gpu` (on a machine
#      without CUDA: DDP over gloo on the CPU), and that checkpoint in pact.
#
#   tools/interop/pact_plugin.sh [WORK_DIR]          (default /tmp/pact-plugin; replaced)
#
# Environment:
#   PYTHON     interpreter the venv is made from (default python3; LeRobot 0.4.4 needs >= 3.10)
#   BASE_SITE  site-packages of an environment that already holds LeRobot 0.4.4's dependencies
#              (torch, …), e.g. /work/venv/lib/python3.11/site-packages: a .pth file puts it on the
#              venv's path, so pip installs only lerobot itself and the plugin. Without it pip
#              installs lerobot==0.4.4 with all its dependencies (for CPU-only torch wheels:
#              PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu).
#   PACT       pact binary (default target/debug/pact, built with `cargo build --locked` if absent)
#   STEPS      lerobot-train steps (default 20)
#   BACKBONE   pact_small (default: pact's small CNN, trains in seconds) or resnet18
#   DDP        1 (default) runs step 4, 0 skips it
set -euo pipefail
cd "$(dirname "$0")/../.."
repo=$PWD
work=${1:-/tmp/pact-plugin}
py=${PYTHON:-python3}
pact=${PACT:-$repo/target/debug/pact}
steps=${STEPS:-20}
backbone=${BACKBONE:-pact_small}
step() { printf '\n== %s\n' "$*"; }
since() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }'; }

rm -rf "$work"
mkdir -p "$work"
if [ ! -x "$pact" ]; then
    step "building pact (cargo build --locked)"
    cargo build --locked
fi

step "venv $work/venv with lerobot==0.4.4 and the plugin"
"$py" -m venv "$work/venv"
vpy=$work/venv/bin/python
if [ -n "${BASE_SITE:-}" ]; then
    site=$("$vpy" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
    echo "$BASE_SITE" > "$site/_pact_plugin_base.pth"
    # lerobot itself (and its console scripts) into the venv; its dependencies come from BASE_SITE.
    "$vpy" -m pip install -q --ignore-installed --no-deps "lerobot==0.4.4"
fi
"$vpy" -m pip install -q "lerobot==0.4.4" "$repo/python/lerobot_policy_pact[test]"
"$vpy" -m pip list 2>/dev/null | grep -Ei '^(lerobot|lerobot_policy_pact|torch|pytest) '
"$vpy" - <<'EOF'
from lerobot.configs.policies import PreTrainedConfig
from lerobot.utils.import_utils import register_third_party_plugins

assert "pact" not in PreTrainedConfig.get_known_choices()
register_third_party_plugins()
assert "pact" in PreTrainedConfig.get_known_choices(), "LeRobot did not import lerobot_policy_pact"
print("LeRobot discovered the plugin: --policy.type=pact is available")
EOF

step "plugin pytest (PACT_BIN=$pact)"
(cd "$work" && PACT_BIN=$pact "$vpy" -m pytest -q -rs "$repo/python/lerobot_policy_pact/tests")

step "pact record: 3 sim episodes of 3 s, one 48x64 camera"
"$vpy" tools/interop/pact_plugin_check.py session --out "$work/session.toml"
"$pact" record --session "$work/session.toml" --episodes 3 --root "$work/ds"

train_args=(--policy.type=pact "--policy.vision_backbone=$backbone" --policy.pretrained_backbone_weights=null
    --policy.dim_model=32 --policy.n_heads=4 --policy.dim_feedforward=64 --policy.n_encoder_layers=2
    --policy.n_vae_encoder_layers=1 --policy.chunk_size=10 --policy.n_action_steps=10
    --policy.optimizer_lr=0.001 --policy.device=cpu --policy.push_to_hub=false
    --dataset.repo_id=local/sim-feeding "--dataset.root=$work/ds" "--steps=$steps" "--save_freq=$steps"
    --batch_size=4 --num_workers=0 --eval_freq=0 --log_freq=5 --wandb.enable=false --seed=7)
[ "$backbone" = pact_small ] && train_args+=("--policy.small_backbone_channels=[8,16,32]")

# Run a checkpoint in pact and in the plugin on four dataset frames; exit 1 above 1e-4.
crosscheck() {
    local ck=$1 tag=$2
    "$vpy" tools/interop/pact_plugin_check.py obs --root "$work/ds" --checkpoint "$ck" \
        --frames 0 47 179 269 --out-prefix "$work/$tag-obs-"
    local obs=() out=()
    for k in 0 1 2 3; do
        "$pact" policy infer --checkpoint "$ck" --obs "$work/$tag-obs-$k.safetensors" \
            --out "$work/$tag-pact-$k.safetensors"
        obs+=("$work/$tag-obs-$k.safetensors")
        out+=("$work/$tag-pact-$k.safetensors")
    done
    "$vpy" tools/interop/pact_plugin_check.py infer --checkpoint "$ck" --obs "${obs[@]}" --compare "${out[@]}"
}

step "lerobot-train --policy.type=pact ($backbone, $steps steps)"
start=$(date +%s.%N)
"$work/venv/bin/lerobot-train" "${train_args[@]}" "--output_dir=$work/lerobot-train" > "$work/lerobot-train.log" 2>&1 \
    || { tail -30 "$work/lerobot-train.log"; exit 1; }
echo "lerobot-train wall time: $(since "$start") s"
tr '\r' '\n' < "$work/lerobot-train.log" | grep -E 'step:|num_learnable_params|PACT:|End of training' | sed 's/^.*INFO/INFO/'

ck=$work/lerobot-train/checkpoints/last/pretrained_model

step "the lerobot-train checkpoint in pact"
crosscheck "$ck" single
# ... and in pact's control loop: one simulated trial driven by the LeRobot-trained PACT.
"$pact" eval --policy "$ck" --session "$work/session.toml" --task feeding --trials 1 --episode-time 3 \
    --te off --out "$work/eval"

if [ "${DDP:-1}" = 1 ]; then
    # --multi_gpu is accelerate's torchrun launcher; without CUDA each process trains on the CPU
    # and DDP reduces the gradients over gloo: the multi-GPU code path, without a GPU.
    step "accelerate launch --multi_gpu --num_processes 2 (CPU, gloo): the same training under DDP"
    start=$(date +%s.%N)
    "$vpy" -m accelerate.commands.launch --multi_gpu --num_processes 2 --num_machines 1 \
        --mixed_precision no --dynamo_backend no -m lerobot.scripts.lerobot_train \
        "${train_args[@]}" "--output_dir=$work/lerobot-ddp" > "$work/lerobot-ddp.log" 2>&1 \
        || { tail -30 "$work/lerobot-ddp.log"; exit 1; }
    echo "accelerate launch wall time: $(since "$start") s"
    tr '\r' '\n' < "$work/lerobot-ddp.log" | grep -E 'step:|Effective batch size|End of training' | sed 's/^.*INFO/INFO/'
    if ! grep -q 'Effective batch size: 4 x 2 = 8' "$work/lerobot-ddp.log"; then
        echo "FAIL: accelerate did not run 2 processes (see $work/lerobot-ddp.log)"
        exit 1
    fi
    step "the DDP checkpoint in pact"
    crosscheck "$work/lerobot-ddp/checkpoints/last/pretrained_model" ddp
fi
step "ok: plugin tests passed and pact reproduces the LeRobot-trained PACT"
