"""``odip.detect``: checkpoints load, predict and evaluate from Python exactly as in Rust.

The checkpoints are tiny: one written untrained by the ``save_checkpoint`` example, one
trained for 30 steps by ``odip train-detector --tiny`` (under a second). The dataset is
six 64² images of coloured squares written here with Pillow. Parity is exact: Python's
detections equal the ``odip eval --detections`` file of the same model and data.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import odip
import odip.detect

ROOT = Path(__file__).resolve().parents[2]
COLOURS = {1: (220, 40, 40), 2: (40, 200, 60), 3: (40, 80, 220)}


def _exe(args: list[str], name: str, sub: str = "") -> Path:
    env = dict(os.environ)
    env.setdefault("CARGO_TARGET_DIR", str(ROOT / "target"))
    subprocess.run(["cargo", "build", "--release", "-q", *args], cwd=ROOT, env=env, check=True)
    return Path(env["CARGO_TARGET_DIR"]) / "release" / sub / name


@pytest.fixture(scope="module")
def odip_bin() -> Path:
    return _exe(["--bin", "odip"], "odip")


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six 64² images, 1-3 squares each (10-20 px), categories 1-3, seeded."""
    image_mod = pytest.importorskip("PIL.Image")
    d = tmp_path_factory.mktemp("squares")
    (d / "images").mkdir()
    rng = np.random.default_rng(0)
    images, anns = [], []
    for i in range(6):
        px = np.full((64, 64, 3), 200, np.uint8)
        for j in range(1 + i % 3):
            c = 1 + (i + j) % 3
            s = int(rng.integers(10, 21))
            x, y = (int(v) for v in rng.integers(0, 64 - s, size=2))
            px[y:y + s, x:x + s] = COLOURS[c]
            anns.append(dict(id=len(anns) + 1, image_id=i, category_id=c, bbox=[x, y, s, s], iscrowd=0))
        name = f"images/{i:06d}.png"
        image_mod.fromarray(px).save(d / name)
        images.append(dict(id=i, file_name=name, width=64, height=64))
    cats = [dict(id=c, name=n, supercategory="") for c, n in [(1, "red"), (2, "green"), (3, "blue")]]
    (d / "annotations.json").write_text(json.dumps(dict(images=images, annotations=anns, categories=cats)))
    return d


@pytest.fixture(scope="module")
def untrained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    exe = _exe(["-p", "odip-agent", "--example", "save_checkpoint"], "save_checkpoint", "examples")
    d = tmp_path_factory.mktemp("ckpt")
    for kind in ["fsod", "conventional"]:
        subprocess.run([str(exe), kind, str(d / kind), "3"], capture_output=True, check=True)
    return {k: d / k for k in ["fsod", "conventional"]}


@pytest.fixture(scope="module")
def trained(odip_bin: Path, data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("trained") / "conv"
    subprocess.run([str(odip_bin), "train-detector", "conventional", "--data", str(data), "--out", str(out),
                    "--steps", "30", "--size", "64", "--tiny"], capture_output=True, check=True)
    return out


def _image(data: Path, i: int) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(data / f"images/{i:06d}.png").convert("RGB"))


def test_load_reports_kind_and_config(untrained: dict[str, Path]) -> None:
    for kind, path in untrained.items():
        m = odip.detect.load(path)
        assert m.kind == kind
        assert m.config["query_size"] == 64 and m.config["widths"] == [8, 16, 32]


def test_predict_returns_coco_boxes_deterministically(untrained: dict[str, Path], data: Path) -> None:
    img = _image(data, 0)
    m = odip.detect.load(untrained["fsod"])
    crops = [img[10:40, 10:40].copy(), img[20:50, 5:35].copy()]
    a = m.predict(img, supports=crops, category=7)
    assert a == m.predict(img, supports=crops, category=7)
    assert 0 < len(a) <= m.config["max_detections"]
    for d in a:
        assert set(d) == {"bbox", "score", "category_id"} and d["category_id"] == 7
        x, y, w, h = d["bbox"]
        assert 0 <= x <= 64 and 0 <= y <= 64 and w >= 0 and h >= 0 and 0 < d["score"] <= 1
    assert all(p["score"] >= q["score"] for p, q in zip(a, a[1:]))
    # Non-contiguous input (a strided view) gives the same boxes as its copy.
    big = np.repeat(np.repeat(img, 2, axis=0), 2, axis=1)[::2, ::2]
    assert not big.flags["C_CONTIGUOUS"] and m.predict(big, crops, 7) == a


def test_conventional_predict_filters_category(untrained: dict[str, Path], data: Path) -> None:
    m = odip.detect.load(untrained["conventional"])
    img = _image(data, 1)
    every = m.predict(img)
    assert {d["category_id"] for d in every} <= {1, 2, 3, 4}
    only = m.predict(img, category=2)
    assert only == [d for d in every if d["category_id"] == 2]


