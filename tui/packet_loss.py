"""MAVLink packet loss from sequence numbers, per sender, over a sliding window.

Every MAVLink packet carries ``seq``, which its sender increments by one per packet (0..255,
then 0 again). A receiver that sees ``seq`` jump by n + 1 has missed n packets. This is what
ground stations (QGroundControl's "link quality", MAVProxy's "link stats") show, and it tells a
lossy network from a bridge that sends less.

A sender is whatever the caller keys it by: (system, component, UDP address) in the client, so
two programs that share ids but not an address are counted apart. A small step back (``seq`` at
most ``REORDER_SPAN`` behind what was expected) is a late or repeated packet: it is not a loss,
and it cancels one loss counted when it went missing. A bigger step back is a new counter (the
sender restarted): it is followed from there, without counting. Many of those from one key mean
two senders share it (``interleaved``). After a silence longer than ``resync_gap_s`` the counter
is picked up again without counting: ``seq`` says nothing about how many times it wrapped.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Hashable

SEQ_MODULUS = 256
_HALF = SEQ_MODULUS // 2
REORDER_SPAN = 16
"""How far behind the expected ``seq`` a packet may be to count as late (not a new counter)."""
_BUCKETS_PER_WINDOW = 10


class _Bucket:
    __slots__ = ("late", "lost", "received", "resyncs", "start_s")

    def __init__(self, start_s: float) -> None:
        self.start_s = start_s
        self.received = 0
        self.lost = 0
        self.late = 0
        self.resyncs = 0


class _Sender:
    __slots__ = ("buckets", "expected", "last_s")

    def __init__(self, expected: int, now_s: float) -> None:
        self.expected = expected
        self.last_s = now_s
        self.buckets: deque[_Bucket] = deque()


class PacketLoss:
    """Received, lost and late packets per sender over the last ``window_s`` seconds.

    Not thread-safe: the client calls it with its state lock held. Times are monotonic seconds.
    ``min_packets`` is how many packets (received + lost) the window needs before a loss is
    given (fewer say too little).
    """

    def __init__(self, window_s: float, resync_gap_s: float, min_packets: int = 10):
        if not window_s > 0:
            raise ValueError(f"packet loss window must be > 0 s, got {window_s!r}")
        self._window_s = window_s
        self._bucket_s = window_s / _BUCKETS_PER_WINDOW
        self._resync_gap_s = resync_gap_s
        self._min_packets = min_packets
        self._senders: dict[Hashable, _Sender] = {}

    def add(self, key: Hashable, seq: int, now_s: float) -> None:
        """Take one packet with sequence number ``seq`` from sender ``key`` at ``now_s``."""
        sender = self._senders.get(key)
        if sender is None:
            sender = self._senders[key] = _Sender((seq + 1) % SEQ_MODULUS, now_s)
            self._bucket(sender, now_s).received += 1
            return
        bucket = self._bucket(sender, now_s)
        bucket.received += 1
        gap = (seq - sender.expected) % SEQ_MODULUS
        if now_s - sender.last_s > self._resync_gap_s:
            gap = 0  # after a silence the counter may have wrapped any number of times
        elif gap >= SEQ_MODULUS - REORDER_SPAN:
            bucket.late += 1  # just behind what was expected: late or repeated, not a loss
            sender.last_s = now_s
            return
        elif gap >= _HALF:
            bucket.resyncs += 1  # far behind: a new counter (restarted, or another sender)
            gap = 0
        bucket.lost += gap
        sender.expected = (seq + 1) % SEQ_MODULUS
        sender.last_s = now_s

    def counts(
        self, now_s: float, match: Callable[[Hashable], bool] | None = None
    ) -> tuple[int, int]:
        """(received, lost) in the window over the senders whose key ``match`` accepts (all if
        None); lost is net of the late packets that turned up after all."""
        received = lost = 0
        start = now_s - self._window_s
        for key, sender in self._senders.items():
            if match is not None and not match(key):
                continue
            late = 0
            for bucket in sender.buckets:
                if bucket.start_s + self._bucket_s > start:
                    received += bucket.received
                    lost += bucket.lost
                    late += bucket.late
            lost -= min(late, lost)  # a late packet was counted lost when it went missing
        return received, lost

    def loss_pct(
        self, now_s: float, match: Callable[[Hashable], bool] | None = None
    ) -> float | None:
        """Lost packets in % of those sent over the window; None with too few packets."""
        received, lost = self.counts(now_s, match)
        sent = received + lost
        if sent < self._min_packets:
            return None
        return 100.0 * lost / sent

    def interleaved(self, now_s: float) -> list[Hashable]:
        """Keys whose counter often starts anew in the window: two senders share the key
        (their counters interleave), so its loss means nothing."""
        found: list[Hashable] = []
        start = now_s - self._window_s
        for key, sender in self._senders.items():
            received = resyncs = 0
            for bucket in sender.buckets:
                if bucket.start_s + self._bucket_s > start:
                    received += bucket.received
                    resyncs += bucket.resyncs
            if resyncs >= 8 and resyncs * 5 >= received:
                found.append(key)
        return found

    def reset(self, match: Callable[[Hashable], bool]) -> None:
        """Forget the senders whose key ``match`` accepts (a restarted sender counts anew)."""
        for key in [k for k in self._senders if match(k)]:
            del self._senders[key]

    def prune(self, now_s: float) -> None:
        """Forget senders silent for longer than the window and the resync gap together."""
        limit = self._window_s + self._resync_gap_s
        for key in [k for k, s in self._senders.items() if now_s - s.last_s > limit]:
            del self._senders[key]

    def _bucket(self, sender: _Sender, now_s: float) -> _Bucket:
        buckets = sender.buckets
        if buckets and now_s < buckets[-1].start_s + self._bucket_s:
            return buckets[-1]
        bucket = _Bucket(now_s)
        buckets.append(bucket)
        start = now_s - self._window_s - self._bucket_s
        while buckets[0].start_s < start:
            buckets.popleft()
        return bucket
