"""Helpers for the estimator outputs a caller may read after every sample (``flags``,
``outputs_finite``) without taking a whole ``estimate``: at 1 kHz every microsecond there is
a tenth of a percent of a core."""

from __future__ import annotations

import math

from bridge.records import EstimatorFlags


def flag_table(*flags: EstimatorFlags) -> tuple[EstimatorFlags, ...]:
    """Every combination of ``flags``, indexed by an int whose bit i stands for ``flags[i]``:
    an estimator's ``flags`` becomes one look-up (or-ing ``IntFlag`` members costs about
    0.4 us each)."""
    return tuple(
        EstimatorFlags(sum(f for i, f in enumerate(flags) if bits >> i & 1))
        for bits in range(1 << len(flags))
    )


def all_finite(*values: float) -> bool:
    """Every one of ``values`` is finite. A finite sum proves it in one step (an inf or NaN
    anywhere makes the sum non-finite); only a non-finite sum, which may also be an overflow of
    huge finite values, checks them one by one."""
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))
