"""odip: a simulated robot cell for Grasp-Observe-Release (GOR), as gymnasium environments.

>>> import gymnasium as gym, odip
>>> env = gym.make("odip/GorCell-v0", render_mode="rgb_array", image_size=64)

Importing :mod:`odip` registers ``odip/GorCell-v0`` (see :class:`odip.envs.GorCellEnv`).
"""

from __future__ import annotations

from odip import envs
from odip._core import __version__
from odip.envs import GorCellEnv, GorCellVectorEnv
from odip.errors import InvalidActionError, InvalidConfigError, OdipError, RenderError, StateError

__all__ = [
    "__version__",
    "envs",
    "GorCellEnv",
    "GorCellVectorEnv",
    "OdipError",
    "InvalidActionError",
    "InvalidConfigError",
    "StateError",
    "RenderError",
]
