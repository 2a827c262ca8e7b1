"""Collect a small COCO dataset with the GOR cell: MOA images annotated with
their one-shot boxes, and the UDO images (the dense piles) they came from.

    python examples/collect_coco.py [OUT_DIR]

Writes ``OUT_DIR/annotations.json`` and ``OUT_DIR/images/*.png`` (default
``out/coco_gor``). The boxes come from the robot's own sensing (no ground
truth); asserts that at least one label was collected and every box lies in
its image.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import odip  # noqa: F401  (registers odip/GorCell-v1)

NOVEL = ["cube", "can", "box", "bottle"]


def save_png(path: Path, rgb: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(rgb).save(path)


def main(out: Path) -> dict:
    (out / "images").mkdir(parents=True, exist_ok=True)
    env = gym.make("odip/GorCell-v1", control_mode="proposer", image_size=96, support_views=2, support_size=48, pile_size=(4, 6))
    images, annotations = [], []
    categories = [{"id": i + 1, "name": n, "supercategory": "novel"} for i, n in enumerate(NOVEL)]
    for episode in range(2):
        obs, info = env.reset(seed=episode)
        cat_id = NOVEL.index(info["category"]) + 1
        misses = 0
        for _ in range(8):
            udo = obs["udo_rgb"]
            # after a miss the pile is often unchanged: try the next candidate
            obs, reward, terminated, truncated, info = env.step(misses)
            misses = 0 if info["grasp_success"] else misses + 1
            if obs["has_label"][0]:
                k = len(images)
                for kind, rgb in (("udo", udo), ("moa", obs["moa_rgb"])):
                    name = f"{episode:02d}_{info['step']:02d}_{kind}.png"
                    save_png(out / "images" / name, rgb)
                    images.append({"id": len(images) + 1, "file_name": f"images/{name}", "width": rgb.shape[1], "height": rgb.shape[0], "kind": kind})
                x0, y0, x1, y1 = (float(v) for v in obs["one_shot_box"])
                annotations.append({"id": len(annotations) + 1, "image_id": k + 2, "category_id": cat_id, "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0), "iscrowd": 0})
            if terminated or truncated:
                break
    env.close()
    coco = {"info": {"description": "odip GOR one-shot labels"}, "images": images, "annotations": annotations, "categories": categories}
    (out / "annotations.json").write_text(json.dumps(coco, indent=1))
    print(f"{len(annotations)} one-shot labels, {len(images)} images in {out}")
    assert annotations, "at least one label should be collected"
    by_id = {im["id"]: im for im in images}
    for a in annotations:
        im = by_id[a["image_id"]]
        x, y, w, h = a["bbox"]
        assert im["kind"] == "moa" and w > 0 and h > 0 and x >= 0 and y >= 0 and x + w <= im["width"] and y + h <= im["height"], a
    return coco


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/coco_gor"))
