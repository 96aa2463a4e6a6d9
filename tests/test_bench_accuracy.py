"""bench/accuracy.py, bench/broad.py and bench/peers.py: the metric, the frames, the loader, the
simulator calibration and a short end-to-end run of the script.

No timing thresholds: the streaming cost is printed, never judged here.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import accuracy, broad, peers  # noqa: E402
from bridge import mpu9250  # noqa: E402
from bridge import quaternion as qm  # noqa: E402
from bridge.calibration.model import Calibrator  # noqa: E402
from bridge.fusion import estimator_names  # noqa: E402
from bridge.records import STANDARD_GRAVITY_MPS2  # noqa: E402
from bridge.rotations import DEFAULT_BOARD_ORIENTATION, rotation_matrix  # noqa: E402
from bridge.sim import (  # noqa: E402
    DEFAULT_DEVICE_ERRORS,
    DEFAULT_FIELD,
    DEFAULT_SIM_INFO,
    PERFECT_DEVICE,
    MagneticField,
    Mpu9250Model,
    SimulatedImu,
    create_scenario,
)
from bridge.units import UnitConverter  # noqa: E402

INSTALLED_PEERS = [name for name in peers.PEER_NAMES if peers.missing(name) is None]


def random_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# --- the metric ----------------------------------------------------------------------------------


def slow_angles(q_est: np.ndarray, q_true: np.ndarray) -> tuple[float, float, float]:
    """The dataset's definitions, one sample, the obvious way."""
    if not (np.all(np.isfinite(q_est)) and np.all(np.isfinite(q_true))):
        return math.nan, math.nan, math.nan
    w, _, _, z = qm.normalize(qm.multiply(qm.normalize(q_est), qm.conjugate(qm.normalize(q_true))))
    total = 2.0 * math.acos(min(1.0, abs(w)))
    heading = math.pi if w == 0.0 else 2.0 * math.atan(abs(z / w))
    inclination = 2.0 * math.acos(min(1.0, math.sqrt(w * w + z * z)))
    return total, heading, inclination


def slow_rmse_deg(q_est: np.ndarray, q_true: np.ndarray, mask: np.ndarray) -> list[float]:
    sums = [0.0, 0.0, 0.0]
    count = 0
    for i in range(len(q_est)):
        if not mask[i]:
            continue
        angles = slow_angles(q_est[i], q_true[i])
        if math.isnan(angles[0]):
            continue
        count += 1
        for k in range(3):
            sums[k] += angles[k] ** 2
    return [math.degrees(math.sqrt(s / count)) for s in sums]


def test_metric_matches_a_slow_per_sample_reference() -> None:
    rng = np.random.default_rng(7)
    n = 400
    q_true = random_quats(rng, n)
    # Errors of all sizes: small perturbations and arbitrary attitudes, unnormalised inputs.
    small = np.array([qm.exp(0.3 * v) for v in rng.standard_normal((n, 3))])
    q_est = broad.quat_multiply(small, q_true) * rng.uniform(0.5, 2.0, size=(n, 1))
    q_est[::10] = random_quats(rng, len(q_est[::10]))
    q_true[5] = np.nan  # lost optical markers
    q_est[17] = np.nan  # an estimator that produced nothing
    mask = rng.uniform(size=n) < 0.7

    total, heading, inclination = broad.error_angles(q_est, q_true)
    for i in range(n):
        ref = slow_angles(q_est[i], q_true[i])
        if math.isnan(ref[0]):
            assert math.isnan(total[i]) and math.isnan(heading[i]) and math.isnan(inclination[i])
        else:
            assert (total[i], heading[i], inclination[i]) == pytest.approx(ref, abs=1e-9)

    result = broad.rmse(q_est, q_true, mask)
    expected = slow_rmse_deg(q_est, q_true, mask)
    got = [result.total_deg, result.heading_deg, result.inclination_deg]
    assert got == pytest.approx(expected, rel=1e-9)


