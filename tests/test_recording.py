"""``imu-bridge run --record DIR``: one capture and one tlog per run, named for it; the tlog holds
both directions and reads with pymavlink's tools; the capture replays; both rotate by size and
survive being cut short."""

from __future__ import annotations

import itertools
import logging
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import pytest
from bridge_harness import REPO, TIMEOUT_S, cli_bridge_command, free_udp_port

from bridge.cli import main
from bridge.mavlink import mavutil
from bridge.mavlink.connection import DIALECT
from bridge.protocol.decoder import FrameDecoder
from bridge.recording import RecordingError, RecordingSettings, RunRecording
from bridge.records import DeviceInfo, RawSample
from bridge.source_factory import SourceSettings
from bridge.sources.base import SourceEvent
from bridge.sources.capture import MAGIC, CaptureSource, CaptureWriter, iter_capture
from bridge.tlog import TlogReadStats, iter_tlog

ATTITUDE_ID = 30
PARAM_REQUEST_READ_ID = 20
CLIENT_SYSTEM = 255
"""The ground station's system id (the simulated operator's too: only it asks for parameters)."""


# -- the files of a run ---------------------------------------------------------------------


def test_a_run_is_named_for_its_start_and_never_overwrites_another(tmp_path: Path) -> None:
    folder = tmp_path / "new" / "runs"
    started = datetime(2026, 3, 4, 5, 6, 7)
    first = RunRecording(RecordingSettings(folder), started)
    assert folder.is_dir()  # created
    assert first.capture_path == folder / "imu-bridge-20260304-050607.capture"
    assert first.tlog_path == folder / "imu-bridge-20260304-050607.tlog"
    first.tlog_path.write_bytes(b"")
    second = RunRecording(RecordingSettings(folder), started)
    assert second.capture_path.name == "imu-bridge-20260304-050607-b.capture"
    settings = second.source_settings(SourceSettings(sim="python"))
    assert settings.record == str(second.capture_path)
    assert settings.record_max_bytes == RecordingSettings(folder).max_file_bytes


def test_record_names_a_folder_not_a_file(tmp_path: Path, capsys) -> None:
    existing = tmp_path / "old.capture"
    existing.write_bytes(MAGIC)
    with pytest.raises(RecordingError, match="takes a folder"):
        RunRecording(RecordingSettings(existing))
    out = ["--out", f"udpout:127.0.0.1:{free_udp_port()}", "--duration", "1"]
    with pytest.raises(SystemExit, match="2"):
        main(["run", "--sim", "--record", str(existing), *out])
    assert "--record takes a folder" in capsys.readouterr().err
    assert existing.read_bytes() == MAGIC  # untouched


def test_recording_settings_refuse_nonsense() -> None:
    with pytest.raises(ValueError, match="size limit"):
        RecordingSettings(Path("x"), max_file_bytes=10)
    with pytest.raises(ValueError, match="flush interval"):
        RecordingSettings(Path("x"), flush_interval_s=5.0)


class ChunkSource:
    """A ByteSource handing out the given chunks, one per read."""

    def __init__(self, chunks: list[bytes]) -> None:
        self._chunks = list(chunks)
        self.description = "chunks"
        self.connected = True

    @property
    def finished(self) -> bool:
        return not self._chunks

    def open(self) -> None:
        pass

    def read(self, timeout_s: float) -> bytes:
        return self._chunks.pop(0) if self._chunks else b""

    def write(self, data: bytes) -> None:
        pass

    def drain_events(self) -> list[SourceEvent]:
        return []

    def close(self) -> None:
        pass


