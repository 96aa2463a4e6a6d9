"""What a flood costs a well-behaved ground station: its ATTITUDE rate and everything else it
receives, while another sender floods the bridge and while many addresses each send once.

Run it from the repository root, with the package installed (Linux: it reads ``/proc``)::

    python3 bench/flood.py                 # 6 s per phase
    python3 bench/flood.py --seconds 10 --flood-rate 30000

It starts a real bridge (``imu-bridge run --sim``, the default handheld scenario, no first-start
calibration, files in a temporary folder) listening on a udpin output, and a well-behaved
pymavlink ground station (udpout to it, HEARTBEAT at 1 Hz) that counts every message it gets in
1 s windows. Phases, one after another, each ``--seconds`` long:

- **quiet**: nobody else talks to the bridge (the reference);
- **flood**: another process sends ``--flood-rate`` datagrams per second from one address: a
  mix of PING, COMMAND_LONG REQUEST_MESSAGE (ATTITUDE, AUTOPILOT_VERSION, HEARTBEAT) and
  random messages (random bytes behind a MAVLink 2 header, and well-formed messages of
  random types with random fields);
- **1000 sources**: ``--sources`` sockets, each from its own port, send one valid HEARTBEAT at
  the start of the phase (the bridge takes the first of them as clients up to its limit and
  forgets them when they fall silent).

The windows of the first second of each phase are left out (the phase's start is not aligned
with the windows). Columns: the lowest and mean ATTITUDE rate over the phase's 1 s windows, the
message types received, the largest difference of any type's mean rate from the quiet phase
(Hz), and the bridge process's CPU (user + system, ``/proc/PID/stat``) in % of a core.

Targets: ATTITUDE >= 49 Hz in every 1 s window of every phase, and the output to the
well-behaved station unchanged by the floods: the same message types, each type's mean rate
within 1 Hz of the quiet phase's. The table ends with each target's verdict.
"""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing
import os
import random
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink.connection import open_connection, read_pending

READY_TIMEOUT_S = 30.0
FLOOD_SYSTEM = 250
ATTITUDE_MIN_HZ = 49.0
RATE_TOLERANCE_HZ = 1.0
WARMUP_S = 3.0
"""Running before the quiet phase starts (the simulated device settles, the station joins)."""


@dataclass(frozen=True)
class Phase:
    name: str
    windows: list[Counter[str]]
    cpu_percent: float

    def mean_rates(self) -> dict[str, float]:
        kinds = {kind for window in self.windows for kind in window}
        n = max(len(self.windows), 1)
        return {kind: sum(w[kind] for w in self.windows) / n for kind in kinds}


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def flood_packets(seed: int, count: int = 4000) -> list[bytes]:
    """The flood's datagrams: PINGs, REQUEST_MESSAGEs and random messages, in a seeded mix."""
    rng = random.Random(seed)
    mav = mavlink2.MAVLink(None, srcSystem=FLOOD_SYSTEM, srcComponent=1)
    classes = [cls for cls in mavlink2.mavlink_map.values() if cls.id < 1000]
    packets: list[bytes] = []
    for k in range(count):
        pick = k % 4
        if pick == 0:
            msg: Any = mavlink2.MAVLink_ping_message(k, k, 0, 0)
        elif pick == 1:
            wanted = rng.choice((30, 148, 0))
            msg = mavlink2.MAVLink_command_long_message(1, 1, 512, 0, wanted, 0, 0, 0, 0, 0, 0)
        elif pick == 2:
            header = bytes([0xFD, rng.randrange(256), 0, 0, rng.randrange(256), FLOOD_SYSTEM, 1])
            packets.append(header + rng.randbytes(rng.randrange(3, 200)))
            continue
        else:
            msg = random_message(rng, rng.choice(classes))
        packets.append(bytes(msg.pack(mav)))
    return packets


def random_message(rng: random.Random, cls: Any) -> Any:
    values: list[Any] = []
    for index, field in enumerate(cls.fieldnames):
        kind = cls.fieldtypes[index]
        length = cls.array_lengths[cls.ordered_fieldnames.index(field)]
        if kind == "char":
            values.append(rng.randbytes(rng.randrange(max(length, 1) + 1)))
            continue

        def one(kind: str = kind) -> float | int:
            if kind in ("float", "double"):
                return rng.choice((float("nan"), float("inf"), 0.0, rng.uniform(-1e6, 1e6)))
            bits = int("".join(c for c in kind if c.isdigit()))
            if kind.startswith("u"):
                return rng.randrange(2**bits)
            return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))

        values.append([one() for _ in range(length)] if length else one())
    return cls(*values)


def flood(port: int, rate_per_s: float, seconds: float, seed: int, sent_rate: Any) -> None:
    """Send the flood's datagrams at ``rate_per_s`` for ``seconds`` (in 5 ms batches); the rate
    achieved goes to ``sent_rate`` (a shared double)."""
    packets = flood_packets(seed)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect(("127.0.0.1", port))
        s.setblocking(False)
        start = time.monotonic()
        sent = 0
        while (now := time.monotonic()) - start < seconds:
            due = int((now - start) * rate_per_s)
            while sent < due:
                with contextlib.suppress(BlockingIOError, ConnectionRefusedError):
                    s.send(packets[sent % len(packets)])
                sent += 1
            time.sleep(0.005)
        sent_rate.value = sent / (time.monotonic() - start)


def many_sources(port: int, count: int) -> None:
    heartbeat = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    sockets = []
    try:
        for k in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sockets.append(s)
            mav = mavlink2.MAVLink(None, srcSystem=1 + k % 200, srcComponent=190)
            s.sendto(bytes(heartbeat.pack(mav)), ("127.0.0.1", port))
    finally:
        for s in sockets:
            s.close()


