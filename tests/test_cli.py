"""The command line: help a newcomer can use, and clear errors instead of tracebacks."""

from __future__ import annotations

import concurrent.futures
import socket
import threading

import pytest
from bridge_harness import free_udp_port

from bridge.cli import main
from bridge.protocol.decoder import FrameDecoder
from bridge.records import DeviceInfo, RawSample
from bridge.sources.capture import iter_capture


def test_help_lists_commands_and_examples(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "run" in out and "heading" in out
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    for text in ("--sim-scenario", "smr-square", "--sim-truth", "--out", "udpout:127.0.0.1:14550"):
        assert text in out
    assert "examples:" in out


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_source_is_required(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["run"])
    assert exit_.value.code == 2
    assert "--port" in capsys.readouterr().err


def test_missing_serial_port(capsys):
    assert main(["run", "--port", "/dev/ttyNOPE9", "--duration", "1"]) == 1
    err = capsys.readouterr().err
    assert "/dev/ttyNOPE9" in err and "not found" in err
    assert "Traceback" not in err


def test_port_that_is_not_a_serial_device(tmp_path, capsys):
    path = tmp_path / "plain-file"
    path.write_text("hello")
    assert main(["run", "--port", str(path), "--duration", "1"]) == 1
    assert str(path) in capsys.readouterr().err


def test_bad_connection_string(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--sim", "--out", "carrier-pigeon:14550", "--duration", "1"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "carrier-pigeon:14550" in err and "udpout:" in err


def test_busy_udp_port(capsys):
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", port))
        assert main(["run", "--sim", "--out", f"udpin:127.0.0.1:{port}", "--duration", "1"]) == 1
    err = capsys.readouterr().err
    assert str(port) in err and "in use" in err


def test_truth_needs_the_simulator(capsys):
    assert main(["run", "--port", "/dev/ttyUSB0", "--sim-truth", "t.csv"]) == 2
    assert "--sim-truth needs --sim" in capsys.readouterr().err


def test_bad_board_orientation(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--sim", "--board-orientation", "SIDEWAYS", "--duration", "1"])
    assert exit_.value.code == 2
    assert "unknown board orientation" in capsys.readouterr().err


def test_bad_calibration_file(tmp_path, capsys):
    bad = tmp_path / "cal.toml"
    bad.write_text("[calibration]\nmag_diag = [1, 2]\n")
    assert main(["run", "--sim", "--calibration", str(bad), "--duration", "1"]) == 1
    assert "mag_diag" in capsys.readouterr().err


def test_duration_must_be_positive(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--sim", "--duration", "-3"])
    assert exit_.value.code == 2
    assert "--duration must be a number of seconds > 0, got -3" in capsys.readouterr().err


def test_runs_for_duration_and_stops_cleanly(tmp_path, capsys):
    port = free_udp_port()
    truth = tmp_path / "truth.csv"
    rc = main(
        [
            "run",
            "--sim",
            "--duration",
            "1.5",
            "--out",
            f"udpout:127.0.0.1:{port}",
            "--sim-truth",
            str(truth),
            "--quiet",
        ]
    )
    assert rc == 0
    lines = truth.read_text().splitlines()
    assert lines[0] == "time_boot_ms,qw,qx,qy,qz,x,y,z"
    # 200 Hz for about 1.5 s; fewer when the machine is loaded, but never none.
    assert len(lines) > 50
    times = [float(line.split(",")[0]) for line in lines[1:]]
    assert times == sorted(times) and 0.0 < times[0] < times[-1] < 10_000.0


def recorded_samples(path) -> int:
    """Samples in a capture from its first INFO on (the bridge drops binary samples that come
    before the device's ranges are known)."""
    decoder = FrameDecoder("auto")
    frames = [f for record in iter_capture(path) for f in decoder.feed(record.data, record.time_s)]
    first_info = next(i for i, f in enumerate(frames) if isinstance(f, DeviceInfo))
    return sum(isinstance(f, RawSample) for f in frames[first_info:])


def test_record_then_replay_a_capture(tmp_path, capsys):
    from bridge_harness import Listener

    sink = free_udp_port()
    out = ["--out", f"udpout:127.0.0.1:{sink}", "--quiet"]
    folder = tmp_path / "recordings"
    assert main(["run", "--sim", "--duration", "1.5", "--record", str(folder), *out]) == 0
    (capture,) = folder.glob("*.capture")
    assert capture.stat().st_size > 5000
    listener = Listener()
    try:
        replay = ["--out", f"udpout:127.0.0.1:{listener.port}", "--quiet", "--duration", "30"]
        # Read while the replay runs: a socket left unread drops datagrams once its buffer fills.
        replayed = threading.Event()
        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            reading = pool.submit(
                listener.collect_until, "the replay's end", lambda _: replayed.is_set()
            )
            try:
                assert main(["run", "--capture", str(capture), *replay]) == 0  # ends with it
            finally:
                replayed.set()
            got = reading.result()
        for msg in listener.collect(0.3).in_order:
            got.add(msg)
        # Every recorded sample replays: ATTITUDE at 50 Hz is every 4th of them.
        assert abs(len(got.of("ATTITUDE")) - recorded_samples(capture) / 4) <= 2
        assert got.of("SYS_STATUS")[-1].errors_comm == 0
    finally:
        listener.close()


def test_tui_with_a_busy_port_says_so(capsys):
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", port))
        assert main(["tui", "--connect", f"udpin:127.0.0.1:{port}"]) == 1
    assert str(port) in capsys.readouterr().err
