"""A MAVProxy session against the simulated bridge, as a person would type it: parameters
fetched and set, the six-position accelerometer calibration (Enter at each prompt), the compass
calibration, gyro calibration and level trim. It prints what MAVProxy showed at each step and
PASS or FAIL, and exits 1 if any step failed.

    python3 -m pip install MAVProxy          # not a dependency of imu-bridge
    python3 tools/mavproxy_session.py        # about three minutes

The bridge runs as `imu-bridge run --sim` with its simulated operator, which turns the
simulated device to each position asked for and tumbles it for the compass; MAVProxy is the
ground station (`mavproxy.py --master=udpin:127.0.0.1:PORT`). Config and calibration files go
to a temporary folder (XDG_CONFIG_HOME), so the user's own are not touched.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class MavProxy:
    """mavproxy.py with its console on pipes: commands in, every line out (kept)."""

    def __init__(self, port: int, state_dir: Path, env: dict[str, str]) -> None:
        exe = shutil.which("mavproxy.py")
        if exe is None:
            raise SystemExit("mavproxy.py not found: python3 -m pip install MAVProxy")
        self.proc = subprocess.Popen(
            [exe, f"--master=udpin:127.0.0.1:{port}", f"--state-basedir={state_dir}", "--nowait"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
        )
        self.lines: list[str] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._lock:
                self.lines.append(line.rstrip())

    def say(self, command: str) -> int:
        """Type ``command`` (and Enter); the line count before it, to look for answers after."""
        with self._lock:
            mark = len(self.lines)
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return mark

    def wait_for(self, text: str, since: int, timeout_s: float) -> str | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                for line in self.lines[since:]:
                    if text in line:
                        return line
            time.sleep(0.1)
        return None

    def close(self) -> None:
        try:
            self.say("exit")
            self.proc.wait(10)
        except (subprocess.TimeoutExpired, BrokenPipeError):
            self.proc.kill()


def main() -> int:
    port = free_port()
    folder = Path(tempfile.mkdtemp(prefix="imu-bridge-mavproxy-"))
    env = {**os.environ, "XDG_CONFIG_HOME": str(folder / "config")}
    bridge = subprocess.Popen(
        [sys.executable, "-m", "bridge.cli", "run", "--sim", "--out", f"udpout:127.0.0.1:{port}"],
        stdout=(folder / "bridge.log").open("w"),
        stderr=subprocess.STDOUT,
        env=env,
    )
    mav = MavProxy(port, folder / "mavproxy", env)
    results: list[tuple[str, str | None]] = []

    def step(name: str, command: str, expect: str, timeout_s: float) -> str | None:
        mark = mav.say(command)
        found = mav.wait_for(expect, mark, timeout_s)
        results.append((name, found))
        print(f"{'PASS' if found else 'FAIL'}  {name}: {found or f'no {expect!r}'}", flush=True)
        return found

    try:
        mav.wait_for("Received", 0, 60.0)  # the parameter download after the FTP NAK
        step("param fetch", "param fetch", "Received", 60.0)
        step("param show", "param show SR_ATT_HZ", "SR_ATT_HZ", 10.0)
        mav.say("param set SR_ATT_HZ 25")
        time.sleep(2.0)
        step("param set", "param show SR_ATT_HZ", "SR_ATT_HZ        25", 10.0)
        step("param set refused", "param set SR_ATT_HZ 5000", "must be in", 10.0)
        step("gyrocal", "gyrocal", "Calibration successful", 30.0)
        mark = mav.say("accelcal")
        for position in ("level", "LEFT", "RIGHT", "nose DOWN", "nose UP", "BACK"):
            if mav.wait_for("Place vehicle", mark, 30.0) is None:
                break
            time.sleep(4.0)  # the simulated person turns the device and holds it still
            mark = mav.say("")
            print(f"      Enter pressed for {position}", flush=True)
        found = mav.wait_for("Calibration successful", mark, 60.0)
        results.append(("accelcal", found))
        print(f"{'PASS' if found else 'FAIL'}  accelcal: {found or 'no success'}", flush=True)
        step("magcal start", "magcal start", "SUCCESS", 240.0)
        step("ahrstrim", "ahrstrim", "Calibration successful", 30.0)
        step("param after magcal", "param show COMPASS_OFS_X", "COMPASS_OFS_X", 10.0)
    finally:
        mav.close()
        bridge.terminate()
        bridge.wait(10)
    failed = [name for name, found in results if found is None]
    print(f"{len(results) - len(failed)} of {len(results)} steps passed; logs in {folder}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
