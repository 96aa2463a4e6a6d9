"""``imu-bridge run --port`` on a device that sends nothing usable (random bytes, as a wrong port
or a wrong baud rate gives): the person is told, during the run and in its summary."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from bridge_harness import REPO, free_udp_port


def _feed_garbage(fd: int, stop: threading.Event, seed: int = 5) -> None:
    rng = np.random.default_rng(seed)
    while not stop.is_set():
        try:
            os.write(fd, rng.integers(0, 256, 100, dtype=np.uint8).tobytes())
        except OSError:
            return
        time.sleep(0.05)  # about 2 KB/s


def test_random_bytes_are_reported_not_silently_ignored(tmp_path: Path) -> None:
    master, slave = os.openpty()
    stop = threading.Event()
    feeder = threading.Thread(target=_feed_garbage, args=(master, stop), daemon=True)
    config = tmp_path / "config.toml"
    config.write_text("")
    cmd = [
        sys.executable,
        "-m",
        "bridge.cli",
        "run",
        "--port",
        os.ttyname(slave),
        "--duration",
        "6",
        "--config",
        str(config),
        "--calibration",
        str(tmp_path / "calibration.toml"),
        "--out",
        f"udpout:127.0.0.1:{free_udp_port()}",
    ]
    feeder.start()
    try:
        proc = subprocess.run(
            cmd, cwd=REPO, capture_output=True, text=True, timeout=90, check=False
        )
    finally:
        stop.set()
        feeder.join(timeout=5)
        os.close(master)
        os.close(slave)
    log = proc.stderr
    assert proc.returncode == 0, log
    assert "IMU input unusable" in log  # during the run, after a few seconds
    assert "bytes arrived and none decoded" in log  # and in the summary
    assert "Traceback" not in log
