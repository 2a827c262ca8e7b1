"""``odip.run``: the main job from Python, with a Python grasp policy plugged in.

Each run uses the ``smoke`` preset (seconds). The malformed-policy runs share one folder
(they fail at their first grasp, so only f_0 and the test sets are ever stored there).
"""

from __future__ import annotations

import _thread
import fcntl
import signal
import sqlite3
import threading
import time
from contextlib import closing
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import odip

ROUNDS = ["1.1", "1.2", "2"]
REPORT = ["results.md", "results.json", "plot.png", "log.jsonl", "odip.db"]


def highest_points(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Top-down grasps at the 5 highest cloud points 2 cm apart (yaw 0, 8 cm), best first."""
    cloud = obs["cloud"]
    inner = np.all(np.abs(cloud[:, :2]) < 0.145, axis=1) & (cloud[:, 2] > 0.006)
    pts = cloud[inner][np.argsort(-cloud[inner][:, 2])]
    picked: list[np.ndarray] = []
    for p in pts:
        if all(np.hypot(*(p[:2] - q)) >= 0.02 for q in picked):
            picked.append(p[:2])
            if len(picked) == 5:
                break
    return np.array([[x, y, 0.0, 0.08] for x, y in picked]).reshape(-1, 4)


def gor_rows(out: Path) -> int:
    with closing(sqlite3.connect(out / "odip.db")) as db:
        return db.execute("SELECT count(*) FROM gor").fetchone()[0]


@pytest.fixture(scope="module")
def failing_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One folder for the runs that fail at their first grasp: f_0 and the test sets are made once."""
    return tmp_path_factory.mktemp("failing")


@pytest.fixture(scope="module")
def python_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], list[dict[str, np.ndarray]]]:
    """The smoke preset with a counting Python policy: (folder, results, observations seen)."""
    out = tmp_path_factory.mktemp("python_run")
    seen: list[dict[str, np.ndarray]] = []

    def counting_policy(obs: dict[str, np.ndarray]) -> np.ndarray:
        seen.append(obs)
        return highest_points(obs)

    results = odip.run("smoke", out, counting_policy, progress=False)
    return out, results, seen


def test_python_policy_run(python_run: tuple[Path, dict[str, Any], list[dict[str, np.ndarray]]]) -> None:
    out, results, seen = python_run
    assert [r["label"] for r in results["odip"]] == ROUNDS
    assert results["grasp_policy"] == "counting_policy"
    assert results["gors"] == 4  # 2 stages x 2 categories x 1 GOR
    for name in REPORT:
        assert (out / name).is_file(), name
    assert any((out / "sheets").iterdir())
    assert len(seen) >= 4
    obs = seen[0]
    assert {"udo_rgb", "udo_depth", "cloud", "moa_rgb"} <= obs.keys()
    assert obs["udo_rgb"].dtype == np.uint8 and obs["udo_rgb"].ndim == 3
    assert obs["cloud"].ndim == 2 and obs["cloud"].shape[1] == 3
    for r in results["odip"]:
        assert 0.0 <= r["ycb2d"]["summary"]["ap"] <= 1.0
        # scored with the smoke preset's two support draws: the AP is their mean
        for test in ("ycb2d", "dense"):
            draws = r[test]["draw_ap"]
            assert len(draws) == results["preset"]["eval_draws"] == 2
            assert r[test]["summary"]["ap"] == pytest.approx(sum(draws) / 2, abs=1e-12)
    fsod = [b for b in results["baselines"] if b["kind"] == "fsod"]
    assert fsod and all(len(b["dense"]["draw_ap"]) == 2 for b in fsod)
    assert all(b["dense"]["draw_ap"] == [] for b in results["baselines"] if b["kind"] == "conventional")


def test_resume_does_not_call_the_policy(python_run: tuple[Path, dict[str, Any], list[dict[str, np.ndarray]]]) -> None:
    out, first, _ = python_run
    calls = 0

    def never_called(obs: dict[str, np.ndarray]) -> np.ndarray:
        nonlocal calls
        calls += 1
        return highest_points(obs)

    never_called.__name__ = "counting_policy"  # a run is pinned to its policy's name
    again = odip.run("smoke", out, never_called, progress=False)
    assert calls == 0
    for key in ["odip", "udo_only", "moa_only", "baselines", "gors", "claims"]:
        assert again[key] == first[key], key


def test_policy_exception_surfaces_and_keeps_committed_gors(tmp_path: Path) -> None:
    calls = 0

    def flaky(obs: dict[str, np.ndarray]) -> np.ndarray:
        nonlocal calls
        calls += 1
        if calls > 1 and gor_rows(tmp_path) >= 1:
            raise RuntimeError("boom")
        return highest_points(obs)

    with pytest.raises(odip.OdipError, match="boom") as info:
        odip.run("smoke", tmp_path, flaky, progress=False)
    assert "flaky" in str(info.value) and "RuntimeError" in str(info.value)
    assert isinstance(info.value.__cause__, RuntimeError)
    assert str(info.value.__cause__) == "boom"
    assert gor_rows(tmp_path) == 1


