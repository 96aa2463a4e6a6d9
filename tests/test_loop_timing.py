"""``bridge.loop_timing``: the loop leaves the device's bytes waiting only while no stream is
due, never past the next stream or service, and the pipeline still takes every sample.

The unit tests drive ``LoopTiming`` with a recorded sleep; the end-to-end test runs the
pipeline on the simulated device at 1 kHz over a real pty, with a real pymavlink listener.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
import time
from pathlib import Path

import pytest
from bridge_harness import Listener, RunningBridge, free_udp_port

from bridge.clock import BridgeClock
from bridge.loop_timing import (
    DUE_FRAME_MARGIN,
    HOLD_LEAD_S,
    SERVICE_INTERVAL_S,
    SHARED_WAKE_S,
    LoopTiming,
    frames_to_due,
)
from bridge.mavlink.endpoint import EndpointSettings
from bridge.pipeline import Pipeline
from bridge.protocol.binary import SAMPLE_WIRE_LEN
from bridge.settings import PipelineSettings
from bridge.source_factory import SourceSettings, open_source
from bridge.sources.base import MAX_READ_MINIMUM
from bridge.sources.serial_port import SerialSettings, SerialSource


def timing(max_hold_s: float = 0.01) -> tuple[LoopTiming, list[float]]:
    slept: list[float] = []
    return LoopTiming(max_hold_s, read_timeout_s=0.01, sleep=slept.append), slept


def test_no_hold_before_the_first_service_or_when_holds_are_off() -> None:
    loop, slept = timing()
    assert loop.before_read(1.0, quiet_until_s=2.0) == 0.0  # the first service is due now
    off, off_slept = timing(max_hold_s=0.0)
    off.next_service_s = 1.5
    assert off.before_read(1.0, quiet_until_s=2.0) == 0.01  # waits on the device instead
    assert slept == [] and off_slept == []


def test_a_hold_ends_before_the_next_stream_and_the_next_service() -> None:
    loop, slept = timing(max_hold_s=0.05)
    loop.next_service_s = 1.0 + SERVICE_INTERVAL_S
    # A stream due in 4 ms: held until HOLD_LEAD_S before it, then the read takes all at once.
    assert loop.before_read(1.0, quiet_until_s=1.004) == 0.0
    assert math.isclose(slept[-1], 0.004 - HOLD_LEAD_S)
    # No stream due for long: held until the service.
    loop.before_read(1.0, quiet_until_s=math.inf)
    assert math.isclose(slept[-1], SERVICE_INTERVAL_S)
    assert loop.holds == 2


def test_no_hold_when_a_stream_is_due_now_or_unknown() -> None:
    loop, slept = timing()
    loop.next_service_s = 1.01
    inside_lead_s = 1.0 + HOLD_LEAD_S / 2
    assert loop.before_read(1.0, quiet_until_s=inside_lead_s) == 0.01  # read now
    assert loop.before_read(1.0, quiet_until_s=-math.inf) == 0.01  # every sample is due
    assert slept == [] and loop.holds == 0


def test_the_hold_is_capped() -> None:
    loop, slept = timing(max_hold_s=0.002)
    loop.next_service_s = 5.0
    loop.before_read(1.0, quiet_until_s=4.0)
    assert slept == [0.002]


def test_service_runs_when_due_or_after_an_empty_read() -> None:
    loop, _ = timing()
    loop.next_service_s = 1.0
    loop.before_read(0.999, quiet_until_s=-math.inf)  # read at once: no hold
    assert not loop.service_due(0.999, got_data=True)
    assert loop.service_due(1.0, got_data=True)
    assert math.isclose(loop.next_service_s, 1.0 + SERVICE_INTERVAL_S)
    # A read that brought nothing: the service runs (the device may be silent).
    assert loop.service_due(1.001, got_data=False)


def run_loop(
    seconds: float, rate_hz: float, stream_hz: float, byte_waits: bool = False
) -> tuple[int, int]:
    """The loop's timing against a device sending a 32-byte SAMPLE frame every 1 / ``rate_hz``
    s, with one sample-driven stream at ``stream_hz`` (due on the first sample stamped at or
    after its time), its reads waiting for the due frame's bytes if ``byte_waits``:
    (services, wake-ups), a wake-up being a hold's sleep or a read that had to wait."""
    now = 0.0
    slept: list[float] = []
    loop = LoopTiming(0.02, read_timeout_s=0.01, sleep=slept.append)
    period_s, interval_s = 1.0 / rate_hz, 1.0 / stream_hz
    next_frame, quiet, services, waits = 0, 0.0, 0, 0
    while now < seconds:
        if loop.serve_before_hold(now, quiet):
            services += 1
        last_s = (next_frame - 1) * period_s if next_frame else -math.inf
        due_bytes = frames_to_due(quiet, last_s, period_s) * SAMPLE_WIRE_LEN if byte_waits else 0
        wait_s = loop.before_read(now, quiet, bytes_to_due=due_bytes)
        now += sum(slept)
        slept.clear()
        # The frame whose arrival ends the read's wait: the next, or the one completing the
        # bytes it waits for.
        ends_wait = next_frame + loop.read_minimum // SAMPLE_WIRE_LEN - (loop.read_minimum > 1)
        if next_frame * period_s > now and wait_s > 0.0:
            waits += 1
            now = min(ends_wait * period_s, now + wait_s)
        got = False
        while next_frame * period_s <= now:
            got = True
            if next_frame * period_s >= quiet:
                quiet = (math.floor(next_frame * period_s / interval_s + 1e-9) + 1) * interval_s
            next_frame += 1
        if loop.service_due(now, got):
            services += 1
    return services, loop.holds + waits


