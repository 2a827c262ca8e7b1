"""Shared helpers of the Python suite: small, fast cells.

With ``ODIP_STRICT_SKIPS=1`` (``scripts/test.sh`` sets it) a test that skips fails
instead, naming its reason: a missing binary, test dependency or system driver then
stops the suite rather than passing it silently. Without it (a developer's quick
``pytest``) skips stay skips.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest

import odip  # noqa: F401  (registers odip/GorCell-v1)

#: A small cell: 64 px images, 2 support views, piles of 3-4 (a reset and a step take a few ms).
SMALL: dict[str, Any] = dict(image_size=64, support_views=2, support_size=32, pile_size=(3, 4))


def _fail_skip(report: Any) -> None:
    if report.skipped and not hasattr(report, "wasxfail") and os.environ.get("ODIP_STRICT_SKIPS") == "1":
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped, which ODIP_STRICT_SKIPS=1 (scripts/test.sh) does not allow: {reason}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Any:
    _fail_skip((yield).get_result())


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Any:
    _fail_skip((yield).get_result())


@pytest.fixture
def small() -> dict[str, Any]:
    return dict(SMALL)


def assert_obs_equal(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