def test_ctrl_c_stops_the_run_and_the_same_call_resumes(tmp_path: Path) -> None:
    timers: list[threading.Timer] = []

    def interrupting(obs: dict[str, np.ndarray]) -> np.ndarray:
        if not timers:  # a Ctrl-C 50 ms later, while Rust works with the GIL released
            timers.append(threading.Timer(0.05, _thread.interrupt_main))
            timers[0].start()
        return highest_points(obs)

    # A shell that starts a command in the background (`cmd &`, no job control) makes it
    # ignore SIGINT, and then Python leaves it ignored and `interrupt_main` does nothing:
    # install Python's own handler for this test.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        t0 = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            odip.run("smoke", tmp_path, interrupting, progress=False)
        assert time.monotonic() - t0 < 30
    finally:
        signal.signal(signal.SIGINT, previous)
    timers[0].join()
    assert 1 <= gor_rows(tmp_path) < 4
    # the run is pinned to its grasp policy: another one is refused, the same one resumes
    with pytest.raises(odip.OdipError, match="grasp_policy"):
        odip.run("smoke", tmp_path, highest_points, progress=False)
    results = odip.run("smoke", tmp_path, interrupting, progress=False)
    assert [r["label"] for r in results["odip"]] == ROUNDS and results["gors"] == 4


@pytest.mark.parametrize(
    ("answer", "match"),
    [
        ([0.0, 0.0, 0.08], "3 values"),
        ([[float("nan"), 0.0, 0.0, 0.08]], "action.x"),
        (np.zeros((2, 2, 4)), "dimensions"),
        ([0.0, 0.0, 0.0, 0.5], "action.width"),
        ("grasp", "policy must return"),
    ],
)
def test_malformed_action_is_a_clear_error(failing_dir: Path, answer: Any, match: str) -> None:
    def bad(obs: dict[str, np.ndarray]) -> Any:
        return answer

    with pytest.raises(odip.InvalidActionError, match=match) as info:
        odip.run("smoke", failing_dir, bad, progress=False)
    assert "bad" in str(info.value)
    assert info.value.field is not None and info.value.field.startswith("action")
    assert gor_rows(failing_dir) == 0


def test_unknown_policy_name(tmp_path: Path) -> None:
    with pytest.raises(odip.InvalidConfigError, match="no-such-policy") as info:
        odip.run("smoke", tmp_path, "no-such-policy", progress=False)
    assert "top-down" in str(info.value) and info.value.field == "grasp_policy"
    with pytest.raises(odip.InvalidConfigError, match="grasp_policy must be"):
        odip.run("smoke", tmp_path, 42, progress=False)  # type: ignore[arg-type]
    with pytest.raises(odip.InvalidConfigError, match='"tiny"') as info:
        odip.run("tiny", tmp_path, progress=False)
    assert info.value.field == "preset"
    assert not (tmp_path / "odip.db").exists()


def test_a_folder_in_use_is_refused_untouched(tmp_path: Path) -> None:
    # another process holding the run's lock (its pid in the file, as odip writes it)
    with open(tmp_path / "odip.db.lock", "w") as held:
        held.write("4242\n")
        held.flush()
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(odip.OdipError, match="in use by process 4242"):
            odip.run("smoke", tmp_path, progress=False)
        assert not (tmp_path / "odip.db").exists()
    # (a lock left by a killed run does not block: tests/selftrain.rs resumes after a kill)


def test_builtin_top_down_by_name(tmp_path: Path) -> None:
    results = odip.run("smoke", tmp_path, "top-down", progress=True)
    assert [r["label"] for r in results["odip"]] == ROUNDS
    assert results["grasp_policy"] == "top-down"
    assert (tmp_path / "results.md").is_file()


def test_builtin_learned_needs_no_checkout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # no models/ folder in the working directory: the shipped C2F checkpoint is compiled in
    monkeypatch.chdir(tmp_path)
    results = odip.run("smoke", tmp_path / "run", "learned", progress=False)
    assert results["grasp_policy"] == "learned" and results["gors"] == 4
    with pytest.raises(odip.InvalidConfigError, match="no-such-checkpoint") as info:
        odip.run("smoke", tmp_path / "other", "learned", grasp_model=tmp_path / "no-such-checkpoint", progress=False)
    assert info.value.field == "grasp_model"


