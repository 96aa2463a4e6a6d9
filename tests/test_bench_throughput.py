"""bench/throughput.py runs end to end on a short workload and prints a complete table.

Behaviour only: the rows and their numbers are checked, never how fast anything is.
"""

from __future__ import annotations

import re
import sys
from types import ModuleType

import pytest
from bench_loader import load_bench

from bridge.fusion import estimator_names

ROW = re.compile(r"^(?P<stage>\S.*?)\s{2,}(?P<us>\d+\.\d+)\s+(?P<rate>\d[\d,]*)$")
HEADROOM = re.compile(
    r"^\s+(?P<stage>pipeline \S+)\s+200 Hz:\s+(?P<h200>[\d.]+)x\s+1000 Hz:\s+(?P<h1k>[\d.]+)x$"
)


def load_script() -> ModuleType:
    return load_bench("throughput")


def test_short_run_prints_a_row_for_every_stage_and_estimator(
    capsys: pytest.CaptureFixture[str],
) -> None:
    bench = load_script()
    assert bench.main(["--samples", "300", "--repeat", "1"]) == 0
    out = capsys.readouterr().out

    rows = {}
    for line in out.splitlines():
        match = ROW.match(line)
        if match:
            rows[match["stage"]] = (float(match["us"]), int(match["rate"].replace(",", "")))
    estimators = estimator_names()
    expected = [
        "parse binary (64-byte reads)",
        "parse text (64-byte reads)",
        "parse auto (binary stream)",
        "timebase + units",
        "calibration",
        *(f"estimator {name}" for name in estimators),
        "mavlink publish (default rates)",
        "mavlink publish (all streams 200 Hz)",
        *(f"pipeline {name}" for name in estimators),
        "pipeline ekf at 1000 Hz, process() per frame",
        "pipeline ekf at 1000 Hz, step() per frame",
        "read loop's own cost (step() minus process())",
    ]
    assert list(rows) == expected
    for stage, (us_per_sample, samples_per_s) in rows.items():
        if stage.startswith("read loop"):  # a difference of two timings: >= 0 after rounding
            assert us_per_sample >= 0, stage
            continue
        assert us_per_sample > 0, stage
        assert samples_per_s > 0, stage

    headroom = [m for line in out.splitlines() if (m := HEADROOM.match(line))]
    assert [m["stage"] for m in headroom] == [f"pipeline {name}" for name in estimators]
    for m in headroom:
        assert float(m["h200"]) > 0 and float(m["h1k"]) > 0
        # 1 kHz leaves a fifth of the 200 Hz budget, whatever the machine.
        # (both are printed to 0.1, so allow for the rounding of each)
        assert float(m["h200"]) == pytest.approx(5 * float(m["h1k"]), abs=0.05 + 5 * 0.05)

    assert "300 samples at 200 Hz" in out
    assert "sample budget: 5000 us at 200 Hz, 1000 us at 1000 Hz" in out
    assert f"Python {sys.version.split()[0]}" in out


def test_rejects_a_sample_count_below_one(capsys: pytest.CaptureFixture[str]) -> None:
    bench = load_script()
    with pytest.raises(SystemExit) as exc:
        bench.main(["--samples", "0"])
    assert exc.value.code == 2
    assert "expected a whole number >= 1, got 0" in capsys.readouterr().err
