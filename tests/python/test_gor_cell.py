"""The gymnasium contract of ``odip/GorCell-v1`` (``odip.envs.gor_cell``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import odip
from conftest import SMALL, assert_obs_equal


@pytest.mark.parametrize("control_mode", ["top_down", "proposer"])
def test_check_env_passes_with_render_check(control_mode: str) -> None:
    env = gym.make("odip/GorCell-v1", render_mode="rgb_array", control_mode=control_mode, **SMALL)
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_check_env_passes_with_release_points() -> None:
    env = gym.make("odip/GorCell-v1", render_mode="rgb_array", auto_release=False, **SMALL)
    assert env.action_space.shape == (6,)
    check_env(env.unwrapped, skip_render_check=False)


def test_spaces_mirror_the_rust_specs() -> None:
    env = odip.GorCellEnv(**SMALL)
    sp = env.observation_space
    assert set(sp.spaces) == {"udo_rgb", "udo_depth", "cloud", "moa_rgb", "supports", "one_shot_box", "has_label"}
    assert sp["udo_rgb"].shape == (64, 64, 3) and sp["udo_rgb"].dtype == np.uint8
    assert sp["udo_depth"].shape == (64, 64) and sp["udo_depth"].dtype == np.float32
    assert sp["cloud"].shape == (2048, 3) and sp["cloud"].dtype == np.float32
    assert sp["supports"].shape == (2, 32, 32, 3)
    assert sp["one_shot_box"].high.max() == 64
    # finite where the physics bounds them: depth to the far plane, the cloud inside the tray, below the camera
    assert sp["udo_depth"].low.min() == 0 and sp["udo_depth"].high.max() == np.float32(1.5)
    np.testing.assert_allclose(sp["cloud"].low[0], [-0.17, -0.17, -0.01], rtol=1e-6)
    np.testing.assert_allclose(sp["cloud"].high[0], [0.17, 0.17, 0.46], rtol=1e-6)  # 0.45 m + 0.01 m of camera jitter
    assert all(np.isfinite(s.low).all() and np.isfinite(s.high).all() for s in sp.spaces.values())
    # top-down mode: x, y within the reach envelope (tray half side 0.17 m), yaw, width from 5 mm to 0.085 m
    np.testing.assert_allclose(env.action_space.low, [-0.17, -0.17, -np.pi, 0.005], rtol=1e-6)
    np.testing.assert_allclose(env.action_space.high, [0.17, 0.17, np.pi, 0.085], rtol=1e-6)
    # pose mode: x, y, z, tilt up to 80 deg, azimuth, yaw, width
    pose = odip.GorCellEnv(control_mode="pose", **SMALL).action_space
    np.testing.assert_allclose(pose.low, [-0.17, -0.17, 0.0, 0.0, -np.pi, -np.pi, 0.005], rtol=1e-6)
    np.testing.assert_allclose(pose.high, [0.17, 0.17, 0.3, np.radians(80), np.pi, np.pi, 0.085], rtol=1e-6)
    assert odip.GorCellEnv(control_mode="pose", auto_release=False, **SMALL).action_space.shape == (9,)
    normalized = odip.GorCellEnv(control_mode="pose", normalized_actions=True, **SMALL).action_space
    assert normalized == gym.spaces.Box(-1.0, 1.0, shape=(7,), dtype=np.float32)
    assert odip.GorCellEnv(control_mode="proposer", num_candidates=5, **SMALL).action_space == gym.spaces.Discrete(5)


def test_arrays_are_numpy_of_declared_dtypes_and_in_space() -> None:
    env = odip.GorCellEnv(**SMALL)
    obs, _ = env.reset(seed=4)
    for k, v in obs.items():
        assert isinstance(v, np.ndarray) and v.dtype == env.observation_space[k].dtype, k
    assert np.isfinite(obs["cloud"]).all()
    assert env.observation_space.contains(obs)


def test_seeded_reset_and_steps_reproduce() -> None:
    def run() -> list:
        env = odip.GorCellEnv(**SMALL)
        env.action_space.seed(1)
        out = [env.reset(seed=11)]
        out += [env.step(env.action_space.sample()) for _ in range(3)]
        return out

    a, b = run(), run()
    for x, y in zip(a, b):
        assert_obs_equal(x[0], y[0])
        assert x[1:] == y[1:]


def test_ground_truth_only_through_privileged_accessors() -> None:
    env = gym.make("odip/GorCell-v1", control_mode="proposer", **SMALL)
    obs, info = env.reset(seed=0)
    assert not any("truth" in k or "mask" in k or "instance" in k for k in obs)
    gt = env.unwrapped.privileged_ground_truth("n")
    assert gt["table"] == "n" and gt["mask"].shape == (64, 64) and gt["mask"].dtype == np.uint32
    assert len(gt["instances"]) == info["pile_size"]
    assert env.unwrapped.privileged_moa_truth() is None
    _, _, _, _, info = env.step(0)
    assert "privileged_one_shot_iou" in info and "one_shot_iou" not in info
    assert "privileged_pick_box_iou" in info and "pick_box_iou" not in info
    assert "privileged_grasped_category" in info and "grasped_category" not in info
    with pytest.raises(ValueError, match="table"):
        env.unwrapped.privileged_ground_truth("x")


def test_a_labelled_step_fills_supports_box_and_moa_image() -> None:
    # cans stand above the tray walls, so the top-down proposer's first candidate is on a can
    # (seed 0: steps 1 and 2 are labelled, measured)
    env = odip.GorCellEnv(image_size=96, support_views=2, support_size=48, pile_size=(4, 5), categories=["can"], control_mode="proposer")
    obs, _ = env.reset(seed=0)
    assert obs["has_label"][0] == 0 and not obs["supports"].any()
    misses = 0
    for _ in range(6):
        obs, reward, _, _, info = env.step(misses % 8)
        misses = 0 if info["grasp_success"] else misses + 1
        if obs["has_label"][0]:
            break
    assert obs["has_label"][0] == 1 and reward == 1.0
    x0, y0, x1, y1 = obs["one_shot_box"]
    assert 0 <= x0 < x1 <= 96 and 0 <= y0 < y1 <= 96
    assert obs["supports"].any()
    assert info["privileged_one_shot_iou"] > 0.3  # the box is on the released object (in the MOA image shown)
    # the picked object left the tray; none was thrown out of it
    assert info["objects_out_of_tray"] == 0 and 3 <= info["objects_left"] <= 4
    # the pick box: the same object in the N-table image the grasp was taken from
    px0, py0, px1, py1 = info["pick_box"]
    assert 0 <= px0 < px1 <= 96 and 0 <= py0 < py1 <= 96
    assert info["privileged_pick_box_iou"] > 0.3


def test_render_is_the_composite_view() -> None:
    env = gym.make("odip/GorCell-v1", render_mode="rgb_array", **SMALL)
    obs, _ = env.reset(seed=2)
    frame = env.render()
    assert frame.shape == (64, 132, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame[:, :64], obs["udo_rgb"])
    np.testing.assert_array_equal(frame[:, 68:], obs["moa_rgb"])


def test_make_kwargs_configure_the_cell() -> None:
    env = gym.make("odip/GorCell-v1", categories=["can"], pile_size=(5, 5), randomization=False, image_size=48, support_views=1, support_size=16)
    obs, info = env.reset(seed=0)
    assert info["category"] == "can" and info["pile_size"] == 5
    assert obs["udo_rgb"].shape == (48, 48, 3) and obs["supports"].shape == (1, 16, 16, 3)
    _, info = env.reset(seed=0, options={"category": "cube", "pile_size": 2})
    assert info["category"] == "cube" and info["pile_size"] == 2


@pytest.mark.parametrize(
    "kwargs, field",
    [({"image_size": 8}, "config.image_size"), ({"no_such_key": 1}, None), ({"categories": ["teapot"]}, None), ({"control_mode": "joint"}, None)],
)
def test_bad_config_raises_invalid_config_error(kwargs: dict, field: str | None) -> None:
    with pytest.raises(odip.InvalidConfigError) as e:
        odip.GorCellEnv(**kwargs)
    assert isinstance(e.value, ValueError) and isinstance(e.value, odip.OdipError)
    if field:
        assert e.value.field == field and field in str(e.value)


def test_step_before_reset_and_close_twice() -> None:
    env = odip.GorCellEnv(**SMALL)
    with pytest.raises(odip.StateError, match="reset"):
        env.step(np.zeros(4, dtype=np.float32) + 0.01)
    env.close()
    env.close()
