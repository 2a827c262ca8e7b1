"""The native vector env (``odip.envs.vector``): batching, parity with single cells, NEXT_STEP autoreset."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

import odip
from conftest import SMALL, assert_obs_equal

ACTIONS = np.array([[0.01, -0.02, 0.3, 0.06], [-0.05, 0.04, -1.0, 0.05]], dtype=np.float32)


def test_make_vec_returns_the_native_vector_env() -> None:
    envs = gym.make_vec("odip/GorCell-v1", num_envs=2, vectorization_mode="vector_entry_point", **SMALL)
    assert isinstance(envs, odip.GorCellVectorEnv) and isinstance(envs, VectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.num_envs == 2 and envs.single_action_space.shape == (4,) and envs.action_space.shape == (2, 4)
    obs, info = envs.reset(seed=5)
    assert envs.observation_space.contains(obs)
    assert info["seed"].tolist() == [5, 6] and info["_seed"].all()
    envs.close()


def test_sub_envs_match_single_envs_with_the_same_seeds() -> None:
    envs = odip.GorCellVectorEnv(num_envs=2, **SMALL)
    vobs, _ = envs.reset(seed=20)
    vstep = envs.step(ACTIONS)
    for i in range(2):
        env = odip.GorCellEnv(**SMALL)
        obs, _ = env.reset(seed=20 + i)
        assert_obs_equal({k: v[i] for k, v in vobs.items()}, obs)
        obs, reward, term, trunc, info = env.step(ACTIONS[i])
        assert_obs_equal({k: v[i] for k, v in vstep[0].items()}, obs)
        assert vstep[1][i] == reward and vstep[2][i] == term and vstep[3][i] == trunc
        assert vstep[4]["objects_left"][i] == info["objects_left"]


def test_next_step_autoreset() -> None:
    envs = odip.GorCellVectorEnv(num_envs=2, max_episode_steps=2, **SMALL)
    envs.reset(seed=0)
    _, _, term, trunc, _ = envs.step(ACTIONS)
    assert not trunc.any()
    last, _, term, trunc, info = envs.step(ACTIONS)
    assert trunc.all() and not term.any() and info["step"].tolist() == [2, 2]
    # the next step ignores the actions, resets both sub-envs and returns their first observation
    obs, reward, term, trunc, info = envs.step(np.full((2, 4), np.float32(0.0)) + ACTIONS)
    assert reward.tolist() == [0.0, 0.0] and not term.any() and not trunc.any()
    assert "seed" in info and "settled" in info and "step" not in info
    assert obs["has_label"].sum() == 0 and not obs["supports"].any()
    single = odip.GorCellEnv(**SMALL)
    first, _ = single.reset(seed=int(info["seed"][0]))
    assert_obs_equal({k: v[0] for k, v in obs.items()}, first)
    _, _, _, _, info = envs.step(ACTIONS)
    assert info["step"].tolist() == [1, 1]


def test_bad_batch_names_the_sub_env_and_changes_nothing() -> None:
    envs = odip.GorCellVectorEnv(num_envs=2, **SMALL)
    envs.reset(seed=1)
    bad = ACTIONS.copy()
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="sub-environment 1") as e:
        envs.step(bad)
    assert e.value.field == "action.width" and e.value.env_index == 1
    with pytest.raises(odip.InvalidActionError, match="shape"):
        envs.step(ACTIONS[0])
    zero_width = ACTIONS.copy()
    zero_width[0, 3] = 0.0  # inside the Box, rejected by the cell before any cell moves
    with pytest.raises(odip.InvalidActionError) as e:
        envs.step(zero_width)
    assert e.value.env_index == 0
    _, _, _, _, info = envs.step(ACTIONS)
    assert info["step"].tolist() == [1, 1]


def test_proposer_mode_and_render() -> None:
    envs = gym.make_vec("odip/GorCell-v1", num_envs=2, control_mode="proposer", render_mode="rgb_array", **SMALL)
    envs.reset(seed=0)
    envs.step(np.array([0, 3]))
    frames = envs.render()
    assert len(frames) == 2 and frames[0].shape == (64, 132, 3)
    envs.close()
