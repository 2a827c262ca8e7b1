"""Shared helpers of the Python suite: small, fast cells."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import odip  # noqa: F401  (registers odip/GorCell-v1)

#: A small cell: 64 px images, 2 support views, piles of 3-4 (a reset and a step take a few ms).
SMALL: dict[str, Any] = dict(image_size=64, support_views=2, support_size=32, pile_size=(3, 4))


@pytest.fixture
def small() -> dict[str, Any]:
    return dict(SMALL)


def assert_obs_equal(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
