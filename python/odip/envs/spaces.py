"""Gymnasium spaces mirrored from the Rust specs (``odip_env::cell::spaces``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from odip import _core
from odip.errors import InvalidConfigError

__all__ = ["observation_space", "action_space", "action_bounds", "CONTROL_MODES", "action_fields"]

#: The named control modes and what their action is.
CONTROL_MODES = {
    "top_down": "Box [x, y, yaw, width] (+ [release_x, release_y] unless auto_release); z from the robot's depth image",
    "pose": "Box [x, y, z, tilt, azimuth, yaw, width] (+ [release_x, release_y] unless auto_release): a 6-DoF grasp",
    "proposer": "Discrete(num_candidates): an index into the top-down grasp proposer's candidates",
}

_DTYPES = {"uint8": np.uint8, "float32": np.float32}


def _box(spec: dict[str, Any]) -> spaces.Box:
    shape = tuple(spec["shape"])
    dtype = _DTYPES[spec["dtype"]]
    # JSON has no infinity: serde writes unbounded limits as null; one value, one a
    # last-axis element or every element's (numpy broadcasting covers all three)
    low = np.broadcast_to(np.asarray([-np.inf if v is None else v for v in spec["low"]], dtype=np.float64), shape).astype(dtype)
    high = np.broadcast_to(np.asarray([np.inf if v is None else v for v in spec["high"]], dtype=np.float64), shape).astype(dtype)
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


def observation_space(config_json: str) -> spaces.Dict:
    """The ``Dict`` observation space of a cell with this config."""
    return spaces.Dict({s["name"]: _box(s) for s in _core.observation_specs(config_json)})


def action_fields(control_mode: str, auto_release: bool) -> list[str]:
    """The names of an action's elements, as error messages use them."""
    release = [] if auto_release else ["action.release[0]", "action.release[1]"]
    if control_mode == "pose":
        return [f"action.position[{i}]" for i in range(3)] + ["action.tilt", "action.azimuth", "action.yaw", "action.width"] + release
    if control_mode == "top_down":
        return ["action.x", "action.y", "action.yaw", "action.width"] + release
    return ["action"]


def action_bounds(config_json: str, control_mode: str, auto_release: bool) -> tuple[np.ndarray, np.ndarray]:
    """The float32 ``(low, high)`` of a Box control mode's actions in the cell's own
    units (what :func:`action_space` offers unless ``normalized``)."""
    specs = _core.action_specs(config_json)
    if control_mode == "pose":
        src, n = specs["pose"], 7
    elif control_mode == "top_down":
        src, n = specs["top_down"], 4
    else:
        raise InvalidConfigError(f"control mode {control_mode!r} has no Box bounds; Box modes: pose, top_down")
    cols = list(range(n if auto_release else n + 2))
    return np.asarray(src["low"], dtype=np.float32)[cols], np.asarray(src["high"], dtype=np.float32)[cols]


def action_space(config_json: str, control_mode: str, auto_release: bool, num_candidates: int, normalized: bool = False) -> spaces.Space[Any]:
    """The action space of ``control_mode`` (see :data:`CONTROL_MODES`): every action
    it contains is valid. ``normalized``: the Box modes' space is ``[-1, 1]`` in every
    element, mapped affinely onto :func:`action_bounds` (no effect on ``proposer``)."""
    if control_mode == "proposer":
        return spaces.Discrete(num_candidates)
    if control_mode not in CONTROL_MODES:
        raise InvalidConfigError(f"unknown control mode {control_mode!r}; known: {', '.join(CONTROL_MODES)}")
    low, high = action_bounds(config_json, control_mode, auto_release)
    if normalized:
        return spaces.Box(low=-1.0, high=1.0, shape=low.shape, dtype=np.float32)
    return spaces.Box(low=low, high=high, dtype=np.float32)