class Station:
    """The well-behaved ground station: HEARTBEAT at 1 Hz, counts what it receives."""

    def __init__(self, port: int):
        self.conn = open_connection(f"udpout:127.0.0.1:{port}", 255, 190)
        self._last_heartbeat = 0.0

    def run_for(self, seconds: float) -> list[Counter[str]]:
        """Read for ``seconds``; what arrived in each whole 1 s window."""
        windows: list[Counter[str]] = []
        start = time.monotonic()
        current: Counter[str] = Counter()
        edge = start + 1.0
        while (now := time.monotonic()) - start < seconds:
            if now - self._last_heartbeat >= 1.0:
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
                self._last_heartbeat = now
            for msg in read_pending(self.conn, max_messages=100000).messages:
                current[msg.get_type()] += 1
            if now >= edge:
                windows.append(current)
                current = Counter()
                edge += 1.0
            time.sleep(0.002)
        return windows


def measure(args: argparse.Namespace) -> list[Phase]:
    port = free_udp_port()
    with tempfile.TemporaryDirectory(prefix="imu-bridge-flood-") as folder:
        (Path(folder) / "config.toml").write_text("")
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
                str(Path(folder) / "config.toml"),
                "--calibration",
                str(Path(folder) / "calibration.toml"),
                "--out",
                f"udpin:127.0.0.1:{port}",
                "--quiet",
            ],
            env={**os.environ, "XDG_CONFIG_HOME": folder},
        )
        try:
            station = Station(port)
            deadline = time.monotonic() + READY_TIMEOUT_S
            while not any(station.run_for(1.1)):
                if time.monotonic() > deadline or bridge.poll() is not None:
                    raise SystemExit("the bridge did not start sending")
            station.run_for(WARMUP_S)
            phases = [phase("quiet", station, bridge.pid, args.seconds, None)]
            sent_rate = multiprocessing.Value("d", 0.0)
            flooder = multiprocessing.Process(
                target=flood,
                args=(port, args.flood_rate, args.seconds + 0.5, args.seed, sent_rate),
            )
            phases.append(phase("flood", station, bridge.pid, args.seconds, flooder))
            print(f"flood sent {sent_rate.value:.0f} datagrams/s")
            sources = multiprocessing.Process(target=many_sources, args=(port, args.sources))
            phases.append(
                phase(f"{args.sources} sources", station, bridge.pid, args.seconds, sources)
            )
        finally:
            bridge.terminate()
            bridge.wait(10)
    return phases


def phase(
    name: str,
    station: Station,
    pid: int,
    seconds: float,
    load: multiprocessing.Process | None,
) -> Phase:
    cpu_before, wall_before = cpu_seconds(pid), time.monotonic()
    if load is not None:
        load.start()
    windows = station.run_for(seconds)
    cpu = 100.0 * (cpu_seconds(pid) - cpu_before) / (time.monotonic() - wall_before)
    if load is not None:
        load.join(30)
    return Phase(name, windows[1:], cpu)


def report(phases: list[Phase]) -> bool:
    quiet = phases[0].mean_rates()
    print("Output to a well-behaved ground station (udpin output, 1 s windows)")
    print(
        f"{'phase':<14} {'ATTITUDE min Hz':>15} {'mean Hz':>8} {'types':>6} "
        f"{'max rate diff Hz':>16} {'bridge CPU %':>12}"
    )
    worst_attitude = float("inf")
    worst_diff = 0.0
    same_types = True
    for p in phases:
        rates = p.mean_rates()
        attitude = [w["ATTITUDE"] for w in p.windows]
        low = min(attitude) if attitude else 0
        worst_attitude = min(worst_attitude, low)
        diff = max(abs(rates.get(k, 0.0) - quiet.get(k, 0.0)) for k in set(rates) | set(quiet))
        worst_diff = max(worst_diff, diff)
        same_types = same_types and set(rates) == set(quiet)
        mean = sum(attitude) / max(len(attitude), 1)
        print(
            f"{p.name:<14} {low:>15} {mean:>8.1f} {len(rates):>6} {diff:>16.2f} "
            f"{p.cpu_percent:>12.1f}"
        )
    print()
    print(f"message types: {', '.join(sorted(quiet))}")
    print()
    verdicts = [
        ("ATTITUDE in every 1 s window (Hz)", worst_attitude, f">= {ATTITUDE_MIN_HZ:g}",
         worst_attitude >= ATTITUDE_MIN_HZ),
        ("largest change of a type's rate (Hz)", worst_diff, f"<= {RATE_TOLERANCE_HZ:g}",
         worst_diff <= RATE_TOLERANCE_HZ),
        ("same message types as quiet", float(same_types), "1", same_types),
    ]  # fmt: skip
    print(f"{'target':<40} {'measured':>9} {'limit':>7} verdict")
    for label, value, limit, met in verdicts:
        print(f"{label:<40} {value:>9.2f} {limit:>7} {'met' if met else 'MISSED'}")
    return all(met for *_, met in verdicts)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="length of each phase")
    parser.add_argument(
        "--flood-rate", type=float, default=30000.0, help="flood datagrams per second"
    )
    parser.add_argument("--sources", type=int, default=1000, help="addresses that send once")
    parser.add_argument("--seed", type=int, default=1, help="seed of the random messages")
    args = parser.parse_args()
    return 0 if report(measure(args)) else 1


if __name__ == "__main__":
    sys.exit(main())
