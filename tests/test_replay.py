"""`imu-bridge replay`: a capture through the same pipeline as a live run, offline.

A live run of the simulated Arduino is recorded with ``CaptureWriter`` while a real pymavlink
listener collects its ATTITUDE; the replay's estimates must match those, sample for sample.
Captures written offline from the simulated device (``bench/replay_speed.py``) check that
replays are byte-identical, that a cut capture replays cleanly and that estimators differ.
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import math
import sys
import threading
from bisect import bisect_left
from itertools import pairwise
from pathlib import Path
from types import ModuleType

import pytest
from bridge_harness import Listener, Received, RunningBridge, free_udp_port

from bridge.cli_replay import add_replay_parser, cmd_replay
from bridge.clock import BridgeClock
from bridge.estimate_csv import HEADER, read_estimate_csv
from bridge.mavlink import mavutil
from bridge.mavlink.endpoint import EndpointSettings
from bridge.pipeline import Pipeline
from bridge.replay import ReplaySettings, run_replay
from bridge.settings import PipelineSettings
from bridge.source_factory import SourceSettings, open_source
from bridge.sources.capture import CaptureWriter

BENCH = Path(__file__).resolve().parents[1] / "bench" / "replay_speed.py"
LIVE_ATTITUDES = 150
"""ATTITUDE messages (50 Hz) the live run must deliver: 3 s of handheld motion."""


def load_bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_replay_speed", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return load_bench()


@pytest.fixture(scope="module")
def capture(bench: ModuleType, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 s of the simulated handheld device at 200 Hz, written offline."""
    path = tmp_path_factory.mktemp("captures") / "handheld.cap"
    assert bench.write_sim_capture(path, 200.0, 4.0) == 800
    return path


def replay_cli(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="imu-bridge")
    add_replay_parser(parser.add_subparsers(dest="command"))
    return cmd_replay(parser.parse_args(["replay", *argv]))


def test_live_run_replays_to_identical_attitude(tmp_path: Path) -> None:
    clock = BridgeClock()
    opened = open_source(
        SourceSettings(
            sim="python", sim_scenario="handheld", sim_link_path=str(tmp_path / "imu-sim")
        ),
        clock,
    )
    start: list[float] = []

    def capture_clock() -> float:
        """The bridge clock; its first reading (in CaptureWriter.open) is the capture's zero."""
        now = clock()
        if not start:
            start.append(now)
        return now

    path = tmp_path / "live.cap"
    listener = Listener()
    settings = PipelineSettings(
        endpoint=EndpointSettings(outputs=(f"udpout:127.0.0.1:{listener.port}",))
    )
    with opened:
        writer = CaptureWriter(opened.source, path, clock=capture_clock)
        bridge = RunningBridge(Pipeline(writer, settings, clock=clock)).start()
        try:
            live = listener.collect_until(
                f"{LIVE_ATTITUDES} ATTITUDE", lambda got: len(got.of("ATTITUDE")) >= LIVE_ATTITUDES
            )
        finally:
            bridge.stop()
            listener.close()
    attitudes = live.of("ATTITUDE")
    csv_path = tmp_path / "replay.csv"
    result = run_replay(ReplaySettings(capture=str(path), csv_path=str(csv_path)), settings)
    assert result.truncated_bytes == 0 and result.frames_corrupt == 0
    rows = read_estimate_csv(csv_path)
    assert len(rows) == result.samples >= len(attitudes)
    times = [row.time_s for row in rows]
    yaws = []
    for msg in attitudes:
        # Replay times count from the capture's start, live ones from the bridge's.
        t_s = msg.time_boot_ms / 1000.0 - start[0]
        i = bisect_left(times, t_s)
        near = min((j for j in (i - 1, i) if 0 <= j < len(rows)), key=lambda j: abs(times[j] - t_s))
        assert abs(times[near] - t_s) < 0.0015, f"no replayed sample at {t_s:.4f} s"
        # The time base never steps back: a first sample that arrived late lends its stamp to
        # the next one, so a time may name more than one sample, and the message is one of them.
        same_time = [row for row in rows if row.time_s == times[near]]
        live_deg = [math.degrees(v) for v in (msg.roll, msg.pitch, msg.yaw)]
        # ATTITUDE carries float32 radians: equal to its precision, not to the CSV's.
        assert any(row.euler_deg == pytest.approx(live_deg, abs=2e-4) for row in same_time), (
            f"at {t_s:.4f} s: {live_deg} is none of {[row.euler_deg for row in same_time]}"
        )
        yaws.append(live_deg[2])
    assert max(yaws) - min(yaws) > 1.0, "the handheld device never turned: nothing compared"


