"""The magnetic field model against closed-form cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.sim.earth import DEFAULT_FIELD, GRAVITY_NED_MPS2, MagneticField


def test_default_field_is_denmark_like() -> None:
    b = DEFAULT_FIELD.ned_ut()
    assert np.linalg.norm(b) == pytest.approx(50.0)
    assert math.degrees(math.atan2(b[2], math.hypot(b[0], b[1]))) == pytest.approx(70.0)
    assert math.degrees(math.atan2(b[1], b[0])) == pytest.approx(4.0)  # east of true north
    assert DEFAULT_FIELD.horizontal_ut == pytest.approx(50.0 * math.cos(math.radians(70.0)))


@pytest.mark.parametrize(
    ("field", "expected"),
    [
        (MagneticField(40.0, 0.0, 0.0), (40.0, 0.0, 0.0)),
        (MagneticField(40.0, 90.0, 0.0), (0.0, 0.0, 40.0)),
        (MagneticField(40.0, -90.0, 0.0), (0.0, 0.0, -40.0)),
        (MagneticField(40.0, 0.0, 90.0), (0.0, 40.0, 0.0)),
        (MagneticField(40.0, 0.0, -90.0), (0.0, -40.0, 0.0)),
        (MagneticField(10.0, 60.0, 180.0), (-5.0, 0.0, 10.0 * math.sqrt(3) / 2)),
    ],
)
def test_field_closed_forms(field: MagneticField, expected: tuple[float, float, float]) -> None:
    np.testing.assert_allclose(field.ned_ut(), expected, atol=1e-12)


def test_gravity_points_down() -> None:
    assert GRAVITY_NED_MPS2 == (0.0, 0.0, 9.80665)


@pytest.mark.parametrize(
    "kwargs", [{"intensity_ut": -1.0}, {"inclination_deg": 91.0}, {"declination_deg": math.nan}]
)
def test_bad_field_is_rejected(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        MagneticField(**kwargs)
