"""Grasp policies measured on dense piles, as ``odip grasp-eval`` measures them.

>>> import odip
>>> r = odip.grasp_eval(["top-down", "antipodal"], piles=2, out="out/grasp_eval")   # doctest: +SKIP
>>> [(row["policy"], row["category"], row["first_attempt_success"]) for row in r["rows"]]  # doctest: +SKIP

The protocol (``odip_agent::grasp::evaluate``, one implementation for the CLI and
Python): every policy on the same piles of each novel category, after a miss the best
candidate more than ``retry_radius`` from the misses since the last success, at most
``attempt_cap`` × the pile's size attempts, and 95 % bootstrap intervals over the piles.
"""

from __future__ import annotations

import json
import os
from typing import Any, Sequence, Union

from odip import _core

__all__ = ["grasp_eval"]

PathLike = Union[str, "os.PathLike[str]"]


def grasp_eval(
    policies: str | Sequence[str] = ("top-down", "antipodal", "learned"),
    *,
    piles: int = 1,
    seed: int = 0,
    attempt_cap: float = 2.0,
    retry_radius: float = 0.04,
    out: PathLike = "out/grasp_eval",
    model: PathLike | None = None,
) -> dict[str, Any]:
    """Evaluates built-in grasp policies on ``piles`` dense piles a novel category.

    Writes ``results.json``, ``comparisons.json`` (each pair of policies, paired by pile),
    ``attempts.jsonl`` and the proposal pictures into ``out``, and returns ``rows`` (per
    policy one row a category and an ``all`` row: ``first_attempt_success`` with its
    ``first_attempt_ci95``, ``picked_first_per_object``, ``attempts_per_object``, …),
    ``comparisons``, ``attempts`` (how many were made) and ``results`` (the path of
    ``results.json``). ``model``: the checkpoint of ``learned`` / ``c2f`` (default: the
    shipped one). Bad arguments raise :class:`odip.InvalidConfigError` naming them.
    """
    names = [policies] if isinstance(policies, str) else list(policies)
    text = _core.grasp_eval(names, os.fspath(out), piles, seed, attempt_cap, retry_radius, None if model is None else os.fspath(model))
    return json.loads(text)
