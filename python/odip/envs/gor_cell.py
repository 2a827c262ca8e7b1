"""``odip/GorCell-v1``: one robot cell, one Grasp-Observe-Release per step."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
from typing import Any, SupportsFloat

import gymnasium
import numpy as np

from odip import _core
from odip.envs import infos as _infos
from odip.envs import llvm_guard
from odip.envs.actions import check_action
from odip.envs.config import config_json, make_config
from odip.envs.spaces import CONTROL_MODES, action_bounds, action_space, observation_space
from odip.errors import InvalidConfigError, StateError

__all__ = ["GorCellEnv"]

ObsType = dict[str, np.ndarray]


@dataclasses.dataclass
class _Episode:
    """What reproduces the current episode: its reset and the action rows since."""

    seed: int
    category: str | None
    pile_size: int | None
    rows: list[np.ndarray]
    last_obs: ObsType


def _digest(obs: ObsType) -> str:
    """A hash of every observation array (key, dtype, shape, bytes)."""
    h = hashlib.sha256()
    for k in sorted(obs):
        a = np.ascontiguousarray(obs[k])
        h.update(f"{k}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


class GorCellEnv(gymnasium.Env[ObsType, Any]):
    """A robot cell that teaches a detector new objects by Grasp-Observe-Release.

    ## Description

    A parallel-jaw gripper picks one object out of a dense pile of one novel
    category on the N-table, shows it to a close-up camera from ``k`` wrist
    rotations (the *support* crops) and releases it on the sparse B-table,
    where the before/after depth images around the release point give a
    one-shot box label. Physics is rapier3d, rendering wgpu (headless; Mesa's
    lavapipe on machines without a GPU). The simulation runs in Rust
    (``odip._core``); this class converts and checks.

    ## Action Space

    Chosen by ``control_mode``. Every action the space contains is valid: the
    Box bounds are exactly what ``step`` accepts, so clipped or sampled actions
    never raise.

    - ``"top_down"`` (default): ``Box(4,)`` float32 ``[x, y, yaw, width]``: the
      grasp point on the N-table (m, world frame, within the reach envelope
      ``|x|, |y| <= 0.17``), the closing-axis yaw (rad, ``[-pi, pi]``) and the
      finger opening (m, ``[0.005, 0.085]``). The approach is straight down and the
      height comes from the robot's own depth image (``Cell::top_down_action``).
    - ``"pose"``: ``Box(7,)`` float32 ``[x, y, z, tilt, azimuth, yaw, width]``:
      a 6-DoF grasp (``odip_env::cell::spaces::pose_spec``): the TCP position
      (``|x|, |y| <= 0.17``, ``z`` within ``[0, 0.3]`` above the table), the
      approach axis tilted ``tilt`` rad from straight down (``[0, 80 deg]``)
      towards the horizontal direction ``azimuth`` (rad from world x towards y,
      ``[-pi, pi]``), the closing axis turned by ``yaw`` about the approach axis
      (``[-pi, pi]``; ``tilt = 0`` is the top-down grasp of that yaw) and the
      finger opening (m, ``[0.005, 0.085]``). ``info["action"]`` reports the
      pose as ``[x, y, z, qw, qx, qy, qz, width]``.
    - ``"proposer"``: ``Discrete(num_candidates)``: index ``i`` picks the
      ``i``-th best candidate of the top-down grasp proposer
      (``odip_agent::TopDownPolicy``), recomputed on each observation. When
      fewer candidates exist the index wraps (``i % m``); with none the grasp
      goes to the table centre. ``info["proposer_candidates"]`` is ``m``.

    With ``normalized_actions=True`` the Box modes take ``Box(-1, 1)`` of the
    same shape instead, mapped affinely onto the bounds above (``-1`` the
    lower bound, ``1`` the upper): what RL libraries that assume symmetric
    action spaces expect. ``proposer`` stays ``Discrete``.

    The release point: with ``auto_release=True`` (default) the cell chooses
    a free spot on the B-table from its own depth image. With
    ``auto_release=False`` the Box modes append ``[release_x, release_y]``
    (m, world, within 0.13 of the B-table centre ``(0.7, 0)``); the proposer
    mode always releases automatically.

    Invalid actions (wrong shape or dtype, NaN, out of bounds) raise
    :class:`odip.InvalidActionError` (a ``ValueError``) naming the field, and
    leave the environment unchanged.

    ## Observation Space

    A ``Dict`` mirroring the Rust ``Observation`` (``spaces.rs``), with
    ``s = image_size``, ``k = support_views``, ``ss = support_size``:

    | key | shape | dtype | meaning |
    |---|---|---|---|
    | ``udo_rgb`` | ``(s, s, 3)`` | uint8 | N-table RGB (the dense pile) |
    | ``udo_depth`` | ``(s, s)`` | float32 | N-table metric depth, m (0 = no hit), at most 1.5 (the far plane) |
    | ``cloud`` | ``(cloud_points, 3)`` | float32 | seeded fixed-size N-table cloud, world frame, m: ``x, y`` within the tray (``[-0.17, 0.17]``), ``z`` from -0.01 to below the camera (``0.45 + camera_jitter_m``) |
    | ``moa_rgb`` | ``(s, s, 3)`` | uint8 | B-table RGB: the MOA image of this step's release when it produced a label (the image ``one_shot_box`` refers to), else the B-table as it stands |
    | ``supports`` | ``(k, ss, ss, 3)`` | uint8 | support crops of this step's object (zeros without a label) |
    | ``one_shot_box`` | ``(4,)`` | float32 | one-shot box ``x0, y0, x1, y1`` in MOA pixels (zeros without a label) |
    | ``has_label`` | ``(1,)`` | uint8 | 1 when this step produced a one-shot label |

    No ground truth is in the observation. It is reachable only through
    :meth:`privileged_ground_truth`, :meth:`privileged_moa_truth` and the
    info keys ``privileged_one_shot_iou``, ``privileged_pick_box_iou`` and
    ``privileged_grasped_category``, for evaluation and dataset annotation.

    A step that produced a label also puts in its info ``release_point``
    (world x, y, z) and ``pick_box``: the grasped object's box ``x0, y0, x1,
    y1`` in the N-table image the grasp was taken from (the previous
    observation's ``udo_rgb``), found by the robot where the N-table's depth
    sank when the object left, or ``None``.

    ## Rewards

    The product of the terms in ``info["reward_terms"]``: 1 for a complete
    GOR (the object was held after the lift, came to rest on the B-table and
    got a one-shot box), else 0.

    ## Starting State

    ``reset`` drops a new pile of ``pile_size`` objects of one category
    (drawn from ``categories`` by the seed, or ``options["category"]``) into
    the N-table tray and lets it settle, scatters base objects on the
    B-table, and draws light, table texture and camera jitter
    (``randomization``), all from the seed. ``options["pile_size"]`` fixes
    the pile size.

    ## Episode End

    Terminated when the N-table's tray is empty. An object a lost grasp threw
    over a wall stays on the table, out of reach and mostly out of view; it is
    counted in ``info["objects_out_of_tray"]``, not in ``info["objects_left"]``.
    Truncated by gymnasium's
    ``TimeLimit`` after ``max_episode_steps`` (40 as registered).

    ## Arguments

    ```python
    gymnasium.make("odip/GorCell-v1", render_mode="rgb_array", control_mode="top_down",
                   auto_release=True, num_candidates=8, normalized_actions=False,
                   image_size=256, support_views=5,
                   support_size=128, categories=["cube", "can", "box", "bottle"], pile_size=None,
                   randomization=True)
    ```

    - ``render_mode``: ``"rgb_array"`` (N-table | B-table side by side) or ``None``.
    - ``control_mode``, ``auto_release``, ``num_candidates``, ``normalized_actions``:
      see Action Space.
    - Every other keyword sets the Rust ``CellConfig`` field of its name:
      ``image_size`` (32-2048), ``focal_256``, ``support_views`` (``k``, 1-16),
      ``support_size``, ``categories`` (names), ``pile_size`` (``(lo, hi)``,
      ``None`` = each category's dense range), ``distractors``,
      ``base_objects``, ``cloud_points``, ``clear_released``,
      ``randomization`` (``True``, ``False`` or a dict of ``light``,
      ``table``, ``camera``, ``camera_jitter_m``), ``physics``, ``gripper``
      (dicts). An unknown keyword raises :class:`odip.InvalidConfigError`.

    The env pickles (multiprocessing, ``AsyncVectorEnv(context="spawn")``, Ray)
    as these arguments, its random generators and the current episode's reset
    and actions. Unpickling re-creates the cell and replays the episode (as long
    as its steps took) and raises :class:`odip.StateError` if the replay does not
    end in the pickled observation. In a freshly spawned process use
    ``gymnasium.make("odip:odip/GorCell-v1", ...)``, which imports odip first.

    ## Version History

    - v1: every action of the spaces is valid: ``pose`` takes ``[x, y, z, tilt,
      azimuth, yaw, width]`` instead of a quaternion (whose samples were often
      rejected), the width starts at 0.005 m instead of 0 (which ``step``
      rejected); ``normalized_actions``; finite bounds of ``udo_depth`` and
      ``cloud``.
    - v0: initial version. An episode ends when the tray is empty: objects
      thrown out of it do not keep it going until truncation.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        render_mode: str | None = None,
        control_mode: str = "top_down",
        auto_release: bool = True,
        num_candidates: int = 8,
        normalized_actions: bool = False,
        **config: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidConfigError(f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}")
        if control_mode not in CONTROL_MODES:
            raise InvalidConfigError(f"unknown control_mode {control_mode!r}; known: {', '.join(CONTROL_MODES)}")
        if not (isinstance(num_candidates, int) and 1 <= num_candidates <= 64):
            raise InvalidConfigError(f"num_candidates = {num_candidates!r} must be an int within 1..=64")
        # what pickling keeps: the arguments, not the cell (see __getstate__)
        self._init_args = dict(
            render_mode=render_mode,
            control_mode=control_mode,
            auto_release=auto_release,
            num_candidates=num_candidates,
            normalized_actions=normalized_actions,
            **copy.deepcopy(config),
        )
        self._episode: _Episode | None = None
        self.render_mode = render_mode
        self.control_mode = control_mode
        self.auto_release = bool(auto_release)
        self.config = make_config(**config)
        text = config_json(self.config)
        self._cell: _core.Cell | None = _core.Cell(text, num_candidates if control_mode == "proposer" else None)
        llvm_guard.guard()
        self.observation_space = observation_space(text)
        self.normalized_actions = bool(normalized_actions)
        self.action_space = action_space(text, control_mode, self.auto_release, num_candidates, self.normalized_actions)
        self._bounds = action_bounds(text, control_mode, self.auto_release) if self.normalized_actions and control_mode != "proposer" else None

    def _require_cell(self) -> _core.Cell:
        if self._cell is None:
            raise StateError("the environment is closed")
        return self._cell

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[ObsType, dict[str, Any]]:
        """Starts an episode. ``options``: ``category`` (a name) and ``pile_size`` (an int)."""
        super().reset(seed=seed)
        options = dict(options or {})
        category = options.pop("category", None)
        pile_size = options.pop("pile_size", None)
        if options:
            raise InvalidConfigError(f"unknown reset options {sorted(options)}; known: category, pile_size")
        cell_seed = seed if seed is not None else int(self.np_random.integers(2**63))
        if cell_seed < 0:
            raise InvalidConfigError(f"seed = {seed} must be non-negative")
        obs, info = self._require_cell().reset(cell_seed, category, pile_size)
        self._episode = _Episode(cell_seed, category, pile_size, [], obs)
        return obs, info

    def step(self, action: Any) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """One Grasp-Observe-Release; see the class docstring for the action."""
        cell = self._require_cell()
        row = check_action(action, self.action_space, self.control_mode, self.auto_release, bounds=self._bounds)
        if self.control_mode == "proposer":
            info_m = len(cell.candidates()[1])
        obs, reward, terminated, truncated, info = cell.step(self.control_mode, row)
        if self._episode is not None:
            self._episode.rows.append(row)
            self._episode.last_obs = obs
        info = _infos.step_info(info)
        if self.control_mode == "proposer":
            info["proposer_candidates"] = info_m
        return obs, float(reward), bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """The N-table and B-table images side by side, ``(s, 2s + 4, 3)`` uint8."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; use render_mode='rgb_array'")
            return None
        return self._require_cell().render_composite()

    def grasp_candidates(self) -> tuple[np.ndarray, np.ndarray]:
        """The proposer's candidates for the current observation (``proposer`` mode):
        ``(actions (m, 8) [x y z qw qx qy qz width], scores (m,))``, best first."""
        return self._require_cell().candidates()

    def privileged_ground_truth(self, table: str = "n") -> dict[str, Any]:
        """PRIVILEGED: ground truth of the current image of ``table`` (``"n"`` or ``"b"``).

        For evaluation and dataset annotation only, never for a policy. A dict
        with ``table``, ``width``, ``height``, ``instances`` (``instance_id``,
        ``category``, ``tight_box``, ``amodal_box``, ``visibility``,
        ``visible_pixels``, ``heavily_occluded``) and ``mask`` (``(h, w)``
        uint32 instance ids, 0 = background).
        """
        return self._require_cell().privileged_ground_truth(table)

    def privileged_moa_truth(self) -> dict[str, Any] | None:
        """PRIVILEGED: ground truth of the MOA image of the last release (the released
        object included), or ``None`` before the first release. Evaluation only."""
        return self._require_cell().privileged_moa_truth()

    def __getstate__(self) -> dict[str, Any]:
        """Pickles as the constructor's arguments, the random generators and the
        current episode's reset and actions, never the cell itself."""
        ep = self._episode
        return {
            "format": 1,
            "args": self._init_args,
            "spec": self.spec,
            "closed": self._cell is None,
            "np_random": self._np_random,
            "np_random_seed": self._np_random_seed,
            "action_space": self.action_space,
            "episode": None if ep is None else (ep.seed, ep.category, ep.pile_size, [r.copy() for r in ep.rows], _digest(ep.last_obs)),
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Re-creates the cell from the arguments and, mid-episode, replays the
        episode's reset and actions (as long as the steps took); raises
        :class:`odip.StateError` if the replay does not end in the pickled
        observation (another odip build, say)."""
        if state.get("format") != 1:
            raise StateError(f"cannot unpickle a GorCellEnv of format {state.get('format')!r}; this odip reads format 1")
        self.__init__(**state["args"])  # type: ignore[misc]
        self.spec = state["spec"]
        self._np_random, self._np_random_seed = state["np_random"], state["np_random_seed"]
        self.action_space = state["action_space"]
        if state["episode"] is not None:
            seed, category, pile_size, rows, digest = state["episode"]
            cell = self._require_cell()
            obs, _ = cell.reset(seed, category, pile_size)
            for row in rows:
                obs = cell.step(self.control_mode, row)[0]
            if _digest(obs) != digest:
                raise StateError(
                    f"unpickling a GorCellEnv mid-episode replayed its reset (seed {seed}) and {len(rows)} steps, "
                    "but the observation differs from the pickled one: the cell behaves differently here "
                    "(another odip version or machine?); pickle it right after reset instead"
                )
            self._episode = _Episode(seed, category, pile_size, list(rows), obs)
        if state["closed"]:
            self.close()

    def close(self) -> None:
        """Frees the cell and its renderer; calling it again is harmless."""
        self._cell = None
        super().close()
