"""MAVLink 2 signing on a listening endpoint, over real UDP sockets, with pymavlink ground
stations signing as MAVProxy does (``setup_signing`` with the passphrase's SHA-256)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from clients_testkit import Station, join, poll_until, wait_kinds
from mavlink_testkit import free_udp_port, of_type, texts

from bridge.mavlink import EndpointSettings, MavlinkEndpoint
from bridge.mavlink.commands import MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
from bridge.mavlink.connection import EndpointError
from bridge.mavlink.requests import ResetEstimator
from bridge.mavlink.signing import key_from_passphrase
from bridge.parameter_table import ParameterSpec, ParameterTable, ParamType

PASSPHRASE = "bridge-signing-test"
KEY = key_from_passphrase(PASSPHRASE)


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(PASSPHRASE + "\n")
    path.chmod(0o600)
    return path


@pytest.fixture
def signed_endpoint(key_file: Path, clock: Any) -> Any:
    port = free_udp_port()
    endpoint = MavlinkEndpoint(
        EndpointSettings(outputs=(f"udpin:127.0.0.1:{port}",), signing_key_file=str(key_file)),
        clock=clock,
    )
    endpoint.open()
    yield endpoint, port
    endpoint.close()


def _reset(station: Station) -> None:
    station.mav.command_long_send(1, 1, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0)


def _resets(requests: list[Any]) -> list[ResetEstimator]:
    return [r for r in requests if isinstance(r, ResetEstimator)]


def test_unsigned_station_gets_telemetry_but_its_commands_are_refused(
    signed_endpoint: Any, stations: Callable[..., Station]
) -> None:
    endpoint, port = signed_endpoint
    assert endpoint.signing
    station = stations(port)
    join(endpoint, station)  # an unsigned HEARTBEAT is fine: telemetry flows
    endpoint.tick()
    (heartbeat,) = wait_kinds(station, "HEARTBEAT", 1)
    assert heartbeat.get_signed() is False  # the station has no key to check it with
    assert heartbeat.get_msgbuf()[2] & 0x01  # but it came signed
    for _ in range(5):
        _reset(station)
    requests = poll_until(endpoint, lambda: endpoint.stats.signing.unsigned_refused == 5)
    assert _resets(requests) == []
    wait_kinds(station, "STATUSTEXT", 1)
    refusals = [t for t in texts(station.received) if "signing is on" in t]
    assert refusals == ["Refused unsigned COMMAND_LONG: signing is on"]  # told once, not 5x
    assert of_type(station.received, "COMMAND_ACK") == []
    assert endpoint.stats.packets_rejected >= 5


def test_signed_station_is_obeyed_and_a_wrong_key_is_refused(
    signed_endpoint: Any, stations: Callable[..., Station]
) -> None:
    endpoint, port = signed_endpoint
    good = stations(port)
    good.conn.setup_signing(KEY, sign_outgoing=True)
    join(endpoint, good)
    _reset(good)
    requests = poll_until(endpoint, lambda: endpoint.stats.signing.signed == 1)
    assert len(_resets(requests)) == 1
    (ack,) = wait_kinds(good, "COMMAND_ACK", 1)
    assert ack.get_signed()  # the station checks the bridge's signature with the same key

    wrong = stations(port)
    wrong.conn.setup_signing(
        key_from_passphrase("not-the-passphrase"),
        sign_outgoing=True,
        allow_unsigned_callback=lambda mav, msg_id: True,  # as MAVProxy's default allows
    )
    join(endpoint, wrong)
    _reset(wrong)
    requests = poll_until(endpoint, lambda: endpoint.stats.signing.badly_signed_refused == 1)
    assert _resets(requests) == []
    wait_kinds(wrong, "STATUSTEXT", 1)
    assert "Refused COMMAND_LONG with a bad signature: signing is on" in texts(wrong.received)


def test_parameter_writes_need_a_signature(
    signed_endpoint: Any, stations: Callable[..., Station]
) -> None:
    endpoint, port = signed_endpoint
    spec = ParameterSpec("SR_ATT_HZ", ParamType.REAL32, 50.0, 0.0, 1000.0, "Attitude rate", "Hz")
    endpoint.set_parameters(ParameterTable([spec], {"SR_ATT_HZ": 50.0}))
    unsigned = stations(port)
    join(endpoint, unsigned)
    unsigned.mav.param_set_send(1, 1, b"SR_ATT_HZ", 5.0, 9)
    requests = poll_until(endpoint, lambda: endpoint.stats.signing.unsigned_refused == 1)
    assert requests == []
    signed = stations(port)
    signed.conn.setup_signing(KEY, sign_outgoing=True)
    join(endpoint, signed)
    signed.mav.param_set_send(1, 1, b"SR_ATT_HZ", 5.0, 9)
    requests = poll_until(endpoint, lambda: endpoint.stats.signing.signed == 1)
    assert [type(r).__name__ for r in requests] == ["SetParameter"]


def test_a_key_file_others_can_read_stops_the_endpoint_opening(key_file: Path) -> None:
    key_file.chmod(0o644)
    endpoint = MavlinkEndpoint(
        EndpointSettings(
            outputs=(f"udpin:127.0.0.1:{free_udp_port()}",), signing_key_file=str(key_file)
        )
    )
    with pytest.raises(EndpointError, match="chmod 600"):
        endpoint.open()
    assert not endpoint.is_open


def test_without_a_key_nothing_is_refused(endpoints: Any, stations: Any) -> None:
    port = free_udp_port()
    endpoint = endpoints(f"udpin:127.0.0.1:{port}")
    station = stations(port)
    join(endpoint, station)
    _reset(station)
    requests: list[Any] = []
    poll_until(endpoint, lambda: bool(_resets(requests)) or bool(requests.extend(endpoint.poll())))
    assert endpoint.stats.signing is None
    assert not endpoint.signing


def test_ftp_is_answered_unsigned_so_ground_stations_fall_back_at_once(
    signed_endpoint: Any, stations: Callable[..., Station]
) -> None:
    """MAVProxy asks for its parameters by MAVLink FTP first; the NAK must come whatever the
    signature, or it waits for a timeout before it falls back to PARAM_REQUEST_LIST."""
    import struct

    endpoint, port = signed_endpoint
    station = stations(port)
    join(endpoint, station)
    body = struct.pack("<HBBBBBBI", 1, 0, 4, 0, 0, 0, 0, 0) + b"@PARAM/param.pck"  # OpenFileRO
    station.mav.file_transfer_protocol_send(0, 1, 1, list(body) + [0] * (251 - len(body)))
    deadline = 100
    while not of_type(station.received, "FILE_TRANSFER_PROTOCOL") and deadline:
        endpoint.poll()
        wait_kinds(station, "FILE_TRANSFER_PROTOCOL", 1, timeout_s=0.02)
        deadline -= 1
    assert of_type(station.received, "FILE_TRANSFER_PROTOCOL")
    assert endpoint.stats.signing.refused == 0


def test_each_kind_of_refused_message_is_told_once(
    signed_endpoint: Any, stations: Callable[..., Station]
) -> None:
    endpoint, port = signed_endpoint
    station = stations(port)
    join(endpoint, station)
    for _ in range(3):
        _reset(station)
        station.mav.param_set_send(1, 1, b"SR_ATT_HZ", 5.0, 9)
    poll_until(endpoint, lambda: endpoint.stats.signing.unsigned_refused == 6)
    wait_kinds(station, "STATUSTEXT", 2)
    refusals = sorted(t for t in texts(station.received) if t.startswith("Refused"))
    assert refusals == [
        "Refused unsigned COMMAND_LONG: signing is on",
        "Refused unsigned PARAM_SET: signing is on",
    ]


def test_a_stranger_flooding_unsigned_commands_is_told_once_and_never_joins(
    signed_endpoint: Any, stations: Callable[..., Station]
) -> None:
    """A sender whose every packet is an unsigned command never becomes a client; it is told
    once, not answered datagram by datagram (no amplification), and logged once."""
    endpoint, port = signed_endpoint
    stranger = stations(port)
    for _ in range(20):
        _reset(stranger)
    poll_until(endpoint, lambda: endpoint.stats.signing.unsigned_refused == 20)
    wait_kinds(stranger, "STATUSTEXT", 1)
    wait_kinds(stranger, "STATUSTEXT", 2, timeout_s=0.3)  # nothing more comes
    assert texts(stranger.received) == ["Refused unsigned COMMAND_LONG: signing is on"]
    assert endpoint.stats.clients == 0


def _refused(endpoint: MavlinkEndpoint) -> int:
    signing = endpoint.stats.signing
    assert signing is not None
    return signing.refused


def test_the_terminal_ui_client_signs_with_the_key_it_is_given(key_file: Path, clock: Any) -> None:
    """``imu-bridge tui --signing-key``: the TUI's client signs what it sends, so a bridge with
    signing on takes its reset; the same client without the key is refused."""
    import time

    from bridge.mavlink.signing import load_signing_key
    from tui.client import MavlinkClient

    for key, expect_reset in ((load_signing_key(key_file), True), (None, False)):
        port = free_udp_port()
        endpoint = MavlinkEndpoint(
            EndpointSettings(outputs=(f"udpout:127.0.0.1:{port}",), signing_key_file=str(key_file)),
            clock=clock,
        )
        endpoint.open()
        client = MavlinkClient(f"udpin:127.0.0.1:{port}", signing_key=key)
        client.start()
        try:
            deadline = time.monotonic() + 10.0
            while client.vehicle is None:
                assert time.monotonic() < deadline, "no bridge heartbeat at the client"
                clock.now_s += 1.0
                endpoint.tick()
                endpoint.poll()
                time.sleep(0.01)
            assert client.request_reset()
            requests: list[Any] = []

            while not requests and _refused(endpoint) == 0:
                assert time.monotonic() < deadline, "the reset never arrived"
                requests.extend(r for r in endpoint.poll() if isinstance(r, ResetEstimator))
                time.sleep(0.005)
            assert bool(requests) is expect_reset
        finally:
            client.close()
            endpoint.close()
