"""Helpers for the TUI tests: a real bridge endpoint driven in a thread, known records, ports.

The endpoint is the bridge's own ``MavlinkEndpoint`` sending to the monitor's udpin port, driven
the way the pipeline drives it (``publish`` per sample at the sample rate on the wall clock,
``tick``, ``poll``), so the monitor sees exactly the messages a running bridge sends.
"""

from __future__ import annotations

import asyncio
import math
import queue
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bridge.mavlink.connection import open_connection
from bridge.mavlink.endpoint import EndpointRequest, EndpointSettings, MavlinkEndpoint
from bridge.records import Estimate, ImuSample, LinkHealth

WAIT_S = 3.0
"""Upper bound for anything to show up over loopback; normally it takes milliseconds."""

ROLL_DEG, PITCH_DEG, YAW_DEG = 10.0, -5.0, 30.0
RATES_DEG_S = (1.0, 2.0, -3.0)
POSITION_M = (1.5, -2.25, 0.5)
VELOCITY_MPS = (0.1, 0.2, -0.3)
HEADING_DEG = 123.4
ACCEL_MPS2 = (0.5, -0.25, -9.8)
GYRO_DEG_S = (0.5, -1.25, 2.0)
MAG_UT = (20.0, -5.0, 40.0)
TEMPERATURE_C = 31.5

HEALTH = LinkHealth(
    device_connected=True,
    gyro_healthy=True,
    accel_healthy=True,
    mag_present=True,
    mag_healthy=False,
    ahrs_healthy=True,
    errors_comm=7,
    drop_rate_comm=125,
)
"""Magnetometer present but unhealthy, 7 corrupt frames, 1.25 % of samples lost."""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(w, x, y, z) of the ZYX (yaw, pitch, roll) rotation, body to NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def make_sample(time_s: float = 0.0) -> ImuSample:
    return ImuSample(
        time_s=time_s,
        dt_s=0.005,
        gyro_rads=np.radians(GYRO_DEG_S),
        accel_mps2=np.array(ACCEL_MPS2),
        mag_ut=np.array(MAG_UT),
        temperature_c=TEMPERATURE_C,
    )


def make_estimate(
    time_s: float = 0.0,
    roll_deg: float = ROLL_DEG,
    pitch_deg: float = PITCH_DEG,
    heading_deg: float = HEADING_DEG,
) -> Estimate:
    euler = np.radians([roll_deg, pitch_deg, YAW_DEG])
    return Estimate(
        time_s=time_s,
        quaternion=quaternion_from_euler(*euler),
        euler_rad=euler,
        rates_rads=np.radians(RATES_DEG_S),
        velocity_mps=np.array(VELOCITY_MPS),
        position_m=np.array(POSITION_M),
        mag_heading_rad=math.radians(heading_deg),
    )


Values = Callable[[float], tuple[ImuSample, Estimate]]


def constant_values(time_s: float) -> tuple[ImuSample, Estimate]:
    return make_sample(time_s), make_estimate(time_s)


class BridgeThread:
    """A bridge endpoint sending to 127.0.0.1:``port``, driven at ``sample_rate_hz`` in its own
    thread (the endpoint is not thread-safe: only that thread touches it; ``call`` queues work
    for it). ``values(t)`` gives the sample and estimate published at bridge time ``t``."""

    def __init__(
        self,
        port: int,
        values: Values = constant_values,
        health: LinkHealth | None = HEALTH,
        sample_rate_hz: float = 200.0,
        **settings: Any,
    ):
        self.endpoint = MavlinkEndpoint(
            EndpointSettings(outputs=(f"udpout:127.0.0.1:{port}",), **settings)
        )
        self._values = values
        self._health = health
        self._period_s = 1.0 / sample_rate_hz
        self._sample_rate_hz = sample_rate_hz
        self._calls: queue.Queue[Callable[[MavlinkEndpoint], None]] = queue.Queue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._lock = threading.Lock()
        self._requests: list[EndpointRequest] = []
        self.failures: list[BaseException] = []

    def __enter__(self) -> BridgeThread:
        self.endpoint.open()
        self.endpoint.set_sample_rate(self._sample_rate_hz)
        if self._health is not None:
            self.endpoint.set_health(self._health)
        self._thread.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.endpoint.close()
        assert not self.failures, self.failures

    def call(self, work: Callable[[MavlinkEndpoint], None]) -> None:
        """Run ``work(endpoint)`` in the bridge thread at its next step."""
        self._calls.put(work)

    @property
    def requests(self) -> list[EndpointRequest]:
        """Everything ``poll()`` returned so far."""
        with self._lock:
            return list(self._requests)

    def _loop(self) -> None:
        start = time.monotonic()
        next_s = start
        try:
            while not self._stop.is_set():
                while not self._calls.empty():
                    self._calls.get_nowait()(self.endpoint)
                t = time.monotonic() - start
                sample, estimate = self._values(t)
                self.endpoint.publish(sample, estimate)
                self.endpoint.tick()
                found = self.endpoint.poll()
                if found:
                    with self._lock:
                        self._requests.extend(found)
                next_s += self._period_s
                delay = next_s - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
                else:
                    next_s = time.monotonic()  # fell behind: do not try to catch up in a burst
        except BaseException as exc:  # surfaced by stop()
            self.failures.append(exc)


class PeerVehicle:
    """A plain pymavlink peer posing as the bridge (system 1, component 1) that sends only what
    a test tells it to, when it tells it to: exact values and sequences that the bridge's
    endpoint, driven by an estimator and its clocks, would not give on demand. It sends to the
    monitor's udpin ``port``."""

    def __init__(self, port: int, system_id: int = 1, component_id: int = 1):
        self._conn = open_connection(f"udpout:127.0.0.1:{port}", system_id, component_id)

    def __enter__(self) -> PeerVehicle:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._conn.close()

    def heartbeat(self) -> None:
        """A HEARTBEAT as the bridge sends it with a device connected: MAV_TYPE_GENERIC,
        MAV_AUTOPILOT_GENERIC, MAV_STATE_ACTIVE."""
        self._conn.mav.heartbeat_send(0, 0, 0, 0, 4)

    def named_int(self, name: str, value: int, time_boot_ms: int) -> None:
        self._conn.mav.named_value_int_send(time_boot_ms, name.encode("ascii"), value)

    def sys_status(
        self, errors_comm: int, drop_rate_comm: int, errors_count: tuple[int, int, int, int]
    ) -> None:
        """A SYS_STATUS with gyro, accel, mag and AHRS present and healthy and these link
        counters (drop_rate_comm in 0.01 %)."""
        sensors = 0x200007
        self._conn.mav.sys_status_send(
            sensors, sensors, sensors, 0, 0, -1, -1, drop_rate_comm, errors_comm, *errors_count
        )


async def wait_until(pilot: Any, condition: Callable[[], bool], timeout_s: float = WAIT_S) -> None:
    """Let the app run until ``condition()`` holds; fail with a clear message after timeout."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        await pilot.pause(0.05)


def wait_for(condition: Callable[[], bool], timeout_s: float = WAIT_S) -> None:
    """The same for code outside the app (blocking, polls every 10 ms)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        time.sleep(0.01)


def run(coro: Any) -> Any:
    """Run a test coroutine (no pytest-asyncio needed)."""
    return asyncio.run(coro)


def screen_text(app: Any) -> str:
    """The whole screen as plain text, one line per terminal row."""
    return "\n".join(strip.text.rstrip() for strip in app.screen._compositor.render_strips())
