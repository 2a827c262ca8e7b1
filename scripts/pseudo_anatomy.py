#!/usr/bin/env python3
"""What a run's pseudo-labels are, against the evaluation-only truth (a diagnosis).

    python3 scripts/pseudo_anatomy.py RUN/odip.db [ROUND ...]     # default: every round

For each round's stored pseudo-labels (the `pseudo` table), each label is, in order of
score: *true* (matches an unmatched visible instance of the pile's category at IoU >= 0.5,
the report's rule), *dup* (IoU >= 0.5 with an instance already matched), *occluded* (IoU
>= 0.5 with a heavily occluded one), *part* (IoU 0.3-0.5 with an instance) or *nothing*.
Then precision and recall of the labels at score cutoffs. Reads the `truth` table, which
the method never reads.
"""
import json
import sqlite3
import statistics as st
import sys


def iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    i = ix * iy
    u = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - i
    return i / u if u > 0 else 0.0


def xyxy(b):
    return [b["x0"], b["y0"], b["x1"], b["y1"]]


def area(b):
    return (b[2] - b[0]) * (b[3] - b[1])


def main(path, names):
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    category = {r[0]: r[1] for r in db.execute("SELECT id, category FROM gor")}
    truth = {r[0]: json.loads(r[1]) for r in db.execute("SELECT gor_id, udo_json FROM truth")}
    names = names or [r[0] for r in db.execute("SELECT DISTINCT name FROM pseudo ORDER BY name")]
    for name in names:
        rows = db.execute("SELECT gor_id, json FROM pseudo WHERE name = ?", (name,)).fetchall()
        kinds = {k: [] for k in ("true", "dup", "occluded", "part", "nothing")}
        scored = []  # (score, is true)
        instances = 0
        for gid, js in rows:
            cat = category[gid]
            boxes = [i for i in truth[gid] if i["category"] == cat and i["tight_box"]]
            vis = [xyxy(i["tight_box"]) for i in boxes if not i["heavily_occluded"]]
            occ = [xyxy(i["tight_box"]) for i in boxes if i["heavily_occluded"]]
            instances += len(vis)
            med = st.median([area(b) for b in vis]) if vis else 1.0
            used = [False] * len(vis)
            for d in sorted(json.loads(js), key=lambda d: -d[4]):
                b = d[:4]
                free = [(iou(b, v), j) for j, v in enumerate(vis) if not used[j]]
                best = max(free, default=(0.0, None))
                if best[0] >= 0.5:
                    used[best[1]] = True
                    k = "true"
                elif any(iou(b, v) >= 0.5 for v in vis):
                    k = "dup"
                elif any(iou(b, v) >= 0.5 for v in occ):
                    k = "occluded"
                elif any(iou(b, v) >= 0.3 for v in vis + occ):
                    k = "part"
                else:
                    k = "nothing"
                kinds[k].append((d[4], area(b) / med))
                scored.append((d[4], k == "true"))
        n = len(scored)
        print(f"{name}: {n} labels on {len(rows)} UDO images, {instances} visible instances")
        for k, v in kinds.items():
            if v:
                print(f"  {k:9s} {len(v):5d} ({len(v) / n:4.0%})  median score {st.median(s for s, _ in v):.3f}"
                      f"  median area / median true box {st.median(a for _, a in v):.2f}")
        for cut in (0.25, 0.3, 0.35, 0.4, 0.45):
            kept = [t for s, t in scored if s >= cut]
            tp = sum(kept)
            print(f"  score >= {cut:.2f}: {len(kept)} labels, precision {tp / max(1, len(kept)):.2f}, recall {tp / max(1, instances):.2f}")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2:])
