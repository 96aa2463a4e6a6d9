"""bench/calibration.py: its truth helper against the simulator, and a 2-device run of the
script (CI checks it runs and that its table says what the routines do)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import calibration  # noqa: E402
from bench.calibration_operator import Operator  # noqa: E402
from bridge import quaternion as qm  # noqa: E402
from bridge.records import STANDARD_GRAVITY_MPS2  # noqa: E402
from bridge.sim import SensorErrors  # noqa: E402


def test_true_calibration_makes_a_noiseless_device_read_the_truth() -> None:
    """The scoring reference: with the truth applied, accelerometer and magnetometer read the
    true specific force and field (to the quantisation)."""
    errors, field_ = calibration.random_device(np.random.default_rng(1))
    quiet = SensorErrors(
        accel_offset_mps2=errors.accel_offset_mps2,
        accel_scale_error=errors.accel_scale_error,
        accel_cross_axis=errors.accel_cross_axis,
        mag_hard_iron_ut=errors.mag_hard_iron_ut,
        mag_soft_iron=errors.mag_soft_iron,
    )
    truth = calibration.true_calibration(quiet)
    op = Operator(quiet, seed=0, field_=field_)
    op.move_to(40.0, -30.0, 120.0)
    r = qm.to_matrix(op.quaternion)
    f_true = r.T @ np.array([0.0, 0.0, -STANDARD_GRAVITY_MPS2])
    m_true = r.T @ field_.ned_ut()
    for s in op.still_samples(0.1):
        a = truth.accel_matrix @ (s.accel_mps2 - truth.accel_offset)
        assert a == pytest.approx(f_true, abs=0.002)
        if s.mag_ut is not None:
            m = np.linalg.solve(truth.soft_iron_body, s.mag_ut - truth.mag_offset)
            assert m == pytest.approx(m_true, abs=0.2)
    assert (
        calibration.soft_iron_error(np.linalg.inv(truth.soft_iron_body), truth.soft_iron_body)
        < 1e-12
    )


def test_a_two_device_run_prints_the_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert calibration.main(["--devices", "2", "--seed", "5"]) == 0
    out = capsys.readouterr().out
    assert "Calibration accuracy over 2 simulated devices" in out
    assert "FAILED" not in out
    values = {}
    for routine, key, metric in calibration.ROWS:
        line = next(
            ln for ln in out.splitlines() if metric in ln and (not routine or routine in ln)
        )
        cells = re.split(r"\s{2,}", line.strip())
        assert cells[-1] == "2/2", line
        values[key] = [float(c) if c != "-" else None for c in cells[-5:-1]]
    # ours mean, ours max, 2015 mean, 2015 max: the routines beat the report where it had a method
    for key in (
        "gyro_warm",
        "accel_offset",
        "accel_scale",
        "hard_iron",
        "soft_iron",
        "trim",
        "gyro_scale",
    ):
        ours_max, report_mean = values[key][1], values[key][2]
        assert ours_max < report_mean, key
    assert values["gyro_bias"][0] == values["gyro_bias"][2]  # same window, same mean
    assert values["accel_offset"][1] < 0.05 and values["hard_iron"][1] < 1.0
    assert values["compass_s"][2] is None
