"""PPO from Stable-Baselines3 on the GOR cell, in the same process as PyTorch.

The policy sees the N-table's RGB image only (``udo_rgb``, 64 px) and outputs a top-down
grasp ``(x, y, yaw, width)`` in ``[-1, 1]`` (``normalized_actions=True``: every action in
the Box is a valid grasp, so SB3's clipping never steps into an error). The reward is
1 for a grasp whose GOR completes with a label. Runs SB3's ``check_env``, trains a few
steps on a ``DummyVecEnv`` of two cells, then rolls the policy out once.

Needs ``pip install stable-baselines3`` (it brings PyTorch, about 3 GB); not run in CI.

    python examples/sb3_ppo.py                   # 256 steps, a minute or two on 2 cores
    python examples/sb3_ppo.py --steps 4096 --envs 4
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
from gymnasium.wrappers import FilterObservation

import odip  # noqa: F401  (registers odip/GorCell-v1)


def make_env(seed: int = 0) -> gym.Env:
    env = gym.make("odip/GorCell-v1", image_size=64, normalized_actions=True, max_episode_steps=20)
    env = FilterObservation(env, ["udo_rgb"])  # the RGB-only view
    env.reset(seed=seed)
    return env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=256)
    ap.add_argument("--envs", type=int, default=2)
    args = ap.parse_args()

    # torch first, then the env, then torch's compiler stack: any order works
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    check_env(make_env())
    vec = DummyVecEnv([lambda i=i: make_env(i) for i in range(args.envs)])
    model = PPO("MultiInputPolicy", vec, n_steps=max(8, args.steps // args.envs // 4), batch_size=16, n_epochs=2, seed=0, verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    secs = time.perf_counter() - t0
    print(f"PPO: {args.steps} steps on {args.envs} cells in {secs:.1f} s ({args.steps / secs:.1f} steps/s), torch {torch.__version__}")

    env = make_env(123)
    obs, _ = env.reset(seed=123)
    total, steps = 0.0, 0
    for _ in range(20):
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        total, steps = total + float(reward), steps + 1
        if terminated or truncated:
            break
    print(f"one episode of the trained policy: {steps} GORs, reward {total:.0f}")
    env.close()
    vec.close()


if __name__ == "__main__":
    main()
