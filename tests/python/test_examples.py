"""The examples in ``examples/`` run and pass their own assertions."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("name", ["random_policy.py", "scripted_top_down.py", "collect_coco.py", "python_policy_run.py"])
def test_example_runs(name: str, tmp_path: Path) -> None:
    if name == "collect_coco.py":
        pytest.importorskip("PIL")
    extra = {"collect_coco.py": [str(tmp_path / "coco")], "python_policy_run.py": ["--out", str(tmp_path / "run")]}
    args = [sys.executable, str(EXAMPLES / name)] + extra.get(name, [])
    r = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
