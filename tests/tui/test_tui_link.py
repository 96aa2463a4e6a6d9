"""What the client knows about the link, against real bridge endpoints over loopback UDP: its
state, a restarted bridge, two bridges with the same ids, packet loss and stream rates."""

from __future__ import annotations

import socket
import threading

import pytest
from tui_testkit import WAIT_S, BridgeThread, free_udp_port, wait_for

from bridge.mavlink.connection import split_packets
from tui.client import MavlinkClient
from tui.settings import ClientSettings

FAST_HEARTBEAT = {"heartbeat_rate_hz": 10.0}
"""Bridge heartbeats at 10 Hz, so a short heartbeat timeout does not flap between them."""


def texts(client: MavlinkClient) -> list[str]:
    return [entry.text for entry in client.log_since(0)]


def boot_ms(client: MavlinkClient) -> int:
    msg = client.latest("ATTITUDE")
    return -1 if msg is None else int(msg.time_boot_ms)


def test_the_link_state_is_waiting_then_connected_then_lost_then_connected_again():
    port = free_udp_port()
    settings = ClientSettings(heartbeat_timeout_s=1.0)
    with MavlinkClient(f"udpin:127.0.0.1:{port}", settings) as client:
        waiting = client.snapshot()
        assert (waiting.link_state, waiting.vehicle, waiting.packet_loss_pct) == (
            "waiting",
            None,
            None,
        )
        assert waiting.link_state_age_s >= 0.0
        with BridgeThread(port, **FAST_HEARTBEAT):
            wait_for(lambda: client.snapshot().link_state == "connected")
            wait_for(lambda: client.snapshot().is_fresh("ATTITUDE", max_age_s=1.0))
        wait_for(lambda: client.snapshot().link_state == "lost")
        assert client.snapshot().heartbeat_lost
        # Every value goes stale, and says how stale. A message the bridge sent between its
        # last two heartbeats is younger than the last one, so its age passes the timeout a
        # little after the link is lost: wait for all of them, not only the heartbeat.
        wait_for(
            lambda: all(age > 1.0 for age in client.snapshot().message_age_s.values()),
            timeout_s=2.0,
        )
        lost = client.snapshot()
        assert lost.heartbeat_lost and lost.message_age_s
        assert not any(lost.is_fresh(kind, max_age_s=1.0) for kind in lost.latest)
        assert lost.link_state_age_s >= 0.0
        later = client.snapshot()
        assert later.link_state_age_s >= lost.link_state_age_s
        with BridgeThread(port, **FAST_HEARTBEAT):
            wait_for(lambda: client.snapshot().link_state == "connected")
            back = client.snapshot()
    assert not back.heartbeat_lost
    log = texts(client)
    assert sum(t.startswith("bridge heartbeat lost") for t in log) == 1
    assert log.count("bridge heartbeat from 1/1") == 2


def test_a_restarted_bridge_is_noticed_counted_and_logged():
    port = free_udp_port()
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client:
        with BridgeThread(port, **FAST_HEARTBEAT):
            wait_for(lambda: boot_ms(client) > 1000, timeout_s=WAIT_S + 2.0)
            assert client.snapshot().restarts == 0
        with BridgeThread(port, **FAST_HEARTBEAT):
            wait_for(lambda: client.snapshot().restarts == 1)
            snap = client.snapshot()
            # A new bridge process is not a second vehicle.
            assert snap.duplicate_vehicle is None
    assert snap.restart_age_s is not None and snap.restart_age_s >= 0.0
    restarted = [t for t in texts(client) if "restarted" in t]
    assert len(restarted) == 1
    assert restarted[0].startswith("bridge 1/1 restarted: its clock went back from ")


def test_two_bridges_with_the_same_ids_on_one_port_are_flagged_once_then_cleared():
    port = free_udp_port()
    settings = ClientSettings(duplicate_hold_s=1.0)
    with MavlinkClient(f"udpin:127.0.0.1:{port}", settings) as client:
        with BridgeThread(port):
            wait_for(lambda: boot_ms(client) > 500, timeout_s=WAIT_S + 2.0)
            with BridgeThread(port):
                wait_for(lambda: client.snapshot().duplicate_vehicle is not None)
                snap = client.snapshot()
                count = client.snapshot().packets_received
                wait_for(lambda: client.snapshot().packets_received > count + 500)
                assert client.snapshot().restarts == 0
                # Each bridge's sequence numbers are followed on their own: no phantom loss.
                loss = client.snapshot().packet_loss_pct
                assert loss is not None and loss < 5.0
            wait_for(lambda: client.snapshot().duplicate_vehicle is None)
        log = texts(client)
    reason = snap.duplicate_vehicle
    assert reason is not None and "system 1 component 1" in reason
    assert "two addresses" in reason
    flagged = [t for t in log if t.startswith("two senders use system 1 component 1")]
    assert flagged == [reason]
    assert "only one sender uses system 1 component 1 now" in log
    assert not any("restarted" in t for t in log)


HEARTBEAT_ID = 0


def is_heartbeat(datagram: bytes) -> bool:
    """A MAVLink 2 HEARTBEAT (message id in header bytes 7..9, little-endian)."""
    return len(datagram) > 10 and datagram[0] == 0xFD and datagram[7:10] == b"\0\0\0"


