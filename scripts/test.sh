#!/usr/bin/env bash
# Every test: the Rust suite, the Rust examples (each asserts what it shows),
# then the Python package built from this checkout and its pytest suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/system-deps.sh
cargo test --quiet
cargo build --release --quiet   # the binary the Python parity test compares with
# a fresh smoke run each time: a run folder of an older protocol is refused, by design
rm -rf out/self_train_smoke
for ex in gor_episode custom_policy export_dataset self_train; do
  cargo run --release --quiet --example "$ex"
done
# the round diagnosis on the smoke run self_train just made (its own validation sets)
cargo run --release --quiet --example round_labels -- --run out/self_train_smoke --labels pseudo-true-exact --steps 4 --draws 1
cargo run --release --quiet --example score_rounds -- --run out/self_train_smoke --models odip/2,odip/1.1,f0@1 --choice validated:4:2 --draws 2
# build the extension in this checkout's target dir, reusing the release build above
CARGO_TARGET_DIR="$PWD/target" python3 -m pip install --quiet --root-user-action=ignore ".[test,ray]"
# ODIP_STRICT_SKIPS: a test that would skip (binary, test extra or driver missing) fails
ODIP_STRICT_SKIPS=1 ODIP_BIN="$PWD/target/release/odip" python3 -m pytest -q tests/python
