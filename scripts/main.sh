#!/usr/bin/env bash
# The main job on its embedded default: one GOR episode with the top-down
# policy, written to out/demo (contact_sheet.png: UDO | supports | MOA).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/system-deps.sh
cargo build --release --quiet
./target/release/odip demo --seed 0 --out out/demo "$@"
