#!/usr/bin/env bash
# Reproduces the shipped weights weights/fast.safetensors: self-supervised training of the `fast`
# preset on the images of ../shared/data (all 21 view pairs of each Middlebury scene at the
# evaluation size, and Motorcycle). Ground truth is only used to print progress on Motorcycle.
#
# Stage 1 (STEPS1, default 2500) trains the network without its refinement from scratch:
#   hypothesis-level term alone for 300 steps, then the paper's loss (multi-scale) plus that term.
# Stage 2 (STEPS2, default 1500) grows it to the full preset (refinement, `src/refinement.rs`,
#   starting as the identity) and trains everything with omega_s held at 0.001.
# Stage 3 (STEPS3, default 800) adds the proxy term (the semi-global matcher's confident
#   disparities, `src/matcher`) to stage 2's loss, without the maximum-depth heuristic.
# Resumable: run it again to continue any stage from runs/pretrain_fast{,_refine,_proxy}/latest
#   (weights, Adam's moments, step and generator state).
# Seeds are fixed. Curves: runs/pretrain_fast{,_refine}/curves.png and log.csv.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
cargo build --release -p sssmnet-node --bin sssmnet
STEPS1="${STEPS1:-2500}"
STEPS2="${STEPS2:-1500}"
STEPS3="${STEPS3:-800}"
data=(--data ../shared/data/middlebury --data ../shared/data/motorcycle --eval ../shared/data/motorcycle)
crops=(--batch 2 --crop-height 224 --crop-width 320 --scale 0.6667 --vflip --seed 0)

./target/release/sssmnet train --resume --config scripts/fast_coarse.yaml "${data[@]}" "${crops[@]}" \
  --out runs/pretrain_fast --steps "$STEPS1" \
  --optimizer adam --lr 1e-3 --lr-after 1e-4 --decay-step 3000 \
  --loss-scales 1 2 4 --w-volume 1 --photometric-hold 300 --w-m-hold 1000 --ws-hold 1000 --ws-ramp 1500 --ws-end 0.01 \
  --eval-every 250 --log-every 50

./target/release/sssmnet train --resume --preset fast --init runs/pretrain_fast/latest.safetensors \
  "${data[@]}" "${crops[@]}" --out runs/pretrain_fast_refine --steps "$STEPS2" \
  --optimizer adam --lr 3e-4 --lr-after 1e-4 --decay-step 3000 \
  --loss-scales 1 2 4 --w-volume 1 --ws-start 0.001 --ws-end 0.001 --ws-hold 0 --ws-ramp 0 \
  --eval-every 300 --log-every 50

./target/release/sssmnet train --resume --weights runs/pretrain_fast_refine/latest.safetensors \
  "${data[@]}" "${crops[@]}" --out runs/pretrain_fast_proxy --steps "$STEPS3" \
  --optimizer adam --lr 3e-4 --lr-after 1e-4 --decay-step 3000 \
  --loss-scales 1 2 4 --w-volume 1 --w-proxy 1 --w-m 0 --ws-start 0.001 --ws-end 0.001 --ws-hold 0 --ws-ramp 0 \
  --eval-every 200 --log-every 50 --checkpoint-every 200 ${THREADS:+--threads "$THREADS"}

mkdir -p weights
cp runs/pretrain_fast_proxy/latest.safetensors weights/fast.safetensors
echo "[pretrain] weights/fast.safetensors from $(cat runs/pretrain_fast_proxy/state.json)"
