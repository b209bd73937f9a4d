#!/usr/bin/env bash
# Sets up (scripts/env.sh) and runs every test of the workspace, then fmt and clippy.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
cargo fmt --all -- --check
cargo build --release --workspace --bins
cargo test --release --workspace -- --test-threads=1
cargo clippy --release --workspace --all-targets -- -D warnings
