#!/usr/bin/env bash
# Crash campaign: kill -9 `pact record` on the simulated bench at random moments, N times,
# and after every kill check what a user would rely on. Kills append to one dataset, except
# that one kill in four (-f) starts a fresh dataset and lands within its first FRESH_MS ms
# (start-up, the first episode and its save), where a kill before the first saved episode
# must leave no dataset at all. After each kill:
#   1. `pact dataset validate` on the dataset exactly as the kill left it;
#   2. a reopen for writing: `pact record --episodes 1` (the same open path as any recording:
#      writer lock, consistency check, leftover removal with a printed report), which must
#      succeed and append one episode;
#   3. reads: `pact dataset validate` and `pact dataset info --read` (pact's reader, every
#      episode decoded), plus LeRobot 0.4.4's own loader (tools/interop/load_with_lerobot.py)
#      when a Python with lerobot is found (PACT_LEROBOT_PYTHON, default /work/venv/bin/python).
# Every episode `pact record` printed as saved ("saved episode K") must still be there.
#
# Prints one line per kill and a summary `tried T / lost L / rejected R`:
#   tried     kills done;
#   lost      episodes printed as saved that the dataset no longer holds after the reopen;
#   rejected  kills after which the reopen was refused or the dataset failed a read after it.
# Also counted: kills whose raw state `validate` flagged (leftovers of the episode being saved,
# which the reopen removes) and kills before the first episode (no dataset yet).
#
# Usage: tools/crash_campaign.sh [-n N] [-s SEED] [-m MAX_MS] [-f FRESH_MS] [-b BINARY] [-k] [--video]
#   -n N        kills (default 20)
#   -s SEED     seed of the kill moments (default: from the clock; printed)
#   -m MAX_MS   kill moments are uniform in [0, MAX_MS) ms after the start (default 3000)
#   -f FRESH_MS kill moments on a fresh dataset are uniform in [0, FRESH_MS) (default 800;
#               0 = always append to the one dataset)
#   -b BINARY   pact binary (default target/release/pact if built, else target/debug/pact)
#   -k          keep the work directory (printed) instead of removing it
#   --video     record mp4 video instead of PNG images (needs ffmpeg)
# Exit status: 0 when lost = rejected = 0, 1 otherwise.
# The whole script is one brace group, parsed before it runs: editing it mid-run is safe.
{
set -uo pipefail
cd "$(dirname "$0")/.."

N=20
SEED=$(( $(date +%s%N) % 1000000 ))
MAX_MS=3000
FRESH_MS=800
BIN=""
KEEP=0
VIDEO=false
while [ $# -gt 0 ]; do
  case "$1" in
    -n) N=$2; shift 2 ;;
    -s) SEED=$2; shift 2 ;;
    -m) MAX_MS=$2; shift 2 ;;
    -f) FRESH_MS=$2; shift 2 ;;
    -b) BIN=$2; shift 2 ;;
    -k) KEEP=1; shift ;;
    --video) VIDEO=true; shift ;;
    -h|--help) sed -n '2,/^# Exit status/p' "$0"; exit 0 ;;
    *) echo "unknown argument $1 (try --help)" >&2; exit 2 ;;
  esac
done
if [ -z "$BIN" ]; then
  if [ -x target/release/pact ]; then BIN=target/release/pact; else BIN=target/debug/pact; fi
fi
[ -x "$BIN" ] || { echo "no pact binary at $BIN: run cargo build first" >&2; exit 2; }
PY=${PACT_LEROBOT_PYTHON:-/work/venv/bin/python}
if ! { [ -x "$PY" ] && "$PY" -c "import lerobot" 2>/dev/null; }; then PY=""; fi

WORK=$(mktemp -d /tmp/pact-crash-campaign.XXXXXX)
ROOT=$WORK/ds-0
SESSION=$WORK/session.toml
cat > "$SESSION" <<EOF
[session]
name = "crash-campaign"
backend = "sim"
fps = 30
episode_time_s = 2.0
reset_time_s = 0.0
episodes = 100000

[sim]
task = "feeding"
seed = 0
realtime = false

[[cameras]]
name = "top"
width = 128
height = 96

[[cameras]]
name = "side"
width = 128
height = 96

[safety]
max_relative_target = 10.0
arm_distance = 8.0

[dataset]
root = "$WORK/unused"
repo_id = "local/crash-campaign"
video = $VIDEO
EOF

echo "crash campaign: $N kills, seed $SEED, kill moments in [0, $MAX_MS) ms, binary $BIN, video $VIDEO"
echo "work directory $WORK; LeRobot read: ${PY:-not available, pact reader only}"
RANDOM=$SEED
reported=0     # episodes printed as saved so far (highest index + 1)
tried=0; lost=0; rejected=0; raw_flagged=0; no_dataset=0; datasets=1

