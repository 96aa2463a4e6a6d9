"""A user runs the bridge on the simulator and a ground station listens on UDP.

The bridge runs as its own process (the real CLI), the simulated Arduino writes frames to a real
pty, the bridge reads it with pyserial, and a real pymavlink listener on 127.0.0.1 collects what
arrives. ATTITUDE is compared against the simulator's ground truth file.
"""

from __future__ import annotations

import csv
import math
import os
import socket
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from bridge.mavlink import mavutil

REPO = Path(__file__).resolve().parents[1]

STREAMS = {
    "RAW_IMU": 50.0,
    "SCALED_IMU": 50.0,
    "HIGHRES_IMU": 50.0,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 10.0,
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
}


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_truth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["time_boot_ms"]) for r in rows])
    q = np.array([[float(r[k]) for k in ("qw", "qx", "qy", "qz")] for r in rows])
    return t, q


def euler_from_quaternion(q: np.ndarray) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def run_bridge(tmp_path: Path, scenario: str, duration_s: float, *extra: str, sim: str = "python"):
    port = free_udp_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    truth_path = tmp_path / "truth.csv"
    cmd = [
        sys.executable,
        "-m",
        "bridge.cli",
        "run",
        "--sim",
        sim,
        "--sim-scenario",
        scenario,
        "--duration",
        str(duration_s),
        "--out",
        f"udpout:127.0.0.1:{port}",
        "--sim-truth",
        str(truth_path),
        *extra,
    ]
    env = {**os.environ, "IMU_BRIDGE_REPO": str(REPO)}
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO, env=env
    )
    messages: dict[str, list] = defaultdict(list)
    deadline = time.monotonic() + duration_s + 20.0
    try:
        while time.monotonic() < deadline:
            msg = listener.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                if proc.poll() is not None:
                    break
                continue
            messages[msg.get_type()].append((time.monotonic(), msg))
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        listener.close()
    assert proc.returncode == 0, out
    return messages, truth_path, out


@pytest.fixture(scope="module")
def tumble(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tumble")
    return run_bridge(tmp, "tumble", 8.0, "--estimator", "report2015")


def test_every_message_type_arrives_at_its_rate(tumble):
    messages, _, out = tumble
    for name, rate in STREAMS.items():
        got = messages.get(name, [])
        assert got, f"no {name} received; bridge said:\n{out}"
        arrivals = [t for t, _ in got]
        span = arrivals[-1] - arrivals[0]
        if rate >= 10:
            measured = (len(got) - 1) / span
            assert measured == pytest.approx(rate, rel=0.1), name
    assert len(messages["HEARTBEAT"]) >= 6


def test_message_contents_are_consistent(tumble):
    messages, _, _ = tumble
    hb = messages["HEARTBEAT"][-1][1]
    assert hb.get_srcComponent() == 1 and hb.get_srcSystem() == 1
    status = messages["SYS_STATUS"][-1][1]
    for bit in (0x1, 0x2, 0x4, 0x200000):
        assert status.onboard_control_sensors_present & bit
        assert status.onboard_control_sensors_health & bit
    assert status.errors_comm == 0
    hr = messages["HIGHRES_IMU"][-1][1]
    assert 0.5 * 9.80665 < math.sqrt(hr.xacc**2 + hr.yacc**2 + hr.zacc**2) < 1.5 * 9.80665
    assert 0.2 < math.sqrt(hr.xmag**2 + hr.ymag**2 + hr.zmag**2) < 2.0  # gauss, incl. hard iron
    raw = messages["RAW_IMU"][-1][1]
    assert raw.temperature != 0
    att_q = messages["ATTITUDE_QUATERNION"][-1][1]
    assert math.isclose(att_q.q1**2 + att_q.q2**2 + att_q.q3**2 + att_q.q4**2, 1.0, rel_tol=1e-5)


def attitude_errors_deg(messages, truth_path: Path, after_ms: float = 3000.0):
    """RMS roll and pitch error of ATTITUDE against the truth file, away from gimbal lock."""
    t_truth, q_truth = read_truth(truth_path)
    errors_roll, errors_pitch = [], []
    for _, att in messages["ATTITUDE"]:
        t = att.time_boot_ms
        if t < after_ms:  # let the filter settle
            continue
        i = int(np.searchsorted(t_truth, t))
        if i <= 0 or i >= len(t_truth):
            continue
        j = i if abs(t_truth[i] - t) < abs(t_truth[i - 1] - t) else i - 1
        assert abs(t_truth[j] - t) < 10.0, "ATTITUDE time_boot_ms not on the truth clock"
        roll, pitch, _ = euler_from_quaternion(q_truth[j])
        if abs(math.degrees(pitch)) > 70:  # Euler roll is ill-defined near gimbal lock
            continue
        errors_roll.append(wrap(att.roll - roll))
        errors_pitch.append(wrap(att.pitch - pitch))
    assert len(errors_roll) > 100
    rms_roll = math.degrees(math.sqrt(np.mean(np.square(errors_roll))))
    rms_pitch = math.degrees(math.sqrt(np.mean(np.square(errors_pitch))))
    return rms_roll, rms_pitch


def test_attitude_follows_the_simulated_motion(tumble):
    messages, truth_path, _ = tumble
    rms_roll, rms_pitch = attitude_errors_deg(messages, truth_path)
    assert rms_roll < 5.0 and rms_pitch < 5.0, (rms_roll, rms_pitch)


def test_real_firmware_in_simavr_end_to_end(tmp_path):
    """The Arduino firmware, unmodified, in simavr on a virtual MPU-9250 fed by the same motion
    and sensor model: through the bridge to a ground station, ATTITUDE follows the motion."""
    from bridge.sim.firmware_build import firmware_paths, toolchain_problem

    problem = toolchain_problem()
    built = firmware_paths(REPO)
    if problem is None and not (built.harness.is_file() and built.firmware_elf.is_file()):
        problem = "firmware or harness not built: make -C firmware && make -C firmware/sim"
    if problem:
        if "CI" in os.environ:
            pytest.fail(f"CI must run the firmware end to end: {problem}")
        pytest.skip(problem)
    messages, truth_path, out = run_bridge(tmp_path, "tumble", 10.0, sim="firmware")
    assert "MPU-9250 fw" in out
    for name in STREAMS:
        assert messages.get(name), f"no {name} from the firmware run; bridge said:\n{out}"
    arrivals = [t for t, _ in messages["ATTITUDE"]]
    assert (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) > 45.0
    assert messages["SYS_STATUS"][-1][1].errors_comm == 0
    rms_roll, rms_pitch = attitude_errors_deg(messages, truth_path)
    # The simulated device is uncalibrated: its accelerometer offsets alone tilt the estimate by
    # up to about 2.3 deg.
    assert rms_roll < 4.0 and rms_pitch < 4.0, (rms_roll, rms_pitch)
