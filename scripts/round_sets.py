"""A diagnosis, not the method: one ODIP round's training data as COCO folders.

    python3 scripts/round_sets.py RUN_DIR ROUND OUT      # ROUND as stored, e.g. odip/4

Reads RUN_DIR/odip.db (read-only) and writes, under OUT, folders that `odip
train-detector fsod --data` and `odip eval --data` take, so that a round's labels can be
swapped one factor at a time and trained by the command line:

| folder | UDO labels | MOA |
|---|---|---|
| `pseudo` | the round's pseudo-labels, as stored | one-shot boxes |
| `pseudo_udo` | the round's pseudo-labels | none |
| `pseudo_true` | (truth used) those matching a true instance (IoU >= 0.5, one to one, best score first), their own boxes | none |
| `pseudo_exact` | (truth used) the same objects, their true boxes | none |
| `truth` | (truth used) every true instance (heavily occluded ones ignored) | none |
| `truth_half` | (truth used) a random half of them (seed 0), the rest unlabelled | none |
| `truth_jitter` | (truth used) every true instance, centre and size jittered (seed 1, sd 0.1 of the size) | none |
| `moa` | no UDO image | one-shot boxes |

Images are in OUT/images (UDO image of GOR g: id 2g, its MOA image: 2g + 1).
OUT/supports/draw{0,1,2}/ID_NAME/ hold 3 of the robot's close-ups a category (the
supports a round is evaluated with), for `odip eval --supports`. OUT/model is the
round's own trained model (the database's `model` row named ROUND, with the run's
detector config), for `odip eval --model`. The truth comes from
the database's evaluation-only table: rows marked (truth used) are diagnoses.
"""
import json
import math
import os
import random
import sqlite3
import sys

from support_fidelity import iou  # scripts/ is on the path when this runs as a script

FOLDERS = ["pseudo", "pseudo_udo", "pseudo_true", "pseudo_exact", "truth", "truth_half", "truth_jitter", "moa"]


