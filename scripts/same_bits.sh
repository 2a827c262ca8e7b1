#!/usr/bin/env bash
# Hashes of what a restructuring must leave bit-identical, for one odip binary:
# datasets (a universe set with and without owned looks, a YCB2D set), a 20-step tiny
# few-shot checkpoint trained on the latter, six GORs of one episode in the cell (the
# demo's contact sheet and step log), and the smoke preset's results.json with its
# timings removed. Run it with the binary before and after a change and compare.
#
#   bash scripts/same_bits.sh BIN OUT      # prints "name sha256" lines
#
# Compare two binaries on one host: the trained checkpoint and the smoke run depend on
# the CPU type (gemm's kernels), e.g. fsod-tiny-20 6603de2c2078f1e7 on 2026-12-22's AMD
# host and ddf74bdd53d8b932 on 2026-12-25's (AVX-512); the datasets do not. Every hash
# assumes lavapipe (scripts/system-deps.sh installs it): wgpu's GL fallback renders
# other pixels, so without it all six differ (universe-16 2d7aaeab8f48a5bd, 2026-12-25).
set -euo pipefail
[ $# -eq 2 ] || { sed -n 2,6p "$0"; exit 2; }
BIN=$(realpath "$1"); OUT=$2
rm -rf "$OUT"; mkdir -p "$OUT"; cd "$OUT"
export RAYON_NUM_THREADS=1
h() { (cd "$1" && cat annotations.json images/*.png | sha256sum | cut -c1-16); }
$BIN dataset universe --categories 50 --n 16 --seed 9 --out universe >/dev/null 2>&1
echo "universe-16 $(h universe)"
$BIN dataset universe --categories 50 --owned-looks 50 --n 16 --seed 9 --out owned >/dev/null 2>&1
echo "universe-owned-16 $(h owned)"
$BIN dataset ycb2d --n 8 --seed 300 --out ycb >/dev/null 2>&1
echo "ycb2d-8 $(h ycb)"
$BIN train-detector fsod --tiny --data ycb --out fsod --steps 20 --seed 0 >/dev/null 2>&1
echo "fsod-tiny-20 $(cat fsod.safetensors | sha256sum | cut -c1-16)"
$BIN demo --seed 3 --category bottle --max-steps 6 --out demo >/dev/null 2>&1
echo "demo-6 $(cd demo && find . -type f | sort | xargs cat | sha256sum | cut -c1-16)"
$BIN run --preset smoke --out smoke >/dev/null 2>&1
python3 - smoke/results.json <<'PY'
import hashlib, json, sys
TIMINGS = {"seconds", "run_seconds", "images_per_second", "date", "command", "meta"}
def strip(x):
    if isinstance(x, dict):
        return {k: strip(v) for k, v in x.items() if k not in TIMINGS}
    return [strip(v) for v in x] if isinstance(x, list) else x
r = strip(json.load(open(sys.argv[1])))
print("smoke-results", hashlib.sha256(json.dumps(r, sort_keys=True).encode()).hexdigest()[:16])
PY
