"""Gymnasium spaces mirrored from the Rust specs (``odip_env::cell::spaces``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from odip import _core
from odip.errors import InvalidConfigError

__all__ = ["observation_space", "action_space", "CONTROL_MODES", "action_fields"]

#: The named control modes and what their action is.
CONTROL_MODES = {
    "top_down": "Box [x, y, yaw, width] (+ [release_x, release_y] unless auto_release); z from the robot's depth image",
    "pose": "Box [x, y, z, qw, qx, qy, qz, width] (+ [release_x, release_y] unless auto_release): the full GOR action",
    "proposer": "Discrete(num_candidates): an index into the top-down grasp proposer's candidates",
}

_DTYPES = {"uint8": np.uint8, "float32": np.float32}


def _box(spec: dict[str, Any]) -> spaces.Box:
    shape = tuple(spec["shape"])
    dtype = _DTYPES[spec["dtype"]]
    # JSON has no infinity: serde writes unbounded limits as null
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
        return [f"action.position[{i}]" for i in range(3)] + [f"action.orientation[{i}]" for i in range(4)] + ["action.width"] + release
    if control_mode == "top_down":
        return ["action.x", "action.y", "action.yaw", "action.width"] + release
    return ["action"]


def action_space(config_json: str, control_mode: str, auto_release: bool, num_candidates: int) -> spaces.Space[Any]:
    """The action space of ``control_mode`` (see :data:`CONTROL_MODES`)."""
    specs = _core.action_specs(config_json)
    pose, top = specs["pose"], specs["top_down"]
    if control_mode == "proposer":
        return spaces.Discrete(num_candidates)
    if control_mode == "pose":
        cols = list(range(8)) if auto_release else list(range(10))
        src = pose
    elif control_mode == "top_down":
        src = {**top, "low": top["low"] + pose["low"][8:], "high": top["high"] + pose["high"][8:]}
        cols = list(range(4)) if auto_release else list(range(6))
    else:
        raise InvalidConfigError(f"unknown control mode {control_mode!r}; known: {', '.join(CONTROL_MODES)}")
    low = np.asarray(src["low"], dtype=np.float32)[cols]
    high = np.asarray(src["high"], dtype=np.float32)[cols]
    return spaces.Box(low=low, high=high, dtype=np.float32)