def test_two_replays_are_byte_identical(capture: Path, tmp_path: Path) -> None:
    outputs = []
    for run in (1, 2):
        csv_path, tlog_path = tmp_path / f"{run}.csv", tmp_path / f"{run}.tlog"
        assert replay_cli(str(capture), "--csv", str(csv_path), "--tlog", str(tlog_path), "-q") == 0
        outputs.append((csv_path.read_bytes(), tlog_path.read_bytes()))
    assert outputs[0] == outputs[1]
    csv_bytes, tlog_bytes = outputs[0]
    assert csv_bytes.startswith(HEADER.encode() + b"\n")
    assert csv_bytes.count(b"\n") == 1 + 800
    log = mavutil.mavlink_connection(str(tmp_path / "1.tlog"))
    attitudes = []
    while (msg := log.recv_match(type="ATTITUDE")) is not None:
        attitudes.append(msg)
    assert len(attitudes) == 200  # 4 s at the default 50 Hz
    assert len(tlog_bytes) > 0


def test_realtime_replay_sends_mavlink_and_gives_the_same_estimates(
    bench: ModuleType, tmp_path: Path
) -> None:
    path = tmp_path / "short.cap"
    bench.write_sim_capture(path, 200.0, 1.0)
    fast, paced = tmp_path / "fast.csv", tmp_path / "paced.csv"
    assert replay_cli(str(path), "--csv", str(fast), "-q") == 0
    listener = Listener()
    received: list[Received] = []
    collector = threading.Thread(
        target=lambda: received.append(
            listener.collect_until("50 ATTITUDE", lambda g: len(g.of("ATTITUDE")) >= 50)
        )
    )
    collector.start()
    try:
        url = f"udpout:127.0.0.1:{listener.port}"
        assert replay_cli(str(path), "--realtime", "--out", url, "--csv", str(paced), "-q") == 0
    finally:
        collector.join(timeout=60)
        listener.close()
    assert fast.read_bytes() == paced.read_bytes()
    assert received, "the listener never got 50 ATTITUDE"
    rows = {round(r.time_s * 1000): r for r in read_estimate_csv(paced)}
    attitudes = received[0].of("ATTITUDE")
    assert len(attitudes) == 50  # 1 s at the default 50 Hz
    for msg in attitudes:
        row = rows[msg.time_boot_ms]
        live_deg = [math.degrees(v) for v in (msg.roll, msg.pitch, msg.yaw)]
        assert row.euler_deg == pytest.approx(live_deg, abs=2e-4)


