"""What the terminal UI costs: CPU of the TUI process, and the time to its first complete frame.

Run it from the repository root, with the package installed (Linux: it reads ``/proc``)::

    python3 bench/tui_cost.py                  # 15 s per case, 120x40 terminal
    python3 bench/tui_cost.py --seconds 30 --size 80x24

Each case starts a real bridge (``imu-bridge run --sim``, the default handheld scenario, no
first-start calibration, files in a temporary folder) sending to the TUI, waits until it sends,
then starts the TUI as a user does (``run_monitor``, the real Textual driver) in a
pseudo-terminal of the given size whose output this script reads and throws away, as a fast
terminal would. Cases: the bridge's default stream rates, and every stream at 200 Hz (the
simulated device's rate), set in the bridge's config file.

Columns:

- **first frame s**: from starting the TUI process (interpreter start and imports included) to
  the first output that shows the monitor's layout (its footer's "Quit"): the end of the blank
  screen.
- **connected s**: from the same start to the first output saying "connected": the frame that
  shows the bridge. It waits for the bridge's next HEARTBEAT (1 Hz), so it is up to a second
  later than the first frame by nature.
- **CPU % of a core**: the TUI process's user + system time (``/proc/PID/stat``, every thread)
  over ``--seconds`` of steady running, starting 2 s after it connected, divided by the wall
  time. The bridge runs in its own process and is not counted.
- **KiB/s**: what the TUI wrote to the terminal meanwhile.

Targets (issue: the TUI at a glance): under 10 % of a core at the default rates, first frame
within 1 s. The table ends with each target's verdict.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import fcntl
import os
import pty
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import termios
import time
from dataclasses import dataclass
from pathlib import Path

ALL_STREAMS_HZ = 200.0
RATE_FIELDS = (
    "imu_rate_hz",
    "attitude_rate_hz",
    "position_rate_hz",
    "sys_status_rate_hz",
    "mag_heading_rate_hz",
    "estimator_flags_rate_hz",
)
"""The bridge's stream-rate settings (EndpointSettings) set to ALL_STREAMS_HZ in the second case
(the heartbeat keeps its 1 Hz)."""
CPU_TARGET_PCT = 10.0
FIRST_FRAME_TARGET_S = 1.0
READY_TIMEOUT_S = 60.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class CaseResult:
    name: str
    first_frame_s: float
    connected_s: float
    cpu_pct: float
    output_kib_s: float


_ESCAPE = re.compile(rb"\x1b\[[0-9;?]*[A-Za-z]|\x1b\][^\x07]*\x07")


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure_tui(
    url: str, seconds: float, size: tuple[int, int], connected_text: bytes = b"connected"
) -> CaseResult:
    """Run the TUI in a pseudo-terminal; see the module docstring for what is measured."""
    cols, rows = size
    started = time.perf_counter()
    pid, fd = pty.fork()
    if pid == 0:  # the TUI, as `imu-bridge tui --connect URL` runs it
        os.environ["TERM"] = "xterm-256color"
        code = f"from tui.app import run_monitor; run_monitor({url!r})"
        os.execv(sys.executable, [sys.executable, "-c", code])
    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
    seen = b""
    first_frame = connected = None
    cpu0 = wall0 = bytes0 = None
    total = 0
    try:
        while True:
            ready, _, _ = select.select([fd], [], [], 0.05)
            if ready:
                try:
                    data = os.read(fd, 1 << 16)
                except OSError:
                    raise SystemExit("the TUI ended early") from None
                total += len(data)
                if connected is None:
                    seen = (seen + data)[-(1 << 18) :]
                    text = _ESCAPE.sub(b"", seen)
                    now = time.perf_counter() - started
                    if first_frame is None and b"Quit" in text:
                        first_frame = now
                    if connected_text in text:
                        connected = now
            now = time.perf_counter()
            if connected is not None and cpu0 is None and now - started >= connected + 2.0:
                cpu0, wall0, bytes0 = _cpu_s(pid), now, total
            if cpu0 is not None and wall0 is not None and now - wall0 >= seconds:
                cpu = 100.0 * (_cpu_s(pid) - cpu0) / (now - wall0)
                kib = (total - (bytes0 or 0)) / (now - wall0) / 1024.0
                break
            if now - started > READY_TIMEOUT_S and connected is None:
                raise SystemExit(f"the TUI showed no connection within {READY_TIMEOUT_S:g} s")
    finally:
        with contextlib.suppress(OSError):
            os.write(fd, b"\x11")  # ctrl+q
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and os.waitpid(pid, os.WNOHANG) == (0, 0):
            with contextlib.suppress(OSError):
                os.read(fd, 1 << 16)
            time.sleep(0.05)
        with contextlib.suppress(ProcessLookupError, ChildProcessError):
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        os.close(fd)
    assert first_frame is not None and connected is not None
    return CaseResult("", first_frame, connected, cpu, kib)


def run_case(
    name: str, rates_hz: float | None, seconds: float, size: str, connected_text: bytes
) -> CaseResult:
    port = free_udp_port()
    with tempfile.TemporaryDirectory(prefix="imu-bridge-tui-cost-") as folder:
        config = Path(folder) / "config.toml"
        lines = ["[endpoint]"]
        if rates_hz is not None:
            lines += [f"{field} = {rates_hz}" for field in RATE_FIELDS]
        config.write_text("\n".join(lines) + "\n")
        bridge = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "bridge.cli",
                "run",
                "--sim",
                "--no-first-calibration",
                "--no-sim-operator",
                "--config",
                str(config),
                "--calibration",
                str(Path(folder) / "calibration.toml"),
                "--out",
                f"udpout:127.0.0.1:{port}",
                "--quiet",
            ],
            env={**os.environ, "XDG_CONFIG_HOME": folder},
        )
        try:
            wait_for_bridge(port)
            url = f"udpin:127.0.0.1:{port}"
            result = measure_tui(url, seconds, parse_size(size), connected_text)
        finally:
            bridge.terminate()
            bridge.wait(10)
    return dataclasses.replace(result, name=name)


def wait_for_bridge(port: int) -> None:
    """Until the bridge sends to ``port``: the TUI then starts against a bridge already up."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        s.settimeout(READY_TIMEOUT_S)
        s.recv(65536)


