#!/usr/bin/env bash
# Training throughput of one detector job on two threads against two jobs side by side on
# one thread each (as `odip run` trains: one lane a core, candle single-threaded), in one
# run: `detect_bench ... 256 STEPS` on 2 threads, then `detect_bench ... 256 STEPS 2` (two
# lanes in one process), in turn, ROUNDS times. Prints, per round, the few-shot steps/s
# and conventional images/s of each, the lanes' sum over the single job, and the lanes'
# GFLOP/s as shares of the single job's large matmul (`matmul_peak_gflops`, 2 threads)
# and of the nominal 296 GFLOP/s of issue 4. Raw JSON goes to OUT_DIR.
#   bash bench/detector_lanes.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/detector_lanes}
ROUNDS=${ROUNDS:-4}
STEPS=${STEPS:-10}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
cargo build --release --quiet --example detect_bench
cargo build --release --quiet --bin odip
ODIP=./target/release/odip
BENCH=./target/release/examples/detect_bench
[ -d "$OUT/train" ] || $ODIP dataset finetune --n 40 --seed 1 --out "$OUT/train" > /dev/null
[ -d "$OUT/test" ] || $ODIP dataset finetune --n 30 --seed 2 --out "$OUT/test" > /dev/null
for r in $(seq 1 "$ROUNDS"); do
  RAYON_NUM_THREADS=2 $BENCH "$OUT/train" "$OUT/test" 256 "$STEPS" > "$OUT/single.r$r.json" 2> /dev/null
  RAYON_NUM_THREADS=1 $BENCH "$OUT/train" "$OUT/test" 256 "$STEPS" 2 > "$OUT/lanes.r$r.json" 2> /dev/null
done
python3 - "$OUT" "$ROUNDS" <<'EOF'
import json, sys
out, rounds = sys.argv[1], int(sys.argv[2])
NOMINAL = 296.0
print("round  single: fsod steps/s  conv img/s  matmul GF/s | two lanes: fsod  conv | lanes/single: fsod  conv | lanes' GF/s of matmul / of 296: fsod  conv")
for r in range(1, rounds + 1):
    s = json.load(open(f"{out}/single.r{r}.json"))
    lanes = json.load(open(f"{out}/lanes.r{r}.json"))
    sf, sc = s["fused"]["fsod_train_images_per_s"], s["fused"]["conv_train_images_per_s"]
    lf, lc = lanes["fsod_train_images_per_s_total"], lanes["conv_train_images_per_s_total"]
    gf, gc = lanes["fsod_train_gflops_total"], lanes["conv_train_gflops_total"]
    mm = s["matmul_peak_gflops"]
    print(f"{r:5d}  {sf:20.2f}  {sc:10.2f}  {mm:11.0f} | {lf:14.2f}  {lc:4.2f} | {lf / sf:18.2f}  {lc / sc:4.2f} | "
          f"{100 * gf / mm:3.0f} % / {100 * gf / NOMINAL:3.0f} %  {100 * gc / mm:3.0f} % / {100 * gc / NOMINAL:3.0f} %")
EOF