def test_capture_cut_mid_frame_replays_cleanly(
    capture: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = capture.read_bytes()
    cut = tmp_path / "cut.cap"
    cut.write_bytes(data[:-9])  # the last record loses part of its SAMPLE packet
    csv_path = tmp_path / "cut.csv"
    assert replay_cli(str(cut), "--csv", str(csv_path)) == 0
    err = capsys.readouterr().err
    assert "replayed 799 samples" in err
    assert "truncated tail of" in err
    tail = int(err.split("truncated tail of ")[1].split()[0])
    assert 0 < tail < 12 + 64
    full = tmp_path / "full.csv"
    assert replay_cli(str(capture), "--csv", str(full), "-q") == 0
    # Everything before the cut is replayed exactly as from the whole capture.
    assert full.read_text().splitlines()[:800] == csv_path.read_text().splitlines()


def test_cut_inside_a_record_header(capture: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.cap"
    cut.write_bytes(capture.read_bytes() + b"\x01\x02\x03")  # 3 of a header's 12 bytes
    result = run_replay(ReplaySettings(capture=str(cut), progress=False), PipelineSettings())
    assert result.samples == 800
    assert result.truncated_bytes == 3
    assert result.frames_corrupt == 0


def test_different_estimators_give_different_csvs(capture: Path, tmp_path: Path) -> None:
    ekf, report = tmp_path / "ekf.csv", tmp_path / "report2015.csv"
    assert replay_cli(str(capture), "--estimator", "ekf", "--csv", str(ekf), "-q") == 0
    assert replay_cli(str(capture), "--estimator", "report2015", "--csv", str(report), "-q") == 0
    a, b = read_estimate_csv(ekf), read_estimate_csv(report)
    assert [r.time_s for r in a] == [r.time_s for r in b]
    assert ekf.read_bytes() != report.read_bytes()
    assert any(abs(x.euler_deg[0] - y.euler_deg[0]) > 1e-3 for x, y in zip(a, b, strict=True))


def test_replay_errors_are_clear(
    capture: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "x.csv")
    with pytest.raises(SystemExit, match="2"):
        replay_cli(str(tmp_path / "missing.cap"), "--csv", out)
    assert "not found" in capsys.readouterr().err
    junk = tmp_path / "junk.cap"
    junk.write_bytes(b"hello world, not a capture")
    assert replay_cli(str(junk), "--csv", out) == 1
    assert "is not an imu-bridge capture" in capsys.readouterr().err
    assert replay_cli(str(capture)) == 2
    assert "writes nothing" in capsys.readouterr().err
    missing = str(tmp_path / "none.toml")
    with pytest.raises(SystemExit, match="2"):
        replay_cli(str(capture), "--csv", out, "--calibration", missing)
    assert "--calibration" in capsys.readouterr().err
    port = free_udp_port()
    with pytest.raises(SystemExit, match="2"):
        replay_cli(str(capture), "--out", f"udpout:127.0.0.1:{port}", "--out", "bad:x")


def test_replay_speed_bench_prints_its_table(capsys: pytest.CaptureFixture[str]) -> None:
    bench = load_bench()
    assert bench.main(["--seconds", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    from bridge.fusion.interface import estimator_names

    for name in estimator_names():
        row = next(line for line in lines if line.startswith(name + " "))
        cells = row.split()[1:]
        assert len(cells) == 2 and all(c.endswith("x") and float(c[:-1]) > 0 for c in cells)
    target = lines[-1]
    assert target.startswith("target: >= 50x real time for ekf at 200 Hz")
    assert target.endswith(("met", "MISSED"))
    assert not any("samples!" in line for line in lines)


def test_progress_line_shows_on_a_terminal_only(
    capture: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import bridge.replay as replay_module

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(replay_module, "PROGRESS_AFTER_S", 0.0)
    monkeypatch.setattr(replay_module, "_PROGRESS_INTERVAL_S", 0.0)
    terminal, pipe = Terminal(), io.StringIO()
    for stream in (terminal, pipe):
        run_replay(ReplaySettings(capture=str(capture)), PipelineSettings(), progress_stream=stream)
    assert "\rreplay" in terminal.getvalue() and "% " in terminal.getvalue()
    assert terminal.getvalue().endswith("\n")
    assert pipe.getvalue() == ""


def test_loop_services_at_a_bounded_rate_while_every_sample_goes_through(
    bench: ModuleType, tmp_path: Path
) -> None:
    """At 1 kHz the loop's fixed work (MAVLink input, clock-driven streams, health) runs about
    every ``SERVICE_INTERVAL_S`` of the capture's time, not once per frame, and no sample is
    skipped for it. The replay's virtual clock makes the count exact run to run."""
    from bridge.loop_timing import SERVICE_INTERVAL_S
    from bridge.replay import ReplaySource, VirtualClock

    path = tmp_path / "fast.cap"
    assert bench.write_sim_capture(path, 1000.0, 2.0) == 2000
    clock = VirtualClock()
    source = ReplaySource(path, clock)
    # Every frame read as it comes (a hold would sleep in wall time beside a virtual clock).
    pipeline = Pipeline(source, PipelineSettings(read_hold_max_s=0.0), clock=clock)
    ticks: list[float] = []
    real_tick = pipeline.endpoint.tick

    def counted_tick() -> None:
        ticks.append(clock())
        real_tick()

    pipeline.endpoint.tick = counted_tick  # type: ignore[method-assign]
    samples: list[float] = []
    pipeline.estimate_sink = lambda sample, _estimate: samples.append(sample.time_s)
    pipeline.run()
    assert len(samples) == 2000
    span_s = source.duration_s
    assert span_s > 1.9
    assert len(ticks) <= span_s / SERVICE_INTERVAL_S + 3  # not once per sample (2000)
    assert len(ticks) >= span_s / (2 * SERVICE_INTERVAL_S)  # but still serviced steadily
    gaps = [b - a for a, b in pairwise(ticks)]
    assert max(gaps) <= 2 * SERVICE_INTERVAL_S
