"""The ``Estimator`` contract, checked on every registered estimator (``ESTIMATORS``): a new one
is covered by being registered.

Input is seeded simulator data (``fusion_data``): a tumble, with the magnetometer (9D) and
without (6D). Outputs are compared exactly: the estimators are deterministic.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np
import pytest
from fusion_data import DT_S, RATE_HZ, Sample, simulated_samples

from bridge.fusion.interface import Estimator, create_estimator, estimator_names
from bridge.records import EstimatorFlags

N_SAMPLES = 1200
"""6 s at 200 Hz: dozens of corrections, the first compass readings, the start of motion."""


@pytest.fixture(scope="module")
def tumble() -> list[Sample]:
    return simulated_samples("tumble", 2 * N_SAMPLES * DT_S, seed=3)


@pytest.fixture(params=estimator_names())
def name(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def make(name: str) -> Estimator:
    return create_estimator(name, rate_hz=RATE_HZ)


def feed(
    est: Estimator, samples: Sequence[Sample], use_mag: bool = True, dts: Sequence[float] = ()
) -> list[tuple[np.ndarray, ...]]:
    """Run ``samples`` (with ``dts`` instead of the nominal dt where given); every output after
    every sample, the covariances and flags included."""
    out = []
    for i, (gyro, accel, mag) in enumerate(samples):
        est.update(gyro, accel, mag if use_mag else None, dts[i] if i < len(dts) else DT_S)
        out.append(outputs(est))
    return out


def outputs(est: Estimator) -> tuple[np.ndarray, ...]:
    e = est.estimate(0.0)
    covariances = (e.attitude_covariance, e.velocity_covariance, e.position_covariance)
    return (
        e.quaternion,
        e.euler_rad,
        e.rates_rads,
        e.velocity_mps,
        e.position_m,
        np.array([e.mag_heading_rad, int(e.flags)]),
        *(np.full(1, np.nan) if c is None else c for c in covariances),
    )


def assert_same_outputs(a: Sequence[tuple[np.ndarray, ...]], b: Sequence[tuple[np.ndarray, ...]]):
    assert len(a) == len(b)
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        for u, v in zip(x, y, strict=True):
            assert np.array_equal(u, v, equal_nan=True), f"outputs differ at sample {i}"


def assert_finite(est: Estimator) -> None:
    for value in (est.quaternion, est.euler, est.rates, est.velocity, est.position):
        assert np.isfinite(value).all()


def same(a: Any, b: Any, ignore: frozenset[str] = frozenset()) -> bool:
    """Deep equality of two state snapshots (dataclasses, arrays, containers; NaN == NaN),
    leaving out dataclass fields named in ``ignore``."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(
            same(getattr(a, f.name), getattr(b, f.name), ignore)
            for f in dataclasses.fields(a)
            if f.name not in ignore
        )
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, (list, tuple, deque)):
        return (
            type(a) is type(b)
            and len(a) == len(b)
            and all(same(x, y, ignore) for x, y in zip(a, b, strict=True))
        )
    if isinstance(a, dict):
        return (
            isinstance(b, dict)
            and a.keys() == b.keys()
            and all(same(a[k], b[k], ignore) for k in a)
        )
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def mutable_parts(x: Any) -> Iterator[object]:
    """Every mutable object inside a snapshot, the snapshot included."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        if not type(x).__dataclass_params__.frozen:  # type: ignore[attr-defined]
            yield x
        for f in dataclasses.fields(x):
            yield from mutable_parts(getattr(x, f.name))
    elif isinstance(x, (np.ndarray, list, deque, dict, set)):
        yield x
        items = x.values() if isinstance(x, dict) else () if isinstance(x, np.ndarray) else x
        for item in items:
            yield from mutable_parts(item)
    elif isinstance(x, tuple):
        for item in x:
            yield from mutable_parts(item)


def test_is_an_estimator_with_flags_and_counters(name: str, tumble: list[Sample]) -> None:
    est = make(name)
    assert isinstance(est, Estimator)
    assert est.name == name
    assert not est.flags & EstimatorFlags.INITIALISED
    feed(est, tumble[:10])
    assert isinstance(est.flags, EstimatorFlags)
    assert est.flags & EstimatorFlags.INITIALISED
    assert est.estimate(1.5).flags == est.flags
    counters = est.counters
    assert isinstance(counters, Mapping)
    assert counters["rejected_samples"] == 0 and counters["bad_dt"] == 0
    with pytest.raises(TypeError):
        counters["bad_dt"] = 7  # type: ignore[index]
    est.update(tumble[10][0], tumble[10][1], None, -1.0)
    assert counters["bad_dt"] == 0, "counters must be a copy, not a live view"
    assert est.counters["bad_dt"] == 1


@pytest.mark.parametrize("use_mag", [True, False], ids=["9D", "6D"])
def test_6d_and_9d_input(name: str, tumble: list[Sample], use_mag: bool) -> None:
    est = make(name)
    feed(est, tumble[:N_SAMPLES], use_mag)
    assert_finite(est)
    assert np.linalg.norm(est.quaternion) == pytest.approx(1.0, abs=1e-12)
    assert bool(est.flags & EstimatorFlags.HEADING_FROM_MAG) == use_mag
    assert math.isnan(est.mag_heading) != use_mag


def test_reset_forgets_everything_but_the_counters(name: str, tumble: list[Sample]) -> None:
    est = make(name)
    feed(est, tumble[N_SAMPLES:])
    est.update(tumble[0][0], tumble[0][1], None, math.nan)  # counted
    est.reset()
    assert est.flags == EstimatorFlags.NONE
    assert np.array_equal(est.quaternion, [1.0, 0.0, 0.0, 0.0])
    assert not est.position.any() and not est.velocity.any()
    assert est.counters["bad_dt"] == 1
    assert_same_outputs(feed(est, tumble[:300]), feed(make(name), tumble[:300]))


@pytest.mark.parametrize("bad_dt", [0.0, -0.005, math.nan, math.inf, -math.inf])
def test_bad_dt_is_counted_and_replaced_by_the_nominal_period(
    name: str, tumble: list[Sample], bad_dt: float
) -> None:
    est, ref = make(name), make(name)
    dts = [DT_S] * 200
    dts[0] = dts[57] = dts[58] = dts[199] = bad_dt  # at initialisation, mid-run, twice in a row
    got = feed(est, tumble[:200], dts=dts)
    assert est.counters["bad_dt"] == 4
    assert_finite(est)
    assert_same_outputs(got, feed(ref, tumble[:200]))


@pytest.mark.parametrize("which", ["gyro", "accel"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_sample_is_counted_and_changes_nothing(
    name: str, tumble: list[Sample], which: str, bad: float
) -> None:
    est, twin = make(name), make(name)
    feed(est, tumble[:400])
    feed(twin, tumble[:400])
    before, outputs_before = est.get_state(), outputs(est)
    gyro, accel, mag = (v if v is None else v.copy() for v in tumble[400])
    (gyro if which == "gyro" else accel)[1] = bad
    est.update(gyro, accel, mag, DT_S)
    assert est.counters["rejected_samples"] == 1
    assert_same_outputs([outputs(est)], [outputs_before])
    after = est.get_state()
    assert not same(after, before)  # the count is part of the state ...
    assert same(after, before, ignore=frozenset({"counters"}))  # ... and the only change
    # Carrying on, it is the estimator that never saw the sample.
    assert_same_outputs(feed(est, tumble[400:800]), feed(twin, tumble[400:800]))


def test_state_round_trip_replays_exactly(name: str, tumble: list[Sample]) -> None:
    est = make(name)
    feed(est, tumble[:N_SAMPLES])
    snapshot = est.get_state()
    kept = copy.deepcopy(snapshot)
    segment = tumble[N_SAMPLES:]
    first = feed(est, segment)
    assert same(snapshot, kept), "running on must not change a snapshot"
    assert not same(est.get_state(), snapshot)  # the run did move the state
    est.set_state(snapshot)
    assert_same_outputs(feed(est, segment), first)
    # The snapshot was copied in: it is still the state it was, and restores again, also into
    # a fresh estimator and after a trip through pickle (a replay may keep snapshots on disk).
    assert same(snapshot, kept)
    other = make(name)
    other.set_state(pickle.loads(pickle.dumps(snapshot)))
    assert_same_outputs(feed(other, segment), first)


def test_snapshots_share_nothing_mutable(name: str, tumble: list[Sample]) -> None:
    est = make(name)
    feed(est, tumble[:N_SAMPLES])
    a, b = est.get_state(), est.get_state()
    ids_a = {id(x) for x in mutable_parts(a)}
    shared = [x for x in mutable_parts(b) if id(x) in ids_a]
    assert not shared, f"two snapshots share {[type(x).__name__ for x in shared]}"
    assert same(a, b)


def test_set_state_refuses_another_estimators_state(name: str, tumble: list[Sample]) -> None:
    est = make(name)
    for other in estimator_names():
        if other != name:
            with pytest.raises(TypeError):
                est.set_state(make(other).get_state())
    with pytest.raises(TypeError):
        est.set_state(None)


def test_identical_input_gives_identical_output(name: str, tumble: list[Sample]) -> None:
    a, b = make(name), make(name)
    assert_same_outputs(feed(a, tumble), feed(b, tumble))
    assert dict(a.counters) == dict(b.counters)
    assert same(a.get_state(), b.get_state())