def test_the_service_shares_the_wake_ups_of_the_samples_that_go_out() -> None:
    # 1 kHz with the default 50 Hz streams: a hold to just before each due sample and one wait
    # for it, and the 20 ms service in one of those wake-ups -- once per gap, not twice.
    services, wakeups = run_loop(1.0, 1000.0, 50.0)
    assert 49 <= services <= 52
    assert 99 <= wakeups <= 103
    services, wakeups = run_loop(1.0, 200.0, 50.0)
    assert 49 <= services <= 52
    assert 99 <= wakeups <= 103


def test_waiting_for_the_due_frames_bytes_halves_the_wake_ups_at_200_hz() -> None:
    # Four frames (128 bytes) to each due one: one wake-up per 20 ms, the service in it.
    services, wakeups = run_loop(1.0, 200.0, 50.0, byte_waits=True)
    assert 49 <= services <= 52
    assert 49 <= wakeups <= 52
    # Twenty frames (640 bytes) at 1 kHz are more than a read can wait for: holds as before.
    assert run_loop(1.0, 1000.0, 50.0, byte_waits=True) == run_loop(1.0, 1000.0, 50.0)


def test_a_read_waits_for_the_due_frames_bytes_instead_of_holding() -> None:
    loop, slept = timing(max_hold_s=0.02)
    loop.next_service_s = 1.02
    timeout_s = loop.before_read(1.0, quiet_until_s=1.018, bytes_to_due=128)
    assert slept == [] and loop.read_minimum == 128 and loop.byte_waits == 1
    # The service (due 2 ms after the frame) shares its wake-up; should the frame be late,
    # the wait ends a read timeout after its time.
    assert math.isclose(timeout_s, 0.018 + 0.01)
    # A service due well before the frame ends the wait at its time.
    loop.next_service_s = 1.005
    assert math.isclose(loop.before_read(1.0, 1.018, bytes_to_due=128), 0.005)
    # One falling due just before the frame (within SHARED_WAKE_S) waits for it.
    loop.next_service_s = 1.018 - SHARED_WAKE_S / 2
    assert math.isclose(loop.before_read(1.0, 1.018, bytes_to_due=128), 0.028)


def test_no_byte_wait_where_a_hold_would_not_be_or_the_bytes_are_too_many() -> None:
    loop, slept = timing(max_hold_s=0.02)
    loop.next_service_s = 1.02
    loop.before_read(1.0, quiet_until_s=1.018, bytes_to_due=MAX_READ_MINIMUM + 1)
    assert loop.read_minimum == 1 and len(slept) == 1  # a hold, as without byte waits
    loop.before_read(1.0, quiet_until_s=1.018, idle=True, bytes_to_due=128)
    assert loop.read_minimum == 1
    loop.before_read(1.0, quiet_until_s=1.0001, bytes_to_due=32)  # due now: plain read
    assert loop.read_minimum == 1
    off, _ = timing(max_hold_s=0.0)  # holds off: every frame as it comes
    off.next_service_s = 1.02
    off.before_read(1.0, quiet_until_s=1.018, bytes_to_due=128)
    assert off.read_minimum == 1 and off.byte_waits == 0 and loop.byte_waits == 0


