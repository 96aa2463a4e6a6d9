"""Report eq. 3.1b/3.2 (tilt) and 3.3-3.5 (tilt-compensated heading) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.fusion.tilt import (
    magnetic_heading,
    pitch_from_accel,
    roll_from_accel,
    tilt_from_accel,
)

G = 9.80665
DIP_FIELD_NED = np.array([20.0, 0.0, 45.0])
"""uT: horizontal 20 uT north, 45 uT down (dip ~66 deg, a mid-latitude field)."""


def body_from_ned(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R^T for R = Rz(yaw) Ry(pitch) Rx(roll), built independently of the code under test."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return (rz @ ry @ rx).T


@pytest.mark.parametrize("theta_deg", [-89.0, -60.0, -10.0, 0.0, 5.0, 30.0, 75.0])
def test_pitch_nose_up(theta_deg: float) -> None:
    th = math.radians(theta_deg)
    f = (G * math.sin(th), 0.0, -G * math.cos(th))
    assert pitch_from_accel(f) == pytest.approx(th, abs=1e-14)
    assert tilt_from_accel(f)[1] == pytest.approx(th, abs=1e-14)
    # Upside down (roll 180) and nose up by theta: still pitch theta.
    assert pitch_from_accel((f[0], 0.0, -f[2])) == pytest.approx(th, abs=1e-14)


@pytest.mark.parametrize("phi_deg", [-179.0, -120.0, -45.0, -3.0, 0.0, 10.0, 90.0, 135.0, 180.0])
def test_roll_right_wing_down(phi_deg: float) -> None:
    phi = math.radians(phi_deg)
    f = (0.0, -G * math.sin(phi), -G * math.cos(phi))
    # f_x = 0: mu has no effect, every mu gives the exact roll.
    for mu in (0.0, 0.01, 0.5):
        assert roll_from_accel(f, mu) == pytest.approx(phi, abs=1e-14)
        assert tilt_from_accel(f, mu)[0] == pytest.approx(phi, abs=1e-14)


def test_roll_result_range_is_half_open() -> None:
    f = (0.0, 0.0, G)  # upside down
    assert roll_from_accel(f) == math.pi
    assert tilt_from_accel(f)[0] == math.pi
    assert roll_from_accel((0.0, -0.0, G)) == math.pi


def test_tilt_from_truth_attitude() -> None:
    rng = np.random.default_rng(10)
    for _ in range(200):
        roll = rng.uniform(-math.pi, math.pi)
        pitch = rng.uniform(-1.2, 1.2)
        f = body_from_ned(roll, pitch, rng.uniform(-3, 3)) @ np.array([0.0, 0.0, -G])
        assert pitch_from_accel(f) == pytest.approx(pitch, abs=1e-12)
        # mu = 0: the plain atan2 is exact.
        assert roll_from_accel(f, mu=0.0) == pytest.approx(roll, abs=1e-12)
        # mu = 0.01: closed form atan2(sin r cos p, sign * sqrt(cos^2 r cos^2 p + mu sin^2 p))
        cp, sp = math.cos(pitch), math.sin(pitch)
        expected = math.atan2(
            math.sin(roll) * cp,
            math.copysign(math.sqrt((math.cos(roll) * cp) ** 2 + 0.01 * sp**2), math.cos(roll)),
        )
        assert roll_from_accel(f, mu=0.01) == pytest.approx(expected, abs=1e-12)


def test_mu_zero_is_plain_atan2() -> None:
    rng = np.random.default_rng(11)
    for f in rng.normal(size=(100, 3)):
        assert roll_from_accel(f, mu=0.0) == pytest.approx(math.atan2(-f[1], -f[2]), abs=1e-15)


def test_singularity_nose_vertical() -> None:
    """The report's singular case, accelerometer along its y (forward) axis.

    Report axes (0, g, 0) are FRD (g, 0, 0) (see the tilt module docstring); FRD (0, g, 0), right
    wing up 90 deg, is regular and must give -90 deg.
    """
    assert roll_from_accel((G, 0.0, 0.0)) == 0.0
    assert roll_from_accel((-G, 0.0, 0.0)) == 0.0
    assert pitch_from_accel((G, 0.0, 0.0)) == pytest.approx(math.pi / 2)
    assert roll_from_accel((0.0, G, 0.0)) == pytest.approx(-math.pi / 2)
    assert roll_from_accel((0.0, G, 0.0), mu=0.0) == pytest.approx(-math.pi / 2)

    rng = np.random.default_rng(12)
    noise = rng.normal(0.0, 0.002 * G, size=(500, 2))  # 2 mg rms, the MPU-9250 at 41 Hz
    with_mu = [roll_from_accel((G, ny, -abs(nz)), mu=0.01) for ny, nz in noise]
    without = [roll_from_accel((G, ny, -abs(nz)), mu=0.0) for ny, nz in noise]
    # mu = 0.01 pins roll near 0: |roll| <= atan(|n_y| / (0.1 g)), under 5 deg here.
    assert max(abs(r) for r in with_mu) < math.radians(5.0)
    assert np.std(with_mu) < math.radians(1.5)
    # Without mu the same noise gives random angles over the whole half circle.
    assert max(without) - min(without) > math.radians(150.0)
    assert all(math.isfinite(r) for r in with_mu + without)


@pytest.mark.parametrize(
    "psi_deg", [-179.0, -135.0, -90.0, -30.0, 0.0, 1.0, 45.0, 90.0, 170.0, 180.0]
)
def test_heading_level(psi_deg: float) -> None:
    psi = math.radians(psi_deg)
    r = body_from_ned(0.0, 0.0, psi)
    m = r @ DIP_FIELD_NED
    f = r @ np.array([0.0, 0.0, -G])
    assert magnetic_heading(m, f) == pytest.approx(psi, abs=1e-13)


def test_heading_level_yaw_180_is_plus_pi() -> None:
    m = (-20.0, 0.0, 45.0)  # nose south: field points backwards
    assert magnetic_heading(m, (0.0, 0.0, -G)) == math.pi
    assert magnetic_heading((-20.0, -0.0, 45.0), (0.0, 0.0, -G)) == math.pi


def test_heading_tilted_is_yaw_exactly() -> None:
    rng = np.random.default_rng(13)
    for _ in range(300):
        roll = rng.uniform(-math.pi, math.pi)
        pitch = rng.uniform(-1.4, 1.4)
        yaw = rng.uniform(-math.pi, math.pi)
        r = body_from_ned(roll, pitch, yaw)
        m = r @ DIP_FIELD_NED
        f = r @ np.array([0.0, 0.0, -G])
        assert magnetic_heading(m, f) == pytest.approx(yaw, abs=1e-11)


def test_heading_independent_of_units() -> None:
    r = body_from_ned(0.3, -0.4, 2.0)
    m_ut = r @ DIP_FIELD_NED
    f = r @ np.array([0.0, 0.0, -G])
    reference = magnetic_heading(m_ut, f)
    assert reference == pytest.approx(2.0, abs=1e-12)
    for m_scale, f_scale in ((0.01, 1.0), (1 / 0.15, 1.0), (1.0, 1 / G), (1e-4, 16384 / G)):
        assert magnetic_heading(m_ut * m_scale, f * f_scale) == pytest.approx(reference, abs=1e-13)


def test_unnormalised_report_formula_would_be_wrong() -> None:
    """Why the vectors are normalised: with f in m/s^2 the report's raw atan2 is off at 45 deg."""
    psi = math.radians(45.0)
    r = body_from_ned(0.0, 0.0, psi)
    m, f = r @ DIP_FIELD_NED, r @ np.array([0.0, 0.0, -G])
    east = np.cross(m, f)
    north = np.cross(f, east)
    raw = math.atan2(east[0], north[0])
    assert raw == pytest.approx(math.atan(1.0 / G), abs=1e-12)  # 5.8 deg instead of 45
    assert magnetic_heading(m, f) == pytest.approx(psi, abs=1e-13)


def test_heading_undefined_cases_are_nan() -> None:
    f = (0.0, 0.0, -G)
    assert math.isnan(magnetic_heading((0.0, 0.0, 0.0), f))
    assert math.isnan(magnetic_heading((0.0, 0.0, 45.0), f))  # field along gravity (a pole)
    assert math.isnan(magnetic_heading((20.0, 0.0, 45.0), (0.0, 0.0, 0.0)))
    assert math.isnan(magnetic_heading((45.0, 0.0, -20.0), (G, 0.0, 0.0)))  # nose straight up
    assert math.isnan(magnetic_heading((math.nan, 0.0, 1.0), f))
