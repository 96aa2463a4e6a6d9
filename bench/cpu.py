"""CPU share and latency of the bridge at 200 Hz and 1 kHz, against the targets for a small
board (a Raspberry Pi Zero runs the bridge, the EKF and a ground link with room to spare).

Run it from the repository root, with the package importable::

    python3 bench/cpu.py                 # 60 s per measurement
    python3 bench/cpu.py --seconds 15    # 15 s per measurement
    python3 bench/cpu.py --short         # 2 s per measurement, a quick check

What runs, one measurement after the other:

- **Device over a pty, 200 Hz and 1 kHz**: the bridge as a user starts it, in its own process
  (``python -m bridge.cli run --port <pty slave> --format binary --no-first-calibration
  --out udpin:...``), fed by this process on the master side of a pty: INFO announcing the rate,
  then the simulated MPU-9250's SAMPLE frames (``tumble`` scenario, seeded) on the device's
  schedule, each frame its own write. A pymavlink ground station on the udpin port leaves the
  stream rates at the bridge's defaults, as QGroundControl and MAVProxy do by default
  (``bench/soak.py``'s client, feed helpers and matching by the nine counts are reused). The
  targets are judged on these runs.
- **Device over a pty at 1 kHz, RAW_IMU with every sample**: the same, with the ground station
  asking RAW_IMU at the sample rate (SET_MESSAGE_INTERVAL 1000 us): a thousand more datagrams a
  second, each packed, sent and carried through the kernel's loopback. Printed for comparison,
  without a target.
- **``imu-bridge run --sim`` at 200 Hz**: the bridge with its simulated Arduino (a thread of the
  same process), so the process's CPU is the bridge and the simulator together.
- **With ``--ablation``, the bridge with part of its work taken out, 200 Hz and 1 kHz**
  (``bench/cpu_ablation.py``): the same pty runs, (1) with the estimator's prediction and
  corrections taken out after its first sample: the most any faster estimator, compiled or not,
  could save; (2) with the samples no message goes out with stopped after their time stamp: what
  a compiled path for the samples between messages could not save. Printed without a verdict.
- **The machine's floor, 200 Hz and 1 kHz** (``bench/cpu_floor.py``): a process that waits as
  the bridge's loop does at the default rates and sends the due frame back in one datagram,
  with none of the bridge's work, fed the same way. What it costs, any program with the bridge's
  wake-ups pays on this machine; printed beside the targets, without a verdict.

CPU share is the bridge process's user + system CPU time (/proc/PID/stat) over the wall time of
the measuring window, as a percentage of one core; the window starts once the client is served
and the first second of samples has gone through. Latency is from the last byte of a frame
written to the pty to the UDP receive, in this process, of the RAW_IMU carrying its sample
(``time.monotonic`` is one clock across processes; p50 and p99): at the default rates one sample
in twenty goes out in a RAW_IMU (50 Hz), and its latency is measured. This process also writes the
frames, so a receive may wait for the frames due in the same turn: the latency is an upper bound.
Each figure is printed beside its target with ``met`` or ``MISSED``; under each pty run, how
often the bridge was woken (its voluntary context switches a second), the figure a change
to the loop moves first. A read that waits for the due frame's bytes (``bridge.loop_timing``,
at 200 Hz on Linux) is also woken by the kernel for each frame before that one, without
returning to the bridge: those count too, so at 200 Hz the figure is about 200 while the
bridge's loop turns about 60 times a second. The machine's other load
counts against the bridge: repeat on a quiet machine and take the best.
"""

from __future__ import annotations

import argparse
import os
import select
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from cpu_ablation import KINDS as ABLATIONS
from cpu_floor import FloorMeasurement, measure_floor
from soak import (
    SCENARIO,
    FrameMatcher,
    GoodClient,
    _stop,
    _wait_ready,
    bridge_command,
    counts_key,
    free_udp_port,
    percentile,
    proc_cpu_s,
    proc_status_number,
    write_all,
)
from soak import _positive_float as positive_float

from bridge.protocol.binary import encode_info, encode_sample
from bridge.sim import Mpu9250Model, SimulatedImu, create_scenario
from bridge.sim.pty_device import PtyDevice

