"""Issue 35, item 2: every action an action space contains is one ``step`` accepts.

RL libraries sample actions from the space and clip theirs to its bounds
(Stable-Baselines3 clips to the Box), so an action space must hold no action the
cell rejects. ``odip/GorCell-v0`` did: its top-down width started at 0 (``step``
wants ``(0, 0.085]``) and its pose Box held quaternions beyond the 80 deg tilt
limit, or zero. Here 1,000 samples of each mode's space step without an error,
then every corner of the Box modes' bounds (where rounding would show), and each
observation lies in the observation space (finite bounds on depth and cloud).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import odip

#: The smallest cell that still grasps: 32 px images, one support view, piles of 2-3.
TINY = dict(image_size=32, support_views=1, support_size=16, pile_size=(2, 3))
MAX_STEPS = 40


def _step_all(env: odip.GorCellEnv, actions) -> int:
    """Steps every action (resetting when an episode ends); returns the number of resets."""
    env.reset(seed=35)
    resets, t = 0, 0
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        assert env.observation_space.contains(obs), {k: (v.min(), v.max()) for k, v in obs.items()}
        assert reward in (0.0, 1.0)
        t += 1
        if terminated or t >= MAX_STEPS:
            env.reset(seed=35 + resets + 1)
            resets, t = resets + 1, 0
    return resets


@pytest.mark.parametrize(
    "control_mode, auto_release, normalized",
    [("top_down", True, False), ("top_down", False, True), ("pose", True, False), ("pose", False, True), ("proposer", True, False)],
)
def test_1000_samples_of_each_space_step_without_error(control_mode: str, auto_release: bool, normalized: bool) -> None:
    env = odip.GorCellEnv(control_mode=control_mode, auto_release=auto_release, normalized_actions=normalized, **TINY)
    env.action_space.seed(35)
    _step_all(env, (env.action_space.sample() for _ in range(1000)))


@pytest.mark.parametrize("control_mode", ["top_down", "pose"])
@pytest.mark.parametrize("auto_release", [True, False])
def test_every_corner_of_the_bounds_steps(control_mode: str, auto_release: bool) -> None:
    env = odip.GorCellEnv(control_mode=control_mode, auto_release=auto_release, **TINY)
    box = env.action_space
    corners = [np.where(np.array(c), box.high, box.low).astype(np.float32) for c in itertools.product([0, 1], repeat=box.shape[0])]
    _step_all(env, corners)