def test_pure_yaw_error_is_all_heading() -> None:
    rng = np.random.default_rng(1)
    q_true = random_quats(rng, 50)
    q_est = broad.quat_multiply(broad.yaw_quaternion(math.radians(10.0)), q_true)
    r = broad.rmse(q_est, q_true)
    assert r.total_deg == pytest.approx(10.0, abs=1e-9)
    assert r.heading_deg == pytest.approx(10.0, abs=1e-9)
    assert r.inclination_deg == pytest.approx(0.0, abs=1e-6)


def test_pure_tilt_error_is_all_inclination() -> None:
    rng = np.random.default_rng(2)
    q_true = random_quats(rng, 50)
    tilt = np.array(qm.from_axis_angle((1.0, 0.0, 0.0), math.radians(5.0)))
    q_est = broad.quat_multiply(tilt, q_true)
    r = broad.rmse(q_est, q_true)
    assert r.inclination_deg == pytest.approx(5.0, abs=1e-9)
    assert r.heading_deg == pytest.approx(0.0, abs=1e-6)
    assert r.total_deg == pytest.approx(5.0, abs=1e-9)


def test_sign_of_the_quaternion_does_not_matter_and_the_mask_selects() -> None:
    rng = np.random.default_rng(3)
    q_true = random_quats(rng, 20)
    assert broad.rmse(-q_true, q_true).total_deg == pytest.approx(0.0, abs=1e-6)
    q_est = q_true.copy()
    q_est[10:] = broad.quat_multiply(broad.yaw_quaternion(math.radians(30.0)), q_true[10:])
    mask = np.arange(20) < 10
    assert broad.rmse(q_est, q_true, mask).total_deg == pytest.approx(0.0, abs=1e-6)
    assert broad.rmse(q_est, q_true, ~mask).heading_deg == pytest.approx(30.0, abs=1e-9)
    assert math.isnan(broad.rmse(q_est, q_true, np.zeros(20, bool)).total_deg)
    with pytest.raises(ValueError, match="mask has shape"):
        broad.rmse(q_est, q_true, np.ones(3, bool))


# --- frames --------------------------------------------------------------------------------------

NED_TO_ENU_MATRIX = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@pytest.mark.parametrize(
    "euler_deg", [(0.0, 0.0, 0.0), (0.0, 0.0, 90.0), (-20.0, 10.0, 30.0), (170.0, -60.0, -135.0)]
)
def test_ned_to_enu_expresses_the_same_attitude(euler_deg: tuple[float, float, float]) -> None:
    q_ned = np.array(qm.from_euler(*np.radians(euler_deg)))
    # The same attitude built independently: ENU = P @ NED for the earth axes.
    r_enu = NED_TO_ENU_MATRIX @ qm.to_matrix(q_ned)
    q_enu_reference = np.array(qm.from_matrix(r_enu))
    q_enu = broad.ned_to_enu(q_ned)
    assert broad.rmse(q_enu[None], q_enu_reference[None]).total_deg == pytest.approx(0, abs=1e-5)
    # And it maps body vectors the way the frames say.
    for v in np.eye(3):
        assert qm.rotate(q_enu, v) == pytest.approx(NED_TO_ENU_MATRIX @ qm.rotate(q_ned, v))


def test_nose_east_level_in_ned_points_along_enu_x() -> None:
    q_ned = np.array(qm.from_euler(0.0, 0.0, math.radians(90.0)))  # level, facing east
    q_enu = broad.ned_to_enu(q_ned)
    assert qm.rotate(q_enu, (1.0, 0.0, 0.0)) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    assert qm.rotate(q_enu, (0.0, 0.0, 1.0)) == pytest.approx((0.0, 0.0, -1.0), abs=1e-12)


