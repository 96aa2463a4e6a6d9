"""The `imu-bridge heading` client against a real endpoint running in a thread."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from mavlink_testkit import free_udp_port, make_estimate, make_sample

from bridge.mavlink import EndpointError, EndpointSettings, MavlinkEndpoint
from bridge.mavlink.client import request_mag_heading
from bridge.records import LinkHealth


@contextmanager
def running_bridge(
    port: int, heading_rad: float, health: LinkHealth, **settings
) -> Iterator[MavlinkEndpoint]:
    """An endpoint sending to 127.0.0.1:``port``, ticked and polled at ~200 Hz in a thread
    (the endpoint is only touched by that thread until it stops)."""
    endpoint = MavlinkEndpoint(EndpointSettings(outputs=(f"udpout:127.0.0.1:{port}",), **settings))
    endpoint.open()
    endpoint.set_health(health)
    stop = threading.Event()
    failures: list[BaseException] = []

    def loop() -> None:
        try:
            k = 0
            while not stop.is_set():
                t = k * 0.005
                endpoint.publish(make_sample(t), make_estimate(t, mag_heading_rad=heading_rad))
                endpoint.tick()
                endpoint.poll()
                k += 1
                time.sleep(0.005)
        except BaseException as exc:  # surfaced in the test below
            failures.append(exc)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield endpoint
    finally:
        stop.set()
        thread.join(timeout=5.0)
        endpoint.close()
    assert not failures, failures


WITH_MAG = LinkHealth(device_connected=True, mag_present=True, mag_healthy=True)
WITHOUT_MAG = LinkHealth(device_connected=True, mag_present=False)


def test_heading_is_requested_and_returned():
    port = free_udp_port()
    # No periodic MAG_HDG: the only way to get it is the client's REQUEST_MESSAGE.
    with running_bridge(port, 1.25, WITH_MAG, mag_heading_rate_hz=0.0) as endpoint:
        heading = request_mag_heading(f"udpin:127.0.0.1:{port}", timeout_s=30.0)
    assert heading == 1.25
    assert endpoint.stats.packets_received >= 1  # the REQUEST_MESSAGE


def test_heading_from_the_periodic_stream_counts_too():
    port = free_udp_port()
    with running_bridge(port, -0.5, WITH_MAG):
        assert request_mag_heading(f"udpin:127.0.0.1:{port}", timeout_s=3.0) == -0.5


def test_no_bridge_heartbeat_times_out_with_a_hint():
    port = free_udp_port()
    started = time.monotonic()
    with pytest.raises(TimeoutError) as err:
        request_mag_heading(f"udpin:127.0.0.1:{port}", timeout_s=0.3)
    assert time.monotonic() - started < 20.0  # it gives up, it does not hang
    assert str(err.value) == (
        f"no bridge heartbeat on udpin:127.0.0.1:{port} within 0.3 s: is `imu-bridge run` running "
        "with an output to this address?"
    )


def test_no_magnetometer_is_reported_at_once():
    port = free_udp_port()
    with running_bridge(port, math.nan, WITHOUT_MAG):
        started = time.monotonic()
        with pytest.raises(EndpointError, match="has no magnetometer"):
            request_mag_heading(f"udpin:127.0.0.1:{port}", timeout_s=120.0)
        assert time.monotonic() - started < 60.0  # at the answer, not at the timeout


def test_no_heading_yet_times_out_with_a_reason():
    port = free_udp_port()
    with (
        running_bridge(port, math.nan, WITH_MAG),
        pytest.raises(TimeoutError, match="no magnetic heading yet"),
    ):
        # Long enough for a loaded machine to bring the 1 Hz heartbeat and the refusal in: the
        # reason is only given at the timeout.
        request_mag_heading(f"udpin:127.0.0.1:{port}", timeout_s=8.0)


def test_client_reports_a_busy_port():
    port = free_udp_port()
    with running_bridge(port, 1.0, WITH_MAG):
        holder = MavlinkEndpoint(EndpointSettings(outputs=(f"udpin:127.0.0.1:{port}",)))
        holder.open()
        try:
            with pytest.raises(
                EndpointError, match="is another bridge or ground station bound to it"
            ):
                request_mag_heading(f"udpin:127.0.0.1:{port}", timeout_s=1.0)
        finally:
            holder.close()
