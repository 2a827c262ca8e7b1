"""The main job from Python: ODIP's staged self-training, with any grasp policy.

:func:`run` is ``odip run`` (the command line) as a function: it collects GORs in the
cell, pseudo-labels, fine-tunes and evaluates the detector stage by stage, runs the
ablation and the baselines, and writes the report into the run folder. The grasp policy
may be a built-in one or a Python callable that sees what the robot sees.

>>> import numpy as np, odip
>>> def highest_point(obs):
...     cloud = obs["cloud"]                                 # (n, 3) world-frame xyz
...     best = cloud[np.argsort(-cloud[:, 2])[:5]]           # the 5 highest points
...     return [(x, y, 0.0, 0.08) for x, y, _ in best]       # top-down: x, y, yaw, width
>>> results = odip.run("smoke", "out/smoke", highest_point)   # doctest: +SKIP
>>> [(r["label"], r["ycb2d"]["summary"]["ap"]) for r in results["odip"]]   # doctest: +SKIP
[('1.1', 0.02...), ('1.2', ...), ('2', ...)]

See ``examples/python_policy_run.py`` for a complete script.
"""

from __future__ import annotations

import json
import os
from typing import Any, Callable, Union

from odip import _core
from odip.errors import InvalidConfigError

__all__ = ["run", "BUILTIN_POLICIES"]

#: The grasp policies :func:`run` knows by name.
BUILTIN_POLICIES = ("random", "top-down", "antipodal", "learned", "c2f")

PathLike = Union[str, "os.PathLike[str]"]
GraspPolicy = Union[str, Callable[[dict], Any], None]


