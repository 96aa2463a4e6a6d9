"""Opening pymavlink connections from connection strings, with errors a user can act on.

pymavlink accepts almost anything (an unknown prefix becomes a serial device, a typo in a port
becomes a bare ValueError, a busy UDP port is silently shared thanks to SO_REUSEADDR), so the
string is parsed and checked here first, and every failure becomes an ``EndpointError`` that says
what was wrong and which forms are accepted.
"""

from __future__ import annotations

import errno
import os
import select
import socket
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil: MAVLink 2 framing

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

DIALECT = "all"
"""The dialect the bridge speaks; every connection is opened with it. The calibration protocol
the bridge speaks is ArduPilot's, whose MAG_CAL_PROGRESS, MAV_CMD_DO_*_MAG_CAL and
MAV_CMD_ACCELCAL_VEHICLE_POS are in ardupilotmega.xml, not common.xml. all.xml includes both
(and every other dialect, without conflicts); QGroundControl is built with it and pymavlink's
mavutil loads it on import, so it costs no extra module (a second large dialect module makes
the garbage collector's full passes, and so publish, measurably slower). Common messages are
encoded the same in every dialect."""

DEFAULT_SERIAL_BAUD = 115200
"""Baud rate for a serial output given without ``,BAUD``."""

ACCEPTED_FORMS = (
    "udpin:HOST:PORT (listen), udpout:HOST:PORT (send to), tcp:HOST:PORT (connect to), "
    "tcpin:HOST:PORT (listen), or a serial device with an optional baud rate "
    "(/dev/ttyUSB0 or /dev/ttyUSB0,57600; COM3 on Windows); udp:HOST:PORT means udpin"
)

_MAX_IDLE_READS = 8
"""Reads in a row that yield nothing while the descriptor still polls readable (a closed TCP
peer, a partial packet) before a drain gives up until the next call."""


class EndpointError(Exception):
    """A MAVLink connection could not be opened or used; the message says why and what to do."""


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection string. ``kind`` is udpin, udpout, tcp, tcpin or serial."""

    url: str
    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_SERIAL_BAUD

    @property
    def pymavlink_device(self) -> str:
        """The string handed to ``mavutil.mavlink_connection`` (serial: the bare device)."""
        if self.kind == "serial":
            return self.device
        return f"{self.kind}:{self.host}:{self.port}"


def _bad(url: str, why: str) -> EndpointError:
    return EndpointError(
        f"bad MAVLink connection string {url!r}: {why}; accepted forms: {ACCEPTED_FORMS}"
    )


def parse_connection_string(url: str) -> ConnectionSpec:
    """Parse and check ``url`` without opening anything; raises ``EndpointError``."""
    text = url.strip()
    if not text:
        raise _bad(url, "it is empty")
    prefix, sep, rest = text.partition(":")
    prefix_lower = prefix.lower()
    if sep and prefix_lower in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        kind = "udpin" if prefix_lower == "udp" else prefix_lower
        host, sep2, port_text = rest.rpartition(":")
        if not sep2 or not host:
            raise _bad(url, f"{prefix_lower}: needs HOST:PORT")
        try:
            port = int(port_text)
        except ValueError:
            raise _bad(url, f"port {port_text!r} is not a number") from None
        listening = kind in ("udpin", "tcpin")
        if not (0 <= port <= 65535) or (port == 0 and not listening):
            raise _bad(url, f"port {port} is out of range (1..65535)")
        return ConnectionSpec(url=url, kind=kind, host=host, port=port)
    if text.startswith("/") or _is_windows_com(text):
        device, comma, baud_text = text.partition(",")
        baud = DEFAULT_SERIAL_BAUD
        if comma:
            try:
                baud = int(baud_text)
            except ValueError:
                raise _bad(url, f"baud rate {baud_text!r} is not a number") from None
            if baud <= 0:
                raise _bad(url, f"baud rate {baud} must be positive")
        return ConnectionSpec(url=url, kind="serial", device=device, baud=baud)
    if sep:
        raise _bad(url, f"unknown connection type {prefix!r}")
    raise _bad(url, "it is neither HOST:PORT with a prefix nor a serial device path")


def _is_windows_com(text: str) -> bool:
    name = text.partition(",")[0].upper()
    return name.startswith("COM") and name[3:].isdigit()


def _resolve(spec: ConnectionSpec) -> None:
    try:
        socket.getaddrinfo(spec.host, spec.port, socket.AF_INET)
    except socket.gaierror as exc:
        raise EndpointError(
            f"cannot resolve host {spec.host!r} in MAVLink connection {spec.url!r}: {exc.strerror}"
        ) from None


def _port_in_use(spec: ConnectionSpec, proto: str) -> EndpointError:
    return EndpointError(
        f"{proto} port {spec.port} on {spec.host} is already in use (MAVLink connection "
        f"{spec.url!r}): is another bridge or ground station bound to it?"
    )


def _check_udp_port_free(spec: ConnectionSpec) -> None:
    """Bind once without SO_REUSEADDR: pymavlink's own bind sets it and would share a busy port."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((spec.host, spec.port))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise _port_in_use(spec, "UDP") from None
        raise EndpointError(
            f"cannot listen on UDP {spec.host}:{spec.port} for MAVLink connection {spec.url!r}: "
            f"{exc.strerror}"
        ) from None
    finally:
        probe.close()


