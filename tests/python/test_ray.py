"""Issue 35, item 4 (part): ``odip.ray.sweep`` runs whole ``odip.run`` calls as Ray
Tune trials, on a local Ray instance and on a two-node ``ray.cluster_utils.Cluster``,
and gives each run the results a local run with the same seed gives (timings aside)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
from ray.cluster_utils import Cluster  # noqa: E402

import odip  # noqa: E402
import odip.ray  # noqa: E402

TIMINGS = {"seconds", "run_seconds", "images_per_second", "date", "command"}


def _without_timings(x):
    if isinstance(x, dict):
        return {k: _without_timings(v) for k, v in x.items() if k not in TIMINGS}
    if isinstance(x, list):
        return [_without_timings(v) for v in x]
    return x


@pytest.fixture(scope="module")
def local_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, dict]:
    root = tmp_path_factory.mktemp("local")
    return {s: odip.run("smoke", root / f"s{s}", "top-down", seed=s, threads=1, progress=False) for s in (0, 1)}


def _check_sweep(res: odip.ray.SweepResult, out: Path, local_runs: dict[int, dict]) -> None:
    assert [(t.preset, t.seed, t.grasp_policy) for t in res.trials] == [("smoke", 0, "top-down"), ("smoke", 1, "top-down")]
    for t in res.trials:
        assert Path(t.folder) == out / odip.ray.trial_name("smoke", t.seed, "top-down")
        remote = json.loads((Path(t.folder) / "results.json").read_text())
        assert _without_timings(remote) == _without_timings(local_runs[t.seed]), f"seed {t.seed}: the trial's run differs from a local one"
        assert len(t.stages_ycb2d) == len(t.stages_dense) == remote["preset"]["stages"] and t.claims == len(remote["claims"])
    lines = res.markdown.read_text().splitlines()
    assert len(lines) == 2 + len(res.trials) and lines[2].startswith("| smoke | 0 | top-down |")
    header = res.csv.read_text().splitlines()[0].split(",")
    assert header[:3] == ["preset", "seed", "grasp_policy"] and "ycb2d_stage1" in header
    assert res.plot is not None and res.plot.stat().st_size > 10_000


def test_a_sweep_on_a_local_instance_matches_local_runs_and_resumes(tmp_path: Path, local_runs: dict[int, dict]) -> None:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        res = odip.ray.sweep("smoke", [0, 1], "top-down", tmp_path, threads_per_trial=1)
        _check_sweep(res, tmp_path, local_runs)
        before = {t.folder: (Path(t.folder) / "odip.db").stat().st_mtime_ns for t in res.trials}
        again = odip.ray.sweep("smoke", [0, 1], "top-down", tmp_path, threads_per_trial=1)
        assert again.trials == res.trials, "a second call resumes the finished runs: same numbers"
        assert before == {t.folder: (Path(t.folder) / "odip.db").stat().st_mtime_ns for t in again.trials}, "and writes nothing to them"
    finally:
        ray.shutdown()


def test_a_sweep_on_a_two_node_cluster_matches_local_runs(tmp_path: Path, local_runs: dict[int, dict]) -> None:
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    try:
        ray.init(address=cluster.address, include_dashboard=False, log_to_driver=False)
        # each node runs its trials on a disk of its own (here both in one machine's temp dir)
        res = odip.ray.sweep("smoke", [0, 1], "top-down", tmp_path / "summary", run_root=tmp_path / "node-local", threads_per_trial=1)
        _check_sweep(res, tmp_path / "summary", local_runs)
        for t in res.trials:
            assert (tmp_path / "node-local" / Path(t.folder).name / "odip.db").is_file()
    finally:
        ray.shutdown()
        cluster.shutdown()


def test_the_core_package_never_imports_ray() -> None:
    import subprocess
    import sys

    code = "import sys, odip, odip.envs, odip.detect; assert 'ray' not in sys.modules, 'odip imported ray'"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(seeds=[]), "seeds is empty"),
        (dict(seeds=[0, 0]), "repeats"),
        (dict(seeds=[-1]), "seed -1"),
        (dict(grasp_policies=["psychic"]), "'psychic'"),
        (dict(threads_per_trial=0), "threads_per_trial = 0"),
        (dict(presets=["huge"]), "preset .huge."),
    ],
)
def test_bad_arguments_are_refused_by_name_before_ray_starts(tmp_path: Path, kwargs: dict, match: str) -> None:
    with pytest.raises(odip.InvalidConfigError, match=match):
        odip.ray.sweep(**{"presets": "smoke", "out": tmp_path, **kwargs})
    assert not ray.is_initialized() and not any(tmp_path.iterdir())
