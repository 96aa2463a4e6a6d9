"""Sample rate the real firmware sustains in the simulator, with its flash and RAM use.

Run it from the repository root with the toolchain installed (see firmware/sim/README.md)::

    python3 bench/firmware_rate.py                    # 200 Hz and 1 kHz, 5 simulated s each
    python3 bench/firmware_rate.py --seconds 20 --rates 200,500,1000
    python3 bench/firmware_rate.py --fast             # unpaced: as fast as the machine allows

It builds nothing: ``make -C firmware && make -C firmware/sim`` first. For each rate the
firmware (firmware/build/imu_bridge.elf) boots in firmware/sim/build/imu_sim against the virtual
MPU-9250 fed by the "tumble" scenario, the bridge's SerialSource reads the pty and its
FrameDecoder decodes it; the rate is set with SET_RATE (the INFO that answers it starts the
measurement) and SAMPLEs are collected for ``--seconds`` of firmware time. Columns:

- flash / RAM: ``avr-size`` of the ELF (flash = .text + .data, static RAM = .data + .bss; the
  stack comes on top; an ATmega328P has 32768 B of flash, 30720 B usable under the Nano's
  bootloader, and 2048 B of RAM).
- frames: SAMPLEs decoded; firmware s: the span of their ``time_us``; rate: (frames - 1) / span.
- lost: sequence gaps (PROTOCOL.md 1.5); corrupt: frames that failed to decode.
- speed: firmware seconds per wall-clock second (1.00 when paced to real time).
- waits: times the harness had to wait for the Python sensor model (simulated time stood still).
- late p50 / max: paced, how long after its data-ready instant (on the device's clock, as the
  ground truth is stamped) a SAMPLE reached the bridge's decoder, in ms: the UART time and the
  pty, plus however far the simulation had fallen behind real time.
- behind max: paced, the furthest simulated time fell behind real time (ms); re-anchors: times it
  fell more than 250 ms behind and stopped catching up. Unpaced (``--fast``, lock-step) these
  three are "-" and host waits counts the times simulated time stood still for the reader.

The tests assert none of these real-time figures (they hold only on an idle machine); they
check counts, sequence numbers and simulated time, which hold at any speed.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from bridge.protocol.binary import encode_command
from bridge.protocol.decoder import FrameDecoder
from bridge.records import DeviceInfo, Frame, HostCommand, HostCommandType, RawSample
from bridge.sim.firmware import FirmwareSim, FirmwareSimSettings
from bridge.sim.firmware_build import firmware_paths
from bridge.sources.base import SourceError
from bridge.sources.serial_port import SerialSettings, SerialSource

FLASH_BYTES = 32768
NANO_BOOTLOADER_BYTES = 2048
RAM_BYTES = 2048


@dataclass(frozen=True)
class RateResult:
    rate_hz: int
    frames: int
    span_s: float
    lost: int
    corrupt: int
    wall_s: float
    waits: int
    late_ms: tuple[float, float] | None
    """(median, max) delivery delay after the data-ready instant; None unpaced."""
    behind_ms: float | None
    """Paced: the furthest simulated time fell behind real time; None unpaced."""
    re_anchors: int
    host_waits: int

    @property
    def measured_hz(self) -> float:
        return (self.frames - 1) / self.span_s if self.span_s > 0 else 0.0

    @property
    def speed(self) -> float:
        return self.span_s / self.wall_s if self.wall_s > 0 else 0.0


def elf_size(elf: Path) -> tuple[int, int]:
    """(flash, static RAM) bytes of an AVR ELF, from avr-size's Berkeley output."""
    out = subprocess.run(["avr-size", str(elf)], capture_output=True, text=True, check=True)
    text, data, bss = (int(v) for v in out.stdout.splitlines()[1].split()[:3])
    return text + data, data + bss


def _wait_info(source: SerialSource, decoder: FrameDecoder, rate_hz: int | None) -> None:
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        for frame in decoder.feed(source.read(0.05), time.monotonic()):
            if isinstance(frame, DeviceInfo) and (rate_hz is None or frame.rate_hz == rate_hz):
                return
    raise SourceError(f"no INFO{f' at {rate_hz} Hz' if rate_hz else ''} within 10 s")


def _late_ms(samples: list[RawSample], sim: FirmwareSim) -> tuple[float, float]:
    """(median, max) of arrival minus data-ready instant over ``samples``, in ms."""
    sim.harness.harness_stats()  # every USE line behind a received SAMPLE has been read now
    instant = {
        (*f.raw.accel, f.raw.temperature or 0, *f.raw.gyro): f.t_wall_s for f in sim.fed_samples()
    }
    late = [
        1e3 * (s.arrival_s - instant[key])
        for s in samples
        if (key := (*s.accel, s.temperature or 0, *s.gyro)) in instant
    ]
    return statistics.median(late), max(late)


