#!/usr/bin/env bash
# A ResNet18 ACT trained by pact uses its cameras, and LeRobot agrees with pact's loss:
# record 8 sim feeding demonstrations (two 48x64 cameras), train 300 steps with
# `--backbone resnet18`, then evaluate the checkpoint in LeRobot 0.4.4 on pact's validation
# episode with real and with zeroed backbone feature maps (feature_map_ablation.py).
#   tools/parity/resnet18_cameras.sh [OUT_DIR] [PYTHON]   (default /tmp/pact-resnet18, /work/venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-/tmp/pact-resnet18}
py=${2:-/work/venv/bin/python}
pact=${PACT:-target/release/pact}
mkdir -p "$out"
sed -e 's/^width = 128/width = 64/' -e 's/^height = 96/height = 48/' \
    -e 's/^realtime = true/realtime = false/' sessions/sim-feeding.toml > "$out/session.toml"
[ -d "$out/ds" ] || "$pact" record --session "$out/session.toml" --episodes 8 --root "$out/ds"
[ -f "$out/act-r18/model.safetensors" ] || "$pact" train --root "$out/ds" --arch act \
    --backbone resnet18 --dim 64 --steps 300 --save-every 0 --out "$out/act-r18"
# pact's validation split for 8 episodes, val_frac 0.1, seed 1000 is episode 1.
"$py" tools/parity/feature_map_ablation.py --checkpoint "$out/act-r18" --root "$out/ds" \
    --episodes 1 --frames 64 --threads 1
grep -o '"val_loss": [0-9.]*' "$out/act-r18/pact_meta.json"