DEFAULT_SECONDS = 60.0
SHORT_SECONDS = 2.0
WARMUP_S = 1.0
"""Samples flow this long before the measuring window opens: the INFO exchange and the first
estimator rebuild for the device's rate are start-up, not the steady cost."""
SIM_STARTUP_S = 3.0
"""``run --sim``: the window opens this long after the bridge answered the client."""
CPU_TARGET_PERCENT = 5.0
LATENCY_P50_TARGET_S = 0.0005
LATENCY_P99_TARGET_S = 0.002
WRITE_TICK_S = 0.001
"""Frames due are written at most every millisecond, as USB full speed delivers them."""

ABLATION_SCRIPT = Path(__file__).resolve().parent / "cpu_ablation.py"

SWITCHES = "voluntary_ctxt_switches"
"""The /proc/PID/status field counting the times the bridge slept and was woken."""


@dataclass(frozen=True)
class PtyMeasurement:
    """One pty run: ``cpu_percent`` of one core over ``window_s``; RAW_IMU latencies of the
    samples received from the window's start on; ``frames`` written and ``matched`` by a
    RAW_IMU over the whole run (warm-up included)."""

    rate_hz: float
    every_sample: bool
    """The ground station asked RAW_IMU at the sample rate (else: the default rates)."""
    ablation: str | None
    """The ``bench/cpu_ablation.py`` kind the bridge ran with (None: the real bridge)."""
    window_s: float
    cpu_percent: float
    frames: int
    matched: int
    latencies_s: tuple[float, ...]
    wakeups_per_s: float
    """The bridge's voluntary context switches (/proc/PID/status) a second over the window:
    how often it went to sleep and was woken, which on a small or virtual machine costs more
    than a frame does."""


@dataclass(frozen=True)
class SimMeasurement:
    rate_hz: float
    window_s: float
    cpu_percent: float


class _Feed:
    """The firmware's frames at ``rate_hz`` on the master side of a pty."""

    def __init__(self, pty: PtyDevice, rate_hz: float, seed: int = 0) -> None:
        self.pty = pty
        self._imu = SimulatedImu(create_scenario(SCENARIO, seed), Mpu9250Model(seed=seed), rate_hz)
        self.frames = 0

    def write_info(self) -> None:
        self._write(encode_info(self._imu.info, self._imu.next_seq()))

    def write_sample(self, matcher: FrameMatcher) -> None:
        raw, _ = self._imu.next_sample()
        assert raw.seq is not None
        matcher.written(counts_key(raw), self._write(encode_sample(raw, raw.seq)))
        self.frames += 1

    def discard_host_commands(self) -> None:
        """Read what the bridge sends (REQUEST_INFO) so the pty never fills; INFO went first."""
        while self.pty.read_some(4096):
            pass

    def _write(self, data: bytes) -> float:
        return write_all(self.pty, data, "the bridge closed the serial port")


def _default_config(directory: Path) -> None:
    """An empty config file: the bridge's defaults, whatever the user's own config says."""
    (directory / "config.toml").write_text("", encoding="utf-8")


def measure_pty(
    rate_hz: float, seconds: float, every_sample: bool = False, ablation: str | None = None
) -> PtyMeasurement:
    """The bridge on a pty fed at ``rate_hz`` for ``WARMUP_S`` + ``seconds``; the ground
    station asks RAW_IMU with ``every_sample`` or leaves the default rates; ``ablation`` starts
    the bridge with that ``bench/cpu_ablation.py`` kind."""
    with tempfile.TemporaryDirectory(prefix="imu-bridge-cpu-") as tmp:
        directory = Path(tmp)
        _default_config(directory)
        udp_port = free_udp_port()
        pty = PtyDevice("the CPU benchmark")
        command = bridge_command(pty.slave_name, udp_port, directory, None)
        if ablation is not None:
            if command[1:3] != ["-m", "bridge.cli"]:
                raise RuntimeError(f"unexpected bridge command {command[:3]}: cannot ablate it")
            command[1:3] = [str(ABLATION_SCRIPT), ablation]
        with open(directory / "bridge.log", "wb") as log_file:
            bridge = subprocess.Popen(command, stdout=log_file, stderr=subprocess.STDOUT)
        client = GoodClient(udp_port, None, round(1e6 / rate_hz) if every_sample else None)
        feed = _Feed(pty, rate_hz)
        try:
            _wait_ready(pty, bridge, client)
            feed.write_info()
            matcher = FrameMatcher()
            _feed(feed, matcher, client, bridge, rate_hz, WARMUP_S)
            warm_latencies = len(matcher.latencies_s)
            switches_start = proc_status_number(bridge.pid, SWITCHES)
            cpu_start, wall_start = proc_cpu_s(bridge.pid), time.monotonic()
            _feed(feed, matcher, client, bridge, rate_hz, seconds)
            cpu_end, wall_end = proc_cpu_s(bridge.pid), time.monotonic()
            switches_end = proc_status_number(bridge.pid, SWITCHES)
            _drain_client(client, matcher)
        finally:
            _stop(bridge)
            client.close()
            pty.close()
    if cpu_start is None or cpu_end is None or switches_start is None or switches_end is None:
        raise RuntimeError("could not read the bridge's CPU time or context switches from /proc")
    window_s = wall_end - wall_start
    return PtyMeasurement(
        rate_hz=rate_hz,
        every_sample=every_sample,
        ablation=ablation,
        window_s=window_s,
        cpu_percent=100.0 * (cpu_end - cpu_start) / window_s,
        frames=feed.frames,
        matched=matcher.matched,
        latencies_s=tuple(sorted(matcher.latencies_s[warm_latencies:])),
        wakeups_per_s=(switches_end - switches_start) / window_s,
    )


