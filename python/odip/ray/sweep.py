"""``odip.ray.sweep``: a grid of ``odip.run`` calls as Ray Tune trials."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any, Sequence, Union

import ray
from ray import tune

import odip
from odip.errors import InvalidConfigError
from odip.run import BUILTIN_POLICIES

PathLike = Union[str, "os.PathLike[str]"]

#: The environment variables a trial sets before its run starts, so that trials sharing
#: a node do not oversubscribe it: rayon's pool (training, datasets), lavapipe's
#: rasteriser threads, and BLAS-style pools some dependencies read.
THREAD_VARS = ("RAYON_NUM_THREADS", "LP_NUM_THREADS", "OMP_NUM_THREADS")

#: The presets ``odip.run`` knows (``Preset::NAMES`` in ``odip-agent``).
PRESETS = ("smoke", "quick", "paper")


@dataclasses.dataclass(frozen=True)
class Trial:
    """One run of a sweep and what it scored (``None`` where the run has no such score)."""

    preset: str
    seed: int
    grasp_policy: str
    folder: str
    #: ODIP's AP (0-100) after each stage's last round, YCB2D and Dense.
    stages_ycb2d: tuple[float, ...]
    stages_dense: tuple[float, ...]
    #: The best few-shot and conventional baselines' AP (0-100), YCB2D / Dense.
    few_shot: tuple[float, float] | None
    conventional: tuple[float, float] | None
    claims_held: int
    claims: int
    seconds: float


@dataclasses.dataclass(frozen=True)
class SweepResult:
    trials: list[Trial]
    #: ``summary.csv``, ``summary.md`` and ``summary.png`` in the sweep folder.
    csv: Path
    markdown: Path
    plot: Path | None


def trial_name(preset: str, seed: int, grasp_policy: str) -> str:
    """The folder name of a trial: ``{preset}-s{seed}-{policy}``."""
    return f"{preset}-s{seed}-{grasp_policy}"


def _tune_name(t: Any) -> str:
    """A Tune trial's name and folder: its run's :func:`trial_name`."""
    c = t.config["trial"]
    return trial_name(c["preset"], c["seed"], c["grasp_policy"])


def _run_trial(param: dict[str, Any]) -> dict[str, Any]:
    """A Tune trainable: one ``odip.run`` in its own folder on whichever node runs it;
    returns its headline numbers and its whole ``results.json`` text."""
    config = param["trial"]
    for var in THREAD_VARS:
        os.environ[var] = str(config["threads"])
    results = odip.run(
        config["preset"],
        config["folder"],
        config["grasp_policy"],
        seed=config["seed"],
        threads=config["threads"],
        progress=False,
    )
    trial = _trial_of(config["preset"], config["seed"], config["grasp_policy"], config["folder"], results)
    return {
        "final_ycb2d": trial.stages_ycb2d[-1],
        "final_dense": trial.stages_dense[-1],
        "claims_held": trial.claims_held,
        "results_json": json.dumps(results),
    }


def _ap(score: dict[str, Any]) -> float:
    return 100.0 * float(score["summary"]["ap"])


def _last_of_each_stage(rounds: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rounds are labelled ``"1"``, ``"1.2"``, ``"2"`` …: keep each stage's last round."""
    last: dict[str, dict[str, Any]] = {}
    for r in rounds:
        last[str(r["label"]).split(".")[0]] = r
    return [last[k] for k in sorted(last, key=int)]


def _best(baselines: list[dict[str, Any]], kind: str) -> tuple[float, float] | None:
    rows = [b for b in baselines if b.get("kind") == kind]
    if not rows:
        return None
    b = max(rows, key=lambda b: b.get("images", 0))
    return (_ap(b["ycb2d"]), _ap(b["dense"]))


def _trial_of(preset: str, seed: int, policy: str, folder: str, results: dict[str, Any]) -> Trial:
    stages = _last_of_each_stage(results["odip"])
    claims = results.get("claims", [])
    return Trial(
        preset=preset,
        seed=seed,
        grasp_policy=policy,
        folder=folder,
        stages_ycb2d=tuple(_ap(r["ycb2d"]) for r in stages),
        stages_dense=tuple(_ap(r["dense"]) for r in stages),
        few_shot=_best(results.get("baselines", []), "fsod"),
        conventional=_best(results.get("baselines", []), "conventional"),
        claims_held=sum(bool(c.get("holds")) for c in claims),
        claims=len(claims),
        seconds=float(results.get("meta", {}).get("run_seconds") or results.get("meta", {}).get("seconds") or math.nan),
    )


