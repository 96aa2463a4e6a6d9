"""The machine's floor under ``bench/cpu.py``'s figures: the bridge's I/O pattern with none of
its work.

A child process (this file run with ``--child``) opens the pty's slave side as the bridge does
(raw, non-blocking) and waits as the bridge's loop waits at the default stream rates
(``bridge.loop_timing``): where the frames up to the next one a 50 Hz stream carries fit in
``MAX_READ_MINIMUM`` (on Linux), it waits on the port for exactly those bytes (termios ``VMIN``)
and reads them; otherwise it sleeps until ``HOLD_LEAD_S`` before that frame is due, reads what
waits, then waits on the port for the frame and reads it. The due frame goes back in one
datagram (the bridge sends a sample's messages in one datagram). It decodes
nothing, estimates nothing and builds no MAVLink. Its CPU share, its wake-ups and the latency
from the due frame's last byte to that datagram's receive here are what any program with the
bridge's wake-ups pays on this machine: the bridge's figures beyond these are its own work.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import socket
import subprocess
import sys
import time
import tty
from collections.abc import Sequence
from dataclasses import dataclass

import serial

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
# Run as a script (the child), the repository root comes next, so the child waits as this
# checkout's bridge does, whatever copy of the package is installed.
sys.path.insert(1, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from soak import free_udp_port, proc_cpu_s, proc_status_number, write_all

from bridge.loop_timing import HOLD_LEAD_S
from bridge.protocol.binary import SAMPLE_WIRE_LEN, encode_sample
from bridge.sim import Mpu9250Model, SimulatedImu, create_scenario
from bridge.sim.pty_device import PtyDevice
from bridge.sources.base import MAX_READ_MINIMUM
from bridge.sources.serial_port import READ_MINIMUM_WORKS, drain_posix, set_vmin

STREAM_RATE_HZ = 50.0
"""The default rate of the sample-driven streams (``EndpointSettings.imu_rate_hz``)."""
WARMUP_S = 1.0
WRITE_TICK_S = 0.001
"""Frames due are written at most every millisecond, as in ``bench/cpu.py``."""
READY_TIMEOUT_S = 10.0
READY = b"ready"
SWITCHES = "voluntary_ctxt_switches"
DRAIN_QUIET_S = 2.0
"""After the run, frames still on their way back are waited for until this long passes
without one."""


@dataclass(frozen=True)
class FloorMeasurement:
    """``cpu_percent`` of one core and ``wakeups_per_s`` of the child over ``window_s``;
    ``latencies_s`` (sorted) of the due frames sent back in the window; over the whole run
    (warm-up included), ``frames`` written, ``echoed`` sent back and matched to a frame
    written, ``unmatched`` received that match none."""

    rate_hz: float
    window_s: float
    cpu_percent: float
    wakeups_per_s: float
    latencies_s: tuple[float, ...]
    frames: int
    echoed: int
    unmatched: int


def frames_per_due(rate_hz: float) -> int:
    """One frame in this many is carried by a 50 Hz stream."""
    return max(1, round(rate_hz / STREAM_RATE_HZ))


def run_child(slave: str, udp_port: int, rate_hz: float) -> None:
    """The bridge's waits and nothing else, until the pty's master side closes."""
    fd = os.open(slave, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(fd)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    address = ("127.0.0.1", udp_port)
    out.sendto(READY, address)
    per_due = frames_per_due(rate_hz)
    period_s = 1.0 / rate_hz
    frames = 0
    partial = b""
    anchor_s = math.inf
    """When frame 0 would have arrived: the earliest of (arrival - index x period), since a
    frame is read no earlier than it arrives (the bridge's time base does the same)."""
    vmin = 1
    while True:
        next_due = (frames // per_due + 1) * per_due
        hold_s = anchor_s + (next_due - 1) * period_s - HOLD_LEAD_S - time.monotonic()
        wait_bytes = (next_due - frames) * SAMPLE_WIRE_LEN - len(partial)
        minimum = wait_bytes if READ_MINIMUM_WORKS and 1 < wait_bytes <= MAX_READ_MINIMUM else 1
        if minimum != vmin:
            set_vmin(fd, minimum)
            vmin = minimum
        timeout_s = 0.05
        if minimum == 1 and math.isfinite(hold_s) and hold_s > 0.0:
            time.sleep(hold_s)
            timeout_s = 0.0
        try:
            data = drain_posix(fd, timeout_s, minimum)  # the bridge's own read
        except (serial.SerialException, OSError):
            return  # the master closed: the run is over
        if not data:
            continue
        now = time.monotonic()
        *complete, partial = (partial + data).split(b"\x00")
        for frame in complete:
            frames += 1
            if frames % per_due == 0:
                out.sendto(frame, address)
        anchor_s = min(anchor_s, now - (frames - 1) * period_s)


def measure_floor(rate_hz: float, seconds: float, seed: int = 0) -> FloorMeasurement:
    """The child fed the simulated MPU-9250's SAMPLE frames at ``rate_hz`` for ``WARMUP_S`` +
    ``seconds``, each frame its own write, as ``bench/cpu.py`` feeds the bridge."""
    pty = PtyDevice("the floor benchmark")
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", free_udp_port()))
    receiver.setblocking(False)
    command = [sys.executable, os.path.abspath(__file__), "--child", pty.slave_name]
    command += [str(receiver.getsockname()[1]), f"{rate_hz:g}"]
    child = subprocess.Popen(command)
    try:
        _wait_ready(receiver, child)
        imu = SimulatedImu(create_scenario("tumble", seed), Mpu9250Model(seed=seed), rate_hz)
        feed = _FloorFeed(pty, imu, receiver)
        feed.run(rate_hz, WARMUP_S)
        window_start = len(feed.latencies_s)
        switches_start = proc_status_number(child.pid, SWITCHES)
        cpu_start, wall_start = proc_cpu_s(child.pid), time.monotonic()
        feed.run(rate_hz, seconds)
        cpu_end, wall_end = proc_cpu_s(child.pid), time.monotonic()
        switches_end = proc_status_number(child.pid, SWITCHES)
        feed.drain(feed.frames // frames_per_due(rate_hz))
    finally:
        pty.close()
        try:
            child.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        receiver.close()
    if None in (cpu_start, cpu_end, switches_start, switches_end):
        raise RuntimeError("could not read the floor process's CPU time from /proc")
    assert cpu_start is not None and cpu_end is not None
    assert switches_start is not None and switches_end is not None
    window_s = wall_end - wall_start
    return FloorMeasurement(
        rate_hz=rate_hz,
        window_s=window_s,
        cpu_percent=100.0 * (cpu_end - cpu_start) / window_s,
        wakeups_per_s=(switches_end - switches_start) / window_s,
        latencies_s=tuple(sorted(feed.latencies_s[window_start:])),
        frames=feed.frames,
        echoed=len(feed.latencies_s),
        unmatched=feed.unmatched,
    )


def _wait_ready(receiver: socket.socket, child: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < deadline:
        if child.poll() is not None:
            raise RuntimeError(f"the floor process exited with {child.returncode}")
        select.select([receiver], [], [], 0.1)
        try:
            if receiver.recv(64) == READY:
                return
        except BlockingIOError:
            pass
    raise RuntimeError(f"the floor process did not open the pty within {READY_TIMEOUT_S:g} s")


class _FloorFeed:
    """Writes frames on the device's schedule and times the ones that come back."""

    def __init__(self, pty: PtyDevice, imu: SimulatedImu, receiver: socket.socket) -> None:
        self._pty = pty
        self._imu = imu
        self._receiver = receiver
        self._written_s: dict[bytes, float] = {}
        self.frames = 0
        self.latencies_s: list[float] = []
        self.unmatched = 0

    def run(self, rate_hz: float, seconds: float) -> None:
        period_s = 1.0 / rate_hz
        total = round(seconds * rate_hz)
        written = 0
        start_s = time.monotonic()
        while written < total:
            self._receive()
            now = time.monotonic()
            due = min(total, int((now - start_s) / period_s) + 1)
            while written < due:
                self._write_frame()
                written += 1
                self.frames += 1
            wait_s = max(start_s + due * period_s, now + WRITE_TICK_S) - time.monotonic()
            if wait_s > 0:
                select.select([self._receiver], [], [], wait_s)
        self._receive()

    def _write_frame(self) -> None:
        raw, _ = self._imu.next_sample()
        assert raw.seq is not None
        frame = encode_sample(raw, raw.seq)
        written_s = write_all(self._pty, frame, "the floor process closed the pty")
        self._written_s[frame[:-1]] = written_s  # the frame ends with its delimiter

    def _receive(self) -> None:
        while True:
            try:
                frame = self._receiver.recv(256)
            except BlockingIOError:
                return
            received_s = time.monotonic()
            written_s = self._written_s.pop(frame, None)
            if written_s is None:
                self.unmatched += 1
            else:
                self.latencies_s.append(received_s - written_s)

    def drain(self, expected: int) -> None:
        """Receive until ``expected`` frames have come back or none came for a while."""
        last_s = time.monotonic()
        while len(self.latencies_s) < expected and time.monotonic() - last_s < DRAIN_QUIET_S:
            count = len(self.latencies_s)
            select.select([self._receiver], [], [], 0.05)
            self._receive()
            if len(self.latencies_s) != count:
                last_s = time.monotonic()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", nargs=3, metavar=("SLAVE", "UDP_PORT", "RATE_HZ"))
    args = parser.parse_args(argv)
    if args.child is None:
        parser.error("run by bench/cpu.py; see its --no-floor")
    slave, udp_port, rate_hz = args.child
    run_child(slave, int(udp_port), float(rate_hz))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