def test_frames_to_due_counts_to_the_first_sample_at_or_after_the_due_time() -> None:
    assert frames_to_due(1.020, 1.000, 0.005) == 4
    assert frames_to_due(1.0197, 1.000, 0.005) == 4  # stamped 0.3 ms after the due time
    assert frames_to_due(1.0153, 1.000, 0.005) == 4  # the fourth is the first at or after
    # Within DUE_FRAME_MARGIN of a period past a stamp, that stamp counts: one early, never
    # one late.
    assert frames_to_due(1.015 + 0.005 * DUE_FRAME_MARGIN / 2, 1.000, 0.005) == 3
    assert frames_to_due(1.0001, 1.000, 0.005) == 1
    assert frames_to_due(0.9, 1.000, 0.005) == 1  # overdue: the next one
    for quiet in (math.inf, -math.inf, math.nan):
        assert frames_to_due(quiet, 1.0, 0.005) == 0
    assert frames_to_due(1.02, -math.inf, 0.005) == 0
    assert frames_to_due(1.02, 1.0, 0.0) == 0


def _run_on_the_simulated_device(tmp_path: Path, rate_hz: float) -> tuple[Pipeline, list[int]]:
    """The pipeline on the simulated device at ``rate_hz`` over a real pty until 100 ATTITUDE
    have reached a real pymavlink listener: the pipeline and their time_boot_ms."""
    clock = BridgeClock()
    opened = open_source(
        SourceSettings(sim="python", sim_rate_hz=rate_hz, sim_link_path=str(tmp_path / "imu")),
        clock,
    )
    listener = Listener()
    settings = PipelineSettings(
        endpoint=EndpointSettings(outputs=(f"udpout:127.0.0.1:{listener.port}",))
    )
    with opened:
        pipeline = Pipeline(opened.source, settings, clock=clock)
        bridge = RunningBridge(pipeline).start()
        try:
            got = listener.collect_until("100 ATTITUDE", lambda got: len(got.of("ATTITUDE")) >= 100)
        finally:
            bridge.stop()
            listener.close()
    assert pipeline.decoder.stats.frames_corrupt == 0
    assert pipeline.decoder.stats.samples_lost == 0
    return pipeline, [msg.time_boot_ms for msg in got.of("ATTITUDE")]


def test_at_1_khz_frames_wait_in_holds_and_every_sample_is_processed(tmp_path: Path) -> None:
    pipeline, stamps = _run_on_the_simulated_device(tmp_path, 1000.0)
    # Twenty frames to each due one are too many bytes to wait for: the loop holds. (A loop
    # that fell behind, a few frames from the due one, may wait for their bytes instead; the
    # steady state is checked without wall-clock timing in the loop simulation above.)
    assert pipeline.timing.holds > 0
    # ATTITUDE (50 Hz) still carries a sample every 20 ms of sample time, none skipped.
    steps = [b - a for a, b in itertools.pairwise(stamps)]
    assert all(18 <= step <= 22 for step in steps[5:]), steps


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VMIN in select is Linux's")
def test_at_200_hz_reads_wait_for_the_due_frame_and_every_sample_is_processed(
    tmp_path: Path,
) -> None:
    pipeline, stamps = _run_on_the_simulated_device(tmp_path, 200.0)
    assert pipeline.timing.byte_waits > 0
    # One ATTITUDE per 20 ms of sample time. At 5 ms a sample, a stamp that the time base
    # moves by a fraction of a millisecond as it settles can put the due time one sample
    # later (a 25 ms step, then a 15 ms one), with holds as with byte waits; never more.
    steps = [b - a for a, b in itertools.pairwise(stamps[5:])]
    assert all(15 <= step <= 25 for step in steps), steps
    assert abs(sum(steps) / len(steps) - 20.0) < 0.5


def test_a_clock_driven_stream_falling_due_wakes_the_loop_for_a_service() -> None:
    loop, slept = timing(max_hold_s=0.05)
    loop.next_service_s = 1.0 + SERVICE_INTERVAL_S
    # A clock-driven stream due in 3 ms, before the next service: the hold ends there.
    loop.before_read(1.0, quiet_until_s=math.inf, clock_quiet_until_s=1.003)
    assert math.isclose(slept[-1], 0.003)
    assert loop.service_due(1.003, got_data=True)
    # Without holds the read's wait ends there too.
    off, _ = timing(max_hold_s=0.0)
    off.next_service_s = 1.0 + SERVICE_INTERVAL_S
    assert math.isclose(off.before_read(1.0, math.inf, clock_quiet_until_s=1.003), 0.003)
    assert not off.service_due(1.002, got_data=True)
    assert off.service_due(1.003, got_data=True)


