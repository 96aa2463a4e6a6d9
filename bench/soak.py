"""Soak test of the bridge: an hour of 1 kHz samples through the real CLI, with bad bytes on the
serial line and unsigned commands on the MAVLink side, and every valid frame accounted for.

Run it from the repository root, with the package installed (``pip install -e .``)::

    python3 bench/soak.py                    # one hour of samples (3.6 M) at 3x: about 20 min
    python3 bench/soak.py --hours 0.1        # six minutes of samples
    python3 bench/soak.py --short            # 3 s of samples, for a quick check
    python3 bench/soak.py --speedup 1        # real time: RAW_IMU carries every sample

What runs:

- **The bridge** as a user starts it, in its own process: ``python -m bridge.cli run --port
  <pty slave> --format binary --no-first-calibration --config <tmp> --calibration <tmp> --out
  udpin:127.0.0.1:<port>`` (plus ``--signing-key <tmp>`` with signing on). It logs at its default
  level into a file, so that its final summary line ("done: N samples ...") can be read; under
  ``--quiet`` the bridge does not print it.
- **The device**: this process holds the master side of a pty and writes what the firmware
  sends: INFO announcing 1000 Hz (first, and again on every REQUEST_INFO the bridge sends), then
  SAMPLE packets of the simulated MPU-9250 (``tumble`` scenario, seeded) with the firmware's
  sequence numbers (one 16-bit counter over all packets) and its micros timestamps, 1000 us
  apart. The frames are written ``--speedup`` times faster than real time, each in its own
  write; the firmware clock still advances 1 ms per sample, so the bridge sees a 1 kHz device.
- **Garbage** on the serial line at ``--garbage-rate`` (default 0.002: 2 in 1000 sample frames,
  drawn at random), one of three kinds in turn: a burst of 1-64 random bytes and a 0x00
  delimiter before the frame; the frame itself with one bit flipped; the frame itself cut short
  (1 to length-2 bytes) and delimited. A damaged frame is that sample lost on the line (its sequence
  number never arrives intact); the books count frames written intact, damaged frames and
  garbage bytes exactly. Every injection ends with a delimiter, so it never spoils the next
  frame.
- **A hostile peer**: another UDP socket, unsigned, sends to the bridge's listening port at
  ``--flood-rate`` (default 30 per s), in turn: COMMAND_LONG MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
  param1=1, PARAM_SET COMPASS_DEC (alternating 0.1 and 0.2 rad) and COMMAND_LONG
  MAV_CMD_PREFLIGHT_CALIBRATION param1=1. Its answers (COMMAND_ACK, PARAM_VALUE echoes) are
  counted: with signing on, none should say accepted. It shares the bridge's udpin port with the
  good client, as a stranger on the network would, so the bridge also streams to it.
- **A well-behaved client** (pymavlink, signing with the same key when signing is on) sends a
  HEARTBEAT every second, asks for RAW_IMU at 1000 us (SET_MESSAGE_INTERVAL, retried until
  acknowledged) and receives.

``--signing/--no-signing``: by default signing is on when ``python -m bridge.cli run --help``
lists ``--signing-key``. The key file holds a passphrase (mode 0600); the key is
sha256(passphrase), as MAVProxy derives it.

Matching samples: RAW_IMU carries the counts exactly as the device sent them, so each RAW_IMU is
matched to the frame that carried its sample by those nine counts (oldest pending frame first
when two frames carry the same counts). ``time_usec`` cannot identify the frame under a speed-up:
it is the sample's firmware time mapped onto the bridge's clock, and when the firmware clock runs
faster than the host's the mapping follows the arrival times, which all frames of one read share.
A RAW_IMU whose counts match no frame written intact is counted as "let in". Frames not matched
within ``MATCH_WINDOW_S`` of being written count as not carried.

A stream asked for at the sample rate goes with every sample, whatever the speed-up, so loss is
judged on RAW_IMU and on the bridge's own count of samples it processed (its summary line),
beside the frames written intact.

Table: samples in and out, frames lost, the bridge's counters (SYS_STATUS errors_comm,
errors_count1..4 and drop_rate_comm, the last one received after the feed ended, and the summary
line), the bridge's CPU per sample, peak memory (VmHWM) and growth (VmRSS sampled every second,
from the end of the first 10 % of the feed to the end), latency from the last byte of a frame
written to the pty to the UDP receive of the RAW_IMU carrying its sample (``time.monotonic`` is
one clock across processes; p50 and p99), each beside its target (zero valid frames lost, growth
under 5 MB, p99 under 2 ms) with ``met`` or ``MISSED``. Receive times are taken in this process's
single loop, which also writes the frames: a receive may wait for the frames due in the same
turn (a few tens of microseconds each), so the latency is an upper bound.
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import random
import re
import select
import socket
import subprocess
import sys
import tempfile
import time
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink import mavutil
from bridge.protocol.binary import encode_info, encode_sample
from bridge.protocol.decoder import FrameDecoder
from bridge.records import HostCommand, HostCommandType, RawSample
from bridge.sim import Mpu9250Model, SimulatedImu, create_scenario
from bridge.sim.pty_device import PtyDevice

RATE_HZ = 1000.0
"""Sample rate of the simulated device (the MPU-9250's fastest, as INFO announces it)."""
DEFAULT_HOURS = 1.0
DEFAULT_SPEEDUP = 3.0
"""Frames are written this many times faster than real time. The bridge costs about 100-230 us
per sample on a 2-core machine; at 3x it has 333 us per sample and leaves a core for the rest."""
SHORT_SECONDS = 3.0
"""Device seconds of samples in ``--short`` mode."""
DEFAULT_GARBAGE_RATE = 0.002
"""Share of sample frames with garbage injected before or instead of them."""
DEFAULT_FLOOD_RATE_HZ = 30.0
"""Unsigned commands per second of the hostile peer."""
SCENARIO = "tumble"
IMU_INTERVAL_US = 1000
"""RAW_IMU interval the client asks for: the sample period."""
MATCH_WINDOW_S = 10.0
"""A frame not carried by a RAW_IMU within this long after it was written counts as not carried."""
WRITE_TICK_S = 0.001
"""The frames due are written at most every millisecond, as USB full speed delivers them (one
poll per 1 ms frame); each frame is still its own write, stamped when its last byte went out."""
FIRST_NOT_CARRIED_SHOWN = 10
"""How many frames not carried by a RAW_IMU the report names."""
DRAIN_QUIET_S = 1.0
"""After the feed, receiving stops once no RAW_IMU came for this long (and SYS_STATUS is fresh)."""
SYS_STATUS_FRESH_S = 1.5
"""The SYS_STATUS reported must have been received this long after the last frame was written."""
RSS_PERIOD_S = 1.0
"""How often the bridge's VmRSS is sampled."""
HEARTBEAT_PERIOD_S = 1.0
CLIENT_RCVBUF_BYTES = 4 * 1024 * 1024
STARTUP_TIMEOUT_S = 30.0
"""Longest wait for the bridge to open the port and answer the client."""
WRITE_TIMEOUT_S = 10.0
"""Longest a frame may wait for room in the pty buffer before the run is abandoned."""
STOP_TIMEOUT_S = 15.0
LATENCY_TARGET_S = 0.002
GROWTH_TARGET_BYTES = 5 * 1024 * 1024
GROWTH_FROM_SHARE = 0.10
"""Memory growth is measured from the end of this share of the feed to the end."""
SIGNING_PASSPHRASE = "imu-bridge-soak-test"
"""One word of printable ASCII, as MAVProxy's ``signing key PASSPHRASE`` takes it."""
CLIENT_SYSTEM, CLIENT_COMPONENT = 255, 190
HOSTILE_SYSTEM, HOSTILE_COMPONENT = 254, 191
BRIDGE_SYSTEM, BRIDGE_COMPONENT = 1, 1
COMPASS_DEC_VALUES_RAD = (0.1, 0.2)

_DONE_LINE = re.compile(
    r"done: (?P<samples>\d+) samples \((?P<mag>\d+) with compass\), (?P<corrupt>\d+) corrupt "
    r"frames, (?P<lost>\d+) lost samples, (?P<disconnects>\d+) disconnects"
)
_MAVLINK2_MAGIC = 0xFD
_MSG_COMMAND_ACK = mavlink2.MAVLINK_MSG_ID_COMMAND_ACK
_MSG_PARAM_VALUE = mavlink2.MAVLINK_MSG_ID_PARAM_VALUE

CountsKey = tuple[int, int, int, int, int, int, int, int, int]
"""accel xyz, gyro xyz, mag xyz counts: how a RAW_IMU is matched to its frame."""


@dataclass(frozen=True)
class SoakSettings:
    """One soak run. ``samples`` at ``RATE_HZ`` device rate, written ``speedup`` times faster
    than real time; ``garbage_rate`` share of frames with an injection (0..1);
    ``flood_rate_hz`` unsigned commands per second (0: none); ``signing`` None: on when the
    bridge offers ``--signing-key``."""

    samples: int = round(DEFAULT_HOURS * 3600 * RATE_HZ)
    speedup: float = DEFAULT_SPEEDUP
    garbage_rate: float = DEFAULT_GARBAGE_RATE
    flood_rate_hz: float = DEFAULT_FLOOD_RATE_HZ
    signing: bool | None = None
    seed: int = 0


DEFAULT_SOAK = SoakSettings()


@dataclass
class Books:
    """Exact counts of what this process wrote to the serial line."""

    frames_generated: int = 0
    frames_intact: int = 0
    frames_bit_flipped: int = 0
    frames_truncated: int = 0
    random_bursts: int = 0
    garbage_bytes: int = 0
    """Bytes of random bursts and of damaged frames, delimiters included."""
    infos_sent: int = 0
    host_commands: int = 0
    max_behind_s: float = 0.0
    """Largest lag of a frame's write behind its schedule (the bridge not keeping up)."""

    @property
    def frames_damaged(self) -> int:
        return self.frames_bit_flipped + self.frames_truncated


@dataclass
class FloodBooks:
    """What the hostile peer sent and what the bridge answered it."""

    sent: collections.Counter[str] = field(default_factory=collections.Counter)
    acks: collections.Counter[tuple[str, int]] = field(default_factory=collections.Counter)
    """(command name, MAV_RESULT) -> COMMAND_ACKs received."""
    param_echoes: int = 0
    """PARAM_VALUE COMPASS_DEC received: a PARAM_SET acknowledged as applied."""
    datagrams_received: int = 0
    """Everything the bridge sent the unsigned peer (its streams included)."""

    @property
    def accepted(self) -> int:
        """Answers saying a command was acted on: ACCEPTED or IN_PROGRESS, and PARAM_SET
        echoes."""
        acted_on = (mavlink2.MAV_RESULT_ACCEPTED, mavlink2.MAV_RESULT_IN_PROGRESS)
        return self.param_echoes + sum(
            n for (_, result), n in self.acks.items() if result in acted_on
        )


@dataclass(frozen=True)
class BridgeSummary:
    """The bridge's final log line."""

    line: str
    samples: int
    corrupt_frames: int
    lost_samples: int
    disconnects: int


@dataclass
class SoakResult:
    settings: SoakSettings
    signing: bool
    books: Books
    flood: FloodBooks
    raw_imu_received: int
    raw_imu_matched: int
    raw_imu_let_in: int
    first_not_carried: list[int]
    latencies_s: array[float]
    sys_status: dict[str, int] | None
    summary: BridgeSummary | None
    bridge_exit: int | None
    vm_hwm_bytes: int | None
    rss_growth_bytes: int | None
    bridge_cpu_s: float | None
    """The bridge's CPU time (user + system) from the first frame to the end of the feed."""
    bench_cpu_s: float
    """This process's CPU time over the whole run (the device, both peers, the books)."""
    wall_s: float
    bridge_warnings: list[str]


# -- the device side -----------------------------------------------------------------------


class DeviceFeed:
    """The simulated firmware on the master side of a pty: INFO, then SAMPLE frames, with
    garbage injected at ``garbage_rate`` and exact books of what went out intact."""

    def __init__(self, pty: PtyDevice, settings: SoakSettings) -> None:
        self.pty = pty
        self.books = Books()
        self._rng = random.Random(settings.seed)
        self._garbage_rate = settings.garbage_rate
        self._imu = SimulatedImu(
            create_scenario(SCENARIO, settings.seed), Mpu9250Model(seed=settings.seed), RATE_HZ
        )
        self._decoder = FrameDecoder("binary")
        self._next_kind = 0

    def write_info(self) -> None:
        self._write(encode_info(self._imu.info, self._imu.next_seq()))
        self.books.infos_sent += 1

    def write_sample(self) -> tuple[CountsKey, float] | None:
        """Write the next sample frame (perhaps garbage first, perhaps damaged); its counts and
        the time its last byte was written when it went out intact, else None."""
        raw, _ = self._imu.next_sample()
        assert raw.seq is not None  # SimulatedImu numbers every packet
        frame = encode_sample(raw, raw.seq)
        self.books.frames_generated += 1
        if self._garbage_rate > 0 and self._rng.random() < self._garbage_rate:
            kind, self._next_kind = self._next_kind, (self._next_kind + 1) % 3
            if kind == 1:
                self._write_damaged(self._bit_flipped(frame))
                self.books.frames_bit_flipped += 1
                return None
            if kind == 2:
                self._write_damaged(frame[: self._rng.randint(1, len(frame) - 2)] + b"\x00")
                self.books.frames_truncated += 1
                return None
            burst = self._rng.randbytes(self._rng.randint(1, 64)) + b"\x00"
            self._write_damaged(burst)
            self.books.random_bursts += 1
        written_s = self._write(frame)
        self.books.frames_intact += 1
        return counts_key(raw), written_s

    def _bit_flipped(self, frame: bytes) -> bytes:
        damaged = bytearray(frame)
        # Never the final delimiter, so the damage stays inside this frame (a flip that makes a
        # data byte 0x00 splits it into two corrupt pieces).
        damaged[self._rng.randrange(len(frame) - 1)] ^= 1 << self._rng.randrange(8)
        return bytes(damaged)

    def _write_damaged(self, data: bytes) -> None:
        self._write(data)
        self.books.garbage_bytes += len(data)

    def _write(self, data: bytes) -> float:
        return write_all(self.pty, data, "the bridge closed the serial port during the soak")

    def serve_host_commands(self) -> None:
        """Answer what the bridge sends the device: INFO on REQUEST_INFO, as the firmware."""
        while data := self.pty.read_some(4096):
            for frame in self._decoder.feed(data, time.monotonic()):
                if isinstance(frame, HostCommand):
                    self.books.host_commands += 1
                    if frame.type == HostCommandType.REQUEST_INFO:
                        self.write_info()


def counts_key(raw: RawSample) -> CountsKey:
    return (*raw.accel, *raw.gyro, *raw.mag)


class FrameMatcher:
    """Frames written intact and not yet seen again, matched to RAW_IMU by their counts."""

    def __init__(self) -> None:
        self._by_key: dict[CountsKey, collections.deque[tuple[int, float]]] = {}
        self._order: collections.deque[tuple[float, int, CountsKey]] = collections.deque()
        self._next_index = 0
        self.matched = 0
        self.let_in = 0
        self.not_carried = 0
        self.first_not_carried: list[int] = []
        """Indices (among the frames written intact, from 0) of the first few not carried."""
        self.latencies_s: array[float] = array("d")

    def written(self, key: CountsKey, written_s: float) -> None:
        index = self._next_index
        self._next_index += 1
        self._by_key.setdefault(key, collections.deque()).append((index, written_s))
        self._order.append((written_s, index, key))

    def received(self, key: CountsKey, received_s: float) -> None:
        pending = self._by_key.get(key)
        if not pending:
            self.let_in += 1
            return
        _, written_s = pending.popleft()
        if not pending:
            del self._by_key[key]
        self.matched += 1
        self.latencies_s.append(received_s - written_s)

    def expire(self, now_s: float, window_s: float = MATCH_WINDOW_S) -> None:
        """Give up on frames written more than ``window_s`` ago."""
        order = self._order
        while order and order[0][0] < now_s - window_s:
            _, index, key = order.popleft()
            pending = self._by_key.get(key)
            if pending and pending[0][0] == index:
                pending.popleft()
                self.not_carried += 1
                if len(self.first_not_carried) < FIRST_NOT_CARRIED_SHOWN:
                    self.first_not_carried.append(index)
                if not pending:
                    del self._by_key[key]


# -- the MAVLink side ----------------------------------------------------------------------


class GoodClient:
    """A pymavlink ground station on the bridge's udpin port that wants RAW_IMU every
    ``raw_imu_interval_us`` (1 kHz unless told), or at the bridge's default rate (None: it asks
    for nothing, as a ground station that leaves the rates alone)."""

    def __init__(
        self, port: int, key: bytes | None, raw_imu_interval_us: int | None = IMU_INTERVAL_US
    ) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}",
            source_system=CLIENT_SYSTEM,
            source_component=CLIENT_COMPONENT,
            dialect="common",
        )
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        # Room for a second of the bridge's streams, so a stall of this process on a busy
        # machine is not counted as the bridge losing samples (the kernel may cap it lower).
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, CLIENT_RCVBUF_BYTES)
        self.fd: int = self.conn.port.fileno()
        self.raw_imu_interval_us = raw_imu_interval_us
        self.interval_acked = raw_imu_interval_us is None
        self.heard_bridge = False
        self.sys_status: dict[str, int] | None = None
        self.sys_status_s = -math.inf
        self.raw_imu = 0
        self._last_heartbeat_s = -math.inf
        self._last_request_s = -math.inf

    def keep_alive(self, now_s: float) -> None:
        """HEARTBEAT every second; SET_MESSAGE_INTERVAL every second until acknowledged."""
        mav = self.conn.mav
        if now_s - self._last_heartbeat_s >= HEARTBEAT_PERIOD_S:
            mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._last_heartbeat_s = now_s
        if not self.interval_acked and now_s - self._last_request_s >= 1.0:
            mav.command_long_send(
                BRIDGE_SYSTEM,
                BRIDGE_COMPONENT,
                mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                mavlink2.MAVLINK_MSG_ID_RAW_IMU,
                self.raw_imu_interval_us,
                0,
                0,
                0,
                0,
                0,
            )
            self._last_request_s = now_s

    def receive(self, matcher: FrameMatcher) -> None:
        """Read every datagram waiting; RAW_IMU go to ``matcher`` stamped on arrival."""
        parser = self.conn.mav
        while True:
            try:
                data = self.conn.recv()
            except OSError:
                return
            if not data:
                return
            received_s = time.monotonic()
            for msg in parser.parse_buffer(data) or []:
                self._dispatch(msg, received_s, matcher)

    def _dispatch(self, msg: Any, received_s: float, matcher: FrameMatcher) -> None:
        kind = msg.get_type()
        if kind == "RAW_IMU":
            self.raw_imu += 1
            matcher.received(
                (
                    msg.xacc,
                    msg.yacc,
                    msg.zacc,
                    msg.xgyro,
                    msg.ygyro,
                    msg.zgyro,
                    msg.xmag,
                    msg.ymag,
                    msg.zmag,
                ),
                received_s,
            )
        elif kind == "HEARTBEAT" and msg.get_srcSystem() == BRIDGE_SYSTEM:
            self.heard_bridge = True
        elif kind == "SYS_STATUS":
            self.sys_status = {
                name: int(getattr(msg, name))
                for name in (
                    "errors_comm",
                    "errors_count1",
                    "errors_count2",
                    "errors_count3",
                    "errors_count4",
                    "drop_rate_comm",
                )
            }
            self.sys_status_s = received_s
        elif (
            kind == "COMMAND_ACK"
            and msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
            and msg.result == mavlink2.MAV_RESULT_ACCEPTED
        ):
            self.interval_acked = True

    def close(self) -> None:
        self.conn.close()


