"""Does a few-shot detector follow its supports?

    python3 scripts/support_fidelity.py DATA/annotations.json DETECTIONS.json [MIN_SCORE]

DETECTIONS.json is `odip eval --detections` output: every category's supports are run
on every image. Of the boxes scoring at least MIN_SCORE (default 0.1) that cover an
object (IoU >= 0.5 with a ground-truth box), *fidelity* is the share whose object is
of the supports' own category. A detector that ignores its supports puts the same
boxes under every category, so its fidelity is 1/K for K categories run on an image
(printed as `blind`); one that follows them scores 1.0. Evaluation only: it reads
the ground truth.
"""
import json
import sys
from collections import defaultdict


def iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter + 1e-9)


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    gt = json.load(open(sys.argv[1]))
    dets = json.load(open(sys.argv[2]))
    min_score = float(sys.argv[3]) if len(sys.argv) == 4 else 0.1
    truth = defaultdict(list)
    for a in gt["annotations"]:
        x, y, w, h = a["bbox"]
        truth[a["image_id"]].append((a["category_id"], (x, y, x + w, y + h)))
    run_on = defaultdict(set)
    for d in dets:
        run_on[d["image_id"]].add(d["category_id"])
    own = other = missed = 0
    blind = 0.0
    for d in dets:
        if d["score"] < min_score:
            continue
        x, y, w, h = d["bbox"]
        box = (x, y, x + w, y + h)
        best = max(truth[d["image_id"]], key=lambda g: iou(box, g[1]), default=None)
        if best is None or iou(box, best[1]) < 0.5:
            missed += 1
            continue
        own += best[0] == d["category_id"]
        other += best[0] != d["category_id"]
        blind += 1.0 / len(run_on[d["image_id"]])
    on = own + other
    print(
        f"boxes >= {min_score}: {on + missed}; on an object {on} (its own category {own}, another {other}); "
        f"fidelity {own / max(on, 1):.2f}, blind {blind / max(on, 1):.2f}"
    )


if __name__ == "__main__":
    main()
