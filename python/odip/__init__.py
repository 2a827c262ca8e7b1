"""odip: a simulated robot cell for Grasp-Observe-Release (GOR), as gymnasium environments.

>>> import gymnasium as gym, odip
>>> env = gym.make("odip/GorCell-v0", render_mode="rgb_array", image_size=64)

Importing :mod:`odip` registers ``odip/GorCell-v0`` (see :class:`odip.envs.GorCellEnv`).
The detectors trained by ``odip train-detector`` load with :func:`odip.detect.load`.
"""

from __future__ import annotations

from odip import detect, envs
from odip._core import __version__
from odip.envs import GorCellEnv, GorCellVectorEnv
from odip.errors import DetectorError, InvalidActionError, InvalidConfigError, OdipError, RenderError, StateError

__all__ = [
    "__version__",
    "detect",
    "envs",
    "GorCellEnv",
    "GorCellVectorEnv",
    "OdipError",
    "InvalidActionError",
    "InvalidConfigError",
    "StateError",
    "RenderError",
    "DetectorError",
]
