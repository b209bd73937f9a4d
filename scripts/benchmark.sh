#!/usr/bin/env bash
# Speed, side by side in one run on this machine: `sssmnet bench` (the node's whole inference,
# `end_to_end`: network and local matching; the network alone, module by module; local matching;
# the matcher that labels frames; guided inference; one online training step at the node's crop)
# on Motorcycle area-resized to 1242x375 and 450x375 and at its own 741x500, the images that
# OpenCV SGBM-3way (scripts/dev/sgbm.py bench) times in the same run; `fast` at 1242x375 for
# comparison; then the time of the paper's 100 online iterations on a 450x370 Middlebury scene
# with each preset. Writes benchmarks/speed.json; BENCHMARKS.md quotes it.
# Run it on an otherwise idle machine.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
cargo build --release -p sssmnet-node --bin sssmnet
out=benchmarks/speed.json
bench() { ./target/release/sssmnet bench --threads 2 --profile "$@"; }
moto=(--pair ../shared/data/motorcycle/left.png ../shared/data/motorcycle/right.png)
{
  echo '{"realtime_1242x375":'; bench --weights weights/realtime.safetensors "${moto[@]}" --width 1242 --height 375
  echo ',"realtime_741x500":'; bench --weights weights/realtime.safetensors "${moto[@]}"
  echo ',"realtime_450x375":'; bench --weights weights/realtime.safetensors "${moto[@]}" --width 450 --height 375
  echo ',"fast_1242x375":'; bench --weights weights/fast.safetensors "${moto[@]}" --width 1242 --height 375
  echo ',"sgbm":'; .venv/bin/python scripts/dev/sgbm.py bench
  for preset in realtime fast; do
    echo ",\"adapt_100_iterations_art_$preset\":"
    ./target/release/sssmnet eval --preset "$preset" --data ../shared/data/middlebury/Art --scale 0.6667 \
      --adapt-steps 100 --threads 2 --json /tmp/sssmnet_adapt_timing.json > /dev/null
    .venv/bin/python -c 'import json; p = json.load(open("/tmp/sssmnet_adapt_timing.json"))["pairs"][0]; print(json.dumps({"size": p["size"], "adapt_seconds": p["adapt_seconds"]}))'
  done
  echo '}'
} > "$out.tmp"
.venv/bin/python -c "import json, sys; json.dump(json.load(open('$out.tmp')), open('$out', 'w'), indent=1)"
rm -f "$out.tmp"
cat "$out"
