"""What a ground station sees when the IMU link misbehaves: a device unplugged mid-run and
plugged back, and garbage on the wire."""

from __future__ import annotations

import os
import threading
import time
import tty

from bridge_harness import Listener, RunningBridge, simulated_bridge

from bridge.clock import BridgeClock
from bridge.mavlink.endpoint import EndpointSettings
from bridge.pipeline import Pipeline, PipelineSettings
from bridge.protocol.binary import encode_info, encode_sample
from bridge.records import DeviceInfo, MagStatus, RawSample
from bridge.sources.serial_port import SerialSettings, SerialSource

SENSORS = 0x1 | 0x2 | 0x4
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5


def test_device_unplugged_and_back(tmp_path):
    sim, listener, bridge = simulated_bridge(tmp_path)
    try:
        before = listener.collect(2.0)
        assert before.of("ATTITUDE"), "no data before the unplug"
        assert before.of("SYS_STATUS")[-1].onboard_control_sensors_health & SENSORS == SENSORS
        assert before.of("HEARTBEAT")[-1].system_status == MAV_STATE_ACTIVE

        sim.unplug()
        unplugged_at = time.monotonic()
        during = listener.collect(3.0)
        # Heartbeat and status keep coming, with the sensors unhealthy.
        assert len(during.of("HEARTBEAT")) >= 2
        assert during.of("HEARTBEAT")[-1].system_status == MAV_STATE_CRITICAL
        status = during.of("SYS_STATUS")[-1]
        assert status.onboard_control_sensors_health & SENSORS == 0
        assert status.onboard_control_sensors_present & SENSORS == SENSORS
        assert any("IMU link lost" in t for t in during.texts()), during.texts()
        late = [t for t, _ in during.by_type.get("ATTITUDE", []) if t > unplugged_at + 0.5]
        assert not late, "ATTITUDE kept coming from a device that is gone"

        sim.replug()
        after = listener.collect(5.0)
        assert any("IMU link restored" in t for t in after.texts()), after.texts()
        assert len(after.of("ATTITUDE")) > 50, "data did not resume"
        assert after.of("SYS_STATUS")[-1].onboard_control_sensors_health & SENSORS == SENSORS
        assert after.of("HEARTBEAT")[-1].system_status == MAV_STATE_ACTIVE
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
    device = threading.Thread(target=_device, args=(master, corrupt_every, n_samples, stop))
    try:
        bridge.start()
        time.sleep(0.3)  # let the bridge open the port before the device talks
        device.start()
        got = listener.collect(n_samples * 0.005 + 2.5)  # + two SYS_STATUS periods
        status = got.of("SYS_STATUS")
        assert status[-1].errors_comm == n_samples // corrupt_every
        assert max(s.drop_rate_comm for s in status) > 0  # the corrupt frames were lost samples
        assert len(got.of("ATTITUDE")) > 100  # and the good ones kept flowing
        assert bridge.pipeline.decoder.stats.samples_lost == n_samples // corrupt_every
    finally:
        stop.set()
        if device.is_alive():
            device.join()
        bridge.stop()
        listener.close()
        os.close(master)
        os.close(slave)
