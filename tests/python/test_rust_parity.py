"""The Python env shows the same images as the Rust binary for the same seed.

`odip demo --seed S` writes the N- and B-table images right after
`reset(S)` with the default config (PNG, lossless); the Python env reset
with the same seed and config must return the same pixels. Needs the
binary: `cargo build --release` (or set ODIP_BIN); skipped without it (a failure under
scripts/test.sh).
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import odip

ROOT = Path(__file__).resolve().parents[2]


def odip_binary() -> Path | None:
    candidates = [os.environ.get("ODIP_BIN")]
    if os.environ.get("CARGO_TARGET_DIR"):
        candidates.append(str(Path(os.environ["CARGO_TARGET_DIR"]) / "release" / "odip"))
    candidates.append(str(ROOT / "target" / "release" / "odip"))
    return next((Path(c) for c in candidates if c and Path(c).is_file()), None)


@pytest.mark.parametrize("seed", [3])
def test_reset_images_equal_the_rust_demo(seed: int, tmp_path: Path) -> None:
    binary = odip_binary()
    if binary is None:
        pytest.skip("the odip binary is not built: run `cargo build --release` or set ODIP_BIN")
    Image = pytest.importorskip("PIL.Image")
    subprocess.run([str(binary), "demo", "--seed", str(seed), "--out", str(tmp_path), "--max-steps", "1"], check=True, capture_output=True, timeout=300)
    env = odip.GorCellEnv()
    obs, _ = env.reset(seed=seed)
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "n_table_start.png").convert("RGB")), obs["udo_rgb"])
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "b_table_start.png").convert("RGB")), obs["moa_rgb"])
