#!/usr/bin/env bash
# Reproduces the shipped weights weights/fast.safetensors: self-supervised training of the `fast`
# preset from scratch on the images of ../shared/data (all 21 view pairs of each Middlebury scene at
# the evaluation size, and Motorcycle). Ground truth is only used to print progress on Motorcycle.
# Resumable: run it again to continue from runs/pretrain_fast/latest.safetensors. Seeds are fixed.
# Curves: runs/pretrain_fast/curves.png and log.csv.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
cargo build --release -p sssmnet-node --bin sssmnet
STEPS="${STEPS:-2500}"
./target/release/sssmnet train --resume --preset fast \
  --data ../shared/data/middlebury --data ../shared/data/motorcycle \
  --eval ../shared/data/motorcycle --out runs/pretrain_fast \
  --steps "$STEPS" --batch 2 --crop-height 224 --crop-width 320 --scale 0.6667 --vflip \
  --optimizer adam --lr 1e-3 --lr-after 1e-4 --decay-step 3000 \
  --loss-scales 1 2 4 --w-volume 1 --photometric-hold 300 --w-m-hold 1000 --ws-hold 1000 --ws-ramp 1500 --ws-end 0.01 \
  --eval-every 250 --log-every 50 --seed 0
mkdir -p weights
cp runs/pretrain_fast/latest.safetensors weights/fast.safetensors
echo "[pretrain] weights/fast.safetensors from $(cat runs/pretrain_fast/state.json)"
