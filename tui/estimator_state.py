"""The bridge estimator's own state, decoded from its NAMED_VALUE_INT "EST_FLAGS".

The value is the bit field ``bridge.records.EstimatorFlags``; the bridge sends it at 1 Hz and at
once when a flag changes, stamped (``time_boot_ms``) with the bridge time of the sample that
changed it. An estimator leaves the bits it does not model at 0, so a clear bit means "not
reported", which the wording on screen respects ("no disturbance detected", not "compass ok").
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from bridge.records import EstimatorFlags
from tui.telemetry import LinkSnapshot

EST_FLAGS_NAME = "EST_FLAGS"
INT32_MASK = 0xFFFF_FFFF
"""NAMED_VALUE_INT.value is int32: a set bit 31 arrives negative; the mask gives the bits back."""


class HeadingSource(enum.Enum):
    """What the estimator's yaw is anchored to."""

    COMPASS = "compass, magnetic north"
    """HEADING_FROM_MAG: the compass anchors yaw to magnetic north."""
    COMPASS_RELATIVE = "compass, relative to start heading"
    """HEADING_FROM_MAG and YAW_RELATIVE: compass-aided, zero at the start or last reset."""
    GYRO_RELATIVE = "gyro only, relative to start"
    """No HEADING_FROM_MAG: integrated gyro, zero at the start or last reset; it drifts."""


@dataclass(frozen=True)
class EstimatorState:
    """One EST_FLAGS value. ``bits`` the unsigned bit field (unknown bits kept),
    ``bridge_time_s`` the bridge time it was stamped with (s since the bridge started),
    ``age_s`` the seconds since it arrived."""

    bits: int
    bridge_time_s: float
    age_s: float

    @property
    def flags(self) -> EstimatorFlags:
        return EstimatorFlags(self.bits)

    @property
    def initialised(self) -> bool:
        return EstimatorFlags.INITIALISED in self.flags

    @property
    def at_rest(self) -> bool:
        return EstimatorFlags.AT_REST in self.flags

    @property
    def mag_disturbed(self) -> bool:
        return EstimatorFlags.MAG_DISTURBED in self.flags

    @property
    def heading_source(self) -> HeadingSource:
        flags = self.flags
        if EstimatorFlags.HEADING_FROM_MAG not in flags:
            return HeadingSource.GYRO_RELATIVE
        if EstimatorFlags.YAW_RELATIVE in flags:
            return HeadingSource.COMPASS_RELATIVE
        return HeadingSource.COMPASS


def estimator_state(snapshot: LinkSnapshot) -> EstimatorState | None:
    """The latest EST_FLAGS in ``snapshot``, or None before the first (state unknown)."""
    named = snapshot.named_ints.get(EST_FLAGS_NAME)
    if named is None:
        return None
    return EstimatorState(
        bits=named.value & INT32_MASK,
        bridge_time_s=named.time_boot_ms / 1000.0,
        age_s=named.age_s,
    )