def measure(rate_hz: int, seconds: float, fast: bool, repo: str | None) -> RateResult:
    history = int((seconds + 10.0) * 1000)  # every sample fed, for the delivery delays
    sim = FirmwareSim(
        FirmwareSimSettings(scenario="tumble", realtime=not fast, repo_dir=repo, history=history)
    )
    sim.start()
    source = SerialSource(SerialSettings(port=sim.port, baud=500000))
    try:
        source.open()
        decoder = FrameDecoder("binary")
        _wait_info(source, decoder, None)
        source.write(
            b"\x00" + encode_command(HostCommand(HostCommandType.SET_RATE, rate_hz=rate_hz))
        )
        _wait_info(source, decoder, rate_hz)
        lost0, corrupt0 = decoder.stats.samples_lost, decoder.stats.frames_corrupt
        stats0 = sim.harness.harness_stats()
        samples: list[RawSample] = []
        wall0 = time.monotonic()
        span_us = 0
        while span_us < seconds * 1e6:
            frames: list[Frame] = decoder.feed(source.read(0.05), time.monotonic())
            samples += [f for f in frames if isinstance(f, RawSample)]
            if len(samples) > 1:
                first_us, last_us = samples[0].time_us, samples[-1].time_us
                if first_us is not None and last_us is not None:  # binary SAMPLEs carry one
                    span_us = (last_us - first_us) % 2**32
            if not sim.running:
                raise SourceError(sim.harness.failure or "the firmware simulation stopped")
        wall = time.monotonic() - wall0
        stats = sim.harness.harness_stats()
        return RateResult(
            rate_hz=rate_hz,
            frames=len(samples),
            span_s=span_us * 1e-6,
            lost=decoder.stats.samples_lost - lost0,
            corrupt=decoder.stats.frames_corrupt - corrupt0,
            wall_s=wall,
            waits=stats["waits"] - stats0["waits"],
            late_ms=None if fast else _late_ms(samples, sim),
            behind_ms=None if fast else stats["behind_ns_max"] * 1e-6,
            re_anchors=stats["lags"] - stats0["lags"],
            host_waits=stats["host_waits"] - stats0["host_waits"],
        )
    finally:
        source.close()
        sim.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="firmware seconds per rate (5)")
    parser.add_argument("--rates", default="200,1000", help="comma-separated rates in Hz")
    parser.add_argument("--fast", action="store_true", help="do not pace to real time")
    parser.add_argument("--repo", default=None, help="repository path (default: this checkout)")
    args = parser.parse_args(argv)
    try:
        rates = [int(r) for r in args.rates.split(",")]
        paths = firmware_paths(args.repo)
        flash, ram = elf_size(paths.firmware_elf)
        results = [measure(r, args.seconds, args.fast, args.repo) for r in rates]
    except (SourceError, subprocess.CalledProcessError, OSError, ValueError) as exc:
        print(f"firmware_rate: {exc}", file=sys.stderr)
        return 1
    fast_run = args.fast
    usable = FLASH_BYTES - NANO_BOOTLOADER_BYTES
    print(
        f"firmware {paths.firmware_elf}: flash {flash} B "
        f"({100 * flash / usable:.1f} % of {usable}), static RAM {ram} B "
        f"({100 * ram / RAM_BYTES:.1f} % of {RAM_BYTES}); "
        f"{'unpaced' if args.fast else 'paced to real time'}"
    )
    header = (
        "rate Hz",
        "flash B",
        "RAM B",
        "frames",
        "firmware s",
        "rate Hz",
        "lost",
        "corrupt",
        "speed",
        "waits",
        "late p50",
        "late max",
        "behind max",
        "re-anchors",
        "host waits",
    )
    rows = [
        (
            f"{r.rate_hz}",
            f"{flash}",
            f"{ram}",
            f"{r.frames}",
            f"{r.span_s:.3f}",
            f"{r.measured_hz:.1f}",
            f"{r.lost}",
            f"{r.corrupt}",
            f"{r.speed:.2f}x",
            f"{r.waits}",
            "-" if r.late_ms is None else f"{r.late_ms[0]:.1f} ms",
            "-" if r.late_ms is None else f"{r.late_ms[1]:.1f} ms",
            "-" if r.behind_ms is None else f"{r.behind_ms:.1f} ms",
            "-" if fast_run else f"{r.re_anchors}",
            f"{r.host_waits}" if fast_run else "-",
        )
        for r in results
    ]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(header)]
    print("  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True)))
    for row in rows:
        print("  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
