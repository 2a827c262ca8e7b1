"""Bad actions: a ``ValueError`` naming the field, and the cell unchanged (``odip.envs.actions``)."""

from __future__ import annotations

import numpy as np
import pytest

import odip
from conftest import SMALL, assert_obs_equal

GOOD = np.array([0.01, -0.02, 0.3, 0.06], dtype=np.float32)


@pytest.mark.parametrize(
    "action, field, message",
    [
        (np.array([np.nan, 0.0, 0.0, 0.05], dtype=np.float32), "action.x", "not a finite"),
        (np.array([0.0, 0.5, 0.0, 0.05], dtype=np.float32), "action.y", "outside the action space"),
        (np.array([0.0, 0.0, 4.0, 0.05], dtype=np.float32), "action.yaw", "outside the action space"),
        (np.array([0.0, 0.0, 0.0, 0.0], dtype=np.float32), "action.width", r"within \(0"),  # inside the Box, rejected by the cell
        (np.zeros(5, dtype=np.float32), "action", r"shape must be \(4,\)"),
        (np.array([0, 0, 0, 1]), "action", "dtype must be floating"),
        ("abcd", "action", "dtype"),
    ],
)
def test_bad_top_down_action_names_field_and_changes_nothing(action, field: str, message: str) -> None:
    env = odip.GorCellEnv(**SMALL)
    env.reset(seed=3)
    with pytest.raises(ValueError, match=message) as e:
        env.step(action)
    assert isinstance(e.value, odip.InvalidActionError) and e.value.field == field
    assert field in str(e.value)
    after = env.step(GOOD)
    fresh = odip.GorCellEnv(**SMALL)
    fresh.reset(seed=3)
    expected = fresh.step(GOOD)
    assert_obs_equal(after[0], expected[0])
    assert after[1:] == expected[1:]


def test_pose_beyond_the_tilt_limit_is_rejected_by_the_cell() -> None:
    env = odip.GorCellEnv(control_mode="pose", **SMALL)
    obs0, _ = env.reset(seed=1)
    level = np.array([0.0, 0.0, 0.05, 1.0, 0.0, 0.0, 0.0, 0.05], dtype=np.float32)  # identity: approach straight up
    with pytest.raises(odip.InvalidActionError, match="deg from straight down") as e:
        env.step(level)
    assert e.value.field == "action.orientation"
    down = np.array([0.0, 0.0, 0.02, 0.0, 1.0, 0.0, 0.0, 0.05], dtype=np.float32)
    obs, *_ = env.step(down)
    assert env.observation_space.contains(obs)


def test_release_point_outside_the_b_table_region() -> None:
    env = odip.GorCellEnv(auto_release=False, **SMALL)
    env.reset(seed=1)
    with pytest.raises(ValueError) as e:
        env.step(np.array([0.0, 0.0, 0.0, 0.05, 0.2, 0.0], dtype=np.float32))
    assert e.value.field == "action.release[0]"


@pytest.mark.parametrize("action, message", [(8, "outside Discrete"), (-1, "outside Discrete"), (1.5, "integer index"), (np.array([1, 2]), "one integer")])
def test_bad_proposer_index(action, message: str) -> None:
    env = odip.GorCellEnv(control_mode="proposer", **SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    env.step(np.int64(7))  # an index of the space always works (it wraps when fewer candidates exist)
