"""Seeded runs give the same bytes in another process (no hidden global state)."""

from __future__ import annotations

import subprocess
import sys
import textwrap


SCRIPT = textwrap.dedent(
    """
    import hashlib, numpy as np, odip
    env = odip.GorCellEnv(image_size=64, support_views=2, support_size=32, pile_size=(3, 4), control_mode="proposer")
    h = hashlib.sha256()
    obs, _ = env.reset(seed=42)
    for a in [0, 1, 2]:
        for k in sorted(obs):
            h.update(np.ascontiguousarray(obs[k]).tobytes())
        obs, r, *_ = env.step(a)
        h.update(np.float64(r).tobytes())
    print(h.hexdigest())
    """
)


def digest_here() -> str:
    ns: dict = {}
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(SCRIPT, ns)
    return out.getvalue().strip()


def test_two_processes_agree() -> None:
    runs = [subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True, timeout=120).stdout.strip() for _ in range(2)]
    assert runs[0] == runs[1] == digest_here()
    assert len(runs[0]) == 64
