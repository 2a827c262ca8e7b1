"""The GORs and training jobs of one ``odip.run`` on Ray (``odip.run(..., executor="ray")``).

The run's scheduler stays in the calling process with its database (the driver): it
decides which job may start and stores every GOR and result, one transaction each.
A stage's GORs are collected by *cell actors*, each a cell with the run's built-in grasp
policy (``odip._core.GorWorker``), all of the stage's GORs at once, and stored in the
order a local run stores them. Each training job (an ODIP or ablation round, a baseline) becomes one Ray task that runs
``odip._core.run_job`` on a worker: the same code on the same inputs, so the results are
the same bits as a local run on the same CPU type. Inputs are named by what they hold
(``f0``, ``tests``, ``gors/STAGE/KNOWN``, ``model/NAME``, ``finetune/N``) and put in the
object store once a run; a task killed with its worker is retried (``max_retries``).
"""

from __future__ import annotations

import json
import os
import threading
from typing import Any

import ray

from odip import _core

#: Retries of a training task whose worker died (a retried task recomputes the same bits).
MAX_RETRIES = 3


def _run_job(header: str, keys: list[str], *blobs: bytes) -> bytes:
    hook = os.environ.get("ODIP_RAY_FAULT_ONCE")
    if hook and not os.path.exists(hook):
        # fault injection for the tests: the first task of a run kills its worker once
        open(hook, "w").close()
        os._exit(17)
    return _core.run_job(header, dict(zip(keys, blobs)))


class _CellActor:
    """A cell and a built-in grasp policy, collecting GORs by their headers."""

    def __init__(self, policy: str, seed: int) -> None:
        self._worker = _core.GorWorker(policy, seed)

    def collect(self, header: str) -> bytes:
        hook = os.environ.get("ODIP_RAY_ACTOR_FAULT_ONCE")
        if hook and not os.path.exists(hook):
            # fault injection for the tests: the first GOR asked of any actor kills it once
            open(hook, "w").close()
            os._exit(17)
        return self._worker.collect(header)


class RayJobs:
    """An executor of ``odip.run``: ``RayJobs()(name, header, inputs) -> bytes``.

    Called from the run's lanes (``threads`` of them run at once), each call submits one
    task and waits for it. ``num_cpus`` is what each task reserves; the workers run candle
    on one thread (``RAYON_NUM_THREADS=1``) unless the task's environment says otherwise.

    ``cells`` cell actors (default: one a CPU of the cluster, at most 16) collect the GORs
    when the run's grasp policy is a built-in one (``collects_gors``; with a Python
    callable the driver's cell collects). They reserve no CPU while idle and are spread
    over the nodes; one that dies is restarted and its GORs collected again.
    """

    def __init__(
        self,
        num_cpus: float = 1.0,
        max_retries: int = MAX_RETRIES,
        runtime_env: dict[str, Any] | None = None,
        cells: int | None = None,
        collects_gors: bool = True,
    ) -> None:
        if not ray.is_initialized():
            ray.init()
        env = {"env_vars": {"RAYON_NUM_THREADS": "1", "LP_NUM_THREADS": "1"}}
        if runtime_env:
            env = {**runtime_env, "env_vars": {**env["env_vars"], **runtime_env.get("env_vars", {})}}
        self._env = env
        self._task = ray.remote(num_cpus=num_cpus, max_retries=max_retries, retry_exceptions=False, runtime_env=env)(_run_job)
        self._refs: dict[str, ray.ObjectRef] = {}
        self._lock = threading.Lock()
        self._cells = cells if cells is not None else max(1, min(16, int(ray.cluster_resources().get("CPU", 1))))
        self._actors: list[Any] = []
        self._actor_key: tuple[str, int] | None = None
        self.collects_gors = collects_gors
        self.jobs = 0
        self.gors = 0

    def collect(self, headers: list[str]) -> list[bytes]:
        """The GORs of ``headers`` (one each), collected on the cell actors, in order."""
        if not headers:
            return []
        h = json.loads(headers[0])
        key = (h["job"]["gor"]["policy"], int(h["preset"]["seed"]))
        if self._actor_key != key:
            for a in self._actors:
                ray.kill(a)
            actor = ray.remote(num_cpus=0, max_restarts=2, max_task_retries=2, runtime_env=self._env, scheduling_strategy="SPREAD")(_CellActor)
            self._actors = [actor.remote(*key) for _ in range(self._cells)]
            self._actor_key = key
        refs = [self._actors[i % len(self._actors)].collect.remote(hd) for i, hd in enumerate(headers)]
        out = ray.get(refs)
        self.gors += len(out)
        return out

    def __call__(self, name: str, header: str, inputs: list[tuple[str, bytes | None]]) -> bytes:
        refs = []
        for key, data in inputs:
            with self._lock:
                ref = self._refs.get(key)
                if ref is None:
                    if data is None:
                        raise KeyError(f"job {name}: input {key!r} was never given to this executor")
                    ref = self._refs[key] = ray.put(data)
            refs.append(ref)
        keys = [k for k, _ in inputs]
        out = ray.get(self._task.options(name=name.replace("/", "_")).remote(header, keys, *refs))
        self.jobs += 1
        return out