def test_peer_frames_and_declination_rotation_on_noiseless_samples() -> None:
    """One-sample attitudes from the perfect device's accelerometer and magnetometer reference
    magnetic north; rotated by Rz(-declination) they match the true-north truth, in ENU directly
    and from NWU through the Madgwick conversion."""
    run = accuracy.simulate("tumble", 2.0, errors=PERFECT_DEVICE)
    rows = np.flatnonzero(np.isfinite(run.mag).all(axis=1))[::20]
    to_true_north = broad.yaw_quaternion(-math.radians(run.field.declination_deg))
    truth = broad.ned_to_enu(run.quat_ned[rows])
    enu = np.array([peers.initial_quaternion(run.acc[i], run.mag[i], "ENU") for i in rows])
    nwu = np.array([peers.initial_quaternion(run.acc[i], run.mag[i], "NWU") for i in rows])
    for q in (enu, broad.quat_multiply(broad.yaw_quaternion(0.5 * math.pi), nwu)):
        assert broad.rmse(broad.quat_multiply(to_true_north, q), truth).total_deg < 0.5
        # Without the declination rotation the heading is off by the declination.
        assert broad.rmse(q, truth).heading_deg == pytest.approx(run.field.declination_deg, abs=0.5)


@pytest.mark.parametrize("name", INSTALLED_PEERS)
def test_each_installed_peer_reports_the_truth_in_enu(name: str) -> None:
    """A wrong frame convention shows as tens of degrees; a right one as a fraction of one."""
    run = accuracy.simulate("still", 8.0, errors=PERFECT_DEVICE)
    results = accuracy.run_sim(run, [], [name])
    assert [r.estimator for r in results] == [name]
    assert results[0].rmse.total_deg < 1.0
    six_d = peers.make(name, run.rate_hz, False).run(run.gyr, run.acc, None)
    truth = broad.ned_to_enu(run.quat_ned)
    assert broad.rmse(six_d.quat_enu[-200:], truth[-200:]).inclination_deg < 0.5


def test_our_estimators_report_enu_through_the_adapter() -> None:
    run = accuracy.simulate("still", 8.0, errors=PERFECT_DEVICE)
    for r in accuracy.run_sim(run, estimator_names(), []):
        assert r.rmse.total_deg < 1.0, r
        assert r.final_drift_m < 0.5, r


# --- the loader ----------------------------------------------------------------------------------


def write_trial(path: Path, n: int = 30, **override: object) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(4)
    data: dict[str, object] = {
        "imu_gyr": rng.standard_normal((n, 3)),
        "imu_acc": rng.standard_normal((n, 3)),
        "imu_mag": rng.standard_normal((n, 3)),
        "opt_quat": random_quats(rng, n),
        "movement": (np.arange(n) % 3 == 0).astype(np.uint8).reshape(n, 1),
        "sampling_rate": np.array([[285.714]]),
    }
    data["opt_quat"][2] = np.nan  # type: ignore[index]
    data.update(override)
    np.savez_compressed(path, **{k: v for k, v in data.items() if v is not None})
    return data  # type: ignore[return-value]


def test_load_trial_reads_every_field(tmp_path: Path) -> None:
    data = write_trial(tmp_path / "07_fast.npz")
    trial = broad.load_trial(tmp_path / "07_fast.npz")
    assert trial.name == "07_fast"
    assert len(trial) == 30
    np.testing.assert_array_equal(trial.gyr, data["imu_gyr"])
    np.testing.assert_array_equal(trial.acc, data["imu_acc"])
    np.testing.assert_array_equal(trial.mag, data["imu_mag"])
    np.testing.assert_array_equal(trial.opt_quat, data["opt_quat"])
    assert trial.movement.dtype == bool and trial.movement.shape == (30,)
    assert trial.movement.sum() == 10
    assert trial.rate_hz == pytest.approx(285.714)
    head = trial.head(0.2)
    assert len(head) == 6 and head.movement.shape == (6,)