def category_ids(run_dir):
    """Category name -> COCO id, from the run's own test set (the ids odip eval uses)."""
    for sub in ["data/test-ycb2d", "data/test-dense-ycb2d", "data/finetune"]:
        p = os.path.join(run_dir, sub, "annotations.json")
        if os.path.isfile(p):
            return {c["name"]: c["id"] for c in json.load(open(p))["categories"]}
    sys.exit(f"{run_dir}: no data/test-ycb2d/annotations.json to read the category ids from")


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    run_dir, name, out = sys.argv[1:]
    db = os.path.join(run_dir, "odip.db")
    if not os.path.isfile(db):
        sys.exit(f"{db}: no such run database")
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    ids = category_ids(run_dir)
    pseudo = {g: json.loads(j) for g, j in con.execute("SELECT gor_id, json FROM pseudo WHERE name = ?", (name,))}
    if not pseudo:
        rounds = sorted({r[0] for r in con.execute("SELECT name FROM pseudo")})
        sys.exit(f"round {name!r}: no pseudo-labels in {db} (rounds with some: {', '.join(rounds) or 'none'})")
    truth = {g: json.loads(j) for g, j in con.execute("SELECT gor_id, udo_json FROM truth")}
    gors = con.execute("SELECT id, category, udo_png, moa_png, box_x0, box_y0, box_x1, box_y1 FROM gor ORDER BY id").fetchall()
    gors = [g for g in gors if g[0] in pseudo]  # the round's GORs: those it labelled
    os.makedirs(os.path.join(out, "images"), exist_ok=True)
    images, anns = [], {f: [] for f in FOLDERS}
    half, jitter = random.Random(0), random.Random(1)

    def add(folder, image_id, cat, box, ignore=0):
        x0, y0, x1, y1 = box
        anns[folder].append(dict(id=len(anns[folder]) + 1, image_id=image_id, category_id=cat,
                                 bbox=[x0, y0, x1 - x0, y1 - y0], area=(x1 - x0) * (y1 - y0), iscrowd=0, ignore=ignore))

    for gid, cat_name, udo, moa, bx0, by0, bx1, by1 in gors:
        cat = ids[cat_name]
        for k, png in ((0, udo), (1, moa)):
            fn = f"images/{2 * gid + k:06d}.png"
            with open(os.path.join(out, fn), "wb") as f:
                f.write(png)
            images.append(dict(id=2 * gid + k, file_name=fn, width=256, height=256))
        for f in ["pseudo", "moa"]:
            add(f, 2 * gid + 1, cat, (bx0, by0, bx1, by1))
        labels = sorted(pseudo[gid], key=lambda d: -d[4])
        for d in labels:
            add("pseudo", 2 * gid, cat, d[:4])
            add("pseudo_udo", 2 * gid, cat, d[:4])
        inst = [t for t in truth.get(gid, []) if t["category"] == cat_name and t["tight_box"]]
        tboxes = [tuple(t["tight_box"][c] for c in ("x0", "y0", "x1", "y1")) for t in inst]
        used = set()
        for d in labels:
            best = max(((iou(d, b), i) for i, b in enumerate(tboxes) if i not in used), default=(0.0, -1))
            if best[0] >= 0.5:
                used.add(best[1])
                add("pseudo_true", 2 * gid, cat, d[:4])
                add("pseudo_exact", 2 * gid, cat, tboxes[best[1]])
        for t, b in zip(inst, tboxes):
            occluded = int(t["heavily_occluded"])
            add("truth", 2 * gid, cat, b, occluded)
            if half.random() < 0.5:
                add("truth_half", 2 * gid, cat, b, occluded)
            w, h = b[2] - b[0], b[3] - b[1]
            cx, cy = (b[0] + b[2]) / 2 + jitter.gauss(0, 0.1 * w), (b[1] + b[3]) / 2 + jitter.gauss(0, 0.1 * h)
            w, h = w * math.exp(jitter.gauss(0, 0.15)), h * math.exp(jitter.gauss(0, 0.15))
            add("truth_jitter", 2 * gid, cat, (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2), occluded)
    cats = [dict(id=i, name=n, supercategory="novel") for n, i in sorted(ids.items(), key=lambda x: x[1])
            if n in {g[1] for g in gors}]
    for f in FOLDERS:
        keep = {a["image_id"] for a in anns[f]} if f != "pseudo" else {i["id"] for i in images}
        d = os.path.join(out, f)
        os.makedirs(d, exist_ok=True)
        link = os.path.join(d, "images")
        if not os.path.lexists(link):
            os.symlink(os.path.join("..", "images"), link)
        with open(os.path.join(d, "annotations.json"), "w") as fh:
            json.dump(dict(images=[i for i in images if i["id"] in keep], annotations=anns[f], categories=cats), fh)
    close_ups = {
        c: con.execute("SELECT s.png FROM support s JOIN gor g ON g.id = s.gor_id WHERE g.category = ? "
                       "AND g.id IN (%s) ORDER BY s.gor_id, s.view" % ",".join(str(g[0]) for g in gors), (c,)).fetchall()
        for c in sorted({g[1] for g in gors})
    }
    rng = random.Random(0)
    for draw in range(3):
        for cat_name, rows in close_ups.items():
            d = os.path.join(out, "supports", f"draw{draw}", f"{ids[cat_name]}_{cat_name}")
            os.makedirs(d, exist_ok=True)
            for i, (png,) in enumerate(rng.sample(rows, min(3, len(rows)))):
                with open(os.path.join(d, f"{i}.png"), "wb") as fh:
                    fh.write(png)
    row = con.execute("SELECT weights FROM model WHERE name = ?", (name,)).fetchone()
    if row is not None:
        detector = json.loads(con.execute("SELECT value FROM meta WHERE key = 'preset'").fetchone()[0])["detector"]
        with open(os.path.join(out, "model.safetensors"), "wb") as fh:
            fh.write(row[0])
        with open(os.path.join(out, "model.json"), "w") as fh:
            json.dump(dict(kind="fsod", config=detector, category_ids=[]), fh)
    print(f"{out}: {len(gors)} GORs of round {name};",
          ", ".join(f"{f} {len(anns[f])} boxes" for f in FOLDERS))


if __name__ == "__main__":
    main()
