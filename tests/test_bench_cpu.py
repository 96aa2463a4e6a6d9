"""bench/cpu.py runs end to end on short windows and prints a judged table.

The bridge runs as its own process on a real pty with a real UDP client. What is checked holds
at any machine speed: every frame written in the window comes back on a RAW_IMU, CPU and
latency are measured (positive, finite) and each figure carries a verdict; the figures are
never compared with their targets here (that is the benchmark's job).
"""

from __future__ import annotations

import math
from types import ModuleType

from bench_loader import load_bench


def load_script() -> ModuleType:
    return load_bench("cpu")


def test_pty_measurement_carries_every_frame_and_is_judged() -> None:
    cpu = load_script()
    m = cpu.measure_pty(200.0, 1.0)
    written = round((cpu.WARMUP_S + 1.0) * 200)
    assert m.frames == written
    assert m.matched == written
    assert len(m.latencies_s) >= 200
    assert all(math.isfinite(x) and x > 0 for x in m.latencies_s)
    assert m.cpu_percent > 0
    report = cpu.format_report([m], None)
    rows = [line for line in report.splitlines() if "<=" in line]
    assert len(rows) == 3
    assert all(line.rstrip().endswith(("met", "MISSED")) for line in rows)
    assert f"{written}/{written}" in report
