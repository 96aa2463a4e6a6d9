"""Sequence-gap accounting of the binary format, cross-checked with the firmware clock.

The firmware numbers every packet it sends (SAMPLE, INFO, TEXT) with one 16-bit counter, and a
sample it could not send still uses up a number, so a gap in the numbers is a loss
(firmware/PROTOCOL.md section 1.5). The numbers alone cannot tell a real gap from a corrupted or
hostile number that happens to carry a good CRC: one such packet would count up to 32767 lost
samples. The firmware's ``time_us`` can: lost samples take sample periods of firmware time.

Rule, for each CRC-valid packet after the first of a connection (``step = (seq - last) mod
65536``):

1. **Restart** (section 1.5): ``step == 0``, ``step > 32768``, an INFO with seq 0 that does not
   follow 65535, or a SAMPLE whose ``time_us`` is behind the previous SAMPLE's. No loss. One
   exception: a SAMPLE numbered backwards (or repeated) whose firmware time moved forward by
   no more than ``slack_packets + 1`` sample periods is a **sequence glitch**, not a restart:
   no reboot (bootloader 0.5..2 s, micros back to 0) is that quick, so the number is wrong.
2. INFO and TEXT carry no time, so their ``step - 1`` is held as *unverified* loss and checked
   together with the next SAMPLE's gap.
3. At a SAMPLE, ``lost = unverified + step - 1`` must fit in the firmware time since the previous
   SAMPLE: ``lost <= dt_us * rate_hz * loss_rate_margin / 1e6 + slack_packets``, with the rate
   of the last INFO (the fastest rate, 1000 Hz, before any INFO). Without a previous SAMPLE time
   (the first SAMPLE, or after a restart on an INFO) at most ``slack_packets`` can be confirmed.
   A gap that does not fit is a **sequence glitch**: counted, no loss counted, the sample kept.
4. A SAMPLE whose ``time_us`` equals the previous SAMPLE's, with a new number, has a **frozen
   clock**: counted, the sample kept (its counts are fine; the time base downstream stamps it
   by arrival and reports the clock); its gap stays unverified for the next SAMPLE.
5. A SAMPLE whose time step is far longer than its numbers allow (more than
   ``time_jump_factor * (lost + 1) + slack_packets`` periods at the last INFO's rate, or at the
   slowest rate, 3 Hz, before any INFO) is a **time jump**: counted, the sample kept (its
   counts are fine; the time base downstream sees the step).
"""

from __future__ import annotations

from dataclasses import dataclass

_SEQ_MASK = 0xFFFF
_SEQ_HALF = 0x8000
_TIME_MASK = 0xFFFFFFFF
_TIME_HALF = 0x80000000


@dataclass(frozen=True, slots=True)
class SequenceSettings:
    """Limits of the cross-check between sequence gaps and firmware time."""

    max_rate_hz: int = 1000
    """Fastest SAMPLE rate the firmware produces (SET_RATE accepts 10..1000 Hz); bounds the loss
    before the first INFO says the real rate."""
    min_rate_hz: int = 3
    """Slowest rate the MPU-9250 divider gives (1000 / 256 Hz, rounded down); bounds the time
    jump check before the first INFO."""
    loss_rate_margin: float = 1.1
    """Factor on the periods that fit in a time step (the rate in INFO is rounded down, and
    the firmware timestamps data-ready with some jitter)."""
    slack_packets: int = 8
    """Lost packets accepted beyond what the time allows: INFO and TEXT use numbers but no
    sample periods."""
    time_jump_factor: float = 2.0
    """A time step longer than this many times the periods the numbers account for is a jump."""


DEFAULT_SEQUENCE_SETTINGS = SequenceSettings()


@dataclass(frozen=True, slots=True)
class SequenceStep:
    """What one packet's number and time mean; at most one of the flags is set, except
    ``time_jump`` which may come with a confirmed loss."""

    lost: int = 0
    """Packets confirmed lost before this one (0 unless it is a SAMPLE)."""
    restart: bool = False
    glitch: bool = False
    """The gap is not supported by the firmware time: no loss counted."""
    frozen: bool = False
    """The SAMPLE's firmware time did not advance: reject the sample."""
    time_jump: bool = False


_PLAIN = SequenceStep()


class SequenceTracker:
    """State of the sequence numbers and firmware time of one connection (see module doc)."""

    __slots__ = ("_last_seq", "_last_time_us", "_rate_hz", "_settings", "_unverified")

    def __init__(self, settings: SequenceSettings = DEFAULT_SEQUENCE_SETTINGS) -> None:
        self._settings = settings
        self._rate_hz: int | None = None
        self._last_seq: int | None = None
        self._last_time_us: int | None = None
        self._unverified = 0

    def reset(self) -> None:
        """A new connection: forget the numbers, the time and the rate."""
        self._last_seq = None
        self._last_time_us = None
        self._unverified = 0
        self._rate_hz = None

    def set_rate(self, rate_hz: int) -> None:
        """The SAMPLE rate the device reported (a valid INFO), Hz."""
        self._rate_hz = rate_hz

    def _few_periods_us(self) -> float:
        """``slack_packets + 1`` sample periods, at the last INFO's rate (else the fastest)."""
        rate = self._rate_hz or self._settings.max_rate_hz
        return (self._settings.slack_packets + 1) * 1e6 / rate

    def observe(self, seq: int, time_us: int | None, boot_info: bool = False) -> SequenceStep:
        """Account one CRC-valid packet: ``time_us`` for a SAMPLE (None for other packets);
        ``boot_info`` when it is an INFO (an INFO with seq 0 may be the boot packet)."""
        last = self._last_seq
        self._last_seq = seq
        if last is None:
            self._last_time_us = time_us
            return _PLAIN
        step = (seq - last) & _SEQ_MASK
        backwards = step == 0 or step > _SEQ_HALF
        boot = boot_info and seq == 0 and step != 1
        restart = backwards or boot
        last_time = self._last_time_us
        dt_us: int | None = None
        if not boot and time_us is not None and last_time is not None:
            dt_us = (time_us - last_time) & _TIME_MASK
            if dt_us > _TIME_HALF:
                restart = True
            elif backwards and 0 < dt_us <= self._few_periods_us():
                # The clock ran on by a sample period or so: no reboot is that quick.
                self._last_time_us = time_us
                self._unverified = 0
                return SequenceStep(glitch=True)
        if restart:
            self._last_time_us = time_us
            self._unverified = 0
            return SequenceStep(restart=True)
        lost = self._unverified + step - 1
        if time_us is None:
            self._unverified = lost
            return _PLAIN
        if dt_us == 0:
            self._unverified = lost
            return SequenceStep(frozen=True)
        self._unverified = 0
        self._last_time_us = time_us
        settings = self._settings
        if dt_us is None:
            if lost > settings.slack_packets:
                return SequenceStep(glitch=True)
            return SequenceStep(lost=lost) if lost else _PLAIN
        rate = self._rate_hz or settings.max_rate_hz
        allowed = int(dt_us * rate * settings.loss_rate_margin / 1e6) + settings.slack_packets
        if lost > allowed:
            return SequenceStep(glitch=True)
        slow_rate = self._rate_hz or settings.min_rate_hz
        periods = dt_us * slow_rate / 1e6
        jump = periods > settings.time_jump_factor * (lost + 1) + settings.slack_packets
        if not lost and not jump:
            return _PLAIN
        return SequenceStep(lost=lost, time_jump=jump)