def open_connection(url: str, system_id: int, component_id: int) -> Any:
    """Open one pymavlink connection speaking MAVLink 2 (``DIALECT``); raises ``EndpointError``.

    Returns the pymavlink ``mavfile``. ``system_id``/``component_id`` are our own identity.
    """
    spec = parse_connection_string(url)
    # Re-load the dialect with MAVLINK20 set, in case pymavlink was imported earlier without it.
    mavutil.set_dialect(DIALECT)
    if spec.kind in ("udpin", "udpout", "tcp", "tcpin"):
        _resolve(spec)
    if spec.kind == "udpin":
        _check_udp_port_free(spec)
    if (
        spec.kind == "serial"
        and not os.path.exists(spec.device)
        and not _is_windows_com(spec.device)
    ):
        raise EndpointError(
            f"serial device {spec.device} does not exist (MAVLink connection {url!r}): "
            "is the cable plugged in and the name right?"
        )
    try:
        conn = mavutil.mavlink_connection(
            spec.pymavlink_device,
            baud=spec.baud,
            source_system=system_id,
            source_component=component_id,
            dialect=DIALECT,
            retries=0,
            autoreconnect=False,
        )
    except OSError as exc:  # socket errors and serial.SerialException
        raise _open_failure(spec, exc) from None
    if conn.WIRE_PROTOCOL_VERSION != "2.0":
        conn.close()
        raise EndpointError(
            f"MAVLink connection {url!r} opened with protocol {conn.WIRE_PROTOCOL_VERSION}, "
            "not 2.0: MAVLINK20 was removed from the environment before pymavlink was loaded"
        )
    return conn


def _open_failure(spec: ConnectionSpec, exc: OSError) -> EndpointError:
    code = exc.errno
    reason = exc.strerror or str(exc)
    if spec.kind == "tcpin" and code == errno.EADDRINUSE:
        return _port_in_use(spec, "TCP")
    if spec.kind == "tcp" and code == errno.ECONNREFUSED:
        return EndpointError(
            f"nothing is listening on TCP {spec.host}:{spec.port} (MAVLink connection "
            f"{spec.url!r}): start the ground station's TCP server first, or use tcpin: to "
            "let it connect to the bridge"
        )
    if spec.kind == "serial":
        return EndpointError(
            f"cannot open serial device {spec.device} (MAVLink connection {spec.url!r}): {reason}"
        )
    return EndpointError(f"cannot open MAVLink connection {spec.url!r}: {reason}")


def _readable(conn: Any) -> bool:
    fd = getattr(conn, "fd", None)
    if fd is None:
        return False
    try:
        ready, _, _ = select.select([fd], [], [], 0)
    except (OSError, ValueError):
        return False
    return bool(ready)


