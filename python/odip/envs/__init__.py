"""Gymnasium environments of the ODIP cell, registered on import."""

from __future__ import annotations

import gymnasium

from odip.envs.gor_cell import GorCellEnv
from odip.envs.vector import GorCellVectorEnv

__all__ = ["GorCellEnv", "GorCellVectorEnv", "ENV_ID"]

#: The id to pass to ``gymnasium.make`` and ``gymnasium.make_vec``.
ENV_ID = "odip/GorCell-v1"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="odip.envs.gor_cell:GorCellEnv",
        vector_entry_point="odip.envs.vector:GorCellVectorEnv",
        max_episode_steps=40,
    )
