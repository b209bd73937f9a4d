#!/usr/bin/env bash
# The main job: set up, build, then replay a sample bag with online learning and print accuracy.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
cargo build --release --workspace --bins
out="$ROOT/runs/main"
rm -rf "$out" && mkdir -p "$out"
./target/release/sssmnet replay bags/motorcycle.mcap --out "$out/motorcycle_replayed.mcap" \
  --params launch-configs/default.yaml --adapt-steps "${ADAPT_STEPS:-5}" \
  --report "$out/report" --summary "$out/summary.json"
echo "[main] output bag, report and summary in $out"