def test_a_capture_continues_in_numbered_files_each_a_capture_of_its_own(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    chunks = [bytes([i]) * 100 for i in range(10)]
    now = [0.0]
    path = tmp_path / "run.capture"
    writer = CaptureWriter(ChunkSource(chunks), path, clock=lambda: now[0], max_bytes=400)
    writer.open()
    for _ in chunks:
        now[0] += 0.5
        writer.read(0.1)
    paths = writer.paths
    writer.close()
    # Each record is 12 header bytes + 100 data bytes; the magic line starts every file.
    names = ["run.capture", "run-1.capture", "run-2.capture", "run-3.capture"]
    assert [p.name for p in paths] == names  # 20 + 3 * 112 bytes fit in 400
    assert f"recording continues in {paths[1]}" in caplog.text
    assert all(p.read_bytes().startswith(MAGIC) and p.stat().st_size <= 400 for p in paths)
    per_file = [list(iter_capture(p)) for p in paths]
    assert [r.data for records in per_file for r in records] == chunks
    # Times count from each file's own start, so each file replays on its own at real time.
    assert [r.time_s for r in per_file[0]] == pytest.approx([0.5, 1.0, 1.5])
    assert [r.time_s for r in per_file[1]] == pytest.approx([0.0, 0.5, 1.0])


def test_a_capture_is_on_disk_within_the_flush_interval_even_when_the_device_goes_quiet(
    tmp_path: Path,
) -> None:
    now = [0.0]
    path = tmp_path / "run.capture"
    writer = CaptureWriter(ChunkSource([b"abc"]), path, clock=lambda: now[0])
    writer.open()
    try:
        writer.read(0.1)
        now[0] += 1.0
        assert writer.read(0.1) == b""  # nothing more arrives: the idle read flushes
        assert [r.data for r in iter_capture(path)] == [b"abc"]
    finally:
        writer.close()


# -- a real run -------------------------------------------------------------------------------


@dataclass
class RecordedRun:
    capture: Path
    tlog: Path
    log: str
    param_value_seen: bool


def _ids(packet: bytes) -> tuple[int, int]:
    """(system id, message id) of a MAVLink 2 packet."""
    return packet[5], int.from_bytes(packet[7:10], "little")


def _tlog_on_disk(path: Path) -> list[bytes]:
    return [r.packet for r in iter_tlog(path)] if path.exists() else []


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> RecordedRun:
    """``imu-bridge run --sim --record DIR`` as a user starts it, with a ground station that
    reads a parameter; stopped (SIGTERM) once the tlog on disk, read while the bridge runs,
    holds the ground station's request and a second's worth of ATTITUDE."""
    folder = tmp_path_factory.mktemp("recorded-run")
    records = folder / "records"
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=CLIENT_SYSTEM)
    # Not --quiet: a test below reads the log line that says where the run is recorded.
    cmd = [c for c in cli_bridge_command(folder, port, "--record", str(records)) if c != "--quiet"]
    proc = subprocess.Popen(cmd, cwd=REPO, env=os.environ.copy(), stderr=subprocess.PIPE, text=True)
    param_value_seen = heard = False
    try:
        deadline = time.monotonic() + TIMEOUT_S
        next_request = 0.0
        while True:
            assert proc.poll() is None, "the bridge stopped by itself"
            assert time.monotonic() < deadline, "the recording never showed both directions"
            msg = gcs.recv_match(blocking=True, timeout=0.05)
            heard = heard or msg is not None  # the bridge's address is known: answer it
            if msg is not None and msg.get_type() == "PARAM_VALUE":
                param_value_seen = param_value_seen or msg.param_id == "SR_ATT_HZ"
            now = time.monotonic()
            if not param_value_seen and now >= next_request and heard:
                gcs.mav.param_request_read_send(1, 1, b"SR_ATT_HZ", -1)
                next_request = now + 1.0
            if param_value_seen and now >= next_request:
                next_request = now + 0.2
                tlogs = list(records.glob("*.tlog"))
                packets = _tlog_on_disk(tlogs[0]) if tlogs else []
                requests = [p for p in packets if _ids(p) == (CLIENT_SYSTEM, PARAM_REQUEST_READ_ID)]
                attitudes = [p for p in packets if _ids(p) == (1, ATTITUDE_ID)]
                if requests and len(attitudes) >= 50:
                    break
    finally:
        gcs.close()
        proc.terminate()
        _, err = proc.communicate(timeout=20)
    assert proc.returncode in (0, -15), err
    (capture,) = records.glob("*.capture")
    (tlog,) = records.glob("*.tlog")
    return RecordedRun(capture, tlog, err, param_value_seen)


