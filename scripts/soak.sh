#!/usr/bin/env bash
# Soak benchmark (not a test): the node in a private network namespace, fed by a Cyclone DDS peer
# publishing Motorcycle pairs at 640x480, 30 Hz, for 10 minutes with online learning on. Prints,
# every 10 s, the node's resident memory, pairs sent, disparities received, trainer steps, replay
# buffer frames, superseded and total drops, and the /diagnostics level and message; then a
# summary (drops by reason, trainer steps, RSS start/end/max) and whether memory stayed flat after
# the replay buffer filled (exit 1 if it grew by more than --rss-slack-mib). Then SIGINT, timed.
#
#   scripts/soak.sh [--duration 600] [--rate 30] [--width 640] [--height 480] [--every 10]
#                   [--capacity 32] [--rss-slack-mib 64] [--weights weights/fast.safetensors]
#
# Needs target/release/sssmnet (cargo build --release --workspace --bins), `unshare -rn` and
# ../shared/data/motorcycle. Logs: $SOAK_DIR (default a fresh mktemp directory).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

if [ "${1:-}" != "--inner" ]; then
  exec unshare -rn sh -c 'ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec "$0" --inner "$@"' "$0" "$@"
fi
shift

DURATION=600 RATE=30 WIDTH=640 HEIGHT=480 EVERY=10 CAPACITY=32 SLACK=64
WEIGHTS="$ROOT/weights/fast.safetensors"
while [ $# -gt 0 ]; do
  case "$1" in
    --duration) DURATION="$2"; shift 2 ;;
    --rate) RATE="$2"; shift 2 ;;
    --width) WIDTH="$2"; shift 2 ;;
    --height) HEIGHT="$2"; shift 2 ;;
    --every) EVERY="$2"; shift 2 ;;
    --capacity) CAPACITY="$2"; shift 2 ;;
    --rss-slack-mib) SLACK="$2"; shift 2 ;;
    --weights) WEIGHTS="$2"; shift 2 ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
done

BIN="$ROOT/target/release/sssmnet"
PY="$ROOT/.venv/bin/python"
[ -x "$BIN" ] || { echo "no $BIN: run cargo build --release --workspace --bins (after source scripts/env.sh)" >&2; exit 2; }
[ -x "$PY" ] || { echo "no $PY: run source scripts/env.sh" >&2; exit 2; }
SOAK_DIR="${SOAK_DIR:-$(mktemp -d /tmp/sssmnet_soak.XXXXXX)}"
mkdir -p "$SOAK_DIR"
DOMAIN=$(( (RANDOM % 200) + 1 ))

echo "soak: ${WIDTH}x${HEIGHT} at ${RATE} Hz for ${DURATION} s, online learning on, replay_capacity ${CAPACITY}, domain ${DOMAIN}, logs in ${SOAK_DIR}"
ROS_DOMAIN_ID=$DOMAIN ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST RUST_LOG="warn,rustdds=error,sssmnet=info,sssmnet_node=info" \
  "$BIN" node --ros-args -r __ns:=/stereo -p device:=cpu -p online_learning.enabled:=true \
  -p "online_learning.replay_capacity:=$CAPACITY" -p "model.weights:=$WEIGHTS" \
  -p "checkpoint.dir:=$SOAK_DIR/checkpoints" -p checkpoint.interval_s:=60.0 \
  >"$SOAK_DIR/node.log" 2>&1 &
NODE=$!
trap 'kill -9 $NODE 2>/dev/null || true' EXIT
trap 'exit 130' INT TERM

set +e
CYCLONEDDS_URI="file://$ROOT/node/tests/py/cyclonedds-lo.xml" PYTHONPATH="$ROOT/node/tests/py" \
  "$PY" "$ROOT/scripts/soak_peer.py" --domain "$DOMAIN" --node-pid "$NODE" --data "$ROOT/../shared/data/motorcycle" \
  --duration "$DURATION" --rate "$RATE" --width "$WIDTH" --height "$HEIGHT" --every "$EVERY" \
  --capacity "$CAPACITY" --rss-slack-mib "$SLACK"
PEER=$?
set -e

# Shutdown after the flood: SIGINT, timed (the trainer finishes at most one admission or step,
# then writes its final checkpoint).
T0=$(date +%s.%N)
kill -INT $NODE 2>/dev/null || true
for _ in $(seq 1 600); do kill -0 $NODE 2>/dev/null || break; sleep 0.1; done
if kill -0 $NODE 2>/dev/null; then
  echo "shutdown: the node did not exit within 60 s of SIGINT"; PEER=1
else
  wait $NODE; RC=$?
  echo "shutdown: exit $RC, $(echo "$(date +%s.%N) - $T0" | bc) s after SIGINT"
fi
echo "checkpoints: $(ls "$SOAK_DIR/checkpoints" 2>/dev/null | tr '\n' ' ')"
echo "node log warnings/errors (last 5):"
grep -E " (WARN|ERROR) " "$SOAK_DIR/node.log" | tail -5 || true
exit $PEER
