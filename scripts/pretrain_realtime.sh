#!/usr/bin/env bash
# Reproduces the shipped weights weights/realtime.safetensors: the `realtime` preset trained from
# scratch, without any ground truth, on the images of ../shared/data (all 21 view pairs of each
# Middlebury scene at the evaluation size, and Motorcycle). The loss: the semi-global matcher's
# confident disparities (proxy term, computed once per pair at load; deep supervision of the
# coarse-to-fine stages), the paper's photometric and smoothness terms everywhere, and the
# hypothesis-level term; no maximum-depth heuristic. Ground truth only prints progress on
# Motorcycle.
#
# Resumable across sessions: each checkpoint (every 250 steps) saves weights, Adam's moments, the
# step and the generator's state under runs/pretrain_realtime/, and on exit the newest complete set
# is copied to the committed weights/resume/realtime/ (about 1.2 MB); a fresh clone continues from
# there. Run the script again to continue exactly where it stopped. STEPS sets the end (default
# 4000), THREADS the intra-op threads.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
cargo build --release -p sssmnet-node --bin sssmnet
STEPS="${STEPS:-4000}"
run=runs/pretrain_realtime
saved=weights/resume/realtime
if [ ! -f "$run/state.json" ] && [ -f "$saved/state.json" ]; then
  mkdir -p "$run" && cp "$saved"/* "$run"/
  echo "[pretrain] continuing from the committed state: $(cat "$saved/state.json")"
fi
save_state() {
  if [ -f "$run/state.json" ]; then
    mkdir -p "$saved"
    cp "$run/latest.safetensors" "$run/optimizer.safetensors" "$run/log.csv" "$run/curves.png" "$saved"/
    cp "$run/state.json" "$saved"/  # last: it names a complete set
  fi
}
trap save_state EXIT
./target/release/sssmnet train --resume --preset realtime \
  --data ../shared/data/middlebury --data ../shared/data/motorcycle --eval ../shared/data/motorcycle \
  --batch 2 --crop-height 224 --crop-width 320 --scale 0.6667 --vflip --seed 0 \
  --out "$run" --steps "$STEPS" --threads "${THREADS:-2}" \
  --optimizer adam --lr 1e-3 --lr-after 1e-4 --decay-step 3000 \
  --w-proxy 1 --loss-scales 1 2 4 --w-volume 1 --w-m 0 --ws-start 0.001 --ws-end 0.001 --ws-hold 0 --ws-ramp 0 \
  --checkpoint-every 250 --eval-every 250 --log-every 50
if [ -f "$run/state.json" ] && grep -q "\"step\":$STEPS[,}]" "$run/state.json"; then
  cp "$run/latest.safetensors" weights/realtime.safetensors
  echo "[pretrain] weights/realtime.safetensors from $(cat "$run/state.json")"
fi
