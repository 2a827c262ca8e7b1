"""``odip.run(..., executor="ray")``: the GORs on cell actors and every training job as a
Ray task give the local run's results and database, bit for bit, on one node and on a
two-node cluster; a task whose worker is killed is retried and changes nothing."""

from __future__ import annotations

import hashlib
import json
import sqlite3
from contextlib import closing
from pathlib import Path
from typing import Any

import pytest

import odip

ray = pytest.importorskip("ray", reason='the ray extra is not installed: pip install ".[test,ray]"')

TIMINGS = {"seconds", "run_seconds", "images_per_second", "meta"}


def strip(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: strip(v) for k, v in x.items() if k not in TIMINGS}
    return [strip(v) for v in x] if isinstance(x, list) else x


def database_content(out: Path) -> dict[str, str]:
    """sha256 of each table of a run database, rows in key order; results without timings."""
    digests = {}
    with closing(sqlite3.connect(out / "odip.db")) as db:
        for table, order in [("gor", "id"), ("support", "gor_id, view"), ("truth", "gor_id"), ("model", "name"), ("pseudo", "name, gor_id")]:
            h = hashlib.sha256()
            for row in db.execute(f"SELECT * FROM {table} ORDER BY {order}"):
                h.update(repr(row).encode())
            digests[table] = h.hexdigest()
        h = hashlib.sha256()
        for name, text in db.execute("SELECT name, json FROM result WHERE name != 'run/seconds' ORDER BY name"):
            h.update(name.encode() + json.dumps(strip(json.loads(text)), sort_keys=True).encode())
        digests["result"] = h.hexdigest()
    return digests


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], dict[str, str]]:
    out = tmp_path_factory.mktemp("local")
    results = odip.run("smoke", out, progress=False)
    return results, database_content(out)


@pytest.fixture
def one_node():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_the_smoke_run_through_ray_is_the_local_run(tmp_path: Path, local_run, one_node) -> None:
    from odip.ray.jobs import RayJobs

    jobs = RayJobs()
    results = odip.run("smoke", tmp_path / "ray", executor=jobs, progress=False)
    assert strip(results) == strip(local_run[0])
    assert database_content(tmp_path / "ray") == local_run[1]
    # every training job and every GOR went through Ray
    assert jobs.jobs == len(results["odip"]) + len(results["udo_only"]) + len(results["moa_only"]) + len(results["baselines"])
    assert jobs.gors == results["gors"] == 4


def test_a_python_policy_collects_in_the_driver_and_trains_on_ray(tmp_path: Path, one_node) -> None:
    from odip.ray.jobs import RayJobs

    def highest(obs):
        x, y, _ = obs["cloud"][obs["cloud"][:, 2].argmax()]
        return [x, y, 0.0, 0.08]

    local = odip.run("smoke", tmp_path / "local", highest, progress=False)
    jobs = RayJobs()
    results = odip.run("smoke", tmp_path / "ray", highest, executor=jobs, progress=False)
    assert jobs.gors == 0 and jobs.jobs > 0
    assert strip(results) == strip(local)
    assert database_content(tmp_path / "ray") == database_content(tmp_path / "local")


def test_a_task_whose_worker_dies_is_retried_and_the_run_is_unchanged(tmp_path: Path, local_run, one_node) -> None:
    from odip.ray.jobs import RayJobs

    marker = tmp_path / "killed-once"
    jobs = RayJobs(runtime_env={"env_vars": {"ODIP_RAY_FAULT_ONCE": str(marker)}})
    results = odip.run("smoke", tmp_path / "ray", executor=jobs, progress=False)
    assert marker.exists(), "the fault hook never ran"
    assert strip(results) == strip(local_run[0])
    assert database_content(tmp_path / "ray") == local_run[1]


def test_a_cell_actor_that_dies_is_restarted_and_the_run_is_unchanged(tmp_path: Path, local_run, one_node) -> None:
    from odip.ray.jobs import RayJobs

    marker = tmp_path / "actor-killed-once"
    jobs = RayJobs(runtime_env={"env_vars": {"ODIP_RAY_ACTOR_FAULT_ONCE": str(marker)}})
    results = odip.run("smoke", tmp_path / "ray", executor=jobs, progress=False)
    assert marker.exists(), "the fault hook never ran"
    assert jobs.gors == results["gors"] == 4
    assert strip(results) == strip(local_run[0])
    assert database_content(tmp_path / "ray") == local_run[1]


def test_a_two_node_cluster_gives_the_same_bits(tmp_path: Path, local_run) -> None:
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    cluster.add_node(num_cpus=1)
    try:
        ray.init(address=cluster.address, log_to_driver=False)
        results = odip.run("smoke", tmp_path / "ray", executor="ray", progress=False)
        nodes = {n["NodeID"] for n in ray.nodes() if n["Alive"]}
        assert len(nodes) == 2
    finally:
        ray.shutdown()
        cluster.shutdown()
    assert strip(results) == strip(local_run[0])
    assert database_content(tmp_path / "ray") == local_run[1]


def test_a_bad_executor_is_refused_by_name(tmp_path: Path) -> None:
    with pytest.raises(odip.InvalidConfigError, match="executor must be") as info:
        odip.run("smoke", tmp_path / "bad", executor="spark", progress=False)
    assert info.value.field == "executor"
    with pytest.raises(odip.InvalidConfigError, match="executor must be") as info:
        odip.run("smoke", tmp_path / "bad", executor=42, progress=False)
    assert not (tmp_path / "bad" / "odip.db").exists()


def test_a_driver_killed_mid_run_resumes_through_ray(tmp_path: Path, local_run, one_node) -> None:
    """The driver (a second process attached to this cluster) is killed with SIGKILL once
    the first round is stored; the same call, here, resumes: nothing lost or duplicated."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "ray"
    address = ray.get_runtime_context().gcs_address
    script = f"import ray, odip; ray.init(address={address!r}, log_to_driver=False); odip.run('smoke', {str(out)!r}, executor='ray', progress=False)"
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 300
        while time.time() < deadline and child.poll() is None:
            if (out / "odip.db").exists():
                with closing(sqlite3.connect(out / "odip.db", timeout=10)) as db:
                    try:
                        rounds = db.execute("SELECT count(*) FROM result WHERE name LIKE 'odip/%'").fetchone()[0]
                    except sqlite3.OperationalError:
                        rounds = 0
                if rounds >= 1:
                    break
            time.sleep(0.2)
        assert child.poll() is None, "the driver finished before it could be killed"
        os.kill(child.pid, signal.SIGKILL)
        child.wait(30)
    finally:
        if child.poll() is None:
            child.kill()
    results = odip.run("smoke", out, executor="ray", progress=False)
    assert strip(results) == strip(local_run[0])
    assert database_content(out) == local_run[1]
