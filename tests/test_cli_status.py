"""The running bridge tells its user what it is doing: a status line redrawn in place on a
terminal (never mixed with log lines), a plain periodic summary in the log otherwise."""

from __future__ import annotations

import logging
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from bridge_harness import REPO, cli_bridge_command, free_udp_port, simulated_bridge

from bridge.mavlink.links import ConnectionStats, EndpointStats
from bridge.records import Estimate, EstimatorFlags
from bridge.status_line import (
    CLEAR_LINE,
    StatusReporter,
    StatusSettings,
    clients_seen,
    estimator_state,
)

TIMEOUT_S = 30.0


def _estimate(flags: EstimatorFlags) -> Estimate:
    zero = np.zeros(3)
    return Estimate(0.0, np.array([1.0, 0, 0, 0]), zero, zero, zero, zero, flags=flags)


def test_estimator_state_in_words() -> None:
    f = EstimatorFlags
    assert estimator_state(None) == "waiting for samples"
    assert estimator_state(_estimate(f.NONE)) == "starting"
    assert estimator_state(_estimate(f.INITIALISED)).startswith("converging")
    assert estimator_state(_estimate(f.INITIALISED | f.HEADING_FROM_MAG)) == "ok"
    assert estimator_state(_estimate(f.INITIALISED | f.HEADING_FROM_MAG | f.AT_REST)) == (
        "ok, at rest"
    )
    disturbed = f.INITIALISED | f.HEADING_FROM_MAG | f.MAG_DISTURBED
    assert estimator_state(_estimate(disturbed)) == "ok, compass disturbed"
    assert "relative" in estimator_state(_estimate(f.INITIALISED | f.YAW_RELATIVE))


def test_clients_seen_are_the_ground_stations_heard_from() -> None:
    def conn(name: str, received: int, clients: int) -> ConnectionStats:
        return ConnectionStats(name, 10, received, 0, 0, 0, clients=clients)

    # a udpout output's destination is its client from the start, seen once it has answered;
    # a udpin output's clients are the ground stations it heard from lately.
    stats = EndpointStats((conn("udpout", 0, 1), conn("udpout2", 3, 1), conn("udpin", 9, 3)))
    assert clients_seen(stats) == 4
    assert clients_seen(stats, internal={"udpout2"}) == 3  # the simulated operator's output
    assert clients_seen(EndpointStats(())) == 0


def test_settings_refuse_nonsense() -> None:
    with pytest.raises(ValueError, match="refresh_s"):
        StatusSettings(refresh_s=0)
    with pytest.raises(ValueError, match="log_every_s"):
        StatusSettings(log_every_s=float("nan"))


def _read_all(fd: int, until: threading.Event) -> bytes:
    """Everything from a pty master until the other side closes (EIO) or ``until`` is set."""
    chunks = []
    while not until.is_set():
        try:
            data = os.read(fd, 65536)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    return b"".join(chunks)


def test_on_a_terminal_the_status_line_is_redrawn_and_never_mixed_with_the_log(
    tmp_path: Path,
) -> None:
    command = cli_bridge_command(tmp_path, free_udp_port(), "--duration", "4", "--verbose")
    command.remove("--quiet")
    master, slave = os.openpty()
    proc = subprocess.Popen(
        command, cwd=REPO, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave, close_fds=True
    )
    os.close(slave)
    timed_out = threading.Event()
    timer = threading.Timer(TIMEOUT_S, timed_out.set)
    timer.start()
    try:
        text = _read_all(master, timed_out).decode("utf-8", "replace")
        assert proc.wait(timeout=TIMEOUT_S) == 0, text
    finally:
        timer.cancel()
        os.close(master)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not timed_out.is_set()
    draws = [s for s in text.split(CLEAR_LINE) if "samples/s" in s]
    assert len(draws) >= 2, text  # redrawn in place, about once a second
    for line in text.replace("\r\n", "\n").split("\n"):
        for segment in line.split(CLEAR_LINE):
            # A log line starts on a cleared line: no status text in front of or behind it.
            assert not ("samples/s" in segment and (" INFO " in segment or "DEBUG" in segment))
        # Each line as it stays on screen holds a log line or the status, never both.
    assert any(" DEBUG " in line for line in text.splitlines())  # the log did run meanwhile
    assert "samples/s | " in draws[-1] and "| ekf: " in draws[-1]
    tail = text[text.rindex("samples/s") :]
    assert CLEAR_LINE in tail  # cleared at the end: the shell prompt starts on a clean line
    assert "done:" in tail