def _check(name: str, values: Sequence[Any], kind: type) -> list[Any]:
    if isinstance(values, (str, int)) or not isinstance(values, Sequence):
        values = [values]
    values = list(values)
    if not values:
        raise InvalidConfigError(f"{name} is empty: a sweep needs at least one value")
    for v in values:
        if not isinstance(v, kind) or isinstance(v, bool):
            raise InvalidConfigError(f"{name}: {v!r} is not a {kind.__name__}")
    if len(set(values)) != len(values):
        raise InvalidConfigError(f"{name} = {values!r} repeats a value")
    return values


def sweep(
    presets: str | Sequence[str] = "quick",
    seeds: int | Sequence[int] = (0,),
    grasp_policies: str | Sequence[str] = ("top-down",),
    out: PathLike = "out/sweep",
    *,
    run_root: PathLike | None = None,
    threads_per_trial: int = 2,
    max_concurrent: int | None = None,
    retries: int = 2,
) -> SweepResult:
    """Runs every ``(preset, seed, grasp policy)`` as a Ray Tune trial.

    Each trial is ``odip.run(preset, out/{preset}-s{seed}-{policy}, policy, seed=seed,
    threads=threads_per_trial)`` on ``threads_per_trial`` CPUs of some node, with
    ``RAYON_NUM_THREADS``, ``LP_NUM_THREADS`` and ``OMP_NUM_THREADS`` set to that number.
    A trial that fails is retried ``retries`` times and goes on from its database when it
    lands on the same node (elsewhere it starts over and, being deterministic, ends the
    same). Uses the Ray cluster the caller connected to (``ray.init(address=...)``) or
    starts a local one.

    Where runs live: by default in ``out`` itself (one machine). On a cluster, give
    ``run_root``, a folder on each node's *local* disk (each run's SQLite database is in
    WAL mode, which network file systems do not support): trial ``T`` then runs in
    ``run_root/T`` on its node, and the driver writes the trial's ``results.json`` into
    ``out/T/``.

    ``grasp_policies`` are built-in names (:data:`odip.run.BUILTIN_POLICIES`; a Python
    callable cannot be named in a folder, so it is not accepted here).

    Writes ``summary.csv``, ``summary.md`` and, with matplotlib installed,
    ``summary.png`` (ODIP's AP over stages, one line a trial) into ``out``, and returns
    them with the trials. Raises :class:`odip.InvalidConfigError` naming a bad argument
    before anything starts.
    """
    presets = _check("presets", presets, str)
    seeds = _check("seeds", seeds, int)
    grasp_policies = _check("grasp_policies", grasp_policies, str)
    for p in presets:
        if p not in PRESETS:
            raise InvalidConfigError(f"preset {p!r} is not one of {', '.join(PRESETS)}")
    for p in grasp_policies:
        if p not in BUILTIN_POLICIES:
            raise InvalidConfigError(f"grasp policy {p!r} is not one of {', '.join(BUILTIN_POLICIES)}")
    for s in seeds:
        if s < 0:
            raise InvalidConfigError(f"seed {s} must be non-negative")
    if not (isinstance(threads_per_trial, int) and threads_per_trial >= 1):
        raise InvalidConfigError(f"threads_per_trial = {threads_per_trial!r} must be a positive int")
    if not (isinstance(retries, int) and retries >= 0):
        raise InvalidConfigError(f"retries = {retries!r} must be a non-negative int")
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    grid = [(p, s, g) for p in presets for s in seeds for g in grasp_policies]
    runs = out if run_root is None else Path(run_root)
    configs = [
        {"preset": p, "seed": s, "grasp_policy": g, "threads": threads_per_trial, "folder": str(runs / trial_name(p, s, g))}
        for p, s, g in grid
    ]
    if not ray.is_initialized():
        ray.init(include_dashboard=False, log_to_driver=False)
    trainable = tune.with_resources(_run_trial, {"cpu": threads_per_trial})
    tuner = tune.Tuner(
        trainable,
        param_space={"trial": tune.grid_search(configs)},
        tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent, trial_name_creator=_tune_name, trial_dirname_creator=_tune_name),
        run_config=tune.RunConfig(name="tune", storage_path=str(out), failure_config=tune.FailureConfig(max_failures=retries), verbose=0),
    )
    grid_result = tuner.fit()
    errors = [r.error for r in grid_result if r.error is not None]
    if errors:
        raise odip.OdipError(f"{len(errors)} of {len(configs)} trials failed after {retries} retries; the first: {errors[0]!r}") from errors[0]
    if run_root is not None:
        for r in grid_result:
            c = r.config["trial"]
            folder = out / trial_name(c["preset"], c["seed"], c["grasp_policy"])
            folder.mkdir(exist_ok=True)
            (folder / "results.json").write_text(r.metrics["results_json"])
    return summarize(out)


