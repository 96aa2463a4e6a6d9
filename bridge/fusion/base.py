"""What every estimator does the same way: settings overrides, input coercion, the ``Estimate``.

Helpers, not a base class: each estimator keeps its own hot path, and these run once per
construction (``with_overrides``), at most once per input vector and sample (``floats3``, only on
the slow path for non-array input), and once per published snapshot (``assemble_estimate``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import TypeVar

import numpy as np

from bridge.fusion.interface import Estimator
from bridge.records import Estimate

SettingsT = TypeVar("SettingsT")


def with_overrides(
    settings: SettingsT, overrides: Mapping[str, object], estimator: str
) -> SettingsT:
    """``settings`` (a frozen settings dataclass) with the fields named in ``overrides`` replaced.

    ``create_estimator(name, **settings)`` passes user input straight through, so an unknown
    name is a ValueError naming the estimator and listing every field it does know (a typo
    must not be silently ignored: the filter would run with the default instead).
    """
    if not overrides:
        return settings
    if not dataclasses.is_dataclass(settings) or isinstance(settings, type):
        raise TypeError(f"{estimator} settings must be a settings dataclass instance")
    known = {f.name for f in dataclasses.fields(settings)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(
            f"unknown {estimator} setting(s) {', '.join(unknown)}; "
            f"expected some of: {', '.join(sorted(known))}"
        )
    replaced: SettingsT = dataclasses.replace(settings, **overrides)
    return replaced


def nominal_dt_s(rate_hz: object) -> float:
    """1 / ``rate_hz`` in s, the dt an estimator uses in place of an unusable one; ValueError
    unless ``rate_hz`` is a positive finite number (Hz)."""
    if not (
        isinstance(rate_hz, (int, float))
        and not isinstance(rate_hz, bool)
        and math.isfinite(rate_hz)
        and rate_hz > 0
    ):
        raise ValueError(f"rate_hz must be a positive finite number, got {rate_hz!r}")
    return 1.0 / rate_hz


def floats3(v: object, label: str) -> list[float]:
    """A 3-vector input (numpy array, list, tuple, any iterable of numbers) as 3 floats.

    ``label`` names the input in the ValueError for anything else (wrong length, not numbers),
    so a caller that swaps arguments or passes a 2-D row learns which input was wrong.
    """
    try:
        if type(v) is np.ndarray and v.ndim == 1:
            out: list[float] = v.tolist()
        else:
            out = [float(x) for x in v]  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be 3 numbers (x, y, z), got {v!r}") from None
    if len(out) != 3:
        raise ValueError(f"{label} must have 3 components (x, y, z), got {len(out)}: {v!r}")
    return out


def all_finite(*values: float) -> bool:
    """Every one of ``values`` is finite. A finite sum proves it in one step (an inf or NaN
    anywhere makes the sum non-finite); only a non-finite sum, which may also be an overflow of
    huge finite values, checks them one by one."""
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


def assemble_estimate(
    est: Estimator,
    time_s: float,
    attitude_covariance: np.ndarray | None = None,
    velocity_covariance: np.ndarray | None = None,
    position_covariance: np.ndarray | None = None,
) -> Estimate:
    """``est``'s output properties as one ``Estimate`` stamped ``time_s`` (bridge clock, s).

    Covariances are passed in because only the estimator knows which it has (None: it has none).
    """
    return Estimate(
        time_s=time_s,
        quaternion=est.quaternion,
        euler_rad=est.euler,
        rates_rads=est.rates,
        velocity_mps=est.velocity,
        position_m=est.position,
        mag_heading_rad=est.mag_heading,
        attitude_covariance=attitude_covariance,
        velocity_covariance=velocity_covariance,
        position_covariance=position_covariance,
        flags=est.flags,
    )
