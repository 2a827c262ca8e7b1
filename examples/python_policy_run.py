"""The main job (``odip run``) from Python, with a grasp policy written in Python.

The policy grasps the highest points of the pile's point cloud top-down (yaw 0,
opening 8 cm), proposing the 5 highest points at least 2 cm apart, best first: after
a miss the run tries the next one. Prints the ODIP rows of the results and asserts
that every round of the preset is there.

    python examples/python_policy_run.py                  # smoke preset, out/python_policy_run
    python examples/python_policy_run.py --preset quick --out out/quick_py
"""

from __future__ import annotations

import argparse

import numpy as np

import odip

TRAY_HALF = 0.17  # inner half side of the N-table tray, metres
RIM = 0.025  # ignore points this close to the tray walls


def highest_points(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Up to 5 top-down grasps ``[x, y, yaw, width]`` at the highest points of ``obs["cloud"]``, 2 cm apart."""
    cloud = obs["cloud"]  # (n, 3) world-frame xyz of the N-table
    inner = np.all(np.abs(cloud[:, :2]) < TRAY_HALF - RIM, axis=1) & (cloud[:, 2] > 0.006)
    picked: list[np.ndarray] = []
    for p in cloud[inner][np.argsort(-cloud[inner][:, 2])]:
        if all(np.hypot(*(p[:2] - q)) >= 0.02 for q in picked):
            picked.append(p[:2])
            if len(picked) == 5:
                break
    if not picked:
        return np.zeros((0, 4))  # nothing to grasp: the run resets the pile
    return np.array([[x, y, 0.0, 0.08] for x, y in picked])


def expected_labels(preset: dict) -> list[str]:
    """The round labels of a preset: ``1.1 .. 1.n`` for a sequential first stage, then ``2 .. T``."""
    n, stages = len(preset["categories"]), preset["stages"]
    first = [f"1.{j}" for j in range(1, n + 1)] if preset["sequential_first_stage"] else ["1"]
    return first + [str(t) for t in range(2, stages + 1)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="smoke", help="smoke (seconds), quick (minutes) or paper (hours)")
    ap.add_argument("--out", default="out/python_policy_run", help="run folder (resumable)")
    a = ap.parse_args()

    results = odip.run(a.preset, a.out, highest_points)

    print(f"grasp policy {results['grasp_policy']}: {results['gors']} GORs")
    print(f"{'round':>6} {'YCB2D AP':>9} {'Dense AP':>9}")
    for r in results["odip"]:
        print(f"{r['label']:>6} {100 * r['ycb2d']['summary']['ap']:9.1f} {100 * r['dense']['summary']['ap']:9.1f}")
    labels = [r["label"] for r in results["odip"]]
    assert labels == expected_labels(results["preset"]), labels
    assert results["grasp_policy"] == "highest_points", results["grasp_policy"]


if __name__ == "__main__":
    main()
