#!/usr/bin/env bash
# Sets up everything on a fresh machine (project-local LibTorch + Python test tools) and builds the
# release binaries. Idempotent: a second run only checks.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
cargo build --release --workspace --bins
echo "[setup] ok: $ROOT/target/release/sssmnet"
