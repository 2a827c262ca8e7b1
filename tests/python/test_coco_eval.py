"""Our Rust COCO evaluator (`odip-agent`'s `coco_eval` example) against pycocotools.

Crafted cases pin the corner cases (crowd/ignore GTs, area ranges, maxDets, ties,
categories without GT, images without detections); random cases cover the rest.
Agreement is required within 0.1 AP (1e-3 as a fraction); it is usually exact.

Run: `python -m pytest tests/python/test_coco_eval.py` from the repository root.
"""
import contextlib
import io
import json
import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TOL = 1e-3


def _pycocotools():
    try:
        import pycocotools  # noqa: F401
    except ImportError:
        r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "pycocotools"], capture_output=True)
        if r.returncode != 0:
            pytest.skip("pycocotools is not installed and pip could not install it: " + r.stderr.decode()[-300:])
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    return COCO, COCOeval


@pytest.fixture(scope="session")
def coco_eval_bin():
    env = dict(os.environ)
    env.setdefault("CARGO_TARGET_DIR", str(ROOT / "target"))
    subprocess.run(
        ["cargo", "build", "--release", "-q", "-p", "odip-agent", "--example", "coco_eval"], cwd=ROOT, env=env, check=True
    )
    return Path(env["CARGO_TARGET_DIR"]) / "release" / "examples" / "coco_eval"


def ours(bin_path, gt, dt, tmp_path):
    g, d = tmp_path / "gt.json", tmp_path / "dt.json"
    g.write_text(json.dumps(gt))
    d.write_text(json.dumps(dt))
    out = subprocess.run([str(bin_path), str(g), str(d)], capture_output=True, check=True, text=True).stdout
    return json.loads(out)


def theirs(gt, dt, tmp_path):
    COCO, COCOeval = _pycocotools()
    gt = json.loads(json.dumps(gt))
    # Our evaluator treats `ignore` like `iscrowd`; pycocotools overwrites ignore with iscrowd.
    for a in gt["annotations"]:
        a["iscrowd"] = int(bool(a.get("iscrowd", 0)) or bool(a.get("ignore", 0)))
    g = tmp_path / "gt_py.json"
    g.write_text(json.dumps(gt))
    with contextlib.redirect_stdout(io.StringIO()):
        cg = COCO(str(g))
        if not dt:
            return None
        cd = cg.loadRes(json.loads(json.dumps(dt)))
        e = COCOeval(cg, cd, "bbox")
        e.evaluate()
        e.accumulate()
        e.summarize()
    per_cat = {}
    for k, cid in enumerate(e.params.catIds):
        s = e.eval["precision"][:, :, k, 0, 2]
        per_cat[cid] = float(s[s > -1].mean()) if (s > -1).any() else -1.0
    return list(map(float, e.stats)), per_cat


def compare(bin_path, gt, dt, tmp_path):
    o = ours(bin_path, gt, dt, tmp_path)
    t = theirs(gt, dt, tmp_path)
    assert t is not None
    stats, per_cat = t
    for i, (a, b) in enumerate(zip(o["stats"], stats)):
        assert abs(a - b) <= TOL, f"stat {i}: ours {a} pycocotools {b}"
    for c in o["per_category"]:
        assert abs(c["ap"] - per_cat[c["category_id"]]) <= TOL, (c, per_cat)
    return o, stats


def ann(i, img, cat, box, **kw):
    a = {"id": i, "image_id": img, "category_id": cat, "bbox": list(box), "area": box[2] * box[3], "iscrowd": 0}
    a.update(kw)
    return a


CATS = [{"id": c, "name": f"c{c}", "supercategory": "novel"} for c in (1, 2, 3)]


def images(n):
    return [{"id": i, "file_name": f"images/{i:06d}.png", "width": 256, "height": 256} for i in range(1, n + 1)]


def test_perfect_detections_give_ap_one(coco_eval_bin, tmp_path):
    gt = {"images": images(2), "categories": CATS,
          "annotations": [ann(1, 1, 1, [10, 10, 40, 40]), ann(2, 2, 2, [100, 100, 120, 120]), ann(3, 2, 1, [5, 5, 10, 10])]}
    dt = [{"image_id": a["image_id"], "category_id": a["category_id"], "bbox": a["bbox"], "score": 0.9} for a in gt["annotations"]]
    o, s = compare(coco_eval_bin, gt, dt, tmp_path)
    assert abs(o["ap"] - 1.0) < 1e-12