def test_load_trials_sorted_and_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"Laidig et al\. 2021, CC BY 4\.0"):
        broad.load_trials(tmp_path / "absent")
    with pytest.raises(FileNotFoundError, match=r"no \.npz trials in .*bench/README"):
        broad.load_trials(tmp_path)
    write_trial(tmp_path / "03_b.npz")
    write_trial(tmp_path / "01_a.npz")
    assert [t.name for t in broad.load_trials(tmp_path)] == ["01_a", "03_b"]
    write_trial(tmp_path / "05_c.npz", imu_mag=None)
    with pytest.raises(ValueError, match=r"05_c\.npz: missing field\(s\) imu_mag"):
        broad.load_trials(tmp_path)
    write_trial(tmp_path / "05_c.npz", opt_quat=np.zeros((30, 3)))
    with pytest.raises(ValueError, match=r"opt_quat has shape \(30, 3\), expected \(30, 4\)"):
        broad.load_trial(tmp_path / "05_c.npz")


# --- the simulator calibration -------------------------------------------------------------------


def test_sim_calibration_makes_the_noiseless_device_read_the_truth() -> None:
    errors = replace(
        DEFAULT_DEVICE_ERRORS,
        gyro_noise_density_rads_per_sqrt_hz=0.0,
        gyro_bias_random_walk_rads_per_sqrt_s=0.0,
        accel_noise_density_mps2_per_sqrt_hz=0.0,
        mag_noise_ut=0.0,
    )
    calibration = accuracy.sim_calibration(errors, DEFAULT_BOARD_ORIENTATION)
    assert calibration.gyro_bias_rads == (0.0, 0.0, 0.0)  # left for the estimators
    imu = SimulatedImu(create_scenario("tumble"), Mpu9250Model(errors, DEFAULT_SIM_INFO, seed=0))
    units = UnitConverter()
    units.set_device_info(imu.info)
    calibrator = Calibrator(calibration)

    # Rounding bounds: half a count on every raw axis, carried through units and calibration.
    accel_lsb = STANDARD_GRAVITY_MPS2 / mpu9250.accel_lsb_per_g(imu.info.accel_fs_code)
    accel_bound = 0.5 * accel_lsb * max(calibration.accel_scale) + 1e-9
    ut_per_count = np.array(
        [mpu9250.MAG_UT_PER_LSB_16BIT * mpu9250.asa_factor(a) for a in imu.info.asa]
    )
    ak_to_body = rotation_matrix(DEFAULT_BOARD_ORIENTATION) @ np.array(
        [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    )
    mag_bound = 0.5 * np.abs(calibration.mag_matrix() @ ak_to_body) @ ut_per_count + 1e-9
    field_ned = DEFAULT_FIELD.ned_ut()

    accel_raw_err = mag_raw_err = 0.0
    mags = 0
    for _ in range(600):
        raw, truth = imu.next_sample()
        uncalibrated = units.convert(raw, truth.time_s, 0.005)
        accel_raw_err = max(
            accel_raw_err,
            float(np.max(np.abs(uncalibrated.accel_mps2 - truth.specific_force_mps2))),
        )
        mag_truth = qm.to_matrix(truth.quaternion).T @ field_ned
        if uncalibrated.mag_ut is not None:
            mag_raw_err = max(mag_raw_err, float(np.max(np.abs(uncalibrated.mag_ut - mag_truth))))
        sample = calibrator.apply(uncalibrated)
        assert np.all(np.abs(sample.accel_mps2 - truth.specific_force_mps2) <= accel_bound)
        if sample.mag_ut is not None:
            mags += 1
            assert np.all(np.abs(sample.mag_ut - mag_truth) <= mag_bound)
    assert mags == 300
    # The errors were there to undo.
    assert accel_raw_err > 0.2
    assert mag_raw_err > 20.0


def test_sim_calibration_in_body_axes_for_the_default_mounting() -> None:
    """ROLL_180_YAW_90: body = (imu_y, imu_x, -imu_z), so offsets swap x/y and negate z, and the
    per-axis scales swap x/y."""
    e = DEFAULT_DEVICE_ERRORS
    c = accuracy.sim_calibration(e, "ROLL_180_YAW_90")
    ox, oy, oz = e.accel_offset_mps2
    assert c.accel_offset_mps2 == pytest.approx((oy, ox, -oz))
    sx, sy, sz = e.accel_scale_error
    assert c.accel_scale == pytest.approx((1 / (1 + sy), 1 / (1 + sx), 1 / (1 + sz)))
    hx, hy, hz = e.mag_hard_iron_ut
    assert c.mag_offset_ut == pytest.approx((hy, hx, -hz))
    r = rotation_matrix("ROLL_180_YAW_90")
    soft = np.array(e.mag_soft_iron).reshape(3, 3)
    np.testing.assert_allclose(c.mag_matrix() @ (r @ soft @ r.T), np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="per-axis scale"):
        accuracy.sim_calibration(e, "YAW_45")


# --- the script end to end -----------------------------------------------------------------------

NUMBER = r"(-?\d+\.\d+|nan)"
TABLE_ROW = re.compile(
    rf"^(?P<trial>\S+)\s+(?P<est>\S+)\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}$"
)


def write_broad_like_folder(folder: Path) -> list[str]:
    """Two 10 s trials from the simulator in BROAD's conventions: the body frame as the sensor
    frame, truth sensor -> ENU referencing magnetic north (declination 0), a magnetometer value on
    every row, a few lost truth samples, movement from 2 s on."""
    folder.mkdir()
    names = []
    field = MagneticField(declination_deg=0.0)
    for k, scenario in enumerate(("tumble", "smr-square")):
        run = accuracy.simulate(scenario, 10.0, field=field, seed=k)
        mag = run.mag.copy()
        for i in range(1, len(mag)):  # hold the 100 Hz readings
            if not np.isfinite(mag[i]).all():
                mag[i] = mag[i - 1]
        opt = broad.ned_to_enu(run.quat_ned)
        opt[500:520] = np.nan
        name = f"0{2 * k + 1}_{scenario}"
        np.savez_compressed(
            folder / f"{name}.npz",
            imu_gyr=run.gyr,
            imu_acc=run.acc,
            imu_mag=mag,
            opt_quat=opt,
            movement=run.time_s >= 2.0,
            sampling_rate=run.rate_hz,
        )
        names.append(name)
    return names


def parse_accuracy_rows(text: str) -> dict[tuple[str, str], list[float]]:
    section = text.split("BROAD: streaming cost")[0]
    rows = {}
    for line in section.splitlines():
        m = TABLE_ROW.match(line.strip())
        if m:
            rows[(m["trial"], m["est"])] = [float(v) for v in m.groups()[2:]]
    return rows


def test_main_on_a_tiny_broad_like_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    trials = write_broad_like_folder(tmp_path / "broad")
    args = ["--broad", str(tmp_path / "broad"), "--sim", "tumble", "--sim-duration", "6"]
    args += ["--peers", ",".join(INSTALLED_PEERS) or "none"]
    assert accuracy.main(args) == 0
    out = capsys.readouterr().out
    contenders = estimator_names() + INSTALLED_PEERS
    rows = parse_accuracy_rows(out)
    assert set(rows) == {(t, c) for t in [*trials, "mean"] for c in contenders}
    for c in contenders:
        for column in range(4):
            per_trial = [rows[(t, c)][column] for t in trials]
            assert all(math.isfinite(v) for v in per_trial), (c, per_trial)
            # Printed with two decimals: the mean of the rounded values is within 0.01.
            assert rows[("mean", c)][column] == pytest.approx(np.mean(per_trial), abs=0.01)
        # A good run on clean simulated data: every contender gets the inclination right.
        assert rows[("mean", c)][2] < 5.0, c
    speed = out.split("BROAD: streaming cost")[1].split("Simulator:")[0]
    for c in contenders:
        assert re.search(rf"^{re.escape(c)}\s+\d+\.\d\s+\d+\.\d\s+4000$", speed, re.M), c
    sim = out.split("Simulator:")[1]
    for c in estimator_names():
        assert re.search(rf"^tumble\s+{re.escape(c)}(\s+{NUMBER}){{5}}$", sim, re.M), c
    for c in INSTALLED_PEERS:
        assert re.search(rf"^tumble\s+{re.escape(c)}(\s+{NUMBER}){{3}}\s+-\s+-$", sim, re.M), c
    targets = out.split("Targets for ekf")[1]
    assert re.search(
        r"^simulator tumble attitude RMSE < 1 deg\s+\d+\.\d\d\s+1\.00\s+", targets, re.M
    )


def test_markdown_tables_and_a_missing_peer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "vqf", None)  # import vqf now raises ImportError
    assert peers.missing("vqf") == peers.INSTALL_HINT
    with pytest.raises(peers.PeerUnavailable, match=r"pip install '\.\[bench\]'"):
        peers.make("vqf", 100.0, True)
    args = ["--sim", "still", "--sim-duration", "6", "--peers", "vqf", "--markdown"]
    args += ["--broad", str(tmp_path / "absent")]
    assert accuracy.main(args) == 2
    assert "Laidig et al. 2021" in capsys.readouterr().err
    assert accuracy.main([*args[:-2], "--no-broad"]) == 0
    out = capsys.readouterr().out
    assert "vqf: (not installed: pip install '.[bench]')" in out
    assert "| scenario | estimator | total |" in out
    assert "|:---|:---|---:|" in out
    lines = [ln for ln in out.splitlines() if ln.startswith("| still |")]
    assert [ln.split("|")[2].strip() for ln in lines] == estimator_names()


