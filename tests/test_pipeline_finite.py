"""The pipeline's per-sample finiteness check against NumPy's ``isfinite(...).all()``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.pipeline import _all_finite

SPECIALS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0)


@pytest.mark.parametrize("seed", range(10))
def test_all_finite_agrees_with_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(200):
        values = rng.normal(size=3) * 10.0 ** rng.integers(-5, 5)
        for index in rng.choice(3, size=rng.integers(0, 3), replace=False):
            values[index] = rng.choice(SPECIALS)
        with np.errstate(over="ignore"):  # 1e308 becomes infinity in float32
            single = values.astype(np.float32)
        for array in (values, single, values.reshape(3, 1)):
            assert _all_finite(array) == bool(np.isfinite(array).all()), array


def test_a_nan_or_an_infinity_anywhere_is_not_finite() -> None:
    assert _all_finite(np.array([0.0, -9.8, 1e300]))
    for bad in (math.nan, math.inf, -math.inf):
        for index in range(3):
            values = np.zeros(3)
            values[index] = bad
            assert not _all_finite(values)