def test_predict_equals_cli_eval_detections(trained: Path, data: Path, odip_bin: Path, tmp_path: Path) -> None:
    dets = tmp_path / "dets.json"
    subprocess.run([str(odip_bin), "eval", "--model", str(trained), "--data", str(data), "--detections", str(dets),
                    "--json", str(tmp_path / "eval.json")], capture_output=True, check=True)
    rust = json.loads(dets.read_text())
    m = odip.detect.load(trained)
    py = [dict(image_id=i, **d) for i in range(6) for d in m.predict(_image(data, i))]
    assert py == rust  # f32 boxes widened to f64 on both sides: bit-identical
    summary = odip.detect.evaluate(trained, data, detections=True)
    assert summary["detections"] == rust and summary["num_detections"] == len(rust)
    cli = json.loads((tmp_path / "eval.json").read_text())
    assert summary["stats"] == cli["stats"] and summary["ap"] == cli["summary"]["ap"]
    assert summary["kind"] == "conventional" and len(summary["stats"]) == 12
    assert [c["category_id"] for c in summary["per_category"]] == [1, 2, 3]


def test_fsod_evaluate_takes_k_or_folder(untrained: dict[str, Path], data: Path, tmp_path: Path) -> None:
    from PIL import Image

    a = odip.detect.evaluate(untrained["fsod"], data, supports=2, seed=1)
    assert a == odip.detect.evaluate(untrained["fsod"], data, supports=2, seed=1) | {"images_per_second": a["images_per_second"]}
    assert -1 <= a["ap"] <= 1 and a["num_detections"] > 0
    for c in (1, 3):
        (tmp_path / f"{c}_crops").mkdir()
        Image.fromarray(np.full((20, 20, 3), COLOURS[c], np.uint8)).save(tmp_path / f"{c}_crops" / "a.png")
    b = odip.detect.evaluate(untrained["fsod"], data, supports=tmp_path, detections=True)
    assert {d["category_id"] for d in b["detections"]} == {1, 3}


def test_errors_are_detector_errors(untrained: dict[str, Path], data: Path, tmp_path: Path) -> None:
    fsod = odip.detect.load(untrained["fsod"])
    img = _image(data, 0)
    cases = [
        (lambda: odip.detect.load(tmp_path / "missing"), "model"),
        (lambda: fsod.predict(img), "supports"),
        (lambda: fsod.predict(img, supports=[]), "supports"),
        (lambda: fsod.predict(img.astype(np.float32), supports=[img]), "image"),
        (lambda: fsod.predict(img[:, :, :2].copy(), supports=[img]), "image"),
        (lambda: fsod.predict(img, supports=[img[:, :, 0]]), "supports"),
        (lambda: odip.detect.load(untrained["conventional"]).predict(img, category=9), "category"),
        (lambda: fsod.evaluate(tmp_path / "nowhere"), "data_dir"),
        (lambda: fsod.evaluate(data, supports=0), "supports"),
        (lambda: fsod.evaluate(data, supports=tmp_path), "supports"),  # no category sub-folders
    ]
    for f, field in cases:
        with pytest.raises(odip.DetectorError) as e:
            f()
        assert isinstance(e.value, odip.OdipError) and isinstance(e.value, ValueError)
        assert e.value.field == field, (field, str(e.value))
    (tmp_path / "bad.json").write_text('{"kind": "fsod"}')
    with pytest.raises(odip.DetectorError, match="bad.json"):
        odip.detect.load(tmp_path / "bad")


def test_conventional_init_copies_the_few_shot_trunk(untrained: dict[str, Path], data: Path, odip_bin: Path,
                                                      tmp_path: Path) -> None:
    """``train-detector conventional --init FSOD`` starts from the few-shot model's trunk, as
    ``odip run``'s baselines do: after 0 steps every ``trunk.*`` tensor is the few-shot one."""
    load_file = pytest.importorskip("safetensors.numpy").load_file
    out = tmp_path / "conv"
    run = [str(odip_bin), "train-detector", "conventional", "--data", str(data), "--steps", "0", "--size", "64", "--tiny"]
    subprocess.run([*run, "--out", str(out), "--init", str(untrained["fsod"])], capture_output=True, check=True)
    subprocess.run([*run, "--out", str(tmp_path / "fresh")], capture_output=True, check=True)
    fsod = load_file(f"{untrained['fsod']}.safetensors")
    conv, fresh = load_file(f"{out}.safetensors"), load_file(f"{tmp_path / 'fresh'}.safetensors")
    trunk = [k for k in conv if k.startswith("trunk.")]
    assert trunk and set(trunk) <= set(fsod) and set(conv) == set(fresh)
    assert all(np.array_equal(conv[k], fsod[k]) for k in trunk)
    assert not all(np.array_equal(fresh[k], fsod[k]) for k in trunk)
    assert json.loads(out.with_suffix(".train.json").read_text())["init"] == str(untrained["fsod"])
    # A conventional checkpoint has no few-shot trunk to give: the error names the file.
    r = subprocess.run([*run, "--out", str(tmp_path / "bad"), "--init", str(out)], capture_output=True, text=True)
    assert r.returncode != 0 and str(out) in r.stderr and not (tmp_path / "bad.safetensors").exists()
