#!/usr/bin/env python3
"""Predicted wall time of a run on 1, 2, 4, ... nodes, simulated from its log.jsonl.

    python3 bench/ray_scaling.py RUN/log.jsonl [--nodes 1 2 4 8 16] [--cores 2]

Reads each job's measured seconds from a finished run's log (``round`` and ``baseline``
events; a GOR's time is the gap to the event before it inside its ``gor stage`` phase)
and replays the run's job graph with ``odip.run(..., executor="ray")``'s rules on
``nodes x cores`` CPUs:

* the setup before the first GOR (f_0, test sets) runs once, on the driver, as measured;
* a round's GORs are collected at once, one GOR a CPU, when the ODIP chain has nothing
  queued or running (the scheduler's rule), on CPUs no training job holds (at least one);
* a training job holds one CPU; an ODIP or UDO-only round starts after the round it
  continues and after its stage's GORs, a MOA-only round after its GORs, a baseline at
  once; free CPUs take the ODIP chain's job first, then the others in the run's order;
* a job takes as long as it took in the run (no speed-up from an idle machine, no
  shipping costs; the log's times were measured with the run's own contention).

Prints a table: nodes, CPUs, predicted wall time, the ODIP chain alone (its rounds and
their GORs, a lower bound for any number of nodes), and the total work / CPUs bound.
"""

from __future__ import annotations

import argparse
import heapq
import json
import re
from dataclasses import dataclass, field


@dataclass
class Job:
    name: str
    seconds: float
    after: str | None = None
    stage_key: str | None = None  # the GOR round this job waits for


@dataclass
class Run:
    setup: float
    gors: dict[str, list[float]] = field(default_factory=dict)  # round label -> GOR seconds
    rounds: list[str] = field(default_factory=list)  # ODIP round labels in order
    jobs: list[Job] = field(default_factory=list)


def parse(path: str) -> Run:
    events = [json.loads(line) for line in open(path) if line.strip()]
    first_gor = next(e["t"] for e in events if e.get("event") == "phase" and e.get("phase", "").startswith("gor"))
    run = Run(setup=first_gor)
    prev_t, collecting, gor_round = 0.0, False, 0
    label_of_gor_phase: list[list[float]] = []
    for e in events:
        if e.get("event") == "phase":
            collecting = e["phase"].startswith("gor")
            if collecting:
                label_of_gor_phase.append([])
            prev_t = e["t"]
        elif e.get("event") == "gor" and collecting:
            label_of_gor_phase[-1].append(e["t"] - prev_t)
            prev_t = e["t"]
    rounds = [e for e in events if e.get("event") == "round"]
    odip = [e["name"].split("/", 1)[1] for e in rounds if e["name"].startswith("odip/")]
    run.rounds = sorted(odip, key=_order)
    for label, secs in zip(run.rounds, label_of_gor_phase):
        run.gors[label] = secs
    for e in rounds:
        variant, label = e["name"].split("/", 1)
        labels = run.rounds
        i = labels.index(label)
        after = None if variant == "moa-only" or i == 0 else f"{variant}/{labels[i - 1]}"
        run.jobs.append(Job(e["name"], e["seconds"], after, label))
    for e in events:
        if e.get("event") == "baseline":
            run.jobs.append(Job(e["name"], e["seconds"]))
    return run


def _order(label: str) -> tuple[int, ...]:
    return tuple(int(x) for x in re.findall(r"\d+", label))


def simulate(run: Run, cpus: int) -> float:
    """The predicted wall time on `cpus` CPUs (see the module docs)."""
    t = run.setup
    done: set[str] = set()
    gors_done: set[str] = set()
    queue = list(run.jobs)
    running: list[tuple[float, str]] = []  # (end time, job name)
    next_round = 0
    chain = lambda j: j.name.startswith("odip/")  # noqa: E731
    while queue or running or next_round < len(run.rounds):
        chain_busy = any(chain(j) for j in queue if j.stage_key in gors_done or j.stage_key is None) or any(n.startswith("odip/") for _, n in running)
        if next_round < len(run.rounds) and not chain_busy:
            label = run.rounds[next_round]
            next_round += 1
            free = max(1, cpus - len(running))
            # GORs one a CPU on the free CPUs: longest first onto the least loaded
            lanes = [0.0] * free
            for s in sorted(run.gors.get(label, []), reverse=True):
                k = lanes.index(min(lanes))
                lanes[k] += s
            t_end = t + max(lanes, default=0.0)
            # the lanes keep training meanwhile
            while running and running[0][0] <= t_end:
                end, name = heapq.heappop(running)
                done.add(name)
            t = t_end
            gors_done.add(label)
            continue
        ready = [j for j in queue if (j.after is None or j.after in done) and (j.stage_key is None or j.stage_key in gors_done)]
        ready.sort(key=lambda j: not chain(j))
        started = False
        while ready and len(running) < cpus:
            j = ready.pop(0)
            queue.remove(j)
            heapq.heappush(running, (t + j.seconds, j.name))
            started = True
        if started:
            continue
        if not running:
            if queue:
                raise SystemExit(f"jobs {[j.name for j in queue]} can never start")
            break
        end, name = heapq.heappop(running)
        t = max(t, end)
        done.add(name)
    return t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("log")
    ap.add_argument("--nodes", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    ap.add_argument("--cores", type=int, default=2)
    a = ap.parse_args()
    run = parse(a.log)
    chain_rounds = sum(j.seconds for j in run.jobs if j.name.startswith("odip/"))
    chain_gors = sum(max(g, default=0.0) for g in run.gors.values())  # each round's longest GOR
    bound = run.setup + chain_rounds + chain_gors
    work = run.setup + sum(sum(g) for g in run.gors.values()) + sum(j.seconds for j in run.jobs)
    print(f"log: {a.log}: {len(run.jobs)} training jobs, {sum(len(g) for g in run.gors.values())} GORs, setup {run.setup:.0f} s")
    print(f"ODIP chain: {chain_rounds:.0f} s of rounds (+ at least {chain_gors:.0f} s of GORs, one a CPU)")
    print("| nodes | CPUs | predicted wall time | chain bound | work / CPUs |")
    print("|---|---|---|---|---|")
    for n in a.nodes:
        cpus = n * a.cores
        w = simulate(run, cpus)
        print(f"| {n} | {cpus} | {w:.0f} s ({w / 60:.1f} min) | {bound / 60:.1f} min | {work / cpus / 60:.1f} min |")


if __name__ == "__main__":
    main()
