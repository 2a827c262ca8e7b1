"""`odip grasp-eval` writes one `attempts.jsonl` line an attempt, and its lines add up
to the figures of `results.json`; `scripts/attempts.py` reads them; two policies get a
paired comparison whose difference is that of their rows. Needs the binary: `cargo
build --release` (or set ODIP_BIN); skipped without it (a failure under scripts/test.sh)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from test_rust_parity import ROOT, odip_binary


def test_attempt_log_adds_up_to_the_results(tmp_path: Path) -> None:
    binary = odip_binary()
    if binary is None:
        pytest.skip("the odip binary is not built: run `cargo build --release` or set ODIP_BIN")
    # one pile a category, at most a quarter of its size in attempts: seconds
    subprocess.run(
        [str(binary), "grasp-eval", "--policy", "top-down,random", "--piles", "2", "--seed", "3", "--attempt-cap", "0.25", "--out", str(tmp_path)],
        check=True, capture_output=True, timeout=600,
    )
    rows = [json.loads(line) for line in (tmp_path / "attempts.jsonl").read_text().splitlines()]
    everything = json.loads((tmp_path / "results.json").read_text())
    results = {r["category"]: r for r in everything if r["policy"] == "top-down"}
    assert rows and {r["policy"] for r in rows} == {"top-down", "random"}
    means = {r["policy"]: r["mean_of_categories"] for r in everything if r["category"] == "all"}
    (cmp,) = json.loads((tmp_path / "comparisons.json").read_text())
    assert (cmp["policy"], cmp["against"]) == ("top-down", "random")
    assert cmp["difference"] == pytest.approx(means["top-down"] - means["random"])
    assert cmp["ci95"][0] <= cmp["ci95"][1]
    picked = {r["policy"]: r["picked_first_mean_of_categories"] for r in everything if r["category"] == "all"}
    assert cmp["per_object_difference"] == pytest.approx(picked["top-down"] - picked["random"])
    assert cmp["per_object_ci95"][0] <= cmp["per_object_ci95"][1]
    for r in everything:
        lo, hi = r["mean_of_categories_ci95"] if r["category"] == "all" else r["first_attempt_ci95"]
        assert 0.0 <= lo <= hi <= 1.0
    rows = [r for r in rows if r["policy"] == "top-down"]
    for cat in ("cube", "can", "box", "bottle"):
        mine = [r for r in rows if r["category"] == cat]
        first = [r for r in mine if r["first"]]
        res = results[cat]
        assert len(mine) * res["success_per_attempt"] == pytest.approx(res["objects_removed"])
        assert sum(r["success"] for r in mine) == res["objects_removed"]
        assert sum(r["success"] for r in first) / len(first) == pytest.approx(res["first_attempt_success"])
        # every object of the piles counts, tried or not (at most a quarter were tried here)
        assert sum(r["success"] for r in first) / res["objects"] == pytest.approx(res["picked_first_per_object"])
        assert res["picked_first_per_object"] <= res["first_attempt_success"] + 1e-12
        lo, hi = res["picked_first_per_object_ci95"]
        assert 0.0 <= lo <= hi <= 1.0
        for seed in {r["seed"] for r in mine}:
            assert [r["attempt"] for r in mine if r["seed"] == seed] == list(range(sum(r["seed"] == seed for r in mine)))
        for r in mine:
            assert r["nearest"]["category"] == cat  # a pile of one category
            assert r["nearest"]["distance"] < 0.2
            assert r["at_max_opening"] == (r["width"] >= 0.085 - 1e-4)
            assert 0.0 <= r["tilt_deg"] <= 90.0
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "attempts.py"), str(tmp_path)], check=True, capture_output=True, text=True).stdout
    assert out.startswith("top-down: first attempts")
    for cat in ("cube", "can", "box", "bottle"):
        n = sum(r["first"] for r in rows if r["category"] == cat)
        assert any(line.split()[:3] == ["category", cat, str(n)] for line in out.splitlines()), out
    # pooled over one folder, the script's difference is the run's own
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "attempts.py"), str(tmp_path), "--compare", "top-down", "random"], check=True, capture_output=True, text=True).stdout
    assert f"top-down - random: {100 * cmp['difference']:+.1f} points" in out, out
    assert out.count("top-down - random:") == 2 and "picked first per object" in out, out
    first, per_object = [line for line in out.splitlines() if line.startswith("  top-down - random:")]
    assert first.startswith(f"  top-down - random: {100 * cmp['difference']:+.1f} points"), out
    assert per_object.startswith(f"  top-down - random: {100 * cmp['per_object_difference']:+.1f} points"), out
    # the same folder twice: twice the piles (a pile is its folder and seed), the same rates
    twice = subprocess.run([sys.executable, str(ROOT / "scripts" / "attempts.py"), str(tmp_path), str(tmp_path), "--compare", "top-down", "random"], check=True, capture_output=True, text=True).stdout
    assert [line.split(" over ")[0] for line in twice.splitlines() if " over " in line] == [line.split(" over ")[0] for line in out.splitlines() if " over " in line], twice
    assert "over 16 piles" in twice and "over 8 piles" in out, (out, twice)
    # without a results.json the per-object comparison says why it is missing
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "attempts.jsonl").write_text((tmp_path / "attempts.jsonl").read_text())
    alone = subprocess.run([sys.executable, str(ROOT / "scripts" / "attempts.py"), str(bare), "--compare", "top-down", "random"], check=True, capture_output=True, text=True).stdout
    assert "not computed, a folder has no results.json" in alone, alone


def test_grasp_eval_from_python_writes_what_the_cli_writes(tmp_path: Path) -> None:
    """``odip.grasp_eval`` is the CLI's protocol: the same rows (timings aside), the same
    attempts, byte for byte, for the same piles."""
    import odip

    binary = odip_binary()
    if binary is None:
        pytest.skip("the odip binary is not built: run `cargo build --release` or set ODIP_BIN")
    r = odip.grasp_eval(["top-down", "antipodal"], piles=1, seed=3, attempt_cap=0.25, out=tmp_path / "py")
    cli_args = ["grasp-eval", "--policy", "top-down,antipodal", "--piles", "1", "--seed", "3", "--attempt-cap", "0.25", "--out", str(tmp_path / "cli")]
    subprocess.run([str(binary), *cli_args], check=True, capture_output=True, timeout=600)
    strip = lambda rows: [{k: v for k, v in row.items() if k != "ms_per_proposal"} for row in rows]  # noqa: E731
    cli = json.loads((tmp_path / "cli" / "results.json").read_text())
    assert strip(r["rows"]) == strip(cli) and len(r["rows"]) == 2 * 5
    assert r["comparisons"] == json.loads((tmp_path / "cli" / "comparisons.json").read_text())
    assert (tmp_path / "py" / "attempts.jsonl").read_bytes() == (tmp_path / "cli" / "attempts.jsonl").read_bytes()
    assert r["attempts"] == len((tmp_path / "py" / "attempts.jsonl").read_text().splitlines())
    with pytest.raises(odip.InvalidConfigError, match="psychic"):
        odip.grasp_eval(["psychic"], out=tmp_path / "bad")
    with pytest.raises(odip.InvalidConfigError, match="piles = 0"):
        odip.grasp_eval("top-down", piles=0, out=tmp_path / "bad")