def run(
    preset: str = "quick",
    out: PathLike = "out/run",
    grasp_policy: GraspPolicy = None,
    *,
    seed: int | None = None,
    threads: int = 2,
    progress: bool = True,
    record_truth: bool = True,
    grasp_model: PathLike | None = None,
    pretrained: PathLike | None = None,
    mix_halves: float | None = None,
    eval_draws: int | None = None,
    pick_boxes: str | None = None,
    train_boxes: bool | None = None,
    steps_per_image: float | None = None,
    max_steps: int | None = None,
    early_stop: bool | None = None,
    report_only: bool = False,
    executor: str | Callable[[str, str, list[tuple[str, bytes | None]]], bytes] | None = None,
) -> dict[str, Any]:
    """Runs (or resumes) the self-training protocol ``preset`` in the folder ``out``.

    Args:
        preset: ``"smoke"`` (seconds, for tests), ``"quick"`` (minutes) or ``"paper"``
            (the paper's protocol; hours on a CPU).
        out: The run folder: ``odip.db`` (the resumable database; one run at a time holds
            it, through ``odip.db.lock``, and a second raises ``OdipError``), ``data/``, and the
            report ``results.md``, ``results.json``, ``plot.png`` / ``plot.svg``, ``sheets/``, ``log.jsonl``.
            Run the same call again to resume; everything the database holds is skipped.
        grasp_policy: ``None`` (the built-in top-down policy), a built-in name (see
            :data:`BUILTIN_POLICIES`), or a callable ``policy(obs)``. ``obs`` is the
            observation dict of ``odip/GorCell-v1`` (``udo_rgb``, ``udo_depth``, ``cloud``,
            ...); the policy returns one action or a sequence / 2-D array of actions, best
            first (after a miss the run tries the best one more than 4 cm from the grasps
            that missed since the last success, or the next one when none is), or
            ``None`` / ``[]`` for "nothing to grasp" (the pile is reset). An action is 4 values
            ``(x, y, yaw, width)`` for a top-down grasp (z from the depth image) or 8
            values ``(x, y, z, qw, qx, qy, qz, width)`` for a full pose, either optionally
            followed by a release point ``(release_x, release_y)``.
        seed: Overrides the preset's seed (a different seed is a different run: use
            another ``out``).
        threads: Worker threads: training lanes (the ODIP chain, the ablation chains
            and the baselines side by side) and dataset generation.
        progress: Progress bars and the AP of each round on ``sys.stderr``.
        record_truth: Store the simulator's truth of UDO images (read only to report the
            pseudo-labels' precision and recall).
        grasp_model: The C2F checkpoint of ``grasp_policy="learned"`` (or ``"c2f"``)
            (default: the shipped ``models/grasp/c2f``, compiled into the package).
        pretrained: A few-shot checkpoint (``odip train-detector fsod --out CKPT``) to use
            as ``f_0`` instead of the preset's; its detector config must be the preset's
            (``odip run --pretrained``).
        mix_halves: Overrides the preset's share of the rounds' joint fine-tuning steps
            whose query is two images of other categories side by side (0 to 1;
            ``odip run --mix-halves``).
        eval_draws: Overrides the preset's number of support draws (``k`` supports a
            category each) every round and few-shot baseline is scored with; scores are
            their mean, ``draw_ap`` lists each draw's AP (``odip run --eval-draws``).
        pick_boxes: Overrides the preset's use of the robot's pick box among a UDO
            image's labels: ``"off"`` (Algorithm 1 as published), ``"add"``, ``"only"``
            or ``"positive"`` (``odip run --pick-boxes``).
        train_boxes: Overrides whether the UDO images' pseudo-labels train the box
            offset and size (``True``, Algorithm 1 as published) or only where objects
            are (``False``, the ``quick`` and ``paper`` presets; ``odip run --train-boxes``).
        steps_per_image: Overrides the preset's step budget a training image: a round
            trains at most ``ceil(steps_per_image * images)`` steps within the preset's
            min and max steps, so later stages with more images train longer; ``0``
            gives every round the max (``odip run --steps-per-image``).
        max_steps: Overrides the most steps a round trains (``odip run --max-steps``).
        early_stop: Overrides whether a round may stop before its budget when its loss
            levels off (``False``: every round trains its whole budget;
            ``odip run --early-stop``).
        report_only: Only (re)write the report from the folder's database, collecting
            and training nothing (``odip run --report-only``).
        executor: Where the work runs: ``None`` or ``"local"`` (this process: its cell
            and ``threads`` training lanes), ``"ray"`` (the GORs on cell actors and each
            training job a Ray task, on the cluster ``ray.init`` connected to or a local
            one; ``pip install "odip[ray]"``; ``threads`` jobs at once), or an executor
            object such as :class:`odip.ray.jobs.RayJobs`. With a Python callable as
            ``grasp_policy`` the GORs are collected here. The database stays in this
            process and the results are the same bits either way. Ctrl-C stops the run
            once the tasks running have ended; the same call resumes.

    Returns:
        The parsed ``results.json``: ``odip`` (one dict a round, with ``label``,
        ``ycb2d`` and ``dense`` scores), ``udo_only``, ``moa_only``, ``baselines``,
        ``claims``, ``preset``, ``meta``, ``gors``, ``grasp_policy``.

    Raises:
        InvalidConfigError: An unknown preset or policy name (``field`` names it).
        InvalidActionError: The policy returned an action of the wrong length, a
            non-finite value, or one outside the reach envelope.
        OdipError: The policy raised (the original exception is the ``__cause__``), or
            the run failed. Whatever was committed before stays in the database.
        KeyboardInterrupt: Ctrl-C; call again to resume.

    The GIL is released while the run works; it is taken back only to call the policy
    and to print progress.
    """
    model = None if grasp_model is None else os.fspath(grasp_model)
    f0 = None if pretrained is None else os.fspath(pretrained)
    text = _core.run(preset, os.fspath(out), grasp_policy, seed, threads, progress, record_truth, model, f0, mix_halves, eval_draws, pick_boxes, train_boxes, steps_per_image, max_steps, early_stop, report_only, _executor(executor))
    return json.loads(text)


def _executor(executor: Any) -> Any:
    if executor is None or executor == "local":
        return None
    if executor == "ray":
        try:
            from odip.ray.jobs import RayJobs
        except ImportError as e:
            err = InvalidConfigError(f'executor="ray" needs Ray: pip install "odip[ray]" ({e})')
            err.field = "executor"
            raise err from None
        return RayJobs()
    if callable(executor):
        return executor
    err = InvalidConfigError(f'executor must be None, "local", "ray" or a callable executor, got {executor!r}')
    err.field = "executor"
    raise err
