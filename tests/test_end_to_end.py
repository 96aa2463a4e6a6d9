"""A user runs the bridge on the simulator and a ground station listens on UDP.

The bridge runs as its own process (the real CLI), the simulated Arduino writes frames to a real
pty, the bridge reads it with pyserial, and a real pymavlink listener on 127.0.0.1 collects what
arrives. ATTITUDE is compared against the simulator's ground truth file.

The simulators run paced to real time, as for a user, but the tests do not depend on how fast
the machine is: the listener waits for a number of ATTITUDE messages (then stops the bridge as a
user would, with SIGINT) instead of listening for a fixed time, and rates are read from the
messages' own timestamps (the device's clock, as the bridge maps it), not from arrival times.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from bridge.mavlink import mavutil
from bridge.sim.sensor import DEFAULT_SIM_INFO

REPO = Path(__file__).resolve().parents[1]
GUARD_S = 100.0
"""The bridge's --duration and the listener's patience, in wall-clock seconds: far longer than a
loaded machine needs, so they only end a run that hangs."""
SETTLE_S = 3.0
"""Device time after the first ATTITUDE before attitude errors count (the filter settles)."""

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


def run_bridge(tmp_path: Path, scenario: str, attitudes: int, *extra: str, sim: str = "python"):
    """Run ``imu-bridge run --sim SIM`` until ``attitudes`` ATTITUDE messages have arrived, then
    stop it with SIGINT; (messages by type as (arrival s, message), truth file, its output)."""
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
        str(GUARD_S),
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
    deadline = time.monotonic() + GUARD_S
    try:
        while len(messages["ATTITUDE"]) < attitudes and time.monotonic() < deadline:
            msg = listener.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                if proc.poll() is not None:
                    break
                continue
            messages[msg.get_type()].append((time.monotonic(), msg))
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # as a user stops it: a clean exit
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        listener.close()
    assert proc.returncode == 0, out
    assert len(messages["ATTITUDE"]) >= attitudes, out
    return messages, truth_path, out


def bridge_time_s(msg) -> float:
    """A message's own timestamp on the bridge clock (s): time_usec where it has one."""
    if hasattr(msg, "time_usec"):
        return msg.time_usec * 1e-6
    return msg.time_boot_ms * 1e-3


def check_sample_stream_rate(messages, name: str, rate_hz: float) -> None:
    """A sample-driven stream at ``rate_hz`` on its own timestamps: every (sample rate / rate)-th
    sample, so the typical step is exactly the interval (the ms resolution of time_boot_ms
    aside), and the count fits the span."""
    stamps = np.array([bridge_time_s(m) for _, m in messages[name]])
    steps = np.diff(stamps)
    assert float(np.median(steps)) == pytest.approx(1.0 / rate_hz, abs=0.0011), name
    measured = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert measured == pytest.approx(rate_hz, rel=0.05), name


@pytest.fixture(scope="module")
def tumble(tmp_path_factory):
    """8 s of device time (400 ATTITUDE at 50 Hz) of the tumbling simulated board."""
    tmp = tmp_path_factory.mktemp("tumble")
    started = time.monotonic()
    run = run_bridge(tmp, "tumble", 400, "--estimator", "report2015")
    return (*run, time.monotonic() - started)


def test_every_message_type_arrives_at_its_rate(tumble):
    messages, _, out, wall_s = tumble
    for name, rate in STREAMS.items():
        assert messages.get(name), f"no {name} received; bridge said:\n{out}"
        if rate >= 10:
            check_sample_stream_rate(messages, name, rate)
    # HEARTBEAT and SYS_STATUS go by the bridge's own clock, 1 Hz: never faster, and they kept
    # coming while 8 s of samples did (which, paced, took at least 8 s).
    for name in ("HEARTBEAT", "SYS_STATUS"):
        assert 4 <= len(messages[name]) <= wall_s + 1, name


def test_message_contents_are_consistent(tumble):
    messages, _, _, _ = tumble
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


def attitude_errors_deg(messages, truth_path: Path, truth_lag_ms: float = 0.0):
    """RMS roll and pitch error of ATTITUDE against the truth file, away from gimbal lock, from
    ``SETTLE_S`` of device time after the first ATTITUDE on; each ATTITUDE is compared with the
    truth ``truth_lag_ms`` before its time_boot_ms."""
    t_truth, q_truth = read_truth(truth_path)
    attitudes = [att for _, att in messages["ATTITUDE"]]
    first_ms = attitudes[0].time_boot_ms
    errors_roll, errors_pitch = [], []
    for att in attitudes:
        if att.time_boot_ms < first_ms + SETTLE_S * 1000.0:  # let the filter settle
            continue
        t = att.time_boot_ms - truth_lag_ms
        i = int(np.searchsorted(t_truth, t))
        if i <= 0 or i >= len(t_truth):
            continue
        j = i if abs(t_truth[i] - t) < abs(t_truth[i - 1] - t) else i - 1
        # Truth is on the device's clock, one row per sample: there is always one within a
        # sample period.
        assert abs(t_truth[j] - t) < 10.0, "the truth clock has a gap"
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
    """The built-in board keeps up with real time (it sends what is due at once when it falls
    behind), so its truth, stamped on its own clock from its boot, is on the bridge's clock:
    each ATTITUDE is compared with the truth at its own time_boot_ms."""
    messages, truth_path, _, _ = tumble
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
    messages, truth_path, out = run_bridge(tmp_path, "tumble", 450, sim="firmware")
    version = ".".join(map(str, DEFAULT_SIM_INFO.firmware_version))
    assert f"MPU-9250 fw {version}" in out  # the same version as the built-in board's
    for name in STREAMS:
        assert messages.get(name), f"no {name} from the firmware run; bridge said:\n{out}"
    check_sample_stream_rate(messages, "ATTITUDE", 50.0)
    assert messages["SYS_STATUS"][-1][1].errors_comm == 0
    # The truth is stamped on the device's clock. simavr may not keep up with real time on a
    # loaded machine; the device's clock then falls behind the bridge's, whose mapping (fixed
    # by the first samples it heard, see bridge/timebase.py) puts every message later than
    # the truth by the lag the simulation had by then. So the comparison looks for that lag
    # (up to 1 s) instead of assuming it is nil.
    lag_ms, (rms_roll, rms_pitch) = min(
        ((lag, attitude_errors_deg(messages, truth_path, lag)) for lag in range(0, 1000, 4)),
        key=lambda found: sum(found[1]),
    )
    # The simulated device is uncalibrated: its accelerometer offsets alone tilt the estimate by
    # up to about 2.3 deg.
    assert rms_roll < 4.0 and rms_pitch < 4.0, (rms_roll, rms_pitch, lag_ms)