def _feed(
    feed: _Feed,
    matcher: FrameMatcher,
    client: GoodClient,
    bridge: subprocess.Popen[bytes],
    rate_hz: float,
    seconds: float,
) -> None:
    """Write ``seconds`` of frames on the device's schedule; receive RAW_IMU in between."""
    period_s = 1.0 / rate_hz
    total = round(seconds * rate_hz)
    written = 0
    start_s = time.monotonic()
    assert feed.pty.master is not None
    fds = [feed.pty.master, client.fd]
    while written < total:
        client.receive(matcher)  # first: a datagram that woke us is stamped before the writes
        now = time.monotonic()
        due = min(total, int((now - start_s) / period_s) + 1)
        while written < due:
            feed.write_sample(matcher)
            written += 1
        feed.discard_host_commands()
        client.keep_alive(now)
        if bridge.poll() is not None:
            raise RuntimeError(f"the bridge exited with {bridge.returncode}")
        wait_s = max(start_s + due * period_s, now + WRITE_TICK_S) - time.monotonic()
        if wait_s > 0:
            select.select(fds, [], [], wait_s)


def _drain_client(client: GoodClient, matcher: FrameMatcher, quiet_s: float = 0.3) -> None:
    last = time.monotonic()
    count = client.raw_imu
    while time.monotonic() - last < quiet_s:
        select.select([client.fd], [], [], 0.05)
        client.receive(matcher)
        if client.raw_imu != count:
            count, last = client.raw_imu, time.monotonic()


def measure_sim(rate_hz: float, seconds: float) -> SimMeasurement:
    """``imu-bridge run --sim`` at ``rate_hz``: bridge and simulator, one process."""
    with tempfile.TemporaryDirectory(prefix="imu-bridge-cpu-") as tmp:
        directory = Path(tmp)
        _default_config(directory)
        udp_port = free_udp_port()
        command = [
            sys.executable,
            "-m",
            "bridge.cli",
            "run",
            "--sim",
            "--sim-rate",
            f"{rate_hz:g}",
            "--config",
            str(directory / "config.toml"),
            "--calibration",
            str(directory / "calibration.toml"),
            "--out",
            f"udpout:127.0.0.1:{udp_port}",
        ]
        with open(directory / "bridge.log", "wb") as log_file:
            bridge = subprocess.Popen(command, stdout=log_file, stderr=subprocess.STDOUT)
        try:
            time.sleep(SIM_STARTUP_S)
            if bridge.poll() is not None:
                log_text = (directory / "bridge.log").read_text(errors="replace")
                raise RuntimeError(f"imu-bridge run --sim exited early:\n{log_text[-2000:]}")
            cpu_start, wall_start = proc_cpu_s(bridge.pid), time.monotonic()
            time.sleep(seconds)
            cpu_end, wall_end = proc_cpu_s(bridge.pid), time.monotonic()
        finally:
            _stop(bridge)
    if cpu_start is None or cpu_end is None:
        raise RuntimeError("could not read the bridge's CPU time from /proc")
    window_s = wall_end - wall_start
    return SimMeasurement(rate_hz, window_s, 100.0 * (cpu_end - cpu_start) / window_s)