def summarize(out: PathLike) -> SweepResult:
    """Reads every folder under ``out`` that has a ``results.json`` and writes the
    summary table and plot (what :func:`sweep` does at its end). A trial's ``folder`` is
    that folder."""
    out = Path(out)
    trials = []
    for folder in sorted(p for p in out.iterdir() if (p / "results.json").is_file()):
        results = json.loads((folder / "results.json").read_text())
        preset = results["preset"]["name"]
        trials.append(_trial_of(preset, int(results["preset"]["seed"]), str(results.get("grasp_policy", "")), str(folder), results))
    if not trials:
        raise InvalidConfigError(f"no run folder with a results.json under {out}")
    csv_path, md_path = out / "summary.csv", out / "summary.md"
    stages = max(len(t.stages_ycb2d) for t in trials)
    header = ["preset", "seed", "grasp_policy"] + [f"{s}_stage{i + 1}" for s in ("ycb2d", "dense") for i in range(stages)]
    header += ["few_shot_ycb2d", "few_shot_dense", "conventional_ycb2d", "conventional_dense", "claims_held", "claims", "seconds"]
    rows = []
    for t in trials:
        pad = lambda v: list(v) + [math.nan] * (stages - len(v))  # noqa: E731
        fs, cv = t.few_shot or (math.nan, math.nan), t.conventional or (math.nan, math.nan)
        rows.append([t.preset, t.seed, t.grasp_policy] + pad(t.stages_ycb2d) + pad(t.stages_dense) + [*fs, *cv, t.claims_held, t.claims, t.seconds])
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    fmt = lambda v: f"{v:.1f}" if isinstance(v, float) and not math.isnan(v) else ("—" if isinstance(v, float) else str(v))  # noqa: E731
    lines = ["| preset | seed | grasp policy | ODIP last stage YCB2D / Dense | few-shot | conventional | claims held |", "|---|---|---|---|---|---|---|"]
    for t in trials:
        fs = "—" if t.few_shot is None else f"{t.few_shot[0]:.1f} / {t.few_shot[1]:.1f}"
        cv = "—" if t.conventional is None else f"{t.conventional[0]:.1f} / {t.conventional[1]:.1f}"
        lines.append(f"| {t.preset} | {t.seed} | {t.grasp_policy} | {fmt(t.stages_ycb2d[-1])} / {fmt(t.stages_dense[-1])} | {fs} | {cv} | {t.claims_held} of {t.claims} |")
    md_path.write_text("\n".join(lines) + "\n")
    return SweepResult(trials, csv_path, md_path, _plot(trials, out / "summary.png"))


def _plot(trials: list[Trial], path: Path) -> Path | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.ticker import MaxNLocator
    except ImportError:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for ax, name, attr in zip(axes, ("YCB2D", "Dense-YCB2D"), ("stages_ycb2d", "stages_dense")):
        for t in trials:
            v = getattr(t, attr)
            ax.plot(range(1, len(v) + 1), v, marker="o", label=trial_name(t.preset, t.seed, t.grasp_policy))
        ax.set_title(f"ODIP on {name}")
        ax.set_xlabel("stage")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("AP (%)")
    axes[1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