class HostilePeer:
    """An unsigned stranger on the bridge's udpin port, sending commands at ``rate_hz``."""

    _COMMAND_NAMES: ClassVar[dict[int, str]] = {
        mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: "PREFLIGHT_REBOOT_SHUTDOWN",
        mavlink2.MAV_CMD_PREFLIGHT_CALIBRATION: "PREFLIGHT_CALIBRATION",
    }

    def __init__(self, port: int, rate_hz: float) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.fd = self.sock.fileno()
        self._target = ("127.0.0.1", port)
        self._period_s = math.inf if rate_hz <= 0 else 1.0 / rate_hz
        self._next_s: float | None = None
        self._turn = 0
        self._mav = mavlink2.MAVLink(None, srcSystem=HOSTILE_SYSTEM, srcComponent=HOSTILE_COMPONENT)
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.books = FloodBooks()

    def send_due(self, now_s: float) -> None:
        if math.isinf(self._period_s):
            return
        if self._next_s is None:
            self._next_s = now_s
        while self._next_s <= now_s:
            name, msg = self._next_message()
            with_errors = False
            try:
                self.sock.sendto(msg.pack(self._mav), self._target)
            except OSError:
                with_errors = True
            if not with_errors:
                self.books.sent[name] += 1
            self._next_s += self._period_s
            if now_s - self._next_s > 1.0:  # a stalled loop does not come back to a burst
                self._next_s = now_s

    def _next_message(self) -> tuple[str, Any]:
        turn, self._turn = self._turn, self._turn + 1
        which = turn % 3
        if which == 0:
            return "PREFLIGHT_REBOOT_SHUTDOWN", self._command(
                mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
            )
        if which == 1:
            value = COMPASS_DEC_VALUES_RAD[(turn // 3) % 2]
            return "PARAM_SET", mavlink2.MAVLink_param_set_message(
                BRIDGE_SYSTEM,
                BRIDGE_COMPONENT,
                b"COMPASS_DEC",
                value,
                mavlink2.MAV_PARAM_TYPE_REAL32,
            )
        return "PREFLIGHT_CALIBRATION", self._command(mavlink2.MAV_CMD_PREFLIGHT_CALIBRATION)

    @staticmethod
    def _command(command: int) -> Any:
        return mavlink2.MAVLink_command_long_message(
            BRIDGE_SYSTEM, BRIDGE_COMPONENT, command, 0, 1, 0, 0, 0, 0, 0, 0
        )

    def receive(self) -> None:
        """Count the answers; the streams the bridge also sends here are only glanced at."""
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.books.datagrams_received += 1
            if len(data) < 10 or data[0] != _MAVLINK2_MAGIC:
                continue
            msg_id = data[7] | (data[8] << 8) | (data[9] << 16)
            if msg_id not in (_MSG_COMMAND_ACK, _MSG_PARAM_VALUE):
                continue
            for msg in self._parser.parse_buffer(data) or []:
                kind = msg.get_type()
                if kind == "COMMAND_ACK" and msg.command in self._COMMAND_NAMES:
                    self.books.acks[(self._COMMAND_NAMES[msg.command], int(msg.result))] += 1
                elif kind == "PARAM_VALUE" and _param_name(msg.param_id) == "COMPASS_DEC":
                    self.books.param_echoes += 1

    def close(self) -> None:
        self.sock.close()


def _param_name(param_id: Any) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return str(param_id).rstrip("\x00")


# -- the bridge process ----------------------------------------------------------------------


def bridge_offers_signing() -> bool:
    """True when ``python -m bridge.cli run --help`` lists ``--signing-key``."""
    done = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "run", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    return "--signing-key" in done.stdout


def write_all(pty: PtyDevice, data: bytes, closed: str) -> float:
    """Write all of ``data`` on the master side, waiting for room in the pty buffer; the time
    of the last byte. ``closed``: the error when the far end has closed the port."""
    rest = data
    deadline = time.monotonic() + WRITE_TIMEOUT_S
    while True:
        written = pty.write_some(rest)
        if written is None:
            raise RuntimeError(closed)
        rest = rest[written:]
        now = time.monotonic()
        if not rest:
            return now
        if now > deadline:
            raise RuntimeError(f"nothing was read from the serial port for {WRITE_TIMEOUT_S:g} s")
        assert pty.master is not None
        select.select([], [pty.master], [], 0.05)


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def write_key_file(path: Path, passphrase: str) -> bytes:
    """Write ``passphrase`` to ``path`` (mode 0600); the 32-byte key, sha256(passphrase)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as file:
        file.write(passphrase + "\n")
    from bridge.mavlink.signing import key_from_passphrase

    return key_from_passphrase(passphrase)


def proc_status_number(pid: int, field_name: str) -> int | None:
    """The number of a /proc/PID/status field (VmRSS and VmHWM in kB, voluntary_ctxt_switches
    a count), or None when unreadable."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as file:
            for line in file:
                if line.startswith(field_name + ":"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def proc_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of PID (/proc/PID/stat), or None."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as file:
            fields = file.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def parse_summary(log_text: str) -> BridgeSummary | None:
    matches = list(_DONE_LINE.finditer(log_text))
    if not matches:
        return None
    m = matches[-1]
    line_start = log_text.rfind("\n", 0, m.start()) + 1
    line_end = log_text.find("\n", m.end())
    return BridgeSummary(
        line=log_text[line_start : None if line_end < 0 else line_end].strip(),
        samples=int(m["samples"]),
        corrupt_frames=int(m["corrupt"]),
        lost_samples=int(m["lost"]),
        disconnects=int(m["disconnects"]),
    )


def bridge_command(port: str, udp_port: int, directory: Path, key_file: Path | None) -> list[str]:
    command = [
        sys.executable,
        "-m",
        "bridge.cli",
        "run",
        "--port",
        port,
        "--format",
        "binary",
        "--no-first-calibration",
        "--config",
        str(directory / "config.toml"),
        "--calibration",
        str(directory / "calibration.toml"),
        "--out",
        f"udpin:127.0.0.1:{udp_port}",
    ]
    if key_file is not None:
        command += ["--signing-key", str(key_file)]
    return command


# -- the run -------------------------------------------------------------------------------


class _RssTrack:
    """VmRSS of the bridge every ``RSS_PERIOD_S``, with the share of the feed done."""

    def __init__(self, pid: int, total: int) -> None:
        self._pid = pid
        self._total = total
        self._next_s = -math.inf
        self.samples: list[tuple[int, int]] = []
        """(frames written, VmRSS kB)."""

    def sample(self, now_s: float, written: int, force: bool = False) -> None:
        if force or now_s >= self._next_s:
            rss = proc_status_number(self._pid, "VmRSS")
            if rss is not None:
                self.samples.append((written, rss))
            self._next_s = now_s + RSS_PERIOD_S

    def growth_bytes(self) -> int | None:
        mark = GROWTH_FROM_SHARE * self._total
        after = [rss for written, rss in self.samples if written >= mark]
        if len(after) < 2:
            return None
        return (after[-1] - after[0]) * 1024


def _wait_ready(pty: PtyDevice, bridge: subprocess.Popen[bytes], client: GoodClient) -> None:
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while not pty.host_attached():
        if bridge.poll() is not None:
            raise RuntimeError(
                f"the bridge exited with {bridge.returncode} before opening the port"
            )
        if time.monotonic() > deadline:
            raise RuntimeError(f"the bridge did not open the port within {STARTUP_TIMEOUT_S:g} s")
        time.sleep(0.02)
    matcher = FrameMatcher()  # nothing is written yet: any RAW_IMU now would be let in
    while not (client.heard_bridge and client.interval_acked):
        now = time.monotonic()
        if bridge.poll() is not None:
            raise RuntimeError(f"the bridge exited with {bridge.returncode} during start-up")
        if now > deadline:
            raise RuntimeError(
                "the bridge did not acknowledge SET_MESSAGE_INTERVAL within "
                f"{STARTUP_TIMEOUT_S:g} s"
            )
        client.keep_alive(now)
        select.select([client.fd], [], [], 0.05)
        client.receive(matcher)
    # Let pyserial's input flush after opening pass before the first byte, as the firmware's
    # boot time does.
    time.sleep(0.2)


def run_soak(settings: SoakSettings = DEFAULT_SOAK) -> SoakResult:
    signing = bridge_offers_signing() if settings.signing is None else settings.signing
    start_wall, start_cpu = time.monotonic(), time.process_time()
    with tempfile.TemporaryDirectory(prefix="imu-bridge-soak-") as tmp:
        directory = Path(tmp)
        key: bytes | None = None
        key_file: Path | None = None
        if signing:
            key_file = directory / "signing.key"
            key = write_key_file(key_file, SIGNING_PASSPHRASE)
        (directory / "config.toml").write_text("", encoding="utf-8")  # the defaults
        udp_port = free_udp_port()
        pty = PtyDevice("the soak benchmark")
        log_path = directory / "bridge.log"
        command = bridge_command(pty.slave_name, udp_port, directory, key_file)
        with open(log_path, "wb") as log_file:
            bridge = subprocess.Popen(command, stdout=log_file, stderr=subprocess.STDOUT)
        client = GoodClient(udp_port, key)
        hostile = HostilePeer(udp_port, settings.flood_rate_hz)
        feed = DeviceFeed(pty, settings)
        matcher = FrameMatcher()
        rss = _RssTrack(bridge.pid, settings.samples)
        vm_hwm_kb: int | None = None
        cpu_s: float | None = None
        try:
            _wait_ready(pty, bridge, client)
            cpu_start_s = proc_cpu_s(bridge.pid)
            feed.write_info()
            _feed_loop(settings, feed, matcher, client, hostile, rss, bridge)
            last_written_s = time.monotonic()
            cpu_end_s = proc_cpu_s(bridge.pid)
            if cpu_start_s is not None and cpu_end_s is not None:
                cpu_s = cpu_end_s - cpu_start_s
            _drain(last_written_s, matcher, client, hostile, feed, rss, settings.samples)
            vm_hwm_kb = proc_status_number(bridge.pid, "VmHWM")
        except RuntimeError as exc:
            _stop(bridge)
            tail = log_path.read_text(encoding="utf-8", errors="replace").splitlines()[-10:]
            raise RuntimeError("\n".join([str(exc), "bridge log (last lines):", *tail])) from None
        finally:
            exit_code = _stop(bridge)
            client.close()
            hostile.close()
            pty.close()
        log_text = log_path.read_text(encoding="utf-8", errors="replace")
    matcher.expire(math.inf)
    return SoakResult(
        settings=settings,
        signing=signing,
        books=feed.books,
        flood=hostile.books,
        raw_imu_received=client.raw_imu,
        raw_imu_matched=matcher.matched,
        raw_imu_let_in=matcher.let_in,
        first_not_carried=matcher.first_not_carried,
        latencies_s=matcher.latencies_s,
        sys_status=client.sys_status,
        summary=parse_summary(log_text),
        bridge_exit=exit_code,
        vm_hwm_bytes=None if vm_hwm_kb is None else vm_hwm_kb * 1024,
        rss_growth_bytes=rss.growth_bytes(),
        bridge_cpu_s=cpu_s,
        wall_s=time.monotonic() - start_wall,
        bench_cpu_s=time.process_time() - start_cpu,
        bridge_warnings=[line for line in log_text.splitlines() if " WARNING " in line],
    )


def _feed_loop(
    settings: SoakSettings,
    feed: DeviceFeed,
    matcher: FrameMatcher,
    client: GoodClient,
    hostile: HostilePeer,
    rss: _RssTrack,
    bridge: subprocess.Popen[bytes],
) -> None:
    """Write ``settings.samples`` frames on schedule, receiving and flooding in between."""
    period_s = 1.0 / (RATE_HZ * settings.speedup)
    total = settings.samples
    books = feed.books
    start_s = time.monotonic()
    assert feed.pty.master is not None
    # The hostile peer's socket is drained every turn but does not wake the loop: the bridge
    # streams to it too, and waking for each of those datagrams would cost this process CPU
    # the bridge could use.
    fds = [feed.pty.master, client.fd]
    while books.frames_generated < total:
        now = time.monotonic()
        due = min(total, int((now - start_s) / period_s) + 1)
        while books.frames_generated < due:
            out = feed.write_sample()
            if out is not None:
                matcher.written(*out)
        behind_s = time.monotonic() - (start_s + (due - 1) * period_s)
        books.max_behind_s = max(books.max_behind_s, behind_s)
        client.receive(matcher)
        hostile.receive()
        feed.serve_host_commands()
        client.keep_alive(now)
        hostile.send_due(now)
        rss.sample(now, books.frames_generated)
        matcher.expire(now)
        if bridge.poll() is not None:
            raise RuntimeError(f"the bridge exited with {bridge.returncode} during the soak")
        wait_s = max(start_s + due * period_s, now + WRITE_TICK_S) - time.monotonic()
        if wait_s > 0:
            select.select(fds, [], [], wait_s)


def _drain(
    last_written_s: float,
    matcher: FrameMatcher,
    client: GoodClient,
    hostile: HostilePeer,
    feed: DeviceFeed,
    rss: _RssTrack,
    total: int,
) -> None:
    """Receive until RAW_IMU stop coming and a SYS_STATUS from after the feed is in."""
    deadline = last_written_s + MATCH_WINDOW_S
    last_count, last_change_s = client.raw_imu, time.monotonic()
    while True:
        now = time.monotonic()
        if client.raw_imu != last_count:
            last_count, last_change_s = client.raw_imu, now
        quiet = now - last_change_s >= DRAIN_QUIET_S
        fresh = client.sys_status_s >= last_written_s + SYS_STATUS_FRESH_S
        if (quiet and fresh) or now > deadline:
            break
        client.keep_alive(now)
        feed.serve_host_commands()
        select.select([client.fd, hostile.fd], [], [], 0.05)
        client.receive(matcher)
        hostile.receive()
    rss.sample(time.monotonic(), total, force=True)


def _stop(bridge: subprocess.Popen[bytes]) -> int | None:
    """SIGTERM (the bridge then logs its summary), then SIGKILL if it hangs."""
    if bridge.poll() is None:
        bridge.terminate()
    try:
        return bridge.wait(timeout=STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        bridge.kill()
        bridge.wait()
        return None


# -- report --------------------------------------------------------------------------------


@dataclass(frozen=True)
class TableRow:
    quantity: str
    value: str
    target: str = ""
    verdict: str = ""
    """``met``, ``MISSED``, or why it was not judged; empty for a row without a target."""


def percentile(ordered: Sequence[float], share: float) -> float:
    """Nearest-rank percentile (``share`` in 0..1) of the sorted ``ordered``; NaN when empty."""
    if not ordered:
        return math.nan
    rank = max(1, math.ceil(share * len(ordered)))
    return ordered[rank - 1]


def frames_lost(result: SoakResult) -> int:
    """Valid frames that never came out: written intact but not carried by a RAW_IMU, or not
    counted by the bridge (when it printed its summary)."""
    intact = result.books.frames_intact
    by_raw_imu = intact - result.raw_imu_matched
    if result.summary is None:
        return by_raw_imu
    return max(max(0, intact - result.summary.samples), by_raw_imu)


def _verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def table_rows(result: SoakResult) -> list[TableRow]:
    b = result.books
    rows = [
        TableRow("samples in (frames written intact)", f"{b.frames_intact}"),
        TableRow("samples out (RAW_IMU received)", f"{result.raw_imu_received}"),
    ]
    carried_share = result.raw_imu_matched / b.frames_intact if b.frames_intact else math.nan
    rows.append(
        TableRow(
            "RAW_IMU matched to a frame (share)",
            f"{result.raw_imu_matched} ({carried_share:.3f})",
        )
    )
    lost = frames_lost(result)
    rows.append(TableRow("valid frames lost", f"{lost}", "0", _verdict(lost == 0)))
    rows.append(
        TableRow(
            "RAW_IMU not from an intact frame",
            f"{result.raw_imu_let_in}",
            "0",
            _verdict(result.raw_imu_let_in == 0),
        )
    )
    rows.append(
        TableRow(
            "frames damaged on the line (flip + cut)",
            f"{b.frames_damaged} ({b.frames_bit_flipped} + {b.frames_truncated})",
        )
    )
    rows.append(
        TableRow("random bursts (garbage bytes in all)", f"{b.random_bursts} ({b.garbage_bytes})")
    )
    summary = result.summary
    if summary is not None:
        rows.append(
            TableRow("bridge: samples processed", f"{summary.samples}", f"{b.frames_intact}")
        )
        rows.append(
            TableRow(
                "bridge: lost samples (sequence gaps)",
                f"{summary.lost_samples}",
                f"{b.frames_damaged} (damaged)",
                _verdict(summary.lost_samples == b.frames_damaged),
            )
        )
        rows.append(
            TableRow(
                "bridge: corrupt frames",
                f"{summary.corrupt_frames}",
                f">= {b.frames_damaged + b.random_bursts} (injections)",
                _verdict(summary.corrupt_frames >= b.frames_damaged + b.random_bursts),
            )
        )
        rows.append(TableRow("bridge: disconnects", f"{summary.disconnects}", "0"))
    status = result.sys_status
    if status is None:
        rows.append(TableRow("SYS_STATUS", "none received"))
    else:
        rows.append(TableRow("SYS_STATUS errors_comm", f"{status['errors_comm']}"))
        counts = " / ".join(f"{status[f'errors_count{i}']}" for i in range(1, 5))
        rows.append(TableRow("SYS_STATUS errors_count1..4", counts))
        rows.append(TableRow("SYS_STATUS drop_rate_comm (c%)", f"{status['drop_rate_comm']}"))
    flood = result.flood
    sent = sum(flood.sent.values())
    rows.append(TableRow("unsigned commands sent", f"{sent}"))
    accepted = flood.accepted
    rows.append(
        TableRow(
            "unsigned commands accepted",
            f"{accepted}",
            "0" if result.signing else "(signing off)",
            _verdict(accepted == 0) if result.signing else "",
        )
    )
    if result.bridge_cpu_s is not None and b.frames_generated:
        per_sample_us = result.bridge_cpu_s / b.frames_generated * 1e6
        rows.append(TableRow("bridge CPU per sample (during the feed)", f"{per_sample_us:.0f} us"))
    if b.frames_generated:
        bench_us = result.bench_cpu_s / b.frames_generated * 1e6
        rows.append(TableRow("benchmark's own CPU per sample", f"{bench_us:.0f} us"))
    rows.append(
        TableRow(
            "peak memory (VmHWM)",
            "?" if result.vm_hwm_bytes is None else f"{result.vm_hwm_bytes / 2**20:.1f} MB",
        )
    )
    growth = result.rss_growth_bytes
    if growth is None:
        rows.append(
            TableRow("memory growth (10 % -> end)", "?", "< 5 MB", "not measured: run too short")
        )
    else:
        rows.append(
            TableRow(
                "memory growth (10 % -> end)",
                f"{growth / 2**20:+.2f} MB",
                "< 5 MB",
                _verdict(growth < GROWTH_TARGET_BYTES),
            )
        )
    lat = sorted(result.latencies_s)
    p50, p99 = percentile(lat, 0.50), percentile(lat, 0.99)
    rows.append(TableRow("latency p50", "?" if math.isnan(p50) else f"{p50 * 1e3:.3f} ms"))
    if math.isnan(p99):
        rows.append(TableRow("latency p99", "?", "< 2 ms", "not measured: no RAW_IMU"))
    else:
        rows.append(
            TableRow(
                "latency p99",
                f"{p99 * 1e3:.3f} ms",
                "< 2 ms",
                _verdict(p99 < LATENCY_TARGET_S),
            )
        )
    return rows


def format_report(result: SoakResult) -> str:
    s, b = result.settings, result.books
    device_s = b.frames_generated / RATE_HZ
    flood = result.flood
    lines = [
        f"imu-bridge soak: {b.frames_generated} samples at {RATE_HZ:g} Hz ('{SCENARIO}', seed "
        f"{s.seed}), {device_s:.0f} s of device time written in {result.wall_s:.0f} s "
        f"(speed-up {s.speedup:g}x; the feed fell at most {b.max_behind_s * 1e3:.1f} ms behind)",
        f"signing {'on' if result.signing else 'off'}; garbage rate {s.garbage_rate:g} of frames; "
        f"unsigned commands {s.flood_rate_hz:g}/s "
        f"({', '.join(f'{n} {name}' for name, n in sorted(flood.sent.items())) or 'none'})",
        "",
    ]
    rows = table_rows(result)
    header = TableRow("quantity", "value", "target", "")
    widths = [
        max(len(getattr(r, name)) for r in (header, *rows))
        for name in ("quantity", "value", "target")
    ]
    for i, r in enumerate((header, *rows)):
        lines.append(
            f"{r.quantity:<{widths[0]}}  {r.value:>{widths[1]}}  {r.target:<{widths[2]}}  "
            f"{r.verdict}".rstrip()
        )
        if i == 0:
            lines.append("  ".join("-" * w for w in widths))
    lines.append("")
    if result.summary is not None:
        lines.append(f"bridge summary: {result.summary.line}")
    else:
        lines.append("bridge summary: none (the bridge printed no 'done:' line)")
    if result.bridge_exit not in (0, None):
        lines.append(f"bridge exit status: {result.bridge_exit}")
    acks = ", ".join(f"{name} result {code}: {n}" for (name, code), n in sorted(flood.acks.items()))
    lines.append(
        f"answers to the hostile peer: {acks or 'no COMMAND_ACK'}; "
        f"PARAM_VALUE COMPASS_DEC echoes: {flood.param_echoes}; "
        f"datagrams the bridge sent it: {flood.datagrams_received}"
    )
    if result.first_not_carried:
        shown = ", ".join(str(i) for i in result.first_not_carried)
        lines.append(f"first frames not carried by a RAW_IMU (index among intact frames): {shown}")
    warnings = result.bridge_warnings
    lines.append(f"bridge warnings logged: {len(warnings)}")
    lines.extend(f"  {w}" for w in warnings[:5])
    judged = [r for r in rows if r.verdict in ("met", "MISSED")]
    missed = [r.quantity for r in judged if r.verdict == "MISSED"]
    unjudged = [r.quantity for r in rows if r.verdict.startswith("not measured")]
    verdict = f"targets: {len(judged) - len(missed)} of {len(judged)} met"
    if missed:
        verdict += f"; MISSED: {', '.join(missed)}"
    if unjudged:
        verdict += f"; not measured: {', '.join(unjudged)}"
    lines.append(verdict)
    return "\n".join(lines)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return value


def _share(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in 0..1, got {text!r}") from None
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"expected a number in 0..1, got {text}")
    return value


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a rate >= 0 per s, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected a rate >= 0 per s, got {text}")
    return value


def parse_args(argv: Sequence[str] | None) -> SoakSettings:
    parser = argparse.ArgumentParser(
        description="Soak the bridge: an hour of 1 kHz samples through `python -m bridge.cli "
        "run`, faster than real time, with garbage on the serial line and unsigned commands on "
        "the side; every valid frame accounted for."
    )
    parser.add_argument(
        "--hours",
        type=_positive_float,
        default=DEFAULT_HOURS,
        help=f"hours of device time (samples at {RATE_HZ:g} Hz; default {DEFAULT_HOURS:g})",
    )
    parser.add_argument(
        "--short",
        action="store_true",
        help=f"{SHORT_SECONDS:g} s of samples instead (a quick check; overrides --hours)",
    )
    parser.add_argument(
        "--speedup",
        type=_positive_float,
        default=DEFAULT_SPEEDUP,
        help=f"how many times faster than real time the frames are written (default "
        f"{DEFAULT_SPEEDUP:g}); the firmware clock still advances 1 ms per sample",
    )
    parser.add_argument(
        "--garbage-rate",
        type=_share,
        default=DEFAULT_GARBAGE_RATE,
        help=f"share of frames with an injection before or instead of them: random bytes, a "
        f"bit-flipped frame, a truncated frame, in turn (default {DEFAULT_GARBAGE_RATE:g})",
    )
    parser.add_argument(
        "--flood-rate",
        type=_rate,
        default=DEFAULT_FLOOD_RATE_HZ,
        help=f"unsigned commands per second from a second UDP socket (default "
        f"{DEFAULT_FLOOD_RATE_HZ:g}; 0: none)",
    )
    parser.add_argument(
        "--signing",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="run the bridge with --signing-key and sign the good client's packets (default: "
        "on when `python -m bridge.cli run --help` lists --signing-key)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of motion, noise and garbage")
    args = parser.parse_args(argv)
    seconds = SHORT_SECONDS if args.short else args.hours * 3600.0
    return SoakSettings(
        samples=max(1, round(seconds * RATE_HZ)),
        speedup=args.speedup,
        garbage_rate=args.garbage_rate,
        flood_rate_hz=args.flood_rate,
        signing=args.signing,
        seed=args.seed,
    )


def main(argv: Sequence[str] | None = None) -> int:
    settings = parse_args(argv)
    sys.setswitchinterval(0.0005)
    result = run_soak(settings)
    print(format_report(result), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
