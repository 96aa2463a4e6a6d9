"""Device faults on a real pty, seen by a real pymavlink ground station: unplugged and replugged
behind a by-id style symlink, stalled, at the wrong baud rate, reset mid-stream. In each the
bridge keeps running, says what happened (STATUSTEXT, SYS_STATUS), and data flows again soon
after the device is back.

Recovery is measured on the wall clock, from the moment the device is back to the first
ATTITUDE after it, and asserted with a bound a loaded machine meets (``RECOVERY_BOUND_S``);
the figures are printed (``pytest -s``).
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from bridge_harness import Listener, Received, RunningBridge
from pty_device import PtyDevice

from bridge.clock import BridgeClock
from bridge.mavlink.endpoint import EndpointSettings
from bridge.pipeline import Pipeline
from bridge.settings import PipelineSettings
from bridge.sources.serial_port import SerialSettings, SerialSource

SENSORS = 0x1 | 0x2 | 0x4
RECOVERY_BOUND_S = 5.0
"""What "within about a second" must stay under on a busy shared machine."""


class Rig:
    def __init__(self, tmp_path: Path) -> None:
        self.device = PtyDevice(tmp_path / "usb-Arduino_Nano_IMU-if00-port0")
        self.listener = Listener()
        settings = PipelineSettings(
            endpoint=EndpointSettings(outputs=(f"udpout:127.0.0.1:{self.listener.port}",))
        )
        self.source = SerialSource(SerialSettings(port=str(self.device.link)))
        self.bridge = RunningBridge(Pipeline(self.source, settings, clock=BridgeClock())).start()
        self.got = Received()

    def until(self, what: str, done) -> Received:
        """Keep collecting (everything, in order) until ``done(all received so far)``."""
        more = self.listener.collect_until(what, lambda got: done(_merged(self.got, got)))
        for msg in more.in_order:
            self.got.add(msg)
        return self.got

    def recovery_s(self, back_monotonic: float, after_text: str) -> float:
        """Wall-clock s from ``back_monotonic`` to the first ATTITUDE after ``after_text``."""
        self.until(
            f"ATTITUDE after {after_text!r}",
            lambda got: bool(got.after_text(after_text).of("ATTITUDE")),
        )
        first = _first_after(self.got, after_text, "ATTITUDE")
        return first - back_monotonic

    def close(self) -> None:
        self.bridge.stop()
        self.listener.close()
        self.device.stop()


def _merged(a: Received, b: Received) -> Received:
    merged = Received()
    for msg in a.in_order + b.in_order:
        merged.in_order.append(msg)
    for name in set(a.by_type) | set(b.by_type):
        merged.by_type[name] = a.by_type.get(name, []) + b.by_type.get(name, [])
    return merged


def _first_after(got: Received, text: str, name: str) -> float:
    """Arrival (monotonic s) of the first ``name`` after the STATUSTEXT containing ``text``."""
    target = got.after_text(text).of(name)[0]
    return next(t for t, m in got.by_type[name] if m is target)


def _healthy(got: Received, attitudes: int = 20) -> bool:
    status = got.of("SYS_STATUS")
    return (
        len(got.of("ATTITUDE")) >= attitudes
        and bool(status)
        and status[-1].onboard_control_sensors_health & SENSORS == SENSORS
    )


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    try:
        r.until("data with healthy sensors", _healthy)
        yield r
    finally:
        r.close()


def test_unplugged_and_replugged_behind_a_symlink(rig: Rig) -> None:
    old_node = rig.device.node
    rig.device.unplug()
    rig.until("the loss reported", lambda got: "IMU link lost" in " ".join(got.texts()))
    time.sleep(2.0)  # long enough for the reconnect backoff to reach its cap
    rig.device.plug()
    back = time.monotonic()
    assert rig.device.node != old_node and os.path.realpath(rig.device.link) == rig.device.node
    recovery = rig.recovery_s(back, "IMU link restored")
    print(f"\nreplug -> first ATTITUDE: {recovery:.2f} s")
    assert recovery < RECOVERY_BOUND_S
    got = rig.until(
        "healthy after the replug", lambda g: _healthy(g.after_text("IMU link restored"))
    )
    lost = got.after_text("IMU link lost")
    assert any(s.onboard_control_sensors_health & SENSORS == 0 for s in lost.of("SYS_STATUS"))
    assert any(t.startswith("IMU data resumed after ") for t in lost.texts())
    assert got.of("SYS_STATUS")[-1].errors_count2 >= 1
    assert rig.source.reconnect_count == 1


def test_stalled_device(rig: Rig) -> None:
    rig.device.mode = "stalled"
    rig.until("the silence reported", lambda got: "IMU silent: no samples for 0.5 s" in got.texts())
    time.sleep(1.0)
    rig.device.mode = "normal"
    back = time.monotonic()
    recovery = rig.recovery_s(back, "IMU data resumed after")
    print(f"\nstall ends -> first ATTITUDE: {recovery:.2f} s")
    assert recovery < RECOVERY_BOUND_S
    got = rig.until("healthy again", lambda g: _healthy(g.after_text("IMU data resumed")))
    silent = got.after_text("IMU silent")
    assert silent.of("SYS_STATUS")[0].onboard_control_sensors_health & SENSORS == 0
    assert got.of("SYS_STATUS")[-1].errors_count2 >= 1


def test_wrong_baud_rate_garbage(rig: Rig) -> None:
    rig.device.mode = "garbage"
    rig.until(
        "the input reported unusable",
        lambda got: any(t.startswith("IMU input unusable (wrong baud?)") for t in got.texts()),
    )
    got = rig.until(
        "a SYS_STATUS after the report",
        lambda g: bool(g.after_text("IMU input unusable").of("SYS_STATUS")),
    )
    status = got.after_text("IMU input unusable").of("SYS_STATUS")[0]
    assert status.onboard_control_sensors_health & SENSORS == 0
    rig.device.mode = "normal"
    back = time.monotonic()
    recovery = rig.recovery_s(back, "IMU input unusable")
    print(f"\nright baud -> first ATTITUDE: {recovery:.2f} s")
    assert recovery < RECOVERY_BOUND_S
    got = rig.until("healthy again", lambda g: _healthy(g.after_text("IMU input unusable")))
    assert sum(t.startswith("IMU input unusable") for t in got.texts()) == 1  # not flooding


def test_device_reset_mid_stream(rig: Rig) -> None:
    rig.device.reset()
    back = time.monotonic()
    recovery = rig.recovery_s(back, "IMU restarted")
    print(f"\nreset -> first ATTITUDE: {recovery:.2f} s")
    assert recovery < RECOVERY_BOUND_S
    got = rig.until(
        "the restart counted and the sensors healthy",
        lambda g: (
            _healthy(g.after_text("IMU restarted")) and g.of("SYS_STATUS")[-1].errors_count3 >= 1
        ),
    )
    after = got.after_text("IMU restarted")
    times = [m.time_boot_ms for m in after.of("ATTITUDE")]
    assert all(b >= a for a, b in itertools.pairwise(times))
    assert rig.bridge.pipeline.decoder.stats.device_restarts == 1
