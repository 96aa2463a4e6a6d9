"""Helpers for the endpoint tests: free ports, a pymavlink ground-station peer, records."""

from __future__ import annotations

import math
import socket
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from bridge.mavlink import EndpointSettings, MavlinkEndpoint
from bridge.mavlink.connection import open_connection, read_pending
from bridge.records import Estimate, EstimatorFlags, ImuSample, RawSample

GCS_SYSTEM = 255
GCS_COMPONENT = 190
WAIT_S = 2.0
"""Upper bound for anything to arrive over loopback UDP; normally it takes microseconds."""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ManualClock:
    """An endpoint clock the test moves by hand (seconds since bridge start)."""

    def __init__(self, now_s: float = 0.0):
        self.now_s = now_s

    def __call__(self) -> float:
        return self.now_s


class Peer:
    """A ground station on udpin: it learns the bridge's address from the first packet it gets.

    Every message received is kept in ``received`` (nothing is thrown away while waiting).
    """

    def __init__(
        self, port: int | None = None, system: int = GCS_SYSTEM, component: int = GCS_COMPONENT
    ):
        self.port = port if port is not None else free_udp_port()
        self.url = f"udpin:127.0.0.1:{self.port}"
        self.conn = open_connection(self.url, system, component)
        self.received: list[Any] = []
        """Everything ever received."""
        self._unread: deque[Any] = deque()
        """Received but not yet looked at by wait_for/collect_until_marker."""
        self.bad_packets = 0

    @property
    def bridge_output(self) -> str:
        """The endpoint output that sends to this peer."""
        return f"udpout:127.0.0.1:{self.port}"

    def close(self) -> None:
        self.conn.close()

    def read(self) -> None:
        """Move what waits on the socket into the unread queue (keeps the socket buffer from
        overflowing during a burst)."""
        result = read_pending(self.conn, max_messages=100000)
        self.bad_packets += result.bad_packets
        self.received.extend(result.messages)
        self._unread.extend(result.messages)

    def drain(self) -> list[Any]:
        """Every message not looked at yet (reading what is waiting on the socket first)."""
        self.read()
        msgs = list(self._unread)
        self._unread.clear()
        return msgs

    def wait_for(
        self,
        predicate: Callable[[Any], bool],
        timeout_s: float = WAIT_S,
        pump: Callable[[], object] | None = None,
    ) -> Any:
        """The first new message matching ``predicate``; ``pump`` (e.g. endpoint.poll) runs
        between reads. Raises AssertionError on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            if pump is not None:
                pump()
            self.read()
            while self._unread:
                msg = self._unread.popleft()
                if predicate(msg):
                    return msg
            if time.monotonic() > deadline:
                kinds = sorted({m.get_type() for m in self.received})
                raise AssertionError(f"no matching message within {timeout_s} s; got {kinds}")
            time.sleep(0.001)

    def wait_type(
        self, kind: str, timeout_s: float = WAIT_S, pump: Callable[[], object] | None = None
    ) -> Any:
        return self.wait_for(lambda m: m.get_type() == kind, timeout_s, pump)

    def collect_until_marker(self, marker: str, timeout_s: float = WAIT_S) -> list[Any]:
        """All messages before a STATUSTEXT ``marker`` (loopback UDP keeps order)."""
        before: list[Any] = []
        deadline = time.monotonic() + timeout_s
        while True:
            self.read()
            while self._unread:
                msg = self._unread.popleft()
                if msg.get_type() == "STATUSTEXT" and msg.text == marker:
                    return before
                before.append(msg)
            if time.monotonic() > deadline:
                raise AssertionError(f"marker {marker!r} did not arrive within {timeout_s} s")
            time.sleep(0.001)

    def command_long(
        self,
        command: int,
        params: Iterable[float] = (),
        target_system: int = 1,
        target_component: int = 1,
    ) -> None:
        p = [*params, *([0.0] * 7)][:7]
        self.conn.mav.command_long_send(target_system, target_component, command, 0, *p)

    def command_int(
        self,
        command: int,
        params: Iterable[float] = (),
        target_system: int = 1,
        target_component: int = 1,
    ) -> None:
        p = [*params, *([0.0] * 7)][:7]
        self.conn.mav.command_int_send(
            target_system,
            target_component,
            0,
            command,
            0,
            0,
            p[0],
            p[1],
            p[2],
            p[3],
            int(p[4]),
            int(p[5]),
            p[6],
        )


def connect(peer: Peer, endpoint: MavlinkEndpoint) -> None:
    """Make the peer know the endpoint's address: take the endpoint's first tick (HEARTBEAT,
    then SYS_STATUS; no heading yet)."""
    endpoint.tick()
    peer.wait_type("HEARTBEAT")
    peer.wait_type("SYS_STATUS")


def make_endpoint(
    *outputs: str, clock: ManualClock | None = None, **settings: Any
) -> MavlinkEndpoint:
    endpoint = MavlinkEndpoint(
        EndpointSettings(outputs=tuple(outputs), **settings), clock=clock or ManualClock()
    )
    endpoint.open()
    return endpoint


def make_sample(
    time_s: float,
    accel_mps2: Iterable[float] = (0.0, 0.0, -9.80665),
    gyro_rads: Iterable[float] = (0.0, 0.0, 0.0),
    mag_ut: Iterable[float] | None = (20.0, 0.0, 40.0),
    temperature_c: float = 25.0,
    raw: RawSample | None = None,
) -> ImuSample:
    if raw is None:
        raw = RawSample(accel=(0, 0, -16384), gyro=(0, 0, 0), mag=(0, 0, 0), arrival_s=time_s)
    return ImuSample(
        time_s=time_s,
        dt_s=0.005,
        gyro_rads=np.array(list(gyro_rads), dtype=float),
        accel_mps2=np.array(list(accel_mps2), dtype=float),
        mag_ut=None if mag_ut is None else np.array(list(mag_ut), dtype=float),
        temperature_c=temperature_c,
        raw=raw,
    )


def make_estimate(
    time_s: float,
    quaternion: Iterable[float] = (1.0, 0.0, 0.0, 0.0),
    euler_rad: Iterable[float] = (0.0, 0.0, 0.0),
    rates_rads: Iterable[float] = (0.0, 0.0, 0.0),
    velocity_mps: Iterable[float] = (0.0, 0.0, 0.0),
    position_m: Iterable[float] = (0.0, 0.0, 0.0),
    mag_heading_rad: float = math.nan,
    flags: EstimatorFlags = EstimatorFlags.INITIALISED,
) -> Estimate:
    return Estimate(
        time_s=time_s,
        quaternion=np.array(list(quaternion), dtype=float),
        euler_rad=np.array(list(euler_rad), dtype=float),
        rates_rads=np.array(list(rates_rads), dtype=float),
        velocity_mps=np.array(list(velocity_mps), dtype=float),
        position_m=np.array(list(position_m), dtype=float),
        mag_heading_rad=mag_heading_rad,
        flags=flags,
    )


def publish_run(
    endpoint: MavlinkEndpoint, start_s: float, count: int, *readers: Peer, rate_hz: float = 200.0
) -> None:
    """``count`` samples at exactly ``rate_hz`` from ``start_s``; ``readers`` read along so a
    burst does not overflow their socket buffers."""
    for k in range(count):
        t = start_s + k / rate_hz
        endpoint.publish(make_sample(t), make_estimate(t))
        if k % 8 == 7:
            for peer in readers:
                peer.read()


def of_type(msgs: Iterable[Any], kind: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == kind]


def texts(msgs: Iterable[Any]) -> list[str]:
    """The STATUSTEXTs among ``msgs`` as a person reads them: chunks sharing an id (MAVLink 2's
    id/chunk_seq) joined in order, each text where its first chunk arrived."""
    out: list[str] = []
    pending: dict[int, int] = {}
    for msg in of_type(msgs, "STATUSTEXT"):
        if msg.id == 0:
            out.append(msg.text)
        elif msg.id in pending:
            out[pending[msg.id]] += msg.text
        else:
            pending[msg.id] = len(out)
            out.append(msg.text)
    return out
