"""A scripted top-down grasp policy written in Python from the point cloud.

Grasp the highest point of the pile (ignoring the tray walls at the rim),
with the fingers closing across the narrow direction of the patch around it.
Asserts that at least one Grasp-Observe-Release produced a label.

    python examples/scripted_top_down.py
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import odip  # noqa: F401  (registers odip/GorCell-v1)

TRAY_HALF = 0.17  # inner half side of the N-table tray, metres
RIM = 0.025  # ignore points this close to the tray walls


def propose(cloud: np.ndarray, tried: list[np.ndarray]) -> np.ndarray:
    """``[x, y, yaw, width]`` for the highest patch of ``cloud`` not grasped at yet."""
    inner = np.all(np.abs(cloud[:, :2]) < TRAY_HALF - RIM, axis=1) & (cloud[:, 2] > 0.006)
    pts = cloud[inner]
    if len(pts) == 0:
        return np.array([0.0, 0.0, 0.0, 0.085], dtype=np.float32)
    for p in pts[np.argsort(-pts[:, 2])]:
        if all(np.hypot(*(p[:2] - t)) > 0.03 for t in tried):
            break
    patch = pts[(np.hypot(*(pts[:, :2] - p[:2]).T) < 0.03) & (pts[:, 2] > p[2] - 0.015)][:, :2]
    centre = patch.mean(axis=0)
    evals, evecs = np.linalg.eigh(np.cov((patch - centre).T) if len(patch) > 2 else np.eye(2))
    minor = evecs[:, 0]  # eigh sorts ascending: the narrow direction
    yaw = float(np.arctan2(minor[1], minor[0]))
    extent = 2 * np.abs((patch - centre) @ minor).max() if len(patch) else 0.03
    width = float(np.clip(extent + 0.035, 0.03, 0.085))
    return np.array([*np.clip(centre, -TRAY_HALF, TRAY_HALF), yaw, width], dtype=np.float32)


def main() -> None:
    env = gym.make("odip/GorCell-v1", image_size=96, support_views=2, support_size=48, pile_size=(4, 5), categories=["cube"])
    obs, info = env.reset(seed=0)
    labels, tried = 0, []
    for _ in range(12):
        action = propose(obs["cloud"], tried)
        obs, reward, terminated, truncated, info = env.step(action)
        tried = [] if info["grasp_success"] else tried + [action[:2]]
        labels += int(obs["has_label"][0])
        print(f"step {info['step']:2d}: grasp {'ok  ' if info['grasp_success'] else 'miss'} reward {reward} objects left {info['objects_left']}")
        if terminated or truncated:
            break
    env.close()
    print(f"{labels} labels collected")
    assert labels >= 1, "the scripted policy should label at least one object"


if __name__ == "__main__":
    main()