def _verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def format_report(
    pty_runs: Sequence[PtyMeasurement],
    sim: SimMeasurement | None,
    floors: Sequence[FloorMeasurement] = (),
) -> str:
    lines = [
        f"{'measurement':<46} {'value':>10} {'target':>10}  verdict",
        "-" * 78,
    ]

    def row(name: str, value: str, target: str, ok: bool | None) -> None:
        verdict = "" if ok is None else _verdict(ok)
        lines.append(f"{name:<46} {value:>10} {target:>10}  {verdict}")

    for m in pty_runs:
        judged = not (m.every_sample or m.ablation)
        streams = "RAW_IMU with every sample" if m.every_sample else "default streams"
        where = f"bridge, pty at {m.rate_hz:g} Hz, {streams}"
        if m.ablation is not None:
            where = f"ablation: {ABLATIONS[m.ablation]}, pty at {m.rate_hz:g} Hz"
        cpu_ok = m.cpu_percent <= CPU_TARGET_PERCENT
        row(
            f"{where}: CPU",
            f"{m.cpu_percent:.2f} %",
            "<= 5 %" if judged else "",
            cpu_ok if judged else None,
        )
        p50 = percentile(m.latencies_s, 0.50)
        p99 = percentile(m.latencies_s, 0.99)
        measured = bool(m.latencies_s)
        row(
            "  latency byte -> RAW_IMU p50",
            f"{p50 * 1e3:.3f} ms",
            "<= 0.5 ms" if judged else "",
            measured and p50 <= LATENCY_P50_TARGET_S if judged else None,
        )
        row(
            "  latency byte -> RAW_IMU p99",
            f"{p99 * 1e3:.3f} ms",
            "<= 2 ms" if judged else "",
            measured and p99 <= LATENCY_P99_TARGET_S if judged else None,
        )
        row("  frames written / carried by a RAW_IMU", f"{m.frames}/{m.matched}", "", None)
        row("  context switches of the bridge a second", f"{m.wakeups_per_s:.0f}", "", None)
    if sim is not None:
        row(
            f"imu-bridge run --sim at {sim.rate_hz:g} Hz: CPU",
            f"{sim.cpu_percent:.2f} %",
            "<= 5 %",
            sim.cpu_percent <= CPU_TARGET_PERCENT,
        )
    for f in floors:
        row(
            f"floor: the bridge's waits, no work, {f.rate_hz:g} Hz: CPU",
            f"{f.cpu_percent:.2f} %",
            "",
            None,
        )
        p50 = percentile(f.latencies_s, 0.50)
        p99 = percentile(f.latencies_s, 0.99)
        row("  latency byte -> datagram p50 / p99", f"{p50 * 1e3:.3f}/{p99 * 1e3:.3f} ms", "", None)
        row("  context switches a second", f"{f.wakeups_per_s:.0f}", "", None)
    lines.append("")
    lines.append(
        "CPU: process CPU time / wall time of the window, % of one core "
        f"({os.cpu_count()} cores here); latency: last byte written -> UDP receive."
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--seconds",
        type=positive_float,
        default=DEFAULT_SECONDS,
        help=f"length of each measuring window (default {DEFAULT_SECONDS:g} s)",
    )
    parser.add_argument("--short", action="store_true", help=f"{SHORT_SECONDS:g} s per measurement")
    parser.add_argument("--no-sim", action="store_true", help="skip the run --sim measurement")
    parser.add_argument(
        "--no-floor", action="store_true", help="skip the machine's floor (bench/cpu_floor.py)"
    )
    parser.add_argument(
        "--ablation",
        action="store_true",
        help="also run the bridge with the ekf's updates skipped, and with only the samples a "
        "message goes out with processed past their time stamp, at 200 Hz and 1 kHz "
        "(bench/cpu_ablation.py): the most a faster estimator, or a compiled path for the "
        "samples between messages, could save",
    )
    args = parser.parse_args(argv)
    seconds = SHORT_SECONDS if args.short else args.seconds
    pty_runs = [
        measure_pty(200.0, seconds),
        measure_pty(1000.0, seconds),
        measure_pty(1000.0, seconds, every_sample=True),
    ]
    if args.ablation:
        pty_runs += [
            measure_pty(r, seconds, ablation=kind) for kind in ABLATIONS for r in (200.0, 1000.0)
        ]
    sim = None if args.no_sim else measure_sim(200.0, seconds)
    floors = [] if args.no_floor else [measure_floor(r, seconds) for r in (200.0, 1000.0)]
    print(format_report(pty_runs, sim, floors))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