def test_a_recorded_run_keeps_a_capture_and_a_tlog_named_for_it(recorded_run: RecordedRun):
    pattern = r"imu-bridge-\d{8}-\d{6}"
    assert re.fullmatch(pattern + r"\.capture", recorded_run.capture.name)
    assert recorded_run.tlog.stem == recorded_run.capture.stem
    line = f"recording to {recorded_run.capture} and {recorded_run.tlog}"
    assert sum(line in entry for entry in recorded_run.log.splitlines()) == 1, recorded_run.log


def test_the_tlog_reads_back_with_pymavlink_and_holds_both_directions(
    recorded_run: RecordedRun,
) -> None:
    conn = mavutil.mavlink_connection(str(recorded_run.tlog), dialect=DIALECT)
    msgs = []
    while (msg := conn.recv_match()) is not None:
        msgs.append(msg)
    conn.close()
    assert all(m.get_type() != "BAD_DATA" for m in msgs)
    by_system = {m.get_srcSystem() for m in msgs}
    assert {1, CLIENT_SYSTEM} <= by_system
    requests = [m for m in msgs if m.get_type() == "PARAM_REQUEST_READ"]
    assert requests and all(m.get_srcSystem() == CLIENT_SYSTEM for m in requests)
    answers = [m for m in msgs if m.get_type() == "PARAM_VALUE" and m.param_id == "SR_ATT_HZ"]
    assert answers and answers[0]._timestamp >= requests[0]._timestamp
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
    assert abs(stamps[0] - recorded_run.tlog.stat().st_mtime) < 3600  # UNIX seconds, today
    # Everything pymavlink read is every record the file holds.
    stats = TlogReadStats()
    assert len(list(iter_tlog(recorded_run.tlog, stats))) == len(msgs)
    assert stats.truncated_bytes == 0


def _mavlogdump() -> list[str]:
    script = shutil.which("mavlogdump.py")
    return (
        [sys.executable, script] if script else [sys.executable, "-m", "pymavlink.tools.mavlogdump"]
    )


