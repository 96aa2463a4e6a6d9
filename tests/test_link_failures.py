"""What a ground station sees when the IMU link misbehaves: a device unplugged mid-run and
plugged back, and garbage on the wire.

The listener waits for what must arrive and checks it by the order the bridge sent it in (the
STATUSTEXT that reports the loss, then what follows it), not by arrival times, so a loaded
machine changes nothing but the test's duration.
"""

from __future__ import annotations

import os
import threading
import time
import tty

from bridge_harness import TIMEOUT_S, Listener, Received, RunningBridge, simulated_bridge

from bridge.clock import BridgeClock
from bridge.mavlink.endpoint import EndpointSettings
from bridge.pipeline import Pipeline
from bridge.protocol.binary import encode_info, encode_sample
from bridge.records import DeviceInfo, MagStatus, RawSample
from bridge.settings import PipelineSettings
from bridge.sources.serial_port import SerialSettings, SerialSource

SENSORS = 0x1 | 0x2 | 0x4
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5


def _flowing(got: Received, attitudes: int = 1) -> bool:
    """Data coming (``attitudes`` ATTITUDE at least), and the latest SYS_STATUS and HEARTBEAT
    say the sensors are healthy and the vehicle active."""
    status, heartbeat = got.of("SYS_STATUS"), got.of("HEARTBEAT")
    return (
        len(got.of("ATTITUDE")) >= attitudes
        and bool(status)
        and status[-1].onboard_control_sensors_health & SENSORS == SENSORS
        and bool(heartbeat)
        and heartbeat[-1].system_status == MAV_STATE_ACTIVE
    )


def test_device_unplugged_and_back(tmp_path):
    sim, listener, bridge = simulated_bridge(tmp_path)
    try:
        listener.collect_until("data with healthy sensors", _flowing)

        sim.unplug()
        during = listener.collect_until(
            "the loss reported, then two HEARTBEAT and a SYS_STATUS",
            lambda got: (
                len((lost := got.after_text("IMU link lost")).of("HEARTBEAT")) >= 2
                and bool(lost.of("SYS_STATUS"))
            ),
        )
        # Heartbeat and status keep coming, with the sensors unhealthy.
        lost = during.after_text("IMU link lost")
        assert lost.of("HEARTBEAT")[-1].system_status == MAV_STATE_CRITICAL
        status = lost.of("SYS_STATUS")[-1]
        assert status.onboard_control_sensors_health & SENSORS == 0
        assert status.onboard_control_sensors_present & SENSORS == SENSORS
        assert not lost.of("ATTITUDE"), "ATTITUDE kept coming from a device that is gone"

        sim.replug()
        listener.collect_until(
            "the link restored, 50 ATTITUDE and healthy sensors after it",
            lambda got: _flowing(got.after_text("IMU link restored"), attitudes=50),
        )
        assert bridge.pipeline.stats.disconnects == 1
    finally:
        bridge.stop()
        listener.close()
        sim.stop()


def _device(master: int, corrupt_every: int, n_samples: int, stop: threading.Event) -> None:
    """A device on a pty that sends INFO, then 200 Hz samples, every n-th with one byte flipped."""
    os.write(master, encode_info(DeviceInfo(), 0))
    t0 = time.monotonic()
    for k in range(1, n_samples + 1):
        if stop.is_set():
            return
        raw = RawSample(
            accel=(0, 0, 16384),
            gyro=(0, 0, 0),
            mag=(100, 200, -300),
            temperature=1000,
            mag_status=int(MagStatus.NEW),
            time_us=k * 5000,
            seq=k,
        )
        wire = bytearray(encode_sample(raw, k))
        if k % corrupt_every == 0:
            wire[5] ^= 0x10  # a bit error on the line: the CRC must catch it
        os.write(master, bytes(wire))
        delay = t0 + k * 0.005 - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def test_garbage_on_the_wire_is_counted_not_fatal():
    master, slave = os.openpty()
    tty.setraw(slave)
    listener = Listener()
    settings = PipelineSettings(
        endpoint=EndpointSettings(outputs=(f"udpout:127.0.0.1:{listener.port}",))
    )
    source = SerialSource(SerialSettings(port=os.ttyname(slave)))
    bridge = RunningBridge(Pipeline(source, settings, clock=BridgeClock()))
    stop = threading.Event()
    n_samples, corrupt_every = 810, 40  # ends on a good sample, which reveals the last gap
    corrupt = n_samples // corrupt_every
    device = threading.Thread(target=_device, args=(master, corrupt_every, n_samples, stop))
    try:
        bridge.start()
        # The device talks once the bridge has the port open (opening flushes its input).
        deadline = time.monotonic() + TIMEOUT_S
        while not source.connected:
            assert time.monotonic() < deadline, "the bridge never opened the port"
            time.sleep(0.01)
        device.start()
        got = listener.collect_until(
            "a SYS_STATUS counting every corrupt frame after the device finished",
            lambda got: (
                not device.is_alive()
                and bool(status := got.of("SYS_STATUS"))
                and status[-1].errors_comm >= corrupt
            ),
        )
        status = got.of("SYS_STATUS")
        assert status[-1].errors_comm == corrupt
        assert max(s.drop_rate_comm for s in status) > 0  # the corrupt frames were lost samples
        assert len(got.of("ATTITUDE")) > 100  # and the good ones kept flowing
        assert bridge.pipeline.decoder.stats.samples_lost == corrupt
    finally:
        stop.set()
        if device.is_alive():
            device.join()
        bridge.stop()
        listener.close()
        os.close(master)
        os.close(slave)
