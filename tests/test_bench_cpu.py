"""bench/cpu.py runs end to end on short windows and prints a judged table.

The bridge runs as its own process on a real pty with a real UDP client. What is checked holds
at any machine speed: every frame written in the window comes back on a RAW_IMU, CPU and
latency are measured (positive, finite) and each figure carries a verdict; the figures are
never compared with their targets here (that is the benchmark's job).
"""

from __future__ import annotations

import math
from types import ModuleType

import pytest
from bench_loader import load_bench


def load_script() -> ModuleType:
    return load_bench("cpu")


def test_pty_measurement_carries_every_frame_and_is_judged() -> None:
    cpu = load_script()
    every = cpu.measure_pty(200.0, 1.0, every_sample=True)
    written = round((cpu.WARMUP_S + 1.0) * 200)
    assert every.frames == written
    assert every.matched == written
    assert len(every.latencies_s) >= 200
    assert all(math.isfinite(x) and x > 0 for x in every.latencies_s)
    assert every.cpu_percent > 0
    default = cpu.measure_pty(200.0, 1.0)
    # The default RAW_IMU rate (50 Hz) carries one sample in four; each is matched.
    assert default.frames == written
    assert 0 < default.matched < written
    assert len(default.latencies_s) > 0
    assert all(math.isfinite(x) and x > 0 for x in default.latencies_s)
    # The bridge sleeps between the frames it handles: at least once a second, and never more
    # often than it is handed a frame or serves its fixed work (every 20 ms) -- with room.
    assert 1 <= default.wakeups_per_s <= 200 + 50 + 100
    report = cpu.format_report([default, every], None)
    judged = [line for line in report.splitlines() if "<=" in line]
    assert len(judged) == 3, "only the run at the default rates is judged"
    assert all(line.rstrip().endswith(("met", "MISSED")) for line in judged)
    assert f"{written}/{written}" in report
    assert report.count("context switches of the bridge a second") == 2


def test_floor_sends_back_every_due_frame_and_is_not_judged() -> None:
    floor = load_bench("cpu_floor")
    cpu = load_script()
    measured = floor.measure_floor(200.0, 1.0)
    written = round((floor.WARMUP_S + 1.0) * 200)
    assert measured.frames == written
    # One frame in four is due at the default 50 Hz: each comes back, byte for byte.
    assert measured.echoed == written // 4
    assert measured.unmatched == 0
    assert len(measured.latencies_s) > 0
    assert all(math.isfinite(x) and x > 0 for x in measured.latencies_s)
    # /proc counts CPU in 10 ms ticks: the floor's share of a 1 s window may round to none.
    assert 0.0 <= measured.cpu_percent < 100.0
    assert measured.wakeups_per_s >= 1
    report = cpu.format_report([], None, [measured])
    assert "floor: the bridge's waits, no work, 200 Hz: CPU" in report
    assert not [line for line in report.splitlines() if line.rstrip().endswith(("met", "MISSED"))]


def test_ablation_skips_the_ekf_updates_after_the_first_sample_and_can_be_undone() -> None:
    ablation = load_bench("cpu_ablation")
    from bridge.fusion.ekf import EkfEstimator

    turning = ([0.0, 0.0, 1.0], [0.0, 0.0, -9.80665], None, 0.01)  # 1 rad/s about down, level
    restore = ablation.skip_ekf_updates()
    try:
        ekf = EkfEstimator(100.0)
        ekf.update(*turning)  # the first sample initialises, as for a user
        first = ekf.quaternion.copy()
        for _ in range(50):
            ekf.update(*turning)
        assert (ekf.quaternion == first).all(), "no update ran after the first sample"
    finally:
        restore()
    for _ in range(50):
        ekf.update(*turning)
    turned = 2.0 * math.atan2(abs(float(ekf.quaternion[3])), abs(float(ekf.quaternion[0])))
    assert turned > 0.4, "the real update is back: half a second at 1 rad/s turns it"


@pytest.mark.parametrize(
    ("kind", "name"), [("ekf", "ekf updates skipped"), ("due-only", "due samples only")]
)
def test_ablated_bridge_runs_on_the_pty_and_is_not_judged(kind: str, name: str) -> None:
    cpu = load_script()
    ablated = cpu.measure_pty(200.0, 1.0, ablation=kind)
    written = round((cpu.WARMUP_S + 1.0) * 200)
    assert ablated.frames == written
    assert 0 < ablated.matched < written  # the default RAW_IMU rate carries one in four
    assert len(ablated.latencies_s) > 0
    report = cpu.format_report([ablated], None)
    assert f"ablation: {name}, pty at 200 Hz: CPU" in report
    assert not [line for line in report.splitlines() if line.rstrip().endswith(("met", "MISSED"))]


def test_the_due_only_ablation_processes_just_the_samples_a_message_goes_out_with() -> None:
    """On the pipeline fed from memory at 1 kHz: every sample counted and stamped, the
    estimator updated only for the 50 Hz ones the default streams go out with (stepping over
    the skipped time, so its corrections keep their rate), and put back afterwards."""
    ablation = load_bench("cpu_ablation")
    throughput = load_bench("throughput")
    from bridge.pipeline import Pipeline

    real = Pipeline._on_sample
    restore = ablation.process_due_samples_only()
    try:
        dts, samples = _run_counting_updates(throughput, samples=2000)
    finally:
        restore()
    assert Pipeline._on_sample is real
    assert samples == 2000
    assert 95 <= len(dts) <= 105  # 2 s of the 50 Hz streams
    assert math.isclose(sum(dts), 1.999, rel_tol=0.02)  # the whole run but its first sample
    # Put back: every sample reaches the estimator again.
    assert len(_run_counting_updates(throughput, samples=200)[0]) >= 199


def _run_counting_updates(throughput: ModuleType, samples: int) -> tuple[list[float], int]:
    """``samples`` frames of the simulated device at 1 kHz through a pipeline fed from memory
    (``bench/throughput.py``'s), one frame per read: (the dt of each estimator update, the
    samples the pipeline counted)."""
    from bridge.fusion import DEFAULT_ESTIMATOR
    from bridge.pipeline import Pipeline

    clock = throughput.SampleClock()
    source = throughput.FrameReads(throughput.loop_frames(samples), clock)
    settings = throughput.pipeline_settings(DEFAULT_ESTIMATOR, throughput.free_udp_port())
    pipeline = Pipeline(source, settings, clock=clock)
    estimator_class = type(pipeline.estimator)  # INFO replaces the instance, at the device rate
    dts: list[float] = []
    real_update = estimator_class.update

    def counted(self: object, gyro: object, accel: object, mag: object, dt: float) -> None:
        dts.append(dt)
        real_update(self, gyro, accel, mag, dt)

    estimator_class.update = counted
    pipeline.endpoint.open()
    try:
        while not source.finished:
            pipeline.process(source.read(0.0), clock.now_s)
    finally:
        pipeline.endpoint.close()
        estimator_class.update = real_update
    return dts, pipeline.stats.samples
