"""scripts/support_fidelity.py on crafted detections: a detector that follows its
supports scores 1.0, one blind to them scores the blind level 1/K."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "support_fidelity.py"

# One image, two objects: category 1 at (0, 0), category 2 at (50, 50).
TRUTH = {
    "images": [{"id": 0, "file_name": "a.png", "width": 100, "height": 100}],
    "annotations": [
        {"id": 1, "image_id": 0, "category_id": 1, "bbox": [0, 0, 20, 20]},
        {"id": 2, "image_id": 0, "category_id": 2, "bbox": [50, 50, 20, 20]},
    ],
    "categories": [{"id": 1, "name": "one"}, {"id": 2, "name": "two"}],
}


def run(tmp_path: Path, dets: list[dict]) -> str:
    (tmp_path / "gt.json").write_text(json.dumps(TRUTH))
    (tmp_path / "dets.json").write_text(json.dumps(dets))
    out = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / "gt.json"), str(tmp_path / "dets.json")], capture_output=True, text=True, check=True)
    return out.stdout


def det(cat: int, x: float, y: float, score: float = 0.9) -> dict:
    return {"image_id": 0, "category_id": cat, "bbox": [x, y, 20, 20], "score": score}


def test_following_detector_scores_one(tmp_path: Path) -> None:
    out = run(tmp_path, [det(1, 1, 0), det(2, 50, 51)])
    assert "its own category 2, another 0" in out and "fidelity 1.00, blind 0.50" in out, out


def test_blind_detector_scores_the_blind_level(tmp_path: Path) -> None:
    dets = [det(c, x, x) for c in (1, 2) for x in (0, 50)]
    # a low-scoring box and one on no object are left out of the share
    dets += [det(1, 80, 0, score=0.05), det(2, 30, 75)]
    out = run(tmp_path, dets)
    assert "boxes >= 0.1: 5; on an object 4 (its own category 2, another 2)" in out, out
    assert "fidelity 0.50, blind 0.50" in out, out


def test_usage_without_arguments() -> None:
    out = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True)
    assert out.returncode != 0 and "support_fidelity.py" in out.stderr
