"""Info dicts: evaluation-only figures renamed ``privileged_*``; vector infos stacked."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["step_info", "stack_infos"]

#: Rust StepInfo fields that are ground truth, and their info keys.
PRIVILEGED = {
    "one_shot_iou": "privileged_one_shot_iou",
    "pick_box_iou": "privileged_pick_box_iou",
    "grasped_category": "privileged_grasped_category",
}


def step_info(info: dict[str, Any]) -> dict[str, Any]:
    """Renames the evaluation-only StepInfo fields to ``privileged_*``."""
    return {PRIVILEGED.get(k, k): v for k, v in info.items()}


def _column(values: list[Any], mask: np.ndarray) -> np.ndarray:
    present = [v for v, m in zip(values, mask) if m]
    n = len(values)
    if all(isinstance(v, (bool, np.bool_)) for v in present):
        out = np.zeros(n, dtype=bool)
    elif all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in present):
        out = np.zeros(n, dtype=np.int64)
    elif all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool) for v in present):
        out = np.zeros(n, dtype=np.float64)
    else:
        out = np.full(n, None, dtype=object)
    for j, (v, m) in enumerate(zip(values, mask)):
        if m:
            out[j] = v
    return out


def stack_infos(infos: list[dict[str, Any]]) -> dict[str, Any]:
    """Gymnasium's vector info layout: ``info[k]`` an array over sub-envs and
    ``info["_" + k]`` the mask of the sub-envs that have ``k``. Keys missing
    or ``None`` in some sub-env give object arrays; nested dicts recurse."""
    keys: list[str] = []
    for info in infos:
        keys += [k for k in info if k not in keys]
    out: dict[str, Any] = {}
    for k in keys:
        mask = np.array([k in info for info in infos])
        values = [info.get(k) for info in infos]
        if all(isinstance(v, dict) for v, m in zip(values, mask) if m):
            out[k] = stack_infos([v if m else {} for v, m in zip(values, mask)])
        else:
            out[k] = _column(values, mask)
        out["_" + k] = mask
    return out