@dataclass
class ReadResult:
    """What one drain of a connection produced."""

    messages: list[Any]
    bad_packets: int = 0
    """Byte runs pymavlink could not parse (bad CRC, garbage, truncated packets)."""
    errors: list[str] | None = None
    """I/O errors met while reading (the connection stays open)."""
    skipped: int = 0
    """Packets of messages the caller did not want, left unparsed."""


def read_pending(
    conn: Any, max_messages: int = 512, wanted: frozenset[int] | None = None
) -> ReadResult:
    """Read every message already waiting on ``conn`` without blocking.

    ``max_messages`` bounds one drain so a flood cannot starve the caller; the rest waits for the
    next call. Garbage never raises: it is counted in ``bad_packets``. On UDP, with ``wanted``
    (message ids), the packets of other messages in a datagram of whole packets are skipped
    by their headers alone (``skipped``): parsing telemetry nobody reads costs more than it.
    """
    if isinstance(conn, mavutil.mavudp):
        return _read_datagrams(conn, max_messages, wanted)
    return _read_stream(conn, max_messages)


def split_packets(data: bytes) -> list[tuple[int, bytes]] | None:
    """(message id, packet bytes) for each packet of a datagram made of whole MAVLink packets
    back to back (by each header's length), else None. MAVLink 2: 10-byte header, payload,
    2-byte CRC, 13-byte signature when incompat flag 1 is set; MAVLink 1: 6-byte header,
    payload, CRC. Nothing is checked but the lengths: the parser checks the rest."""
    packets: list[tuple[int, bytes]] = []
    at, end = 0, len(data)
    while at < end:
        if data[at] == 0xFD and end - at >= 12:
            size = 12 + data[at + 1] + (13 if data[at + 2] & 0x01 else 0)
            msg_id = data[at + 7] | data[at + 8] << 8 | data[at + 9] << 16
        elif data[at] == 0xFE and end - at >= 8:
            size = 8 + data[at + 1]
            msg_id = data[at + 5]
        else:
            return None
        if at + size > end:
            return None
        packets.append((msg_id, data[at : at + size]))
        at += size
    return packets or None


def _read_datagrams(conn: Any, max_messages: int, wanted: frozenset[int] | None) -> ReadResult:
    """UDP: every datagram is parsed on its own. pymavlink's parser keeps a partial packet for
    the next read, which on a serial line is right but on UDP lets one truncated datagram
    swallow the valid packet in the next one."""
    result = ReadResult(messages=[])
    parser = conn.mav
    while len(result.messages) + result.bad_packets + result.skipped < max_messages:
        try:
            data = conn.recv()
        except OSError as exc:
            result.errors = [exc.strerror or str(exc)]
            break
        if not data:
            break
        if wanted is not None:
            packets = split_packets(data)
            if packets is not None:
                kept = [packet for msg_id, packet in packets if msg_id in wanted]
                result.skipped += len(packets) - len(kept)
                if not kept:
                    continue
                data = b"".join(kept)
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                result.bad_packets += 1
            else:
                result.messages.append(msg)
        if parser.buf_len() > 0:
            result.bad_packets += 1  # a truncated packet at the end of the datagram
            _discard_partial(parser)
    return result


def _discard_partial(parser: Any) -> None:
    """Drop the parser's unfinished packet (pymavlink keeps it in these three attributes)."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink2.HEADER_LEN_V1 + 2


def _read_stream(conn: Any, max_messages: int) -> ReadResult:
    """Serial and TCP: a byte stream, packets may span reads."""
    result = ReadResult(messages=[])
    idle = 0
    while len(result.messages) + result.bad_packets < max_messages:
        try:
            msg = conn.recv_msg()
        except OSError as exc:
            result.errors = [exc.strerror or str(exc)]
            break
        if msg is None:
            idle += 1
            if idle >= _MAX_IDLE_READS or not _readable(conn):
                break
            continue
        idle = 0
        if msg.get_type() == "BAD_DATA":
            result.bad_packets += 1
        else:
            result.messages.append(msg)
    return result
