"""Detector checkpoints written by the Rust agent load with Python's `safetensors`.

The `save_checkpoint` example writes a seeded checkpoint and prints every tensor's shape
and sum; the Python reader must see the same names, shapes and values.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _load_file():
    try:
        from safetensors.numpy import load_file
    except ImportError:
        r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "safetensors", "numpy"], capture_output=True)
        if r.returncode != 0:
            pytest.skip("safetensors is not installed and pip could not install it")
        from safetensors.numpy import load_file
    return load_file


@pytest.mark.parametrize("kind", ["fsod", "conventional"])
def test_checkpoint_loads_in_python(tmp_path, kind):
    load_file = _load_file()
    env = dict(os.environ)
    env.setdefault("CARGO_TARGET_DIR", str(ROOT / "target"))
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "odip-agent", "--example", "save_checkpoint"],
                   cwd=ROOT, env=env, check=True)
    exe = Path(env["CARGO_TARGET_DIR"]) / "release" / "examples" / "save_checkpoint"
    out = subprocess.run([str(exe), kind, str(tmp_path / "model"), "7"], capture_output=True, text=True, check=True).stdout
    expected = json.loads(out)
    tensors = load_file(str(tmp_path / "model.safetensors"))
    meta = json.loads((tmp_path / "model.json").read_text())
    assert meta["kind"] == kind and meta["config"]["query_size"] == 64
    assert set(tensors) == set(expected)
    for name, (shape, total) in expected.items():
        assert list(tensors[name].shape) == shape, name
        assert str(tensors[name].dtype) == "float32"
        assert abs(float(tensors[name].astype("float64").sum()) - total) <= 1e-6 * max(1.0, abs(total)), name
    assert "trunk.stem1.conv.weight" in tensors and "head.out.bias" in tensors
    if kind == "fsod":
        assert tensors["cisa.q.weight"].shape == (32, 16)
    else:
        assert tensors["head.out.weight"].shape == (8, 32, 1, 1)  # 4 classes + 4 regression channels
