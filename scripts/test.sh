#!/usr/bin/env bash
# Every test: Rust (cargo test over the default members) and, once the
# Python package is there, its pytest suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/system-deps.sh
cargo test --quiet 2>&1
