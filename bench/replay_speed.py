"""Replay speed: how many times faster than real time `imu-bridge replay` runs a capture.

For each rate (200 Hz and 1 kHz) a capture of the simulated Arduino is written offline: the
simulated device's INFO and SAMPLE packets, exactly the bytes the firmware sends, each packet a
record stamped with its data-ready time plus a fixed transport delay. Each capture is then
replayed through each registered estimator, writing the CSV of estimates as a user's replay
would (to a temporary file), and the table prints recorded seconds / wall seconds.

    python3 bench/replay_speed.py                 60 s per capture
    python3 bench/replay_speed.py --seconds 10    quicker

Target: at least 50x real time for the default estimator at 200 Hz.
"""

from __future__ import annotations

import argparse
import struct
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bridge.fusion.interface import DEFAULT_ESTIMATOR, estimator_names
from bridge.protocol import binary as wire
from bridge.replay import ReplayResult, ReplaySettings, run_replay
from bridge.settings import PipelineSettings
from bridge.sim.device import SimulatedImu
from bridge.sim.scenarios import create_scenario
from bridge.sim.sensor import Mpu9250Model
from bridge.sources.capture import MAGIC

RATES_HZ = (200.0, 1000.0)
TARGET_SPEED = 50.0
"""Multiple of real time the default estimator must reach at 200 Hz."""
TRANSPORT_DELAY_S = 0.002
"""Arrival time - data-ready time of every packet in a generated capture (USB latency)."""
INFO_AT_S = 0.05
"""When the generated capture's INFO arrives (the firmware's boot delay)."""
_RECORD = struct.Struct("<QI")


def write_sim_capture(
    path: Path,
    rate_hz: float = 200.0,
    duration_s: float = 60.0,
    scenario: str = "handheld",
    seed: int = 0,
) -> int:
    """Write a capture of the simulated Arduino booting and streaming ``duration_s`` seconds
    of ``scenario`` at ``rate_hz``: INFO first, then one record per SAMPLE packet. Returns the
    number of samples. Deterministic for a given set of arguments."""
    imu = SimulatedImu(create_scenario(scenario, seed), Mpu9250Model(seed=seed), rate_hz)
    count = round(duration_s * rate_hz)
    with path.open("wb") as fh:
        fh.write(MAGIC)
        info = wire.encode_info(imu.info, imu.next_seq())
        fh.write(_RECORD.pack(round(INFO_AT_S * 1e6), len(info)) + info)
        for _ in range(count):
            t_s = imu.time_s
            raw, _truth = imu.next_sample()
            assert raw.seq is not None  # the simulated device numbers every sample
            packet = wire.encode_sample(raw, raw.seq)
            arrival_us = round((INFO_AT_S + t_s + TRANSPORT_DELAY_S) * 1e6)
            fh.write(_RECORD.pack(arrival_us, len(packet)) + packet)
    return count


def measure(capture: Path, estimator: str, csv_path: Path) -> ReplayResult:
    settings = PipelineSettings(estimator=estimator)
    return run_replay(
        ReplaySettings(capture=str(capture), csv_path=str(csv_path), progress=False), settings
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="recorded seconds (60)")
    args = parser.parse_args(argv)
    names = estimator_names()
    results: dict[tuple[str, float], ReplayResult] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for rate_hz in RATES_HZ:
            capture = folder / f"sim-{rate_hz:.0f}hz.cap"
            write_sim_capture(capture, rate_hz, args.seconds)
            for name in names:
                results[(name, rate_hz)] = measure(capture, name, folder / "estimates.csv")
    print(f"replay speed, multiple of real time ({args.seconds:g} s simulated handheld capture)")
    print(f"{'estimator':<12}" + "".join(f"{f'{r:.0f} Hz':>12}" for r in RATES_HZ))
    for name in names:
        cells = "".join(f"{results[(name, r)].speed:>11.1f}x" for r in RATES_HZ)
        print(f"{name:<12}{cells}")
    for (name, rate_hz), result in sorted(results.items()):
        expected = round(args.seconds * rate_hz)
        if result.samples != expected:
            print(f"  {name} at {rate_hz:.0f} Hz: {result.samples} of {expected} samples!")
    default = results[(DEFAULT_ESTIMATOR, RATES_HZ[0])].speed
    verdict = "met" if default >= TARGET_SPEED else "MISSED"
    print(
        f"target: >= {TARGET_SPEED:.0f}x real time for {DEFAULT_ESTIMATOR} at "
        f"{RATES_HZ[0]:.0f} Hz: {default:.1f}x {verdict}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
