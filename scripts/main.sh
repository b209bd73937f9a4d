#!/usr/bin/env bash
# The main job: set up, build, then replay a sample bag with online learning and print accuracy.
# The paper's per-frame protocol (--adapt-steps) on the learning core's crop, 384x640: a little
# more accurate here than the live stream's 384x512, sized for its compute budget (BENCHMARKS.md).
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
cargo build --release --workspace --bins
out="$ROOT/runs/main"
rm -rf "$out" && mkdir -p "$out"
./target/release/sssmnet replay bags/motorcycle.mcap --out "$out/motorcycle_replayed.mcap" \
  --params launch-configs/default.yaml --adapt-steps "${ADAPT_STEPS:-5}" \
  --set online_learning.crop_height=384 --set online_learning.crop_width=640 \
  --report "$out/report" --summary "$out/summary.json"
echo "[main] output bag, report and summary in $out"
