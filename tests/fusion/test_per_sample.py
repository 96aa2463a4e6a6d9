"""The per-sample output helpers against the slow obvious versions."""

from __future__ import annotations

import functools
import itertools
import math
import operator

from bridge.fusion.per_sample import all_finite, flag_table
from bridge.records import EstimatorFlags as F


def test_flag_table_holds_every_combination_by_bit():
    flags = (F.INITIALISED, F.AT_REST, F.YAW_RELATIVE)
    table = flag_table(*flags)
    assert len(table) == 8
    for chosen in itertools.product((False, True), repeat=3):
        index = sum(1 << i for i, on in enumerate(chosen) if on)
        want = functools.reduce(
            operator.or_, (f for f, on in zip(flags, chosen, strict=True) if on), F.NONE
        )
        assert table[index] == want and type(table[index]) is F


def test_all_finite_tells_overflow_from_non_finite_values():
    assert all_finite(1e308, 1e308, -1.0)  # the sum overflows, every value is finite
    assert all_finite()
    assert not all_finite(1.0, math.nan)
    assert not all_finite(math.inf, -math.inf)  # the sum is NaN
    assert not all_finite(1e308, 1e308, math.inf)
