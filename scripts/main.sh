#!/usr/bin/env bash
# The main job on its embedded default: ODIP's staged self-training (Algorithm 1)
# with the `quick` preset, its baselines, ablation and report, into out/run
# (results.md, results.json, plot.png, sheets/). Resumable: run it again after a stop.
# Arguments replace the defaults (e.g. `bash scripts/main.sh --preset paper --out out/paper`).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/system-deps.sh
cargo build --release --quiet
if [ $# -gt 0 ]; then
  ./target/release/odip run "$@"
else
  ./target/release/odip run --preset quick --out out/run
fi