class DroppingRelay:
    """Forwards datagrams from 127.0.0.1:``listen_port`` to ``to_port``, dropping every
    ``drop_every``-th one but HEARTBEATs (so the vehicle is never lost; the bridge sends them
    alone); ``dropped`` and ``forwarded`` count the MAVLink packets in those datagrams."""

    def __init__(self, to_port: int, drop_every: int):
        self._in = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._in.bind(("127.0.0.1", 0))
        self._in.settimeout(0.1)
        self.listen_port = self._in.getsockname()[1]
        self._out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._to = ("127.0.0.1", to_port)
        self._drop_every = drop_every
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self.forwarded = self.dropped = 0

    def __enter__(self) -> DroppingRelay:
        self._thread.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._in.close()
        self._out.close()

    def _loop(self) -> None:
        n = 0
        while not self._stop.is_set():
            try:
                data = self._in.recv(65535)
            except TimeoutError:
                continue
            if not is_heartbeat(data):
                n += 1
            # A datagram may hold several packets (the messages of one sample): count packets,
            # as the sequence numbers do.
            packets = len(split_packets(data) or [data])
            if not is_heartbeat(data) and n % self._drop_every == 0:
                self.dropped += packets
            else:
                self.forwarded += packets
                self._out.sendto(data, self._to)


@pytest.mark.parametrize("drop_every", [10, 4])
def test_packet_loss_is_measured_from_sequence_numbers(drop_every: int):
    port = free_udp_port()
    with (
        MavlinkClient(f"udpin:127.0.0.1:{port}") as client,
        DroppingRelay(port, drop_every) as relay,
        BridgeThread(relay.listen_port),
    ):
        wait_for(lambda: client.snapshot().vehicle is not None)
        wait_for(lambda: relay.forwarded > 1000, timeout_s=WAIT_S + 5.0)
        loss = client.snapshot().packet_loss_pct
        dropped, forwarded = relay.dropped, relay.forwarded
    assert dropped > 0
    expected_pct = 100.0 * dropped / (dropped + forwarded)  # nearly 100 / drop_every
    assert loss is not None and loss == pytest.approx(expected_pct, abs=1.0)


def test_no_loss_on_a_clean_link():
    port = free_udp_port()
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client, BridgeThread(port):
        wait_for(lambda: client.snapshot().packets_received > 500, timeout_s=WAIT_S + 2.0)
        assert client.snapshot().packet_loss_pct == 0.0


def counts(client: MavlinkClient) -> tuple[int, int]:
    c = client.snapshot().counts
    return c.get("ATTITUDE", 0), c.get("HIGHRES_IMU", 0)


def attitude_share(client: MavlinkClient, imu_messages: int) -> float:
    """ATTITUDE messages per HIGHRES_IMU (50 Hz) while ``imu_messages`` HIGHRES_IMU arrive."""
    attitude0, imu0 = counts(client)
    wait_for(lambda: counts(client)[1] >= imu0 + imu_messages, timeout_s=WAIT_S + 10.0)
    attitude1, imu1 = counts(client)
    return (attitude1 - attitude0) / (imu1 - imu0)


def test_stream_rates_are_set_and_read_back_with_message_interval():
    port = free_udp_port()
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client, BridgeThread(port):
        wait_for(lambda: client.snapshot().vehicle is not None)
        assert client.request_message_interval("ATTITUDE")
        wait_for(lambda: client.snapshot().message_intervals_us.get("ATTITUDE") == 20_000)
        assert attitude_share(client, 100) == pytest.approx(1.0, abs=0.2)

        assert client.set_message_rate("ATTITUDE", 10.0)
        wait_for(lambda: client.snapshot().message_intervals_us.get("ATTITUDE") == 100_000)
        assert "rate ATTITUDE 10 Hz: COMMAND_ACK ACCEPTED" in texts(client)
        assert attitude_share(client, 250) == pytest.approx(0.2, abs=0.1)

        assert client.set_message_rate("ATTITUDE", 0.0)
        wait_for(lambda: client.snapshot().message_intervals_us.get("ATTITUDE") == -1)
        assert attitude_share(client, 100) < 0.02  # at most one already on the way

        assert client.set_message_rate("ATTITUDE", None)
        wait_for(lambda: client.snapshot().message_intervals_us.get("ATTITUDE") == 20_000)
        assert attitude_share(client, 100) == pytest.approx(1.0, abs=0.2)
        assert "rate ATTITUDE off: COMMAND_ACK ACCEPTED" in texts(client)
        assert "rate ATTITUDE default: COMMAND_ACK ACCEPTED" in texts(client)

        with pytest.raises(ValueError, match="unknown MAVLink message"):
            client.set_message_rate("NO_SUCH_MESSAGE", 5.0)
        with pytest.raises(ValueError, match="Hz >= 0"):
            client.set_message_rate("ATTITUDE", -1.0)


def test_a_rate_the_bridge_refuses_is_logged():
    port = free_udp_port()
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client, BridgeThread(port):
        wait_for(lambda: client.snapshot().vehicle is not None)
        assert client.set_message_rate("GPS_RAW_INT", 5.0)  # a message the bridge never sends
        wait_for(lambda: "rate GPS_RAW_INT 5 Hz: COMMAND_ACK DENIED" in texts(client))


def test_a_corrupted_packet_is_counted_and_the_next_one_read():
    """A whole MAVLink 2 packet in a datagram takes the fast decoding path: a bad CRC there is
    counted as a bad packet like any other garbage."""
    from pymavlink.dialects.v20 import all as dialect

    port = free_udp_port()
    packer = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    good = bytes(dialect.MAVLink_heartbeat_message(0, 0, 0, 0, 4, 3).pack(packer))
    bad = good[:-1] + bytes([good[-1] ^ 0xFF])
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(bad, ("127.0.0.1", port))
            s.sendto(good, ("127.0.0.1", port))
        wait_for(lambda: client.snapshot().vehicle == (1, 1))
        snap = client.snapshot()
    assert (snap.bad_packets, snap.counts["HEARTBEAT"]) == (1, 1)
