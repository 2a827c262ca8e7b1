"""Issue 35, item 3: ``GorCellEnv``, ``GorCellVectorEnv`` and ``odip.detect.Detector``
pickle, for multiprocessing, spawn-based vector envs and Ray.

An env pickles as its constructor's arguments, its random generators and the
current episode's reset and actions (the vector env: the calls since its last
reset); unpickling re-creates the cell and replays them, and checks that the
replay ends in the pickled observation. A detector pickles as its checkpoint's bytes.
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import pickle
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import odip
from conftest import SMALL, assert_obs_equal

ROOT = Path(__file__).resolve().parents[2]
ACTION = np.array([0.01, -0.02, 0.3, 0.06], dtype=np.float32)


def _steps(env, n: int) -> list:
    return [env.step(ACTION) for _ in range(n)]


def _assert_steps_equal(a: list, b: list) -> None:
    for x, y in zip(a, b, strict=True):
        assert_obs_equal(x[0], y[0])
        assert x[1:4] == y[1:4]


def test_a_fresh_env_pickles_as_its_arguments() -> None:
    env = odip.GorCellEnv(control_mode="pose", normalized_actions=True, **SMALL)
    copy = pickle.loads(pickle.dumps(env))
    assert copy.control_mode == "pose" and copy.normalized_actions and copy.config == env.config
    assert copy.action_space == env.action_space and copy.observation_space == env.observation_space
    with pytest.raises(odip.StateError):
        copy.step(copy.action_space.sample())  # no episode yet, like the original


def test_after_reset_and_mid_episode_the_copy_continues_exactly() -> None:
    env = odip.GorCellEnv(**SMALL)
    env.reset(seed=7)
    after_reset = pickle.loads(pickle.dumps(env))
    _steps(env, 2)
    mid = pickle.dumps(env)
    expected = _steps(env, 3)
    _assert_steps_equal(_steps(pickle.loads(mid), 3), expected)
    # the copy taken right after reset replays the same five steps
    _assert_steps_equal(_steps(after_reset, 5)[2:], expected)


def test_the_random_generators_travel_with_the_env() -> None:
    env = odip.GorCellEnv(**SMALL)
    env.reset(seed=3)
    env.action_space.seed(5)
    copy = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(copy.action_space.sample(), env.action_space.sample())
    # an unseeded reset draws the cell's seed from np_random: the same one in both
    assert_obs_equal(copy.reset()[0], env.reset()[0])


def test_a_wrapped_env_from_make_pickles() -> None:
    env = gym.make(odip.envs.ENV_ID, **SMALL)
    env.reset(seed=1)
    copy = pickle.loads(pickle.dumps(env))
    assert copy.spec == env.spec and copy.unwrapped.spec.id == odip.envs.ENV_ID
    _assert_steps_equal(_steps(copy, 1), _steps(env, 1))


def test_a_closed_env_stays_closed() -> None:
    env = odip.GorCellEnv(**SMALL)
    env.close()
    with pytest.raises(odip.StateError, match="closed"):
        pickle.loads(pickle.dumps(env)).reset(seed=0)


def test_a_replay_that_differs_raises_a_clear_error() -> None:
    env = odip.GorCellEnv(**SMALL)
    env.reset(seed=2)
    env.step(ACTION)
    state = env.__getstate__()
    seed, category, pile, rows, _ = state["episode"]
    state["episode"] = (seed, category, pile, rows, "0" * 64)  # as if the cell behaved differently
    with pytest.raises(odip.StateError, match="observation differs from the pickled one"):
        odip.GorCellEnv.__new__(odip.GorCellEnv).__setstate__(state)


def _step_in_child(env: odip.GorCellEnv) -> tuple:
    obs, reward, terminated, truncated, _ = env.step(ACTION)
    return obs, reward, terminated, truncated


def test_an_env_steps_in_a_spawned_process() -> None:
    env = odip.GorCellEnv(**SMALL)
    env.reset(seed=4)
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        theirs = pool.apply(_step_in_child, (env,))
    ours = env.step(ACTION)
    assert_obs_equal(theirs[0], ours[0])
    assert theirs[1:] == ours[1:4]


def test_async_vector_env_with_spawned_workers() -> None:
    # a spawned worker starts without odip imported: "odip:" makes gym.make import it
    envs = gym.vector.AsyncVectorEnv([functools.partial(gym.make, f"odip:{odip.envs.ENV_ID}", **SMALL)] * 2, context="spawn")
    try:
        obs, _ = envs.reset(seed=0)
        obs, rewards, *_ = envs.step(np.tile(ACTION, (2, 1)))
        assert envs.observation_space.contains(obs) and rewards.shape == (2,)
        # sub-env 0 was seeded 0, like a local env
        local = odip.GorCellEnv(**SMALL)
        local.reset(seed=0)
        np.testing.assert_array_equal(obs["udo_rgb"][0], local.step(ACTION)[0]["udo_rgb"])
    finally:
        envs.close()


def test_a_vector_env_pickles_fresh_after_reset_and_mid_run() -> None:
    envs = odip.envs.GorCellVectorEnv(num_envs=2, max_episode_steps=3, **SMALL)
    fresh = pickle.loads(pickle.dumps(envs))
    assert fresh.num_envs == 2 and fresh.single_action_space == envs.single_action_space
    envs.reset(seed=11)
    after_reset = pickle.loads(pickle.dumps(envs))
    acts = np.tile(ACTION, (2, 1))
    for _ in range(4):  # past the 3-step truncation: one autoreset, seeded from np_random
        envs.step(acts)
    mid = pickle.loads(pickle.dumps(envs))
    for _ in range(4):
        after_reset.step(acts)
    for _ in range(2):
        want = envs.step(acts)
        for got in (mid.step(acts), after_reset.step(acts)):
            assert_obs_equal(got[0], want[0])
            for k in (1, 2, 3):
                np.testing.assert_array_equal(got[k], want[k])
    assert_obs_equal(fresh.reset(seed=11)[0], odip.envs.GorCellVectorEnv(num_envs=2, max_episode_steps=3, **SMALL).reset(seed=11)[0])


def test_a_vector_env_that_replays_differently_or_too_long_raises() -> None:
    envs = odip.envs.GorCellVectorEnv(num_envs=1, **SMALL)
    envs.reset(seed=2)
    envs.step(ACTION[None])
    state = envs.__getstate__()
    state["digest"] = "0" * 64
    with pytest.raises(odip.StateError, match="observations differ"):
        odip.envs.GorCellVectorEnv.__new__(odip.envs.GorCellVectorEnv).__setstate__(state)
    envs._calls = None  # as after MAX_REPLAY_CALLS steps
    with pytest.raises(odip.StateError, match="too many to replay"):
        pickle.dumps(envs)
    envs.reset(seed=3)
    pickle.dumps(envs)  # a reset makes it picklable again


def _boxes_in_child(det, image, supports) -> list:
    return det.predict(image, supports=supports, category=1)


def test_a_detector_pickles_as_its_bytes_and_predicts_the_same_in_a_spawned_process(tmp_path) -> None:
    import odip.detect

    src = ROOT / "models" / "detect" / "fsod_base"
    for ext in (".json", ".safetensors"):
        shutil.copy(str(src) + ext, tmp_path / ("m" + ext))
    det = odip.detect.load(tmp_path / "m")
    blob = pickle.dumps(det)
    for ext in (".json", ".safetensors"):
        (tmp_path / ("m" + ext)).unlink()  # the copy must not need the files
    copy = pickle.loads(blob)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (96, 96, 3), dtype=np.uint8)
    supports = [rng.integers(0, 255, (40, 40, 3), dtype=np.uint8) for _ in range(2)]
    want = det.predict(image, supports=supports, category=1)
    assert copy.predict(image, supports=supports, category=1) == want and copy.config == det.config
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        assert pool.apply(_boxes_in_child, (det, image, supports)) == want
    state = det.__getstate__()
    state["files"] = dict(state["files"], **{".json": b"{}"})
    with pytest.raises(odip.DetectorError, match="sha256"):
        odip.detect.Detector.__new__(odip.detect.Detector).__setstate__(state)


def test_a_detector_from_its_bytes_predicts_as_the_file_and_bad_bytes_are_named() -> None:
    import odip.detect

    src = str(ROOT / "models" / "detect" / "fsod_base")
    meta, weights = open(src + ".json", "rb").read(), open(src + ".safetensors", "rb").read()
    det = odip.detect.Detector.from_bytes(meta, weights)
    ref = odip.detect.load(src)
    rng = np.random.default_rng(1)
    image = rng.integers(0, 255, (96, 96, 3), dtype=np.uint8)
    supports = [rng.integers(0, 255, (40, 40, 3), dtype=np.uint8) for _ in range(2)]
    assert det.kind == "fsod" and det.config == ref.config
    assert det.predict(image, supports=supports, category=1) == ref.predict(image, supports=supports, category=1)
    assert pickle.loads(pickle.dumps(det)).predict(image, supports=supports, category=1) == ref.predict(image, supports=supports, category=1)
    with pytest.raises(odip.DetectorError, match="unknown model kind"):
        odip.detect.Detector.from_bytes(meta.replace(b'"fsod"', b'"yolo"'), weights)
    small = json.loads(meta)
    small["config"]["widths"] = [16, 32, 64]
    with pytest.raises(odip.DetectorError, match="shape"):
        odip.detect.Detector.from_bytes(json.dumps(small), weights)
    with pytest.raises(odip.DetectorError, match="metadata"):
        odip.detect.Detector.from_bytes("not json", weights)
