"""odip: a simulated robot cell for Grasp-Observe-Release (GOR), as gymnasium environments.

>>> import gymnasium as gym, odip
>>> env = gym.make("odip/GorCell-v1", render_mode="rgb_array", image_size=64)

Importing :mod:`odip` registers ``odip/GorCell-v1`` (see :class:`odip.envs.GorCellEnv`).
The detectors trained by ``odip train-detector`` load with :func:`odip.detect.load`.
The main job (``odip run``: staged self-training, ablation, baselines, report) runs with
:func:`odip.run`, with a built-in or a Python grasp policy.
"""

from __future__ import annotations

from odip import detect, envs
from odip._core import __version__
from odip.envs import GorCellEnv, GorCellVectorEnv
from odip.errors import DetectorError, InvalidActionError, InvalidConfigError, OdipError, RenderError, StateError
from odip.grasp import grasp_eval
from odip.run import run

__all__ = [
    "__version__",
    "detect",
    "envs",
    "GorCellEnv",
    "GorCellVectorEnv",
    "run",
    "grasp_eval",
    "OdipError",
    "InvalidActionError",
    "InvalidConfigError",
    "StateError",
    "RenderError",
    "DetectorError",
]
