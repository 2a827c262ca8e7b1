#!/usr/bin/env python3
"""Merges `odip dataset` folders into one training set without copying images.

    python3 scripts/merge_coco.py OUT DIR [DIR ...]

OUT/annotations.json lists every image of the DIRs (file names relative to OUT, ids
renumbered in order) and the union of their categories; `odip train-detector --data
OUT` then trains on all of them. Refuses an OUT that already holds annotations.json.
"""
import json
import os
import sys


def main(argv):
    if len(argv) < 3:
        sys.exit(__doc__)
    out, dirs = argv[1], argv[2:]
    target = os.path.join(out, "annotations.json")
    if os.path.exists(target):
        sys.exit(f"{target} exists: choose another OUT or remove it")
    merged = {"info": {"description": "merged: " + ", ".join(dirs)}, "images": [], "annotations": [], "categories": []}
    seen = {}
    for d in dirs:
        coco = json.load(open(os.path.join(d, "annotations.json")))
        ids = {}
        rel = os.path.relpath(d, out)
        for im in coco["images"]:
            new = len(merged["images"])
            ids[im["id"]] = new
            merged["images"].append({**im, "id": new, "file_name": os.path.join(rel, im["file_name"])})
        for a in coco["annotations"]:
            merged["annotations"].append({**a, "id": len(merged["annotations"]) + 1, "image_id": ids[a["image_id"]]})
        for c in coco["categories"]:
            if c["id"] in seen and seen[c["id"]] != c["name"]:
                sys.exit(f"category id {c['id']} is {seen[c['id']]} in one set and {c['name']} in {d}")
            if c["id"] not in seen:
                seen[c["id"]] = c["name"]
                merged["categories"].append(c)
    merged["info"].update({"version": coco.get("info", {}).get("version", ""), "kind": "merged", "seed": 0})
    os.makedirs(out, exist_ok=True)
    json.dump(merged, open(target, "w"))
    print(f"{target}: {len(merged['images'])} images, {len(merged['annotations'])} annotations, {len(merged['categories'])} categories")


if __name__ == "__main__":
    main(sys.argv)
