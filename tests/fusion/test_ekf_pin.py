"""Pins the ``ekf``'s output on a fixed, seeded input, to about 12 significant digits.

The expected numbers were computed by the filter as it stood before its state was gathered into
``EkfState`` (the refactor was bit-for-bit identical). A change to the filter's numerics fails
here; if it is meant, re-pin and say why in the commit. If the input digest test fails too, the
simulator or units stage changed, not the filter: re-pin from the new input.
"""

from __future__ import annotations

import pytest
from fusion_data import DT_S, RATE_HZ, digest, simulated_samples

from bridge.fusion.ekf import EkfEstimator

SECONDS = 15.0
RTOL = 1e-12
ATOL = 1e-14
"""Absolute floor for components that are numerically zero (scale errors at rest are ~1e-7)."""

DIGESTS = {
    "tumble": "fcee0db29287e9bd7b60d4f17faa5e8335267c4fe1ca0e0a6bd2f320794215b6",
    "still": "b2e8ffd01e4680bec7039a29f779ffdfcdea97b26e330d6ebd523ec5f2f61237",
}
PINNED: dict[tuple[str, str], dict[str, tuple[float, ...]]] = {
    ("tumble", "9D"): {
        "quaternion": (
            6.637755340082e-02,
            -6.563482285887e-01,
            6.535495334693e-01,
            -3.710445128755e-01,
        ),
        "gyro_bias": (-1.383370395737e-02, 1.913750579780e-02, -1.053222938856e-02),
        "gyro_scale_error": (-5.020852708947e-03, 1.000203359290e-03, 9.583387161095e-03),
        "position": (1.610880960725e00, 1.971393010719e00, -9.868672707843e-03),
    },
    ("tumble", "6D"): {
        "quaternion": (
            2.226124794718e-01,
            -8.767418932986e-01,
            2.987524835345e-01,
            -3.041616183883e-01,
        ),
        "gyro_bias": (-1.383339349285e-02, 1.913709887243e-02, -1.053297640986e-02),
        "gyro_scale_error": (-5.080007721587e-03, 9.961638939183e-04, 9.557787071944e-03),
        "position": (-5.639908552752e-01, 2.475426625258e00, -9.865875738822e-03),
    },
    ("still", "9D"): {
        "quaternion": (
            9.504896689830e-01,
            3.022166716701e-02,
            -8.677585077701e-03,
            3.091613486637e-01,
        ),
        "gyro_bias": (-1.403365624557e-02, 1.922181578094e-02, -1.056896805783e-02),
        "gyro_scale_error": (-6.720947823371e-07, -1.996034320663e-06, -4.070092289882e-08),
        "position": (9.340292049475e-05, 4.881497119874e-05, 8.644875398848e-05),
    },
    ("still", "6D"): {
        "quaternion": (
            9.995054918236e-01,
            2.606164097894e-02,
            -1.759093125199e-02,
            3.490296916397e-04,
        ),
        "gyro_bias": (-1.403365683051e-02, 1.922181563030e-02, -1.056896800066e-02),
        "gyro_scale_error": (-6.775377020164e-07, -1.993584508150e-06, -4.065067543916e-08),
        "position": (1.045614696565e-04, -1.589510327244e-05, 8.644791117761e-05),
    },
}


@pytest.fixture(scope="module")
def inputs() -> dict[str, list]:
    return {scenario: simulated_samples(scenario, SECONDS) for scenario in DIGESTS}


def test_pinned_input_is_unchanged(inputs: dict[str, list]) -> None:
    for scenario, expected in DIGESTS.items():
        assert digest(inputs[scenario]) == expected, f"simulated {scenario!r} input changed"


@pytest.mark.parametrize(("scenario", "dims"), sorted(PINNED))
def test_ekf_output_is_pinned(inputs: dict[str, list], scenario: str, dims: str) -> None:
    est = EkfEstimator(rate_hz=RATE_HZ)
    for gyro, accel, mag in inputs[scenario]:
        est.update(gyro, accel, mag if dims == "9D" else None, DT_S)
    got = {
        "quaternion": est.quaternion,
        "gyro_bias": est.gyro_bias,
        "gyro_scale_error": est.gyro_scale_error,
        "position": est.position,
    }
    for name, expected in PINNED[(scenario, dims)].items():
        assert got[name].tolist() == pytest.approx(expected, rel=RTOL, abs=ATOL), name
