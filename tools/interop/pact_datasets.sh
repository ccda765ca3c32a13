#!/usr/bin/env bash
# LeRobot 0.4.4 loads what `pact record` writes: records a sim dataset with PNG frames and one
# with mp4 video (cameras of two sizes, 96x128 and 64x80), then loads each with
# LeRobotDataset, decodes every item and trains a tiny LeRobot ACT on it for 3 steps
# (load_with_lerobot.py; exit 1 on the first dataset that fails).
#   tools/interop/pact_datasets.sh [OUT_DIR] [PYTHON]   (default /tmp/pact-datasets, /work/venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-/tmp/pact-datasets}
py=${2:-/work/venv/bin/python}
pact=${PACT:-target/release/pact}
mkdir -p "$out"
for kind in image video; do
    video=false
    [ "$kind" = video ] && video=true
    # The side camera shrinks to 64x80; a 4 s episode limit keeps the run short.
    awk -v video="$video" '
        /^\[\[cameras\]\]/ { cam++ }
        cam == 2 && /^width = / { $0 = "width = 80" }
        cam == 2 && /^height = / { $0 = "height = 64" }
        /^realtime = true/ { $0 = "realtime = false" }
        /^episode_time_s = / { $0 = "episode_time_s = 4.0" }
        /^repo_id = / { print; print "video = " video; next }
        { print }
    ' sessions/sim-feeding.toml > "$out/$kind.toml"
    rm -rf "$out/$kind"
    "$pact" record --session "$out/$kind.toml" --episodes 3 --root "$out/$kind"
    "$py" tools/interop/load_with_lerobot.py "$out/$kind" --episodes 3 --fps 30 \
        --image-size observation.images.top=96x128 --image-size observation.images.side=64x80 \
        --train-steps 3
done
