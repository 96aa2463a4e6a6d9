"""A pipeline fed by hand on a simulated clock, publishing to a real pymavlink listener on
127.0.0.1, and the device packets the link tests send it.

Its source is a real serial port on a pty whose far end stays silent, so the link counts as
connected while the test hands the pipeline the device's bytes itself.

``process(bytes, t)`` is what the pipeline does with one read of the device; ``step()``
services the endpoint and the health report. The clock is the test's, so time-dependent
behaviour (rate limits, diagnosis delays, health timeouts) is exact; the UDP listener waits
for what must arrive with generous timeouts.
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
from pathlib import Path
from typing import Any

from bridge_harness import TIMEOUT_S, Listener, Received

from bridge.mavlink.endpoint import EndpointSettings
from bridge.pipeline import Pipeline
from bridge.protocol.binary import encode_info, encode_sample
from bridge.records import DeviceInfo, MagStatus, RawSample
from bridge.settings import PipelineSettings
from bridge.sources.serial_port import SerialSettings, SerialSource

SENSORS = 0x1 | 0x2 | 0x4
AHRS = 0x200000


class Clock:
    """The bridge clock of a hand-fed pipeline, in s."""

    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def level_sample(k: int, period_us: int = 5000, time_us: int | None = None) -> RawSample:
    """Sample ``k`` of a level, still device (binary: seq ``k``, firmware time k periods)."""
    return RawSample(
        accel=(0, 0, 16384),
        gyro=(3, -2, 1),
        mag=(120, -40, 300),
        temperature=1000,
        mag_status=int(MagStatus.NEW),
        time_us=k * period_us if time_us is None else time_us,
        seq=k & 0xFFFF,
    )


def binary_stream(first: int, count: int, **kwargs: Any) -> list[bytes]:
    return [
        encode_sample(level_sample(k, **kwargs), k & 0xFFFF) for k in range(first, first + count)
    ]


class HandFed:
    """An opened pipeline on a silent pty and a listener."""

    def __init__(self, tmp_path: Path, fmt: str = "binary", **settings: Any) -> None:
        self._master, slave = os.openpty()
        port = os.ttyname(slave)
        os.close(slave)
        self.listener = Listener()
        self.clock = Clock()
        base = PipelineSettings(
            fmt=fmt,
            read_timeout_s=0.0,
            read_hold_max_s=0.0,
            endpoint=EndpointSettings(outputs=(f"udpout:127.0.0.1:{self.listener.port}",)),
        )
        self.pipeline = Pipeline(
            SerialSource(SerialSettings(port=port)),
            dataclasses.replace(base, **settings),
            clock=self.clock,
        )
        self.pipeline.open()
        self.got = Received()
        """Everything the listener received so far, read by a thread as it arrives (the
        simulated clock runs faster than real time; the socket buffer must not overflow)."""
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            msg = self.listener.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                self.got.add(msg)

    def info(self, rate_hz: int = 200) -> None:
        """INFO, after a delimiter that ends whatever came before."""
        data = b"\x00" + encode_info(DeviceInfo(rate_hz=rate_hz), 0)
        self.pipeline.process(data, self.clock.now_s)

    def feed(self, data: bytes, at_s: float) -> None:
        """One read of ``data`` at ``at_s``, then one turn of the loop."""
        self.clock.now_s = at_s
        self.pipeline.process(data, at_s)
        self.pipeline.step()

    def idle(self, at_s: float) -> None:
        self.clock.now_s = at_s
        self.pipeline.step()

    def wait_for(self, what: str, done: Any, timeout_s: float = TIMEOUT_S) -> Received:
        """Wait (wall clock) until ``done(self.got)`` holds; AssertionError naming ``what``."""
        end = time.monotonic() + timeout_s
        while not done(self.got):
            if time.monotonic() > end:
                counts = {name: len(items) for name, items in self.got.by_type.items()}
                raise AssertionError(f"never {what} in {timeout_s} s; got {counts}")
            time.sleep(0.02)
        return self.got

    def settle(self) -> Received:
        """Wait until everything sent so far has arrived: a marker text sent last is seen."""
        marker = f"marker {time.monotonic_ns()}"
        self.pipeline.endpoint.statustext(6, marker)
        return self.wait_for("the marker", lambda got: marker in got.texts())

    def close(self) -> None:
        self._stop.set()
        self._reader.join(timeout=2)
        self.pipeline.close()
        self.listener.close()
        os.close(self._master)
