"""bench/soak.py runs end to end on a few seconds of samples and prints a consistent table.

The bridge runs as its own process on a real pty, with real UDP peers on 127.0.0.1. What is
checked holds at any machine speed: the books of frames written, damaged and processed agree
with each other and with the bridge's own counters; latency and memory are only checked to be
measured, never against their targets.
"""

from __future__ import annotations

import re
from types import ModuleType

import pytest
from bench_loader import load_bench

SAMPLES = 3000
"""``--short``: 3 s of samples at 1 kHz."""


def load_script() -> ModuleType:
    return load_bench("soak")


def table(out: str) -> dict[str, list[str]]:
    """quantity -> [value, target, verdict] of the printed table."""
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("quantity "))
    rows: dict[str, list[str]] = {}
    for line in lines[start + 2 :]:
        if not line.strip():
            break
        quantity, *rest = re.split(r"\s{2,}", line.strip())
        rows[quantity] = rest
    return rows


def number(text: str) -> int:
    match = re.match(r"[+-]?\d+", text)
    assert match, text
    return int(match.group())


def test_short_soak_books_agree_with_the_bridge(capsys: pytest.CaptureFixture[str]) -> None:
    bench = load_script()
    assert bench.main(["--short", "--speedup", "2", "--garbage-rate", "0.03"]) == 0
    out = capsys.readouterr().out
    rows = table(out)

    assert f"imu-bridge soak: {SAMPLES} samples at 1000 Hz" in out
    intact = number(rows["samples in (frames written intact)"][0])
    damaged_text = rows["frames damaged on the line (flip + cut)"][0]
    damaged, flipped, cut = (int(n) for n in re.findall(r"\d+", damaged_text))
    bursts = number(rows["random bursts (garbage bytes in all)"][0])
    # Every frame is written intact or damaged; injections come in turn (burst, flip, cut).
    assert intact + damaged == SAMPLES
    assert damaged == flipped + cut
    assert bursts > 0 and flipped > 0 and cut > 0
    assert max(bursts, flipped, cut) - min(bursts, flipped, cut) <= 1

    # The bridge processed every intact frame and saw exactly the damaged ones missing.
    assert rows["bridge: samples processed"][0] == str(intact)
    assert rows["bridge: lost samples (sequence gaps)"] == [
        str(damaged),
        f"{damaged} (damaged)",
        "met",
    ]
    assert number(rows["bridge: corrupt frames"][0]) >= damaged + bursts
    assert rows["valid frames lost"] == ["0", "0", "met"]
    assert rows["RAW_IMU not from an intact frame"] == ["0", "0", "met"]
    assert number(rows["SYS_STATUS errors_comm"][0]) == number(rows["bridge: corrupt frames"][0])

    received = number(rows["samples out (RAW_IMU received)"][0])
    matched = number(rows["RAW_IMU matched to a frame (share)"][0])
    assert 0 < matched == received <= intact

    assert number(rows["unsigned commands sent"][0]) > 0
    assert rows["peak memory (VmHWM)"][0].endswith(" MB")
    assert rows["latency p99"][0].endswith(" ms")
    assert re.search(r"^bridge summary: .*done: \d+ samples", out, re.M)
    assert re.search(r"^targets: \d+ of \d+ met", out, re.M)
    assert re.search(r"^signing (on|off);", out, re.M)


def test_real_time_soak_carries_every_sample_on_raw_imu_or_names_the_missing(
    capsys: pytest.CaptureFixture[str],
) -> None:
    bench = load_script()
    assert bench.main(["--short", "--speedup", "1", "--flood-rate", "0"]) == 0
    out = capsys.readouterr().out
    rows = table(out)
    intact = number(rows["samples in (frames written intact)"][0])
    matched = number(rows["RAW_IMU matched to a frame (share)"][0])
    lost = number(rows["valid frames lost"][0])
    # At real time the RAW_IMU stream is judged too: each frame it did not carry is lost, and
    # the report names the first of them.
    assert matched + lost == intact
    assert (lost == 0) == ("first frames not carried" not in out)
    assert rows["unsigned commands sent"][0] == "0"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--speedup", "0"], "expected a number > 0, got 0"),
        (["--garbage-rate", "1.5"], "expected a number in 0..1, got 1.5"),
        (["--flood-rate", "-1"], "expected a rate >= 0 per s, got -1"),
    ],
)
def test_rejects_bad_options(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    bench = load_script()
    with pytest.raises(SystemExit) as exc:
        bench.main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
