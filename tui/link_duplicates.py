"""Two senders with the same MAVLink ids on one link (two bridges sending as 1/1 to one port).

MAVLink names a sender only by (system, component), so two bridges with the default ids sending
to the same port look like one vehicle whose values jump between two devices. The client gives
three signs of it, each enough on its own:

- the UDP source address: packets of one (system, component) come from two addresses in turn
  (a restarted bridge also comes from a new address, but the old one falls silent; a switch
  *back* to an address heard from recently is what a single sender never does);
- the boot clocks interleave (``tui.link_restart``), which also works on serial and TCP links;
- the sequence numbers keep stepping back (``tui.packet_loss``).

``DuplicateWatch`` follows the addresses and keeps the verdict: a sentence for the user,
logged once when it starts and once when the second sender has been silent for ``hold_s``.
"""

from __future__ import annotations

from collections.abc import Hashable

from tui.event_log import EventLog
from tui.mavlink_names import SEVERITY_INFO, SEVERITY_WARNING

Source = tuple[int, int]


def format_address(address: Hashable) -> str:
    """``("127.0.0.1", 14550)`` as ``127.0.0.1:14550``; anything else as ``str``."""
    if isinstance(address, tuple) and len(address) == 2:
        return f"{address[0]}:{address[1]}"
    return str(address)


class _Addresses:
    __slots__ = ("last", "returns_s", "seen_s")

    def __init__(self, address: Hashable, now_s: float) -> None:
        self.last = address
        self.seen_s: dict[Hashable, float] = {address: now_s}
        self.returns_s: list[float] = []
        """When packets switched back to an address heard from within the hold time."""


class DuplicateWatch:
    """Per (system, component): the UDP addresses it sends from, and the current verdict.

    Not thread-safe: the client calls it with its state lock held. Times are monotonic seconds.
    """

    def __init__(self, hold_s: float, log: EventLog):
        self._hold_s = hold_s
        self._log = log
        self._senders: dict[Source, _Addresses] = {}
        self._evidence_s: dict[Source, float] = {}
        self._reason: dict[Source, str] = {}

    def seen(self, source: Source, address: Hashable | None, now_s: float) -> None:
        """Take a packet from ``source`` that came from ``address`` (None: the link has no
        addresses, e.g. a serial line)."""
        if address is None:
            return
        sender = self._senders.get(source)
        if sender is None:
            self._senders[source] = _Addresses(address, now_s)
            return
        if address != sender.last:
            previous = sender.seen_s.get(address)
            if previous is not None and now_s - previous <= self._hold_s:
                sender.returns_s.append(now_s)
                sender.returns_s[:] = [t for t in sender.returns_s if now_s - t <= self._hold_s]
                if len(sender.returns_s) >= 2:
                    others = [a for a in sender.seen_s if now_s - sender.seen_s[a] <= self._hold_s]
                    where = " and ".join(format_address(a) for a in sorted(others, key=str))
                    self.flag(source, f"from two addresses ({where})", now_s)
            sender.last = address
        sender.seen_s[address] = now_s

    def flag(self, source: Source, evidence: str, now_s: float) -> None:
        """Record a sign that two senders share ``source``'s ids (from any of the checks)."""
        self._evidence_s[source] = now_s
        if source in self._reason:
            return
        system, component = source
        reason = (
            f"two senders use system {system} component {component} on this link "
            f"({evidence}): two bridges with the same ids? Their messages are mixed; give "
            f"each bridge its own system id or port."
        )
        self._reason[source] = reason
        self._log.append(SEVERITY_WARNING, reason)

    def check(self, now_s: float) -> None:
        """Clear verdicts without a sign for ``hold_s`` and forget silent addresses."""
        for source, last_s in list(self._evidence_s.items()):
            if now_s - last_s > self._hold_s:
                del self._evidence_s[source]
                if self._reason.pop(source, None) is not None:
                    self._log.append(
                        SEVERITY_INFO,
                        f"only one sender uses system {source[0]} component {source[1]} now",
                    )
        for sender in self._senders.values():
            if len(sender.seen_s) > 1:
                for address in [
                    a for a, t in sender.seen_s.items() if now_s - t > 2 * self._hold_s
                ]:
                    if address != sender.last:
                        del sender.seen_s[address]

    @property
    def flagged(self) -> frozenset[Source]:
        return frozenset(self._reason)

    def reason(self, prefer: Source | None = None) -> str | None:
        """The sentence for ``prefer`` (the vehicle) if flagged, else for any flagged sender."""
        if prefer is not None and prefer in self._reason:
            return self._reason[prefer]
        return next(iter(self._reason.values()), None)
