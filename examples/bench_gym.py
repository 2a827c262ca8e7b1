"""Speed of the gymnasium env on the peers' pick workload (not a test).

The workload of ``shared/peers/bench_env.py``: a 20-object pile reset and
settled, each step one pick with one 128x128 RGB-D observation, 5 picks an
episode, env-steps/s including resets. An odip step is a whole GOR (grasp,
lift, one support view, release on the B-table, MOA render), more work than
the peers' pick. Measured: the Python env alone; the native vector env with
1 and 2 cells; gymnasium's AsyncVectorEnv over two copies of the Python env.
The vector figures are paired: every sub-env of every vector env replays the same
piles and actions (an explicit seeded reset starts each episode), so n cells do
exactly n times the work of one cell.

    python examples/bench_gym.py [--reps 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

import odip

CFG = dict(image_size=128, pile_size=(20, 20), support_views=1, support_size=32)
PICKS = 5


def make_env(max_steps: int = PICKS) -> gym.Env:
    import odip  # noqa: F401  (in a spawned worker)

    return gym.make("odip/GorCell-v1", max_episode_steps=max_steps, **CFG)


def make_vector_sub_env() -> gym.Env:
    # one step longer than the PICKS picks of an episode: no autoreset inside the
    # timed picks (each episode starts with an explicit reset)
    return make_env(PICKS + 1)


def single(reps: int) -> dict:
    env = make_env()
    rng = np.random.default_rng(123)
    resets, steps, success = [], [], []
    for rep in range(reps):
        for ep in range(2):
            t0 = time.perf_counter()
            env.reset(seed=rep * 100 + ep)
            resets.append(time.perf_counter() - t0)
            done = False
            while not done:
                a = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
                t0 = time.perf_counter()
                _, r, term, trunc, info = env.step(a)
                steps.append(time.perf_counter() - t0)
                success.append(info["grasp_success"])
                done = term or trunc
    r, s = statistics.median(resets), statistics.median(steps)
    rate = PICKS / (r + PICKS * s)
    print(f"single env: reset s min {min(resets):.3f} / med {r:.3f}; step s min {min(steps):.3f} / med {s:.3f}; grasp success {np.mean(success):.2f}")
    print(f"single env: episode (reset + {PICKS} picks) -> {rate:.2f} env-steps/s incl. resets")
    return dict(reset_med=r, step_med=s, steps_per_s=rate)


def vector(reps: int) -> dict:
    episodes = 4
    envs = {
        "native1": odip.GorCellVectorEnv(num_envs=1, max_episode_steps=PICKS + 1, **CFG),
        "native2": odip.GorCellVectorEnv(num_envs=2, max_episode_steps=PICKS + 1, **CFG),
        "async2": gym.vector.AsyncVectorEnv([make_vector_sub_env] * 2, context="spawn", autoreset_mode=AutoresetMode.SAME_STEP),
    }
    rates: dict[str, list[float]] = {k: [] for k in envs}
    for rep in range(reps):
        for name, ve in envs.items():
            n = ve.num_envs
            rng = np.random.default_rng(rep)
            space = ve.single_action_space
            # paired: every sub-env replays the same seeded piles and actions, so n
            # cells do exactly n times the work of one (piles differ 2x in cost). Each
            # episode starts with an explicit reset seeding every sub-env alike (an
            # autoreset would draw a different seed for each sub-env), then PICKS picks.
            picks = 0
            t0 = time.perf_counter()
            for ep in range(episodes):
                ve.reset(seed=[rep * 1000 + ep] * n)
                for _ in range(PICKS):
                    a = np.repeat(rng.uniform(space.low, space.high, (1, *space.shape)).astype(np.float32), n, axis=0)
                    ve.step(a)
                    picks += n
            rates[name].append(picks / (time.perf_counter() - t0))
    for name, rs in rates.items():
        print(f"{name:8s}: env-steps/s (picks, resets amortised) max {max(rs):.2f} / med {statistics.median(rs):.2f}  all {np.round(rs, 2).tolist()}")
    r21 = [b / a for a, b in zip(rates["native1"], rates["native2"])]
    r2a = [b / a for a, b in zip(rates["async2"], rates["native2"])]
    print(f"native2 / native1 per rep: {np.round(r21, 2).tolist()} (median {statistics.median(r21):.2f}, target >= 1.7)")
    print(f"native2 / async2  per rep: {np.round(r2a, 2).tolist()} (median {statistics.median(r2a):.2f}, target > 1)")
    for ve in envs.values():
        ve.close()
    return rates


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--out", default=None, help="write the figures as JSON here")
    a = ap.parse_args()
    res = dict(single=single(a.reps), vector={k: dict(median=statistics.median(v), max=max(v), all=v) for k, v in vector(a.reps).items()})
    if a.out:
        import json

        with open(a.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
