"""The native vector env: ``n`` cells stepped on Rust threads with the GIL released."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from odip import _core
from odip.envs import infos as _infos
from odip.envs import llvm_guard
from odip.envs.actions import check_actions
from odip.envs.config import config_json, make_config
from odip.envs.spaces import CONTROL_MODES, action_bounds, action_space, observation_space
from odip.errors import InvalidConfigError, StateError

__all__ = ["GorCellVectorEnv"]


class GorCellVectorEnv(VectorEnv):
    """``num_envs`` GOR cells (see :class:`odip.envs.GorCellEnv`) in one process,
    each step run on ``num_envs`` Rust threads with the GIL released.

    What ``gymnasium.make_vec("odip/GorCell-v1", num_envs=n)`` returns (the
    registered ``vector_entry_point``). Takes the keywords of ``GorCellEnv``
    plus ``max_episode_steps`` (truncation inside the cells; 40 as registered).

    Autoreset is ``AutoresetMode.NEXT_STEP``, like gymnasium's own vector
    envs: the step that ends a sub-env's episode returns its last observation;
    the next ``step`` ignores that sub-env's action, resets it (with a seed
    drawn from this env's ``np_random``) and returns the new first
    observation with reward 0, ``terminated = truncated = False`` and the
    reset info.

    ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i``; a list seeds each.
    Infos follow gymnasium's layout (``info[k]`` array, ``info["_k"]`` mask).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        render_mode: str | None = None,
        control_mode: str = "top_down",
        auto_release: bool = True,
        num_candidates: int = 8,
        normalized_actions: bool = False,
        max_episode_steps: int | None = None,
        **config: Any,
    ) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise InvalidConfigError(f"num_envs = {num_envs!r} must be a positive int")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidConfigError(f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}")
        if control_mode not in CONTROL_MODES:
            raise InvalidConfigError(f"unknown control_mode {control_mode!r}; known: {', '.join(CONTROL_MODES)}")
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.control_mode = control_mode
        self.auto_release = bool(auto_release)
        self.config = make_config(max_steps=max_episode_steps, **config)
        text = config_json(self.config)
        self._cells: _core.CellVec | None = _core.CellVec(num_envs, text, num_candidates if control_mode == "proposer" else None)
        llvm_guard.guard()
        self.single_observation_space = observation_space(text)
        self.normalized_actions = bool(normalized_actions)
        self.single_action_space = action_space(text, control_mode, self.auto_release, num_candidates, self.normalized_actions)
        self._bounds = action_bounds(text, control_mode, self.auto_release) if self.normalized_actions and control_mode != "proposer" else None
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._width = 1 if control_mode == "proposer" else int(np.prod(self.single_action_space.shape))
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._started = False

    def _require(self) -> _core.CellVec:
        if self._cells is None:
            raise StateError("the vector environment is closed")
        return self._cells

    def _seed(self) -> int:
        return int(self.np_random.integers(2**63))

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Resets every sub-env. ``options``: ``category`` and ``pile_size`` for all."""
        cells = self._require()
        if isinstance(seed, (list, tuple)):
            if len(seed) != self.num_envs:
                raise InvalidConfigError(f"{len(seed)} seeds for {self.num_envs} sub-environments")
            seeds = [int(s) if s is not None else None for s in seed]
            self._np_random, self._np_random_seed = seeding.np_random(seeds[0])
        else:
            if seed is not None:
                self._np_random, self._np_random_seed = seeding.np_random(seed)
            seeds = [seed + i if seed is not None else None for i in range(self.num_envs)]
        seeds = [s if s is not None else self._seed() for s in seeds]
        options = dict(options or {})
        category, pile = options.pop("category", None), options.pop("pile_size", None)
        if options:
            raise InvalidConfigError(f"unknown reset options {sorted(options)}; known: category, pile_size")
        if any(s < 0 for s in seeds):
            raise InvalidConfigError(f"seeds {seeds} must be non-negative")
        zeros = np.zeros((self.num_envs, self._width))
        obs, _, _, _, infos = cells.run([(s, category, pile) for s in seeds], self.control_mode, zeros)
        self._autoreset[:] = False
        self._started = True
        return obs, _infos.stack_infos(infos)

    def step(self, actions: Any) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every sub-env (or resets those whose episode ended last step)."""
        cells = self._require()
        if not self._started:
            raise StateError("step called before reset")
        rows = check_actions(actions, self.single_action_space, self.num_envs, self.control_mode, self.auto_release, self._bounds)
        resets = [(self._seed(), None, None) if done else None for done in self._autoreset]
        obs, rewards, terminated, truncated, infos = cells.run(resets, self.control_mode, rows)
        infos = [info if resets[i] is not None else _infos.step_info(info) for i, info in enumerate(infos)]
        rewards = rewards.astype(np.float64)
        self._autoreset = terminated | truncated
        return obs, rewards, terminated, truncated, _infos.stack_infos(infos)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Each sub-env's composite view (``rgb_array``), as a tuple."""
        if self.render_mode is None:
            return None
        cells = self._require()
        return tuple(cells.render_composite(i) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        self._cells = None