def test_with_stdout_a_pipe_nothing_is_redrawn(tmp_path: Path) -> None:
    command = cli_bridge_command(tmp_path, free_udp_port(), "--duration", "2.5")
    command.remove("--quiet")
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""
    for stream in (done.stdout, done.stderr):
        assert "\r" not in stream and "\x1b" not in stream
    assert "samples/s" not in done.stderr  # the summary comes once a minute, not each second
    assert "done:" in done.stderr


def test_without_a_terminal_a_plain_summary_goes_to_the_log(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    sim, listener, bridge = simulated_bridge(tmp_path)
    out_path = tmp_path / "stdout.txt"
    try:
        with (
            caplog.at_level(logging.INFO, logger="imu-bridge"),
            out_path.open("w") as stdout,
            StatusReporter(bridge.pipeline, stdout, StatusSettings(log_every_s=0.2)) as reporter,
        ):
            assert not reporter.terminal
            listener.collect_until("HEARTBEAT", lambda got: bool(got.of("HEARTBEAT")))
            listener.conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # a ground station answers
            end = time.monotonic() + TIMEOUT_S
            while time.monotonic() < end:
                listener.collect(0.1)
                summaries = [r.getMessage() for r in caplog.records if "status:" in r.message]
                if len(summaries) >= 2 and "1 MAVLink client," in summaries[-1]:
                    break
            else:
                raise AssertionError(f"no summary with the client and the estimator: {summaries}")
    finally:
        bridge.stop()
        listener.close()
        sim.stop()
    last = summaries[-1]
    assert "ekf ok" in last
    rate = float(last.split("status: ")[1].split(" samples/s")[0])
    assert rate > 0
    assert "0 corrupt frames, 0 samples lost, 0 disconnects, device connected" in last
    assert out_path.read_text() == ""  # nothing drawn on a file


def test_a_log_line_clears_the_status_line_and_it_comes_back(tmp_path: Path) -> None:
    sim, listener, bridge = simulated_bridge(tmp_path)
    master, slave = os.openpty()
    screen = os.fdopen(slave, "w", buffering=1, encoding="utf-8")
    handler = logging.StreamHandler(screen)
    handler.setFormatter(logging.Formatter("LOG %(message)s"))
    logger = logging.getLogger("imu-bridge")
    logger.addHandler(handler)
    try:
        # Redrawn from the pipeline only every minute: the test draws the lines itself.
        with StatusReporter(bridge.pipeline, screen, StatusSettings(refresh_s=60)) as reporter:
            assert reporter.terminal
            assert handler not in logger.handlers  # routed through the clearing handler
            reporter.show("STATUS one")
            logger.warning("a warning")
            reporter.show("STATUS two")
        assert handler in logger.handlers  # given back as it was
        screen.flush()
        os.set_blocking(master, False)
        text = os.read(master, 65536).decode()
    finally:
        logger.removeHandler(handler)
        screen.close()
        os.close(master)
        bridge.stop()
        listener.close()
        sim.stop()
    first = text.index("STATUS one")
    warning = text.index("LOG a warning")
    assert text[first:warning] == f"STATUS one{CLEAR_LINE}"  # cleared, then the log line
    after = text[warning:]
    assert after.startswith("LOG a warning\r\n" + CLEAR_LINE + "STATUS one")  # drawn again
    assert "STATUS two" in after
    assert text.endswith(CLEAR_LINE)  # and cleared when the run ends
