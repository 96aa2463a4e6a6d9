"""``outputs_finite``, the per-sample check that spares a full snapshot, against the estimate
guard's own test on the snapshot (``bridge.estimate_guard.finite``), for every estimator."""

from __future__ import annotations

import dataclasses
import math

import pytest
from bridge_harness import estimate_is_finite as finite
from fusion_data import DT_S, RATE_HZ, simulated_samples

from bridge.fusion.interface import Estimator, create_estimator, estimator_names

CORRUPTIONS = {
    "ekf": [
        lambda s: dataclasses.replace(s, quaternion=(math.nan, 0.0, 0.0, 0.0)),
        lambda s: dataclasses.replace(s, rates_rads=(0.0, math.inf, 0.0)),
        lambda s: dataclasses.replace(s, velocity_mps=[0.0, 0.0, -math.inf]),
        lambda s: dataclasses.replace(s, position_m=[math.nan, 0.0, 0.0]),
    ],
    "report2015": [
        lambda s: dataclasses.replace(s, roll_rad=math.nan),
        lambda s: dataclasses.replace(s, pitch_rad=math.inf),
        lambda s: dataclasses.replace(s, yaw_rad=-math.inf),
        lambda s: dataclasses.replace(s, rates_rads=(0.0, math.nan, 0.0)),
        lambda s: dataclasses.replace(s, velocity_mps=[math.inf, 0.0, 0.0]),
        lambda s: dataclasses.replace(s, position_m=[0.0, 0.0, math.nan]),
    ],
}


def snapshot_finite(est: Estimator) -> bool:
    """The guard's verdict: a snapshot that cannot even be built counts as not finite."""
    try:
        return finite(est.estimate(0.0))
    except (ValueError, ArithmeticError):
        return False


def test_every_estimator_has_its_corruptions_listed():
    assert sorted(CORRUPTIONS) == estimator_names()


@pytest.mark.parametrize("name", estimator_names())
def test_agrees_with_the_snapshot_on_every_sample_and_every_corruption(name: str):
    est = create_estimator(name, rate_hz=RATE_HZ)
    assert est.outputs_finite == snapshot_finite(est)
    for gyro, accel, mag in simulated_samples("tumble", 4.0, seed=1):
        est.update(gyro, accel, mag, DT_S)
        assert est.outputs_finite == snapshot_finite(est) == True  # noqa: E712
    good = est.get_state()
    for corrupt in CORRUPTIONS[name]:
        est.set_state(corrupt(good))
        assert est.outputs_finite == snapshot_finite(est) == False  # noqa: E712
