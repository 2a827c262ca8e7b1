#!/usr/bin/env bash
# odip's detectors beside the same architecture in PyTorch, on this CPU, in one run:
# `detect_bench` and bench/torch_detector.py in turn (ROUNDS times, on 1 and 2 threads),
# after a check that the PyTorch mirror, given the shipped f_0's weights, finds the
# boxes odip finds. Prints the ratios; the raw figures go to OUT_DIR.
#   bash bench/detector_peer.sh [OUT_DIR]
# Needs PyTorch: TORCH_PY, a Python with torch (a path or a command; default
# ~/.cache/odip-torch/bin/python, made here with `python3 -m venv DIR && DIR/bin/pip install
# torch numpy` when missing), and the odip Python package (`pip install .`) for the parity check.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/detector_peer}
ROUNDS=${ROUNDS:-2}
STEPS=${STEPS:-10}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
# TORCH_PY may be a path or a command on PATH (e.g. TORCH_PY=python3 where torch is installed);
# only the default, a venv of its own, is created when missing
DEFAULT_TORCH_PY=$HOME/.cache/odip-torch/bin/python
TORCH_PY=${TORCH_PY:-$DEFAULT_TORCH_PY}
if [ "$TORCH_PY" = "$DEFAULT_TORCH_PY" ] && [ ! -x "$TORCH_PY" ]; then
  python3 -m venv "$(dirname "$(dirname "$TORCH_PY")")"
  "$TORCH_PY" -m pip install --quiet torch numpy
fi
command -v "$TORCH_PY" > /dev/null || { echo "TORCH_PY=$TORCH_PY: no such Python" >&2; exit 2; }
cargo build --release --quiet --example detect_bench
ODIP=./target/release/odip
[ -d "$OUT/train" ] || $ODIP dataset finetune --n 40 --seed 1 --out "$OUT/train" > /dev/null
[ -d "$OUT/test" ] || $ODIP dataset finetune --n 30 --seed 2 --out "$OUT/test" > /dev/null

# parity: one test image, three 64x64 crops of one category from the training images
python3 - "$OUT" <<'EOF'
import json, sys
import numpy as np
from PIL import Image
import odip.detect
out = sys.argv[1]
test, train = json.load(open(f"{out}/test/annotations.json")), json.load(open(f"{out}/train/annotations.json"))
q = np.asarray(Image.open(f"{out}/test/{test['images'][0]['file_name']}").convert("RGB"))
cat = test["annotations"][0]["category_id"]
crops = []
for a in train["annotations"]:
    if a["category_id"] != cat or a["ignore"] or len(crops) == 3:
        continue
    im = np.asarray(Image.open(f"{out}/train/{train['images'][a['image_id']]['file_name']}").convert("RGB"))
    x, y, w, h = a["bbox"]
    x0 = int(min(max(x + w / 2 - 32, 0), im.shape[1] - 64))
    y0 = int(min(max(y + h / 2 - 32, 0), im.shape[0] - 64))
    crops.append(im[y0:y0 + 64, x0:x0 + 64])
np.save(f"{out}/query.npy", q)
np.save(f"{out}/supports.npy", np.stack(crops))
dets = odip.detect.load("models/detect/fsod_base").predict(q, crops, cat)
json.dump(dets, open(f"{out}/odip.json", "w"))
EOF
"$TORCH_PY" bench/torch_detector.py --parity models/detect/fsod_base "$OUT" | tee "$OUT/parity.json"

for r in $(seq 1 "$ROUNDS"); do
  for t in 1 2; do
    RAYON_NUM_THREADS=$t ./target/release/examples/detect_bench "$OUT/train" "$OUT/test" 256 "$STEPS" > "$OUT/odip.t$t.r$r.json"
    "$TORCH_PY" bench/torch_detector.py --threads "$t" --steps "$STEPS" --json "$OUT/torch.t$t.r$r.json" > /dev/null
  done
done

python3 - "$OUT" "$ROUNDS" <<'EOF'
import json, sys
out, rounds = sys.argv[1], int(sys.argv[2])
load = lambda name: [json.load(open(f"{out}/{name}.r{r}.json")) for r in range(1, rounds + 1)]
keys = ["fsod_train_images_per_s", "conv_train_images_per_s", "fsod_infer_images_per_s", "conv_infer_images_per_s", "fsod_train_gflops", "conv_train_gflops"]
print(f"{'figure':28s} {'thr':>3s} {'odip':>8s} {'torch':>8s} {'odip/torch':>10s}   (per round)")
for t in (1, 2):
    runs, torch = load(f"odip.t{t}"), load(f"torch.t{t}")
    odip = [run["fused"] for run in runs]
    mean = lambda runs, k: sum(run[k] for run in runs) / rounds
    for k in keys:
        ratios = ", ".join(f"{o[k] / p[k]:.2f}" for o, p in zip(odip, torch))
        print(f"{k:28s} {t:3d} {mean(odip, k):8.2f} {mean(torch, k):8.2f} {mean(odip, k) / mean(torch, k):10.2f}   ({ratios})")
    pk = mean(runs, "fma_peak_gflops")
    for k in ["fsod_train_gflops", "conv_train_gflops"]:
        print(f"{k + ' of FMA peak':28s} {t:3d} {100 * mean(odip, k) / pk:7.1f}% {100 * mean(torch, k) / pk:7.1f}%   (measured peak {pk:.0f} GFLOP/s)")
EOF