def test_crowd_and_ignore_absorb_detections(coco_eval_bin, tmp_path):
    gt = {"images": images(2), "categories": CATS, "annotations": [
        ann(1, 1, 1, [10, 10, 50, 50]),
        ann(2, 1, 1, [80, 80, 60, 60], iscrowd=1),
        ann(3, 2, 1, [30, 30, 40, 40], ignore=1),
        ann(4, 2, 1, [150, 150, 40, 40]),
    ]}
    dt = [
        {"image_id": 1, "category_id": 1, "bbox": [12, 11, 48, 50], "score": 0.8},
        {"image_id": 1, "category_id": 1, "bbox": [85, 85, 20, 20], "score": 0.95},  # inside crowd
        {"image_id": 1, "category_id": 1, "bbox": [90, 90, 30, 30], "score": 0.7},   # inside crowd
        {"image_id": 2, "category_id": 1, "bbox": [31, 29, 40, 41], "score": 0.99},  # on ignored
        {"image_id": 2, "category_id": 1, "bbox": [160, 150, 40, 40], "score": 0.6},
        {"image_id": 2, "category_id": 1, "bbox": [0, 200, 20, 20], "score": 0.65},  # false positive
    ]
    compare(coco_eval_bin, gt, dt, tmp_path)


def test_area_ranges_maxdets_ties_and_empty_categories(coco_eval_bin, tmp_path):
    anns = [ann(1, 1, 1, [0, 0, 20, 20]), ann(2, 1, 1, [50, 50, 60, 60]), ann(3, 1, 2, [100, 100, 130, 130]),
            ann(4, 2, 1, [10, 10, 30, 31]), ann(5, 2, 1, [70, 10, 30, 30])]
    gt = {"images": images(3), "categories": CATS, "annotations": anns}
    dt = []
    for k in range(15):  # more than 10 per image, ties in score
        dt.append({"image_id": 1, "category_id": 1, "bbox": [k * 3, k * 3, 20 + k, 20 + k], "score": 0.5})
    dt += [{"image_id": 2, "category_id": 1, "bbox": [10, 10, 30, 30], "score": 0.5},
           {"image_id": 2, "category_id": 1, "bbox": [71, 10, 30, 30], "score": 0.5},
           {"image_id": 3, "category_id": 3, "bbox": [1, 1, 5, 5], "score": 0.3},  # category without GT
           {"image_id": 1, "category_id": 2, "bbox": [105, 98, 125, 130], "score": 0.2}]
    compare(coco_eval_bin, gt, dt, tmp_path)


@pytest.mark.parametrize("seed", range(6))
def test_random_scenes_agree(coco_eval_bin, tmp_path, seed):
    rng = random.Random(seed)
    n_img = 12
    anns, dts = [], []
    for img in range(1, n_img + 1):
        for _ in range(rng.randint(0, 8)):
            w, h = rng.uniform(4, 140), rng.uniform(4, 140)
            box = [rng.uniform(0, 256 - w), rng.uniform(0, 256 - h), w, h]
            cat = rng.choice([1, 2, 3])
            anns.append(ann(len(anns) + 1, img, cat, box, iscrowd=int(rng.random() < 0.1), ignore=int(rng.random() < 0.05)))
            for _ in range(rng.randint(0, 3)):  # jittered true positives
                j = [box[0] + rng.gauss(0, 0.1 * w), box[1] + rng.gauss(0, 0.1 * h), w * rng.uniform(0.8, 1.2), h * rng.uniform(0.8, 1.2)]
                dts.append({"image_id": img, "category_id": cat if rng.random() < 0.9 else rng.choice([1, 2, 3]),
                            "bbox": j, "score": round(rng.random(), 2)})
        for _ in range(rng.randint(0, 30 if seed % 2 else 5)):  # background false positives
            w, h = rng.uniform(2, 120), rng.uniform(2, 120)
            dts.append({"image_id": img, "category_id": rng.choice([1, 2, 3]),
                        "bbox": [rng.uniform(0, 256 - w), rng.uniform(0, 256 - h), w, h], "score": round(rng.random(), 2)})
    if seed == 5:  # more than 100 detections on one image
        for k in range(130):
            dts.append({"image_id": 1, "category_id": 1, "bbox": [k, k, 30, 30], "score": rng.random()})
    gt = {"images": images(n_img), "categories": CATS, "annotations": anns}
    compare(coco_eval_bin, gt, dts, tmp_path)