def test_pretrained_and_mix_halves_as_the_command_line_takes_them(tmp_path: Path) -> None:
    """``odip.run(pretrained=, mix_halves=, eval_draws=, pick_boxes=, train_boxes=, steps_per_image=, max_steps=)`` is
    ``odip run --pretrained --mix-halves --eval-draws --pick-boxes --train-boxes --steps-per-image --max-steps``:
    the same results (timings aside); bad values are refused by name before anything runs."""
    import json
    import subprocess

    from test_rust_parity import odip_binary

    binary = odip_binary()
    if binary is None:
        pytest.skip("the odip binary is not built: run `cargo build --release` or set ODIP_BIN")
    run = lambda *a: subprocess.run([str(binary), *map(str, a)], check=True, capture_output=True, timeout=600)  # noqa: E731
    run("dataset", "base", "--n", "4", "--seed", "1", "--out", tmp_path / "base")
    run("train-detector", "fsod", "--tiny", "--size", "128", "--steps", "2", "--data", tmp_path / "base", "--out", tmp_path / "f0")
    budget = {"steps_per_image": 1.5, "max_steps": 7, "early_stop": False}
    ours = odip.run("smoke", tmp_path / "py", pretrained=tmp_path / "f0", mix_halves=0.5, eval_draws=3, pick_boxes="add", train_boxes=False, progress=False, **budget)
    run("run", "--preset", "smoke", "--pretrained", tmp_path / "f0", "--mix-halves", "0.5", "--eval-draws", "3", "--pick-boxes", "add", "--train-boxes", "false",
        "--steps-per-image", "1.5", "--max-steps", "7", "--early-stop", "false", "--quiet", "--out", tmp_path / "cli")
    theirs = json.loads((tmp_path / "cli" / "results.json").read_text())

    def strip(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in {"seconds", "run_seconds", "images_per_second", "meta"}}
        return [strip(v) for v in x] if isinstance(x, list) else x

    assert strip(ours) == strip(theirs) and ours["preset"]["mix_halves"] == 0.5
    assert ours["preset"]["eval_draws"] == 3 and all(len(r["dense"]["draw_ap"]) == 3 for r in ours["odip"])
    assert ours["preset"]["pseudo"]["pick_boxes"] == "add" and ours["preset"]["pseudo"]["train_boxes"] is False
    # the step budget grows with a round's images, each trained whole: 1.1 and 1.2 train
    # 2 and 4 images (3 steps, raised to the smoke preset's 4, and 6), stage 2 trains 8
    # (12, capped at 7)
    assert ours["preset"]["convergence"]["steps_per_image"] == 1.5 and ours["preset"]["convergence"]["max_steps"] == 7
    assert [r["train"]["steps"] for r in ours["odip"]] == [4, 6, 7]
    # the report alone, from the database: the same results, nothing collected or trained
    (tmp_path / "py" / "results.json").unlink()
    again = odip.run("smoke", tmp_path / "py", pretrained=tmp_path / "f0", mix_halves=0.5, eval_draws=3, pick_boxes="add", train_boxes=False, report_only=True, progress=False, **budget)
    assert strip(again) == strip(ours) and (tmp_path / "py" / "results.json").is_file()
    with pytest.raises(odip.InvalidConfigError, match="no run database") as info:
        odip.run("smoke", tmp_path / "empty", report_only=True, progress=False)
    assert info.value.field == "report_only" and not (tmp_path / "empty").exists()
    with pytest.raises(odip.InvalidConfigError, match='"all"') as info:
        odip.run("smoke", tmp_path / "bad", pick_boxes="all", progress=False)
    assert info.value.field == "pick_boxes"
    assert "f0" in json.dumps(ours["preset"]["pretrained"])
    with pytest.raises(odip.InvalidConfigError, match="mix_halves = 1.5") as info:
        odip.run("smoke", tmp_path / "bad", mix_halves=1.5, progress=False)
    assert info.value.field == "mix_halves"
    with pytest.raises(odip.InvalidConfigError, match="eval_draws = 0") as info:
        odip.run("smoke", tmp_path / "bad", eval_draws=0, progress=False)
    assert info.value.field == "eval_draws"
    with pytest.raises(odip.InvalidConfigError, match="steps_per_image = -1") as info:
        odip.run("smoke", tmp_path / "bad", steps_per_image=-1.0, progress=False)
    assert info.value.field == "steps_per_image"
    with pytest.raises(odip.InvalidConfigError, match="max_steps = 2") as info:
        odip.run("smoke", tmp_path / "bad", max_steps=2, progress=False)
    assert info.value.field == "max_steps"
    with pytest.raises(odip.InvalidConfigError, match="no_such_f0") as info:
        odip.run("smoke", tmp_path / "bad", pretrained=tmp_path / "no_such_f0", progress=False)
    assert info.value.field == "pretrained" and not (tmp_path / "bad" / "odip.db").exists()
