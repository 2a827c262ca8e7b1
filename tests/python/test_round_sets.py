"""scripts/round_sets.py on a crafted run database: each folder gets the labels its
row of the table promises, the robot's supports are written by category, and a round
with no pseudo-labels is refused by name."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "round_sets.py"
SCHEMA = """
CREATE TABLE gor (id INTEGER PRIMARY KEY, stage INTEGER NOT NULL, category TEXT NOT NULL, idx INTEGER NOT NULL,
    seed INTEGER NOT NULL, attempts INTEGER NOT NULL, resets INTEGER NOT NULL, udo_png BLOB NOT NULL, moa_png BLOB NOT NULL,
    box_x0 REAL NOT NULL, box_y0 REAL NOT NULL, box_x1 REAL NOT NULL, box_y1 REAL NOT NULL);
CREATE TABLE support (gor_id INTEGER NOT NULL, view INTEGER NOT NULL, png BLOB NOT NULL, PRIMARY KEY (gor_id, view));
CREATE TABLE truth (gor_id INTEGER PRIMARY KEY, udo_json TEXT NOT NULL, one_shot_iou REAL);
CREATE TABLE pseudo (name TEXT NOT NULL, gor_id INTEGER NOT NULL, json TEXT NOT NULL, PRIMARY KEY (name, gor_id));
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE model (name TEXT PRIMARY KEY, weights BLOB NOT NULL);
"""
DETECTOR = {"query_size": 64, "support_size": 32, "widths": [8, 16, 32]}


def inst(cat: str, box: tuple[float, float, float, float], occluded: bool = False) -> dict:
    x0, y0, x1, y1 = box
    return {"category": cat, "tight_box": {"x0": x0, "y0": y0, "x1": x1, "y1": y1}, "heavily_occluded": occluded}


def make_run(tmp_path: Path) -> Path:
    run = tmp_path / "run"
    (run / "data" / "test-ycb2d").mkdir(parents=True)
    cats = [{"id": 1, "name": "cube"}, {"id": 2, "name": "can"}, {"id": 5, "name": "sphere"}]
    (run / "data" / "test-ycb2d" / "annotations.json").write_text(json.dumps({"images": [], "annotations": [], "categories": cats}))
    con = sqlite3.connect(run / "odip.db")
    con.executescript(SCHEMA)
    for gid, cat in ((1, "cube"), (2, "can")):
        con.execute("INSERT INTO gor VALUES (?, 1, ?, 0, 0, 1, 0, ?, ?, 10, 10, 30, 30)", (gid, cat, b"udo%d" % gid, b"moa%d" % gid))
        for v in range(5):
            con.execute("INSERT INTO support VALUES (?, ?, ?)", (gid, v, b"close-up %d %d" % (gid, v)))
        truth = [inst(cat, (0, 0, 20, 20)), inst(cat, (100, 100, 140, 140)), inst(cat, (200, 0, 220, 30), occluded=True),
                 {"category": cat, "tight_box": None, "heavily_occluded": True}]
        con.execute("INSERT INTO truth VALUES (?, ?, 1.0)", (gid, json.dumps(truth)))
        # one label on the first object (IoU 0.81), one on nothing
        con.execute("INSERT INTO pseudo VALUES ('odip/2', ?, ?)", (gid, json.dumps([[1, 1, 20, 20, 0.9], [60, 60, 80, 80, 0.5]])))
    con.execute("INSERT INTO meta VALUES ('preset', ?)", (json.dumps({"name": "smoke", "detector": DETECTOR}),))
    con.execute("INSERT INTO model VALUES ('odip/2', ?)", (b"weights of round 2",))
    con.commit()
    con.close()
    return run


def annotations(out: Path, folder: str) -> dict:
    return json.loads((out / folder / "annotations.json").read_text())


def test_folders_hold_the_labels_they_promise(tmp_path: Path) -> None:
    run, out = make_run(tmp_path), tmp_path / "sets"
    r = subprocess.run([sys.executable, str(SCRIPT), str(run), "odip/2", str(out)], capture_output=True, text=True, check=True)
    assert "2 GORs of round odip/2" in r.stdout
    assert (out / "images" / "000002.png").read_bytes() == b"udo1" and (out / "images" / "000003.png").read_bytes() == b"moa1"
    boxes = lambda f: sorted((a["image_id"], a["category_id"], a["bbox"], a["ignore"]) for a in annotations(out, f)["annotations"])
    assert boxes("moa") == [(3, 1, [10, 10, 20, 20], 0), (5, 2, [10, 10, 20, 20], 0)]
    assert boxes("pseudo_udo") == sorted([(2, 1, [1, 1, 19, 19], 0), (2, 1, [60, 60, 20, 20], 0), (4, 2, [1, 1, 19, 19], 0), (4, 2, [60, 60, 20, 20], 0)])
    assert boxes("pseudo") == sorted(boxes("pseudo_udo") + boxes("moa"))
    assert boxes("pseudo_true") == [(2, 1, [1, 1, 19, 19], 0), (4, 2, [1, 1, 19, 19], 0)]
    assert boxes("pseudo_exact") == [(2, 1, [0, 0, 20, 20], 0), (4, 2, [0, 0, 20, 20], 0)]
    truth = boxes("truth")
    assert [t[3] for t in truth if t[0] == 2] == [0, 0, 1] and len(truth) == 6  # occluded: ignored; no box: left out
    assert len(boxes("truth_jitter")) == 6 and boxes("truth_jitter") != truth
    assert all(b in truth for b in boxes("truth_half"))
    meta = annotations(out, "pseudo")
    assert [c["name"] for c in meta["categories"]] == ["cube", "can"] and len(meta["images"]) == 4
    assert {i["id"] for i in annotations(out, "moa")["images"]} == {3, 5}
    for draw in range(3):
        for d in ("1_cube", "2_can"):
            files = sorted((out / "supports" / f"draw{draw}" / d).iterdir())
            assert len(files) == 3 and all(f.read_bytes().startswith(b"close-up") for f in files)
    assert (out / "truth" / "images" / "000002.png").read_bytes() == b"udo1"  # the folders share OUT/images
    assert (out / "model.safetensors").read_bytes() == b"weights of round 2"
    assert json.loads((out / "model.json").read_text()) == {"kind": "fsod", "config": DETECTOR, "category_ids": []}


def test_unknown_round_is_refused_by_name(tmp_path: Path) -> None:
    run = make_run(tmp_path)
    r = subprocess.run([sys.executable, str(SCRIPT), str(run), "odip/7", str(tmp_path / "x")], capture_output=True, text=True)
    assert r.returncode != 0 and "odip/7" in r.stderr and "odip/2" in r.stderr and not (tmp_path / "x").exists()
