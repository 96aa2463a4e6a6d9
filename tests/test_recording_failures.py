"""A recording that cannot be written never stops the bridge: a full disk or a file-size limit
stops the recording, the reason is kept and reported once, and the bytes and packets go on; a
FIFO or a device where a recorded file should go is refused at once, never waited on.

The write errors are real ones: a child process runs the writers under ``RLIMIT_FSIZE`` with
SIGXFSZ ignored, so the kernel answers a write past the limit with EFBIG, as a full disk answers
with ENOSPC (both go through the same path)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from bridge_harness import REPO, raised_within

from bridge.recording import RecordingSettings, RunRecording
from bridge.regular_files import NotARegularFile
from bridge.rotating_file import RotatingFile
from bridge.sources.base import SourceError, SourceEvent
from bridge.sources.capture import MAGIC, CaptureSource, CaptureWriter, iter_capture
from bridge.tlog import TlogWriter, iter_tlog

LIMIT_BYTES = 20_000
"""The child's file-size limit: far below the recording's own rotation size."""

CHILD = textwrap.dedent(
    """
    import json, resource, signal, sys
    from datetime import datetime
    from pathlib import Path

    from bridge.recording import RecordingSettings, RunRecording
    from bridge.sources.capture import CaptureWriter

    folder, limit, max_file = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    class Chunks:
        description = "chunks"
        connected = True
        finished = False
        def open(self): pass
        def read(self, timeout_s): return bytes(range(200))
        def write(self, data): pass
        def drain_events(self): return []
        def close(self): pass

    now = [0.0]
    recording = RunRecording(
        RecordingSettings(folder, max_file_bytes=max_file, flush_interval_s=0.01),
        datetime(2026, 1, 2, 3, 4, 5),
        tlog_clock=lambda: 1.7e9 + now[0],
    )
    reasons = []
    recording.set_failure_handler(reasons.append)
    capture = CaptureWriter(Chunks(), recording.capture_path, clock=lambda: now[0],
                            max_bytes=max_file, flush_interval_s=0.01)
    capture.open()
    recording.attach_capture(capture)
    tlog = recording.open_tlog()
    passed = 0
    packet = bytes([0xFD, 9, 0, 0, 1, 1, 1, 0, 0, 0]) + bytes(9) + bytes(2)
    for i in range(2000):
        now[0] += 0.02
        passed += len(capture.read(0.01))
        tlog.write(packet)
        tlog.flush_if_due()
    capture.close()
    tlog.close()
    print(json.dumps({
        "reasons": reasons, "failed": recording.failed, "passed": passed,
        "capture_failed": capture.failed, "tlog_failed": tlog.failed,
        "records": capture.records_written, "packets": tlog.packets_written,
        "capture_paths": [str(p) for p in capture.paths],
        "tlog_paths": [str(p) for p in tlog.paths],
    }))
    """
)


def run_child(folder: Path, max_file_bytes: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1")
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(folder), str(LIMIT_BYTES), str(max_file_bytes)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_write_error_stops_the_recording_not_the_bridge(tmp_path: Path) -> None:
    result = run_child(tmp_path, 10_000_000)
    # The source went on being read to the end: every chunk passed through.
    assert result["passed"] == 2000 * 200
    # Reported once, one line, naming the file and the kernel's reason.
    assert len(result["reasons"]) == 1
    reason = result["reasons"][0]
    assert "\n" not in reason and "File too large" in reason
    assert result["failed"] == reason
    assert "recording stopped" in reason and "cannot write" in reason
    assert result["capture_failed"] == reason or result["tlog_failed"] == reason
    # The whole recording stopped: both writers, well before the end of the input.
    assert result["records"] < 2000 and result["packets"] < 2000
    # What was written before the failure reads back, in whole records.
    captures = [Path(p) for p in result["capture_paths"]]
    tlogs = [Path(p) for p in result["tlog_paths"]]
    assert all(p.stat().st_size <= LIMIT_BYTES for p in captures + tlogs)
    chunks = [r.data for p in captures for r in iter_capture(p)]
    assert len(chunks) >= 1 and set(chunks) == {bytes(range(200))}
    assert sum(1 for p in tlogs for _ in iter_tlog(p)) >= 1


class Chunks:
    description = "chunks"
    connected = True
    finished = False

    def open(self) -> None:
        pass

    def read(self, timeout_s: float) -> bytes:
        return bytes(range(100))

    def write(self, data: bytes) -> None:
        pass

    def drain_events(self) -> list[SourceEvent]:
        return []

    def close(self) -> None:
        pass


def test_a_rotation_that_cannot_make_its_next_file_stops_the_recording(tmp_path: Path) -> None:
    from datetime import datetime

    recording = RunRecording(
        RecordingSettings(tmp_path, max_file_bytes=2_000), datetime(2026, 1, 2, 3, 4, 5)
    )
    told: list[str] = []
    recording.set_failure_handler(told.append)
    blocked = tmp_path / f"{recording.name}-1.capture"
    blocked.mkdir()  # where the capture continues: a folder in the way
    capture = CaptureWriter(Chunks(), recording.capture_path, max_bytes=2_000)
    capture.open()
    recording.attach_capture(capture)
    tlog = recording.open_tlog()
    passed = sum(len(capture.read(0.01)) for _ in range(100))
    assert passed == 100 * 100  # the bytes went on
    assert len(told) == 1 and told[0] == recording.failed == capture.failed
    assert str(blocked) in told[0] and "is a directory" in told[0]
    assert tlog.closed  # the recording stopped as a whole
    capture.close()
    assert [r.data for r in iter_capture(recording.capture_path)] == [bytes(range(100))] * (
        (2_000 - len(MAGIC)) // 112
    )


def test_rotating_files_past_the_limit_record_everything(tmp_path: Path) -> None:
    # Control: with files smaller than the limit, nothing fails, so the test above can fail.
    result = run_child(tmp_path, 4_000)
    assert result["reasons"] == [] and result["failed"] is None
    assert result["records"] == 2000 and result["packets"] == 2000


def test_a_handler_set_after_the_failure_is_told_at_once(tmp_path: Path) -> None:
    file = RotatingFile(tmp_path / "x.tlog", None, b"", "tlog", 1.0, time.monotonic)
    file.open()
    os.close(file._file.fileno())  # type: ignore[union-attr]  # the drive went away
    assert file.write(b"x" * 10_000) is False  # larger than the buffer: written at once
    assert file.failed is not None and "Bad file descriptor" in file.failed
    told: list[str] = []
    file.set_failure_handler(told.append)
    assert told == [file.failed]
    assert file.write(b"more") is False
    file.close()  # never raises
    assert told == [file.failed]


class Quiet:
    description = "quiet"
    connected = True
    finished = False

    def open(self) -> None:
        pass

    def read(self, timeout_s: float) -> bytes:
        return b""

    def write(self, data: bytes) -> None:
        pass

    def drain_events(self) -> list[SourceEvent]:
        return []

    def close(self) -> None:
        pass


@pytest.mark.parametrize("reader", [False, True], ids=["no-reader", "reader"])
def test_a_fifo_where_a_recording_goes_is_refused_not_waited_on(
    tmp_path: Path, reader: bool
) -> None:
    fifo = tmp_path / "run.capture"
    os.mkfifo(fifo)
    peer = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK) if reader else None
    try:
        writer = CaptureWriter(Quiet(), fifo)
        exc = raised_within(10.0, writer.open)
        assert isinstance(exc, SourceError)
        assert str(fifo) in str(exc) and "FIFO" in str(exc)
        exc = raised_within(10.0, lambda: TlogWriter(fifo, None))
        assert isinstance(exc, NotARegularFile) and "FIFO" in str(exc)
    finally:
        if peer is not None:
            os.close(peer)


def test_a_device_is_refused_before_it_is_written(tmp_path: Path) -> None:
    exc = raised_within(10.0, lambda: TlogWriter(Path("/dev/null"), None))
    assert isinstance(exc, NotARegularFile)
    assert "/dev/null: it is a character device" in str(exc)


def test_a_fifo_given_as_a_capture_to_replay_is_refused(tmp_path: Path) -> None:
    fifo = tmp_path / "in.capture"
    os.mkfifo(fifo)
    exc = raised_within(10.0, CaptureSource(fifo).open)
    assert isinstance(exc, SourceError) and "FIFO" in str(exc) and str(fifo) in str(exc)
    exc = raised_within(10.0, lambda: list(iter_tlog(fifo)))
    assert isinstance(exc, NotARegularFile)


def test_a_run_file_name_taken_by_a_fifo_is_refused_in_the_run(tmp_path: Path) -> None:
    from datetime import datetime

    recording = RunRecording(RecordingSettings(tmp_path), datetime(2026, 1, 2, 3, 4, 5))
    os.mkfifo(recording.tlog_path)  # made after the run was named
    exc = raised_within(10.0, recording.open_tlog)
    assert isinstance(exc, OSError) and str(recording.tlog_path) in str(exc)
    assert recording.failed is None  # nothing was recorded, so nothing stopped
    assert not recording.capture_path.exists()


def _limited(limit_bytes: int):
    def setup() -> None:
        import resource
        import signal

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of being killed
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return setup


def test_the_bridge_runs_on_when_its_recording_cannot_be_written(tmp_path: Path) -> None:
    from bridge_harness import TIMEOUT_S, cli_bridge_command, free_udp_port

    from bridge.mavlink import mavutil
    from bridge.mavlink.connection import DIALECT

    records = tmp_path / "records"
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect=DIALECT)
    err_path = tmp_path / "stderr.txt"
    cmd = cli_bridge_command(tmp_path, port, "--record", str(records))
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1")
    with err_path.open("w") as err:
        proc = subprocess.Popen(
            cmd, cwd=REPO, env=env, stderr=err, preexec_fn=_limited(LIMIT_BYTES)
        )
    logging_bit = 0x1000000  # MAV_SYS_STATUS_LOGGING
    told: list[str] = []
    logging_health: list[bool] = []
    try:
        deadline = time.monotonic() + 4 * TIMEOUT_S
        after_failure = 0
        while after_failure < 50 or not logging_health or logging_health[-1]:
            assert proc.poll() is None, err_path.read_text()
            assert time.monotonic() < deadline, "no failure, or no MAVLink after it"
            msg = gcs.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "STATUSTEXT" and "Recording stopped" in msg.text:
                told.append(msg.text)
            elif kind == "SYS_STATUS" and msg.onboard_control_sensors_present & logging_bit:
                logging_health.append(bool(msg.onboard_control_sensors_health & logging_bit))
            elif kind == "ATTITUDE" and told:
                after_failure += 1
    finally:
        gcs.close()
        proc.terminate()
        proc.wait(timeout=20)
    log = err_path.read_text()
    assert proc.returncode in (0, -15), log
    # Each file says once why it stopped (once the run's recording watches its capture too,
    # the first failure stops both and is the only one).
    assert "File too large" in log
    # The ground station is told once (STATUSTEXT, the first chunk of it), and SYS_STATUS shows
    # the recorder present, healthy at first, then unhealthy for the rest of the run.
    assert len(told) == 1 and told[0].startswith("Recording stopped")
    assert logging_health[-1] is False
    assert log.count("Recording stopped") == 1
    assert log.count("tlog recording stopped") <= 2 and log.count("capture recording stopped") <= 2
    assert "Traceback" not in log
    files = sorted(records.iterdir())
    assert [p.suffix for p in files] == [".capture", ".tlog"]
    assert all(0 < p.stat().st_size <= LIMIT_BYTES for p in files)
    assert len(list(iter_capture(files[0]))) > 0 and len(list(iter_tlog(files[1]))) > 0


def test_record_given_a_fifo_says_what_it_is(tmp_path: Path) -> None:
    from bridge.recording import RecordingError

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    exc = raised_within(10.0, lambda: RunRecording(RecordingSettings(fifo)))
    assert isinstance(exc, RecordingError)
    assert f"{fifo} is a FIFO (named pipe)" in str(exc) and "takes a folder" in str(exc)
