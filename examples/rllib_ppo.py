"""PPO from RLlib on the GOR cell: odip's native vector env, registered with Ray Tune.

Each RLlib env runner steps ``--envs`` cells in one ``odip.envs.GorCellVectorEnv`` (Rust
threads, GIL released; RLlib's ``gym_env_vectorize_mode="vector_entry_point"``), seen as RGB only (``udo_rgb``, 64 px), with top-down grasps in
``[-1, 1]`` (``normalized_actions=True``). Trains a few iterations and prints the mean
episode return. Needs ``pip install "ray[rllib]"`` and PyTorch; not run in CI.

    python examples/rllib_ppo.py                 # 2 iterations, about a minute on 2 cores
    python examples/rllib_ppo.py --iterations 20 --envs 4
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import odip  # noqa: F401  (registers odip/GorCell-v1)


def rgb_space(space: gym.spaces.Dict) -> gym.spaces.Box:
    """``udo_rgb`` as floats in [0, 1] (RLlib's CNN encoder takes floats)."""
    return gym.spaces.Box(0.0, 1.0, space["udo_rgb"].shape, np.float32)


class RgbOnly(gym.ObservationWrapper):
    """A single cell seen as its N-table RGB image only."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = rgb_space(env.observation_space)

    def observation(self, obs: dict) -> np.ndarray:
        return obs["udo_rgb"].astype(np.float32) / 255.0


class RgbOnlyVec(gym.vector.VectorObservationWrapper):
    """The native vector env seen as its N-table RGB images only."""

    def __init__(self, env: gym.vector.VectorEnv) -> None:
        super().__init__(env)
        self.single_observation_space = rgb_space(env.single_observation_space)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, env.num_envs)

    def observations(self, obs: dict) -> np.ndarray:
        return obs["udo_rgb"].astype(np.float32) / 255.0


CELL = dict(image_size=64, normalized_actions=True)


def make_cells(config: dict) -> gym.Env | gym.vector.VectorEnv:
    """What ``tune.register_env`` registers. RLlib calls it with ``num_envs`` in ``config``
    (its EnvContext) for the vector entry point: then it is odip's native vector env, all
    cells stepped on Rust threads; without, one cell."""
    n = config.get("num_envs")
    if n:
        return RgbOnlyVec(gym.make_vec("odip/GorCell-v1", num_envs=n, vectorization_mode="vector_entry_point", max_episode_steps=20, **CELL))
    return RgbOnly(gym.make("odip/GorCell-v1", max_episode_steps=20, **CELL))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--envs", type=int, default=2)
    args = ap.parse_args()

    import ray
    from ray import tune
    from ray.rllib.algorithms.ppo import PPOConfig

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    tune.register_env("odip-gor-rgb", make_cells)
    config = (
        PPOConfig()
        .environment("odip-gor-rgb")
        .env_runners(num_env_runners=0, num_envs_per_env_runner=args.envs, rollout_fragment_length=16, gym_env_vectorize_mode="vector_entry_point")
        .training(train_batch_size_per_learner=64, minibatch_size=32, num_epochs=1)
        .rl_module(model_config={"conv_filters": [[16, [8, 8], 4], [32, [4, 4], 2], [64, [6, 6], 1]]})
    )
    algo = config.build_algo()
    envs = algo.env_runner.env.unwrapped
    print(f"the env runner steps {type(envs).__name__} with {envs.num_envs} cells")
    for i in range(args.iterations):
        r = algo.train()
        ret = r.get("env_runners", {}).get("episode_return_mean", float("nan"))
        print(f"iteration {i + 1}: {r['env_runners']['num_env_steps_sampled_lifetime']} env steps, mean episode return {ret:.2f}")
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
