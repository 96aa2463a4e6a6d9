"""What the client knows about the link itself, beyond the messages: packet loss, restarts of
the bridge and a second sender with the bridge's ids.

``LinkWatch.seen`` takes every packet (a few dictionary operations: the reader thread calls it
for each of hundreds of messages a second); ``check`` draws the conclusions a few times a second
and logs them once each.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any

from tui.event_log import EventLog
from tui.link_duplicates import DuplicateWatch
from tui.link_restart import BOOT_TIME_TYPES, Restart, RestartWatch
from tui.mavlink_names import SEVERITY_WARNING
from tui.packet_loss import PacketLoss
from tui.settings import ClientSettings

Source = tuple[int, int]

CHECK_INTERVAL_S = 0.1
"""How often ``check`` looks at the evidence (it is called on every read)."""


class LinkWatch:
    """Packet loss per sender, restarts and duplicate senders. See the module docstring.

    Not thread-safe: the client calls it with its state lock held. Times are monotonic seconds.
    """

    def __init__(self, settings: ClientSettings, log: EventLog):
        self._log = log
        self.loss = PacketLoss(settings.packet_loss_window_s, settings.heartbeat_timeout_s)
        self._restarts = RestartWatch(
            settings.restart_tolerance_ms, settings.restart_confirm_s, settings.duplicate_hold_s
        )
        self.duplicates = DuplicateWatch(settings.duplicate_hold_s, log)
        self.restart_count = 0
        self.restart_s: float | None = None
        """When the latest restart was noticed (monotonic seconds); None if none was."""
        self._next_check_s = -1.0

    def seen(
        self, msg: Any, kind: str, source: Source, address: Hashable | None, now_s: float
    ) -> None:
        """Take one packet of type ``kind`` from ``source`` that came from ``address``."""
        self.loss.add((source, address), msg.get_seq(), now_s)
        self.duplicates.seen(source, address, now_s)
        if kind in BOOT_TIME_TYPES:
            self._restarts.seen(source, kind, int(msg.time_boot_ms), now_s)

    def check(self, now_s: float, force: bool = False) -> list[Restart]:
        """Conclude from the evidence (at most every ``CHECK_INTERVAL_S`` unless ``force``):
        flag duplicate senders, confirm and log restarts (returned, so the caller can reset
        what no longer holds)."""
        if not force and now_s < self._next_check_s:
            return []
        self._next_check_s = now_s + CHECK_INTERVAL_S
        for source in self._restarts.interleaving(now_s):
            self.duplicates.flag(source, "their clocks interleave", now_s)
        for key in self.loss.interleaved(now_s):
            if isinstance(key, tuple) and key and isinstance(key[0], tuple):
                self.duplicates.flag(key[0], "their sequence numbers interleave", now_s)
        self.duplicates.check(now_s)
        restarts = self._restarts.due(now_s, self.duplicates.flagged)
        for restart in restarts:
            self.restart_count += 1
            self.restart_s = now_s
            self._log.append(SEVERITY_WARNING, restart.describe())
            self.loss.reset(_from_source(restart.source))
        self.loss.prune(now_s)
        return restarts

    def packet_loss_pct(self, vehicle: Source | None, now_s: float) -> float | None:
        """Packet loss from ``vehicle`` (all its addresses) in %; None before enough packets
        or without a vehicle."""
        if vehicle is None:
            return None
        return self.loss.loss_pct(now_s, _from_source(vehicle))

    def duplicate_vehicle(self, vehicle: Source | None) -> str | None:
        return self.duplicates.reason(vehicle)


def _from_source(source: Source) -> Callable[[Hashable], bool]:
    """A key filter for ``PacketLoss``: the keys (source, address) of ``source``."""
    return lambda key: isinstance(key, tuple) and bool(key) and key[0] == source
