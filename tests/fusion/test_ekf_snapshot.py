"""The ``ekf``'s ``estimate()`` and ``flags``, built straight from the state, against the slow
obvious versions: the output properties one by one and the flag members or-ed together."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from bridge_harness import BROAD
from fusion_data import DT_S, RATE_HZ, simulated_samples

from bridge.fusion.base import assemble_estimate
from bridge.fusion.ekf import EkfEstimator
from bridge.offline_data import read_broad_npz
from bridge.records import Estimate, EstimatorFlags

ARRAY_FIELDS = (
    "quaternion",
    "euler_rad",
    "rates_rads",
    "velocity_mps",
    "position_m",
    "attitude_covariance",
    "velocity_covariance",
    "position_covariance",
)


def reference_estimate(est: EkfEstimator, time_s: float) -> Estimate:
    """The snapshot from the public properties, each computed afresh."""
    return assemble_estimate(
        est,
        time_s,
        attitude_covariance=est.attitude_covariance,
        velocity_covariance=est.velocity_covariance,
        position_covariance=est.position_covariance,
    )


def reference_flags(est: EkfEstimator) -> EstimatorFlags:
    st = est.get_state()
    f = EstimatorFlags.NONE
    if st.initialised:
        f |= EstimatorFlags.INITIALISED
    if st.heading_initialised and st.mag_seen:
        f |= EstimatorFlags.HEADING_FROM_MAG
    if est.at_rest:
        f |= EstimatorFlags.AT_REST
    if est.mag_disturbed:
        f |= EstimatorFlags.MAG_DISTURBED
    return f


def assert_same(got: Estimate, want: Estimate) -> None:
    """Bit for bit: the same floats, shapes, dtypes and flags."""
    for field in dataclasses.fields(Estimate):
        a, b = getattr(got, field.name), getattr(want, field.name)
        if field.name in ARRAY_FIELDS:
            assert a.dtype == b.dtype and a.shape == b.shape, field.name
            assert np.array_equal(a, b), field.name
        elif field.name == "mag_heading_rad":
            assert a == b or (a != a and b != b), field.name
        else:
            assert a == b, field.name
            assert type(a) is type(b), field.name


def test_estimate_and_flags_equal_the_properties_on_every_sample():
    samples = simulated_samples("tumble", 8.0)
    est = EkfEstimator(rate_hz=RATE_HZ)
    seen_flags = set()
    for i, (gyro, accel, mag) in enumerate(samples):
        est.update(gyro, accel, mag if i % 3 else None, DT_S)
        assert_same(est.estimate(i * DT_S), reference_estimate(est, i * DT_S))
        assert est.flags == reference_flags(est)
        seen_flags.add(est.flags)
    assert EstimatorFlags.AT_REST in {f & EstimatorFlags.AT_REST for f in seen_flags}
    assert len(seen_flags) >= 2


def test_snapshots_follow_reset_and_set_state_and_own_their_arrays():
    samples = simulated_samples("tumble", 4.0)
    est = EkfEstimator(rate_hz=RATE_HZ)
    for gyro, accel, mag in samples[:400]:
        est.update(gyro, accel, mag, DT_S)
    saved = est.get_state()
    first = est.estimate(1.0)
    first.attitude_covariance[0, 0] = -1.0  # a consumer writing to its copy changes nothing
    first.position_covariance[1, 1] = -1.0
    assert_same(est.estimate(1.0), reference_estimate(est, 1.0))
    for gyro, accel, mag in samples[400:]:
        est.update(gyro, accel, mag, DT_S)
    est.set_state(saved)
    assert_same(est.estimate(2.0), reference_estimate(est, 2.0))
    est.reset()
    assert_same(est.estimate(3.0), reference_estimate(est, 3.0))
    est.update(*samples[0], DT_S)  # initialises: tilt and heading covariance set
    assert_same(est.estimate(4.0), reference_estimate(est, 4.0))
    assert est.estimate(4.0).attitude_covariance[0, 0] > 0.0


@pytest.mark.skipif(not BROAD.is_dir(), reason=f"no BROAD data at {BROAD} (see bench/README.md)")
@pytest.mark.parametrize(
    "trial", ["07_undisturbed_fast_rotation_B", "29_disturbed_stationary_magnet_B"]
)
def test_estimate_equals_the_properties_on_broad_trials(trial: str):
    path = BROAD / f"{trial}.npz"
    if not path.exists():
        pytest.skip(f"{path.name} is not in {BROAD}")
    data = read_broad_npz(path)
    est = EkfEstimator(rate_hz=data.rate_hz)
    for i, s in enumerate(data.samples):
        est.update(s.gyro_rads, s.accel_mps2, s.mag_ut, s.dt_s)
        if i % 7 == 0:  # every correction phase and rest state, at a fraction of the cost
            assert_same(est.estimate(s.time_s), reference_estimate(est, s.time_s))
            assert est.flags == reference_flags(est)