def test_a_service_due_within_the_coming_hold_runs_before_it() -> None:
    loop, slept = timing(max_hold_s=0.02)
    loop.next_service_s = 1.01
    # A stream due in 20 ms: the hold would be cut by the service at 10 ms, a wake-up of its
    # own; the loop is awake now, so the service runs now and the hold goes to the stream.
    assert loop.serve_before_hold(1.0, quiet_until_s=1.02)
    assert math.isclose(loop.next_service_s, 1.0 + SERVICE_INTERVAL_S)
    loop.before_read(1.0, quiet_until_s=1.02)
    assert len(slept) == 1 and math.isclose(slept[0], 0.02 - HOLD_LEAD_S)
    # Not now: the service falls due after the hold, no hold is coming, or holds are off.
    assert not loop.serve_before_hold(1.0, quiet_until_s=1.005)
    loop.next_service_s = 1.0001
    assert not loop.serve_before_hold(1.0, quiet_until_s=1.0 + HOLD_LEAD_S / 2)
    off, _ = timing(max_hold_s=0.0)
    off.next_service_s = 1.001
    assert not off.serve_before_hold(1.0, quiet_until_s=1.02)


def test_idle_the_read_waits_longer_and_the_fixed_work_runs_less_often() -> None:
    slept: list[float] = []
    loop = LoopTiming(0.02, read_timeout_s=0.01, idle_read_timeout_s=0.05, sleep=slept.append)
    loop.next_service_s = 1.0
    assert loop.service_due(1.0, got_data=False, idle=True)
    assert math.isclose(loop.next_service_s, 1.05)
    assert math.isclose(loop.before_read(1.0, quiet_until_s=-math.inf, idle=True), 0.05)
    # Not idle: the usual wait and interval.
    assert math.isclose(loop.before_read(1.0, quiet_until_s=-math.inf), 0.01)
    assert loop.service_due(1.001, got_data=False)
    assert math.isclose(loop.next_service_s, 1.001 + SERVICE_INTERVAL_S)
    # A clock-driven stream (HEARTBEAT) due sooner still ends the idle wait when it falls due.
    loop.service_due(2.0, got_data=False, idle=True)
    wait_s = loop.before_read(2.0, -math.inf, clock_quiet_until_s=2.03, idle=True)
    assert math.isclose(wait_s, 0.03)
    assert slept == []  # no hold with no sample coming
    # No ground station (a udpin output nobody talks to): no stream is ever due, and still no
    # hold, nor a service before one.
    loop.service_due(3.0, got_data=False, idle=True)
    assert not loop.serve_before_hold(3.04, math.inf, idle=True)
    assert math.isclose(loop.before_read(3.04, math.inf, idle=True), 0.01)
    assert loop.serve_before_hold(3.04, math.inf)  # not idle: the service shares the wake-up
    assert slept == []
    # An idle wait shorter than the usual service interval never shortens the interval.
    short = LoopTiming(0.02, read_timeout_s=0.01, idle_read_timeout_s=0.0, sleep=slept.append)
    assert short.service_due(1.0, got_data=False, idle=True)
    assert math.isclose(short.next_service_s, 1.0 + SERVICE_INTERVAL_S)
    assert short.before_read(1.0, -math.inf, idle=True) == 0.0


@pytest.mark.parametrize("ground_station", [True, False])
def test_a_silent_device_wakes_the_loop_about_20_times_a_second(ground_station: bool) -> None:
    """With a ground station (udpout) or none (a udpin output nobody has talked to, so no
    stream is ever due)."""
    master, slave = os.openpty()
    port = os.ttyname(slave)
    os.close(slave)
    listener = Listener()
    output = f"udpout:127.0.0.1:{listener.port}"
    if not ground_station:
        output = f"udpin:127.0.0.1:{free_udp_port()}"
    settings = PipelineSettings(endpoint=EndpointSettings(outputs=(output,)))
    pipeline = Pipeline(SerialSource(SerialSettings(port=port)), settings, clock=BridgeClock())
    services: list[float] = []
    serve = pipeline._service

    def counted(now: float) -> None:
        services.append(now)
        serve(now)

    pipeline._service = counted  # type: ignore[method-assign]
    bridge = RunningBridge(pipeline).start()
    try:
        # The link counts as silent after its timeout (0.5 s); look from then on.
        if ground_station:
            listener.collect_until("a HEARTBEAT", lambda got: bool(got.of("HEARTBEAT")))
        else:
            listener.collect(settings.link_timeout_s)
        assert not pipeline.receiving(pipeline.clock())
        start = time.monotonic()
        first = len(services)
        idle = listener.collect(2.0)
        served = len(services) - first
        elapsed_s = time.monotonic() - start
    finally:
        bridge.stop()
        listener.close()
        os.close(master)
    # The clock-driven streams go on while idle (1 Hz), to a ground station that is there.
    assert bool(idle.of("HEARTBEAT")) is ground_station
    # At most one service per idle wait (50 ms) and per HEARTBEAT, with room; a loaded machine
    # only makes fewer. Without the idle wait it would be about 100 a second.
    assert 1 <= served <= elapsed_s / settings.idle_read_timeout_s + 2 * elapsed_s + 5