def test_unknown_names_are_rejected(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        accuracy.main(["--estimators", "kalman9000", "--sim", "none"])
    assert exc.value.code == 2
    assert "unknown estimator(s) kalman9000" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        accuracy.main(["--peers", "vqf,xsens", "--sim", "none"])
    assert "unknown peer(s) xsens" in capsys.readouterr().err


def test_targets_judge_against_the_same_run_and_say_what_was_not_measured() -> None:
    def summary(total: float, incl: float, us: float) -> accuracy.BroadSummary:
        return accuracy.BroadSummary(total, total, incl, incl, us, us, 1000)

    def sim(scenario: str, total: float, drift: float = 0.0) -> accuracy.SimResult:
        rmse = broad.Rmse(total, total, total)
        return accuracy.SimResult(scenario, "ekf", rmse, drift, drift, True)

    runs = {"ekf": summary(2.0, 0.8, 10.0), "vqf": summary(2.4, 0.7, 1.0)}
    runs["madgwick"] = summary(6.0, 2.0, 29.0)
    table = accuracy.targets_table(runs, [sim("tumble", 0.4), sim("still", 0.0, 0.06)], 60.0, "")
    verdicts = {row[0].split(" <")[0]: row[3] for row in table.rows}
    assert verdicts == {
        "BROAD mean 9D total": "met",
        "BROAD mean 9D inclination": "MISSED",  # 0.8 > vqf's 0.7
        "BROAD mean 6D inclination": "MISSED",
        "streaming cost 9D": "MISSED",  # 10 us > 29 / 3
        "simulator tumble attitude RMSE": "met",
        "simulator still position drift": "MISSED",  # 6 cm
    }
    assert not table.notes

    nothing = accuracy.targets_table(None, [], 20.0, "BROAD was skipped (--no-broad)")
    assert [row[3] for row in nothing.rows[:4]] == [
        "not measured: BROAD was skipped (--no-broad)"
    ] * 4
    assert nothing.rows[4][3] == "not measured: scenario tumble with ekf was not run"
    no_peer = accuracy.targets_table({"ekf": runs["ekf"]}, None, 60.0, "")
    assert no_peer.rows[0][3] == "not measured: vqf was not run"
    short = accuracy.targets_table(None, [sim("still", 0.0, 0.0)], 20.0, "skipped")
    assert "this run lasted 20 s" in short.notes[0]
