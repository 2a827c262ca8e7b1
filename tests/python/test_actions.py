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
        (np.array([0.0, 0.0, 0.0, 0.0], dtype=np.float32), "action.width", "outside the action space"),  # v0's Box held 0, which the cell rejects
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


def test_pose_beyond_the_tilt_limit_is_outside_the_space() -> None:
    env = odip.GorCellEnv(control_mode="pose", **SMALL)
    env.reset(seed=1)
    level = np.array([0.0, 0.0, 0.05, np.radians(81), 0.0, 0.0, 0.05], dtype=np.float32)  # 1 deg past the 80 deg limit
    with pytest.raises(odip.InvalidActionError, match="outside the action space") as e:
        env.step(level)
    assert e.value.field == "action.tilt"
    limit = np.array([0.0, 0.0, 0.02, np.radians(80), 2.0, -1.0, 0.05], dtype=np.float32)
    obs, *_, info = env.step(limit)
    assert env.observation_space.contains(obs)
    # info["action"] is the pose as a quaternion: its approach axis is 80 deg from straight down
    w, x, y, z = info["action"][3:7]
    approach_z = 1 - 2 * (x * x + y * y)  # (R e_z).z of the unit quaternion
    assert np.degrees(np.arccos(-approach_z)) == pytest.approx(80, abs=1e-3)


def test_normalized_actions_map_onto_the_bounds() -> None:
    raw = odip.GorCellEnv(control_mode="pose", auto_release=False, **SMALL)
    norm = odip.GorCellEnv(control_mode="pose", auto_release=False, normalized_actions=True, **SMALL)
    low, high = (b.astype(np.float64) for b in (raw.action_space.low, raw.action_space.high))
    for u in (-np.ones(9), np.ones(9), np.zeros(9), np.linspace(-1, 1, 9)):
        a = (low + (u + 1) * 0.5 * (high - low)).astype(np.float32)
        if abs(u).max() == 1 and (u == u[0]).all():
            np.testing.assert_array_equal(a, raw.action_space.low if u[0] < 0 else raw.action_space.high)
        for env in (raw, norm):
            env.reset(seed=2)
        want = raw.step(a)
        got = norm.step(u.astype(np.float32))
        assert got[4]["action"] == want[4]["action"]
        assert_obs_equal(got[0], want[0])
    with pytest.raises(odip.InvalidActionError, match="outside the normalised action space") as e:
        norm.step(np.full(9, 1.5, dtype=np.float32))
    assert e.value.field == "action.position[0]"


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
