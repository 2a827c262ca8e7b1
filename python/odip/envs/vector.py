"""The native vector env: ``n`` cells stepped on Rust threads with the GIL released."""

from __future__ import annotations

import copy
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
from odip.envs.gor_cell import _digest
from odip.envs.spaces import CONTROL_MODES, action_bounds, action_space, observation_space
from odip.errors import InvalidConfigError, StateError

__all__ = ["GorCellVectorEnv"]

#: Steps since the last ``reset`` up to which a vector env still pickles (each is
#: replayed on unpickling; an RL loop that never resets explicitly would grow without end).
MAX_REPLAY_CALLS = 4096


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

    Pickles as its constructor's arguments, its random generator and what the cells
    were given since the last ``reset`` (the reset, each step's actions and the
    autoresets' seeds); unpickling re-creates the cells and replays that, and raises
    :class:`odip.StateError` if the replay does not end in the pickled observations.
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
        # what pickling keeps: the arguments and the calls since the last reset, not the cells
        self._init_args = dict(
            num_envs=num_envs,
            render_mode=render_mode,
            control_mode=control_mode,
            auto_release=auto_release,
            num_candidates=num_candidates,
            normalized_actions=normalized_actions,
            max_episode_steps=max_episode_steps,
            **copy.deepcopy(config),
        )
        self._calls: list[tuple[list[Any], np.ndarray]] | None = []
        # the observations the cells ended in, hashed only when pickled (as GorCellEnv does)
        self._last_obs: dict[str, np.ndarray] | None = None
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
        resets = [(s, category, pile) for s in seeds]
        obs, _, _, _, infos = cells.run(resets, self.control_mode, zeros)
        self._autoreset[:] = False
        self._started = True
        self._calls = [(resets, zeros)]
        self._last_obs = obs
        return obs, _infos.stack_infos(infos)

    def step(self, actions: Any) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every sub-env (or resets those whose episode ended last step)."""
        cells = self._require()
        if not self._started:
            raise StateError("step called before reset")
        rows = check_actions(actions, self.single_action_space, self.num_envs, self.control_mode, self.auto_release, self._bounds)
        resets = [(self._seed(), None, None) if done else None for done in self._autoreset]
        obs, rewards, terminated, truncated, infos = cells.run(resets, self.control_mode, rows)
        if self._calls is not None:
            self._calls.append((resets, np.array(rows, copy=True)))
            self._last_obs = obs
            if len(self._calls) > MAX_REPLAY_CALLS:
                self._calls = None  # too long to replay: pickling now raises until the next reset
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

    def __getstate__(self) -> dict[str, Any]:
        """The constructor's arguments, the random generator, and the cells' calls since
        the last reset with a hash of the observations they ended in."""
        if self._calls is None:
            raise StateError(
                f"this GorCellVectorEnv has stepped more than {MAX_REPLAY_CALLS} times since its last reset, "
                "too many to replay on unpickling; pickle it before stepping or after a reset"
            )
        return {
            "format": 1,
            "args": self._init_args,
            "spec": self.spec,
            "closed": self._cells is None,
            "np_random": self._np_random,
            "np_random_seed": self._np_random_seed,
            "action_space": self.action_space,
            "single_action_space": self.single_action_space,
            "started": self._started,
            "autoreset": self._autoreset.copy(),
            "calls": [(list(r), a.copy()) for r, a in self._calls],
            "digest": None if self._last_obs is None else _digest(self._last_obs),
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Re-creates the cells and replays the calls since the last reset."""
        if state.get("format") != 1:
            raise StateError(f"cannot unpickle a GorCellVectorEnv of format {state.get('format')!r}; this odip reads format 1")
        self.__init__(**state["args"])  # type: ignore[misc]
        self.spec = state["spec"]
        self._np_random, self._np_random_seed = state["np_random"], state["np_random_seed"]
        self.action_space, self.single_action_space = state["action_space"], state["single_action_space"]
        if state["calls"] and not state["closed"]:
            cells = self._require()
            for resets, rows in state["calls"]:
                obs = cells.run(resets, self.control_mode, rows)[0]
            if _digest(obs) != state["digest"]:
                raise StateError(
                    f"unpickling a GorCellVectorEnv replayed its reset and {len(state['calls']) - 1} steps, but the "
                    "observations differ from the pickled ones: the cells behave differently here "
                    "(another odip version or machine?); pickle it right after reset instead"
                )
            self._calls, self._last_obs = state["calls"], obs
        self._started, self._autoreset = state["started"], state["autoreset"]
        if state["closed"]:
            self.close()