# highest "saved episode K" in a log, +1 (0 when none)
saved_upto() { grep -o '^saved episode [0-9]*' "$1" | awk 'BEGIN{m=0} {if ($3+1>m) m=$3+1} END{print m}'; }
# the first violation `validate` printed, without the dataset path
first_violation() { grep -m1 ': ' "$1" | sed "s|^$ROOT/||" | cut -c1-90; }
# episodes in the dataset according to `pact dataset info --json` (-1 when it does not open)
episodes_now() {
  "$BIN" dataset info "$ROOT" --json 2>/dev/null | awk -F': ' '/"episodes":/{gsub(/,/,"",$2); print $2; f=1} END{if(!f) print -1}'
}

for i in $(seq 1 "$N"); do
  log=$WORK/run-$i
  window=$MAX_MS; fresh=""
  if [ "$i" -gt 1 ] && [ "$FRESH_MS" -gt 0 ] && [ $((RANDOM % 4)) -eq 0 ]; then
    ROOT=$WORK/ds-$i; reported=0; window=$FRESH_MS; fresh=" (fresh dataset)"
    datasets=$((datasets + 1))
  fi
  "$BIN" --session "$SESSION" record --root "$ROOT" --episodes 100000 >"$log.out" 2>"$log.err" &
  pid=$!
  ms=$(( (RANDOM * 32768 + RANDOM) % window ))
  sleep "$(printf '%d.%03d' $((ms / 1000)) $((ms % 1000)))"
  kill -9 "$pid" 2>/dev/null
  wait "$pid" 2>/dev/null
  tried=$((tried + 1))
  r=$(saved_upto "$log.out"); [ "$r" -gt "$reported" ] && reported=$r
  verdict=""

  # 1. the dataset as the kill left it
  if [ -f "$ROOT/meta/info.json" ]; then
    if "$BIN" dataset validate "$ROOT" >"$log.validate" 2>&1; then
      raw="valid"
    else
      raw="flagged: $(first_violation "$log.validate")"
      raw_flagged=$((raw_flagged + 1))
    fi
  else
    raw="no dataset yet"; no_dataset=$((no_dataset + 1))
    "$BIN" dataset validate "$ROOT" >"$log.validate" 2>&1 && { raw="no info.json but validate passed"; verdict="rejected"; }
  fi

  # 2. reopen for writing and append one episode; it lands at the index after the episodes
  # kept, so an index below what was printed as saved means printed episodes were lost
  missing=0
  if "$BIN" --session "$SESSION" record --root "$ROOT" --episodes 1 >"$log.reopen.out" 2>"$log.reopen.err"; then
    reopen="ok"
    grep -q "reopened after an interrupted recording" "$log.reopen.err" && reopen="ok, repaired: $(grep -c '^  removed\|^  dropped\|^  rebuilt' "$log.reopen.err") action(s)"
    r=$(saved_upto "$log.reopen.out")
    [ "$r" -gt 0 ] && [ $((r - 1)) -lt "$reported" ] && missing=$((reported - r + 1))
    reported=$r
  else
    reopen="REFUSED: $(tail -1 "$log.reopen.err")"; verdict="rejected"
  fi

  # 3. reads after the reopen
  reads="validate"
  "$BIN" dataset validate "$ROOT" >"$log.validate2" 2>&1 || { reads="validate FAILED"; verdict="rejected"; }
  "$BIN" dataset info "$ROOT" --read >"$log.info" 2>&1 && reads="$reads, pact read" || { reads="$reads, pact read FAILED"; verdict="rejected"; }
  have=$(episodes_now)
  if [ -n "$PY" ] && [ "$have" -ge 0 ]; then
    if "$PY" tools/interop/load_with_lerobot.py "$ROOT" --episodes "$have" >"$log.lerobot" 2>&1; then reads="$reads, LeRobot read"
    else reads="$reads, LeRobot read FAILED"; verdict="rejected"; fi
  fi
  [ "$missing" -eq 0 ] && [ "$have" -lt "$reported" ] && missing=$((reported - have))
  lost=$((lost + missing))
  [ "$verdict" = "rejected" ] && rejected=$((rejected + 1))
  printf 'kill %2d at %4d ms%s: printed saved %3d, dataset %3d | raw: %s | reopen: %s | %s%s\n' \
    "$i" "$ms" "$fresh" "$reported" "$have" "$raw" "$reopen" "$reads" "$([ "$missing" -gt 0 ] && echo " | LOST $missing")"
done

echo "tried $tried / lost $lost / rejected $rejected"
echo "  raw state flagged by validate before the reopen: $raw_flagged; killed before the first episode: $no_dataset"
echo "  datasets: $datasets; the last holds $(episodes_now) episodes, $reported printed as saved"
if [ "$KEEP" = 1 ]; then echo "kept $WORK"; else rm -rf "$WORK"; fi
[ "$lost" -eq 0 ] && [ "$rejected" -eq 0 ]
exit
}