def test_mavlogdump_counts_the_attitude_messages(recorded_run: RecordedRun) -> None:
    conn = mavutil.mavlink_connection(str(recorded_run.tlog), dialect=DIALECT)
    attitudes = 0
    while conn.recv_match(type="ATTITUDE") is not None:
        attitudes += 1
    conn.close()
    assert attitudes >= 50
    dump = subprocess.run(
        [*_mavlogdump(), "--types", "ATTITUDE", str(recorded_run.tlog)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    lines = [line for line in dump.stdout.splitlines() if ": ATTITUDE {" in line]
    assert len(lines) == attitudes
    summary = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavsummarize", str(recorded_run.tlog)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert summary.returncode == 0 and "Total time" in summary.stdout, summary.stderr


def _samples(chunks: list[bytes]) -> list[RawSample]:
    """The samples the bridge publishes from these chunks: from the first INFO on (binary
    samples before the device's ranges are known are dropped)."""
    decoder = FrameDecoder("auto")
    frames = [f for chunk in chunks for f in decoder.feed(chunk, 0.0)]
    first_info = next(i for i, f in enumerate(frames) if isinstance(f, DeviceInfo))
    return [f for f in frames[first_info:] if isinstance(f, RawSample)]


def _replay(path: Path) -> tuple[list[bytes], CaptureSource]:
    source = CaptureSource(path, speed=0.0)
    source.open()
    chunks: list[bytes] = []
    deadline = time.monotonic() + TIMEOUT_S
    while not source.finished:
        assert time.monotonic() < deadline
        if data := source.read(0.01):
            chunks.append(data)
    source.close()
    return chunks, source


def test_the_capture_replays_the_samples_the_run_published(recorded_run: RecordedRun) -> None:
    chunks, source = _replay(recorded_run.capture)
    assert source.truncated_bytes == 0
    assert chunks == [r.data for r in iter_capture(recorded_run.capture)]
    samples = _samples(chunks)
    seqs = [s.seq for s in samples]
    assert all((b - a) % 65536 == 1 for a, b in itertools.pairwise(seqs))  # none lost
    conn = mavutil.mavlink_connection(str(recorded_run.tlog), dialect=DIALECT)
    attitudes = 0
    while conn.recv_match(type="ATTITUDE") is not None:
        attitudes += 1
    conn.close()
    # ATTITUDE at its default 50 Hz is every 4th sample of the 200 Hz device.
    assert abs(attitudes - len(samples) / 4) <= 3


@pytest.mark.parametrize("cut", [1, 7, 13, 333])
def test_a_capture_cut_mid_frame_reads_back_cleanly(
    recorded_run: RecordedRun, tmp_path: Path, cut: int
) -> None:
    records = list(iter_capture(recorded_run.capture))
    data = recorded_run.capture.read_bytes()
    cut_file = tmp_path / "cut.capture"
    cut_file.write_bytes(data[: len(data) - cut])  # odd offsets: mid-record and mid-frame
    kept = list(iter_capture(cut_file))
    assert 0 < len(kept) < len(records)
    assert [r.data for r in kept] == [r.data for r in records[: len(kept)]]
    chunks, source = _replay(cut_file)
    assert chunks == [r.data for r in kept]
    assert source.records_replayed == len(kept)
    assert 0 < source.truncated_bytes < cut + 12 + max(len(r.data) for r in records)
    assert len(cut_file.read_bytes()) - source.truncated_bytes == 20 + sum(
        12 + len(r.data) for r in kept
    )
    assert len(_samples(chunks)) > 0


def test_a_killed_run_keeps_its_rotated_files_readable(tmp_path: Path) -> None:
    """Small files (``--record-max-mb 0.01``) and a SIGKILL once each kind has continued in a
    second file: every file reads back, in order, with no more than a cut record at the end."""
    records = tmp_path / "records"
    extra = ("--no-sim-operator", "--record", str(records), "--record-max-mb", "0.01")
    # Not --quiet: the rotation is said in the log.
    cmd = [c for c in cli_bridge_command(tmp_path, free_udp_port(), *extra) if c != "--quiet"]
    proc = subprocess.Popen(cmd, cwd=REPO, env=os.environ.copy(), stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while not (any(records.glob("*-1.capture")) and any(records.glob("*-2.tlog"))):
            assert proc.poll() is None, "the bridge stopped by itself"
            assert time.monotonic() < deadline, "the recorded files never rotated"
            time.sleep(0.05)
        seen = len(_tlog_on_disk(next(records.glob("*-1.tlog"))))
        assert seen > 0  # the finished file is complete on disk
    finally:
        proc.kill()
        _, err = proc.communicate(timeout=20)
    assert "reached its size limit; recording continues in" in err
    captures = sorted(records.glob("*.capture"), key=lambda p: (len(p.name), p.name))
    tlogs = sorted(records.glob("*.tlog"), key=lambda p: (len(p.name), p.name))
    stem = captures[0].stem
    assert [p.name for p in tlogs[:3]] == [f"{stem}.tlog", f"{stem}-1.tlog", f"{stem}-2.tlog"]
    assert all(p.stat().st_size <= 10_000 for p in [*captures, *tlogs])
    stamps: list[float] = []
    for path in tlogs:
        stats = TlogReadStats()
        stamps += [r.time_s for r in iter_tlog(path, stats)]
        assert stats.truncated_bytes == 0 or path == tlogs[-1]
    assert stamps == sorted(stamps) and len(stamps) > seen
    for path in captures:
        chunks, source = _replay(path)
        if path != captures[-1]:  # the last one was cut short: it may hold nothing yet
            assert chunks and source.truncated_bytes == 0
