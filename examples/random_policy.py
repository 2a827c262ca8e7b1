"""Random top-down grasps in the GOR cell, through ``gymnasium.make``.

    python examples/random_policy.py

Asserts the observations stay inside the declared space and the rendered
frame is the composed N-table | B-table view.
"""

from __future__ import annotations

import gymnasium as gym

import odip  # noqa: F401  (registers odip/GorCell-v1)


def main() -> None:
    env = gym.make("odip/GorCell-v1", render_mode="rgb_array", image_size=64, support_views=2, support_size=32, pile_size=(3, 4))
    env.action_space.seed(0)
    obs, info = env.reset(seed=0)
    grasps = 0
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        grasps += info["grasp_success"]
        if terminated or truncated:
            obs, info = env.reset()
    frame = env.render()
    assert frame is not None and frame.shape == (64, 2 * 64 + 4, 3), frame.shape
    env.close()
    print(f"{grasps} successful random grasps in 10 steps; frame {frame.shape}")


if __name__ == "__main__":
    main()
