"""The bridge's link counters, as it reports them in SYS_STATUS.

common.xml leaves ``errors_count1..4`` to the autopilot; the bridge gives them these meanings
(all counts since the bridge started), beside the standard ``errors_comm`` (corrupt device
frames) and ``drop_rate_comm`` (samples lost over the last second, in 0.01 %). A bridge that
does not count something sends 0 there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

DROP_RATE_UNITS_PER_PERCENT = 100.0
"""SYS_STATUS.drop_rate_comm is in 0.01 %."""


@dataclass(frozen=True)
class LinkCounters:
    """``frames_corrupt`` (errors_comm): device frames that failed to decode.
    ``drop_rate_pct`` (drop_rate_comm / 100): share of device samples lost lately, %.
    ``samples_lost`` (errors_count1): device samples lost to sequence gaps.
    ``link_interruptions`` (errors_count2): times the device link went away.
    ``device_restarts`` (errors_count3): device restarts seen (its sequence starting over).
    ``packets_rejected`` (errors_count4): MAVLink packets the bridge refused (bad or unsigned).
    """

    frames_corrupt: int
    drop_rate_pct: float
    samples_lost: int
    link_interruptions: int
    device_restarts: int
    packets_rejected: int

    @classmethod
    def from_sys_status(cls, msg: Any) -> LinkCounters:
        """From a pymavlink SYS_STATUS message."""
        return cls(
            frames_corrupt=int(msg.errors_comm),
            drop_rate_pct=int(msg.drop_rate_comm) / DROP_RATE_UNITS_PER_PERCENT,
            samples_lost=int(msg.errors_count1),
            link_interruptions=int(msg.errors_count2),
            device_restarts=int(msg.errors_count3),
            packets_rejected=int(msg.errors_count4),
        )
