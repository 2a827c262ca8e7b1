"""Checking actions in Python before they reach Rust, with messages that name the field."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from odip.errors import InvalidActionError
from odip.envs.spaces import action_fields

__all__ = ["check_action", "check_actions"]


def _fail(field: str, msg: str, env_index: int | None = None) -> InvalidActionError:
    where = f"sub-environment {env_index}: " if env_index is not None else ""
    err = InvalidActionError(f"{where}invalid {field}: {msg}")
    err.field = field
    err.env_index = env_index
    return err


def _check_index(action: Any, n: int, env_index: int | None) -> np.ndarray:
    a = np.asarray(action)
    if a.dtype == np.bool_ or a.dtype.kind not in "iu":
        raise _fail("action", f"a proposer action is an integer index, got dtype {a.dtype} ({action!r})", env_index)
    if a.size != 1 or a.ndim > 1:
        raise _fail("action", f"a proposer action is one integer index, got shape {a.shape}", env_index)
    i = int(a.reshape(()))
    if not 0 <= i < n:
        raise _fail("action", f"index {i} is outside Discrete({n}): must be within [0, {n - 1}]", env_index)
    return np.array([float(i)])


def check_action(
    action: Any,
    space: spaces.Space[Any],
    control_mode: str,
    auto_release: bool,
    env_index: int | None = None,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """The action as a float64 row for ``odip._core``; raises :class:`InvalidActionError`
    for a wrong shape or dtype, a non-finite element or one outside ``space``'s bounds.
    ``bounds``: ``space`` is normalised (``[-1, 1]``) and maps affinely onto these."""
    if isinstance(space, spaces.Discrete):
        return _check_index(action, int(space.n), env_index)
    assert isinstance(space, spaces.Box)
    a = np.asarray(action)
    if a.dtype.kind != "f":
        raise _fail("action", f"dtype must be floating (float32 or float64), got {a.dtype}", env_index)
    if a.shape != space.shape:
        raise _fail("action", f"shape must be {space.shape} in control mode {control_mode!r}, got {a.shape}", env_index)
    a32 = a.astype(np.float32)
    fields = action_fields(control_mode, auto_release)
    for j, name in enumerate(fields):
        v = a32[j]
        if not np.isfinite(v):
            raise _fail(name, f"{float(a[j])} is not a finite number", env_index)
        lo, hi = space.low[j], space.high[j]
        if not lo <= v <= hi:
            raise _fail(name, f"{float(a[j])} is outside the {'normalised ' if bounds else ''}action space: must be within [{lo:.6g}, {hi:.6g}]", env_index)
    if bounds is None:
        return a32.astype(np.float64)
    low, high = (b.astype(np.float64) for b in bounds)
    # the clip only undoes rounding: -1 and 1 map onto the bounds themselves
    return np.clip(low + (a32.astype(np.float64) + 1.0) * 0.5 * (high - low), low, high).astype(np.float32).astype(np.float64)


def check_actions(
    actions: Any,
    single: spaces.Space[Any],
    num_envs: int,
    control_mode: str,
    auto_release: bool,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """A batch of actions as a ``(num_envs, d)`` float64 array; see :func:`check_action`."""
    if isinstance(single, spaces.Discrete):
        a = np.asarray(actions)
        if a.shape != (num_envs,):
            raise _fail("action", f"a batch of proposer actions has shape ({num_envs},), got {a.shape}")
        return np.stack([check_action(a[i], single, control_mode, auto_release, i, bounds) for i in range(num_envs)])
    a = np.asarray(actions)
    want = (num_envs, *single.shape)
    if a.shape != want:
        raise _fail("action", f"a batch of actions has shape {want}, got {a.shape}")
    return np.stack([check_action(a[i], single, control_mode, auto_release, i, bounds) for i in range(num_envs)])
