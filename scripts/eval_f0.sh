#!/usr/bin/env bash
# Scores a pretrained few-shot detector as models/detect/README.md reports f_0: COCO AP on
# the base, YCB2D and Dense-YCB2D test sets (and any further dataset folders given), each
# with three support draws (--seed 0, 1, 2; 3 ground-truth crops a category), plus the
# support fidelity of draw 0 at scores >= 0.1 and >= 0.3.
#
#   bash scripts/eval_f0.sh CKPT OUT [EXTRA_SET ...]
#
# Test sets (made once, in TESTS, default out/f0-tests): base seed 200, ycb2d seed 300,
# dense-ycb2d seed 310, 100 images each, as in models/detect/README.md.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { sed -n 2,10p "$0"; exit 2; }
CKPT=$1; OUT=$2; shift 2
BIN=${ODIP_BIN:-./target/release/odip}
TESTS=${TESTS:-out/f0-tests}
mkdir -p "$OUT" "$TESTS"
[ -f "$TESTS/base_test/annotations.json" ] || $BIN dataset base --n 100 --seed 200 --out "$TESTS/base_test" >/dev/null
[ -f "$TESTS/ycb_test/annotations.json" ] || $BIN dataset ycb2d --n 100 --seed 300 --out "$TESTS/ycb_test" >/dev/null
[ -f "$TESTS/dense_test/annotations.json" ] || $BIN dataset dense-ycb2d --n 100 --seed 310 --out "$TESTS/dense_test" >/dev/null
for SET in "$TESTS/base_test" "$TESTS/ycb_test" "$TESTS/dense_test" "$@"; do
  NAME=$(basename "$SET")
  for S in 0 1 2; do
    $BIN eval --model "$CKPT" --data "$SET" --seed $S --json "$OUT/$NAME.$S.json" --detections "$OUT/$NAME.$S.dets.json" >/dev/null
  done
  python3 - "$OUT" "$NAME" <<'PY'
import json, sys
out, name = sys.argv[1], sys.argv[2]
ap = [100 * json.load(open(f"{out}/{name}.{s}.json"))["summary"]["ap"] for s in range(3)]
print(f"{name}: AP {sum(ap)/3:.1f} ({min(ap):.1f}-{max(ap):.1f})")
PY
  for M in 0.1 0.3; do
    python3 scripts/support_fidelity.py "$SET/annotations.json" "$OUT/$NAME.0.dets.json" $M | tail -1 | sed "s/^/  $NAME fidelity >= $M: /"
  done
done