def parse_size(text: str) -> tuple[int, int]:
    width, _, height = text.partition("x")
    return int(width), int(height)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="steady running per case")
    parser.add_argument("--size", default="120x40", help="terminal size WIDTHxHEIGHT")
    parser.add_argument(
        "--connected-text",
        default="connected",
        help="the text that shows the bridge is connected (for measuring an older TUI, whose "
        "words differ)",
    )
    args = parser.parse_args()
    parse_size(args.size)
    mark = args.connected_text.encode()
    cases = [
        run_case("default rates", None, args.seconds, args.size, mark),
        run_case(
            f"all streams {ALL_STREAMS_HZ:g} Hz", ALL_STREAMS_HZ, args.seconds, args.size, mark
        ),
    ]
    print(f"TUI cost, {args.size} terminal, {args.seconds:g} s per case")
    print(
        f"{'case':<22} {'first frame s':>13} {'connected s':>11} {'CPU % of a core':>16} "
        f"{'KiB/s':>7}"
    )
    for c in cases:
        print(
            f"{c.name:<22} {c.first_frame_s:>13.2f} {c.connected_s:>11.2f} {c.cpu_pct:>16.1f} "
            f"{c.output_kib_s:>7.1f}"
        )
    default = cases[0]
    print()
    print(f"{'target':<40} {'measured':>9} {'limit':>7} verdict")
    for label, value, limit in (
        ("CPU at the default rates (% of a core)", default.cpu_pct, CPU_TARGET_PCT),
        ("first frame (s)", default.first_frame_s, FIRST_FRAME_TARGET_S),
    ):
        verdict = "met" if value < limit else "MISSED"
        print(f"{label:<40} {value:>9.2f} {limit:>7.1f} {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
