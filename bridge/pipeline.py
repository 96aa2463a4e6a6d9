"""Wires the stages together: source -> frames -> units -> calibration -> estimator -> endpoint.

This is the only module that knows every stage. Each stage gets only the record types of
``bridge.records``; the pipeline moves them along, watches the link's health, and carries the
endpoint's requests (estimator reset) back to the estimator.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
from collections.abc import Callable

import numpy as np

from bridge.calibration.model import Calibrator
from bridge.calibration.store import CalibrationHistory
from bridge.clock import BridgeClock
from bridge.device_report import describe_device, device_warnings
from bridge.device_text import DeviceTextLimiter, TextOut
from bridge.estimate_guard import guarded_update
from bridge.fusion.interface import Estimator, create_estimator
from bridge.link_diagnosis import InputWatch, describe
from bridge.loop_timing import LoopTiming, frames_to_due
from bridge.mavlink.endpoint import MavlinkEndpoint
from bridge.pipeline_control import ControlPlane
from bridge.pipeline_stats import PipelineStats
from bridge.protocol.binary import encode_command
from bridge.protocol.decoder import FrameDecoder
from bridge.records import (
    DeviceInfo,
    DeviceText,
    Estimate,
    HostCommand,
    HostCommandType,
    ImuSample,
    LinkHealth,
    RawSample,
)
from bridge.settings import DEFAULT_PIPELINE_SETTINGS, PipelineSettings
from bridge.settings_store import SettingsStore
from bridge.sources.base import ByteSource, MinimumReads
from bridge.timebase import Timebase
from bridge.units import UnitConverter

log = logging.getLogger(__name__)

MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_NOTICE = 5
MAV_SEVERITY_INFO = 6
NOMINAL_RATE_HZ = 200.0
"""The rate the estimator is built for until the device's is known (the firmware's default)."""
TEXT_RATE_CHECK_SAMPLES = 200
"""Text format: how often (in samples) the measured rate is compared with the estimator's."""
TEXT_RATE_TOLERANCE = 0.05
"""Text format: relative departure of the measured rate that rebuilds the estimator."""
REPEAT_WARNING_S = 30.0
"""A fault that lasts (invalid samples, a non-finite estimate) is warned of at most this often."""
SNAPSHOT_MAX_AGE_S = 0.1
"""``last_estimate`` is at most this old (s of sample time) even when no message needs one."""


def _all_finite(values: np.ndarray) -> bool:
    """No NaN or infinity in ``values``: ``np.isfinite(values).all()`` for a three-vector,
    at a fifth of its cost (it runs twice per sample)."""
    return all(map(math.isfinite, values.ravel().tolist()))


class Pipeline:
    """Runs the bridge on one byte source until stopped or the duration is over."""

    def __init__(
        self,
        source: ByteSource,
        settings: PipelineSettings = DEFAULT_PIPELINE_SETTINGS,
        clock: Callable[[], float] | None = None,
        endpoint: MavlinkEndpoint | None = None,
        store: SettingsStore | None = None,
        estimate_sink: Callable[[ImuSample, Estimate], None] | None = None,
    ) -> None:
        """``store`` keeps parameter writes and calibrations between runs (config and
        calibration files); None keeps them in memory for this run. ``estimate_sink`` gets
        every calibrated sample with the estimate made from it, after the endpoint (a replay's
        CSV of estimates)."""
        self.settings = settings
        self.estimate_sink = estimate_sink
        self.clock = clock if clock is not None else BridgeClock()
        self.source = source
        self.decoder = FrameDecoder(settings.fmt)
        self.timebase = Timebase(settings.timebase)
        self.units = UnitConverter(settings.units)
        self.calibrator = Calibrator(settings.calibration)
        self.estimator_rate_hz = NOMINAL_RATE_HZ
        """The sample rate the estimator is built for: the device's, once known."""
        self._measured_rate_hz = math.nan
        self.estimator: Estimator = create_estimator(
            settings.estimator, rate_hz=self.estimator_rate_hz, settings=settings.estimator_settings
        )
        self.endpoint = endpoint or MavlinkEndpoint(settings.endpoint, clock=self.clock)
        if store is None:
            history = CalibrationHistory.fresh()
            if not settings.calibration.is_identity():
                history = history.applied(settings.calibration, "initial")
            store = SettingsStore.in_memory(settings, history)
        self.control = ControlPlane(self, store)
        self.stats = PipelineStats()
        self.info: DeviceInfo | None = None
        self.last_estimate: Estimate | None = None
        """The latest estimate built (for a message, or every ``SNAPSHOT_MAX_AGE_S``)."""
        self._snapshot_time_s = 0.0
        self._snapshot_s = -math.inf
        self._host_seq = 0
        self._last_info_request = -math.inf
        self._first_sample_wait = math.nan
        self._last_mag_s = -math.inf
        self._last_health_s = -math.inf
        self._lost_window_mark = 0
        self._received_mark = 0
        self._warned_no_info = False
        self._was_healthy = False
        self.texts = DeviceTextLimiter()
        """Rate limit and severity cap of the device's TEXT packets."""
        self.input_watch = InputWatch()
        """Says why, when bytes arrive and nothing decodes."""
        self._outage_since_s = math.nan
        """When the data stopped (link lost or silent), until it resumes."""
        self._clock_frozen = False
        self._restarts_seen = 0
        self._estimate_fault_s = -math.inf
        self._invalid_sample_s = -math.inf
        self._last_warned: dict[str, float] = {}
        self._recording = (False, True)
        s = settings
        self.timing = LoopTiming(s.read_hold_max_s, s.read_timeout_s, s.idle_read_timeout_s)
        self._minimum_reads = source if isinstance(source, MinimumReads) else None
        """The source, when its reads can wait for a number of bytes (a Linux tty)."""

    # -- lifecycle -------------------------------------------------------------------------

    def open(self) -> None:
        """Open the endpoint and the source; errors propagate with their clear messages."""
        self.endpoint.open()
        self.control.publish_parameters()
        self.source.open()
        self.stats.started_s = self.clock()
        self._request_info(force=True)

    def close(self) -> None:
        self.source.close()
        self.endpoint.close()

    def run(self, duration_s: float | None = None, stop: threading.Event | None = None) -> None:
        """Open, loop until ``duration_s`` has passed or ``stop`` is set, then close."""
        self.open()
        try:
            end = math.inf if duration_s is None else self.stats.started_s + duration_s
            while self.clock() < end and not (stop is not None and stop.is_set()):
                self.step()
                if getattr(self.source, "finished", False):
                    break  # a capture that has been replayed to its end
        finally:
            self.close()

    def step(self) -> None:
        """One turn of the loop: read what the device sent and process it; service MAVLink,
        the link's health and the device's texts when they are due (``bridge.loop_timing``:
        while no stream is due, bytes are left waiting so that one wake-up takes several
        frames; the sample a message carries is still processed as it arrives; with no sample
        for the link timeout, the loop waits and serves less often)."""
        endpoint = self.endpoint
        now, quiet_s = self.clock(), endpoint.quiet_until_s()
        idle = not self.receiving(now)
        if self.timing.serve_before_hold(now, quiet_s, idle):
            self._service(now)  # it may change the streams
            now, quiet_s = self.clock(), endpoint.quiet_until_s()
        clock_quiet_s = endpoint.quiet_until_s(sample_driven=False)
        waits = self._minimum_reads
        due_bytes = 0
        if waits is not None and waits.read_minimum_supported:
            due_bytes = self._bytes_to_due(quiet_s)
        timeout_s = self.timing.before_read(now, quiet_s, clock_quiet_s, idle, due_bytes)
        if waits is not None:
            waits.set_read_minimum(self.timing.read_minimum)
        data = self.source.read(timeout_s)
        now = self.clock()
        if data:
            self.process(data, now)
        if self.timing.service_due(now, bool(data), idle):
            self._service(now)

    def _bytes_to_due(self, quiet_s: float) -> int:
        """The bytes until the end of the binary SAMPLE frame a stream is due with (0 if not
        binary or not known), for a read that waits for them (``bridge.loop_timing``)."""
        timebase = self.timebase
        frames = frames_to_due(quiet_s, timebase.last_time_s, timebase.nominal_dt_s)
        return self.decoder.bytes_for_samples(frames)

    def _service(self, now: float) -> None:
        """The loop's fixed work: link events, MAVLink requests, INFO requests, device texts,
        input diagnosis, health and the clock-driven streams."""
        for event in self.source.drain_events():
            self._on_source_event(event.kind, event.message)
        for request in self.endpoint.poll():
            self.control.handle(request)
        if self.info is None and self.source.connected:
            self._request_info()
        for out in self.texts.poll(now):
            self._send_text(out)
        problem = self.input_watch.check(now)
        if problem is not None:
            self.warn(f"IMU input unusable ({problem.value}?): {describe(problem)}")
            self._report_health(now)
        if now - self._last_health_s >= self.settings.health_interval_s:
            self._report_health(now)
        self.endpoint.tick()

    # -- data path -------------------------------------------------------------------------

    def process(self, data: bytes, arrival_s: float) -> None:
        """Decode ``data`` and push every frame through the stages. The samples of one read
        share one arrival time: the timebase spreads those it stamps from arrival."""
        frames = self.decoder.feed(data, arrival_s)
        self.input_watch.observe(data, len(frames), arrival_s)
        samples = sum(type(frame) is RawSample for frame in frames)
        if samples:
            self.timebase.begin_batch(arrival_s, samples)
        for frame in frames:
            if isinstance(frame, RawSample):
                self._on_sample(frame)
            elif isinstance(frame, DeviceInfo):
                self._on_info(frame)
            elif isinstance(frame, DeviceText):
                self.stats.device_texts += 1
                for out in self.texts.offer(frame, arrival_s):
                    self._send_text(out)
        restarts = self.decoder.stats.device_restarts
        if restarts != self._restarts_seen:
            self._restarts_seen = restarts
            self.warn("IMU restarted (sequence and clock from 0)")

    def _send_text(self, out: TextOut) -> None:
        """A device text (or the summary of suppressed ones), logged and sent."""
        level = logging.ERROR if out.severity <= 3 else logging.WARNING
        log.log(level if out.severity <= 4 else logging.INFO, "device: %s", out.text)
        self.endpoint.statustext(out.severity, out.text[:150])

    def _on_sample(self, raw: RawSample) -> None:
        if self.info is None and raw.time_us is not None:
            # Binary data without INFO: the ranges are unknown, so scaling would be a guess.
            if math.isnan(self._first_sample_wait):
                self._first_sample_wait = raw.arrival_s
            if raw.arrival_s - self._first_sample_wait < self.settings.info_wait_s:
                self.stats.samples_before_info += 1
                return
            if not self._warned_no_info:
                self._warned_no_info = True
                self.warn("no INFO from the device: assuming +/-250 deg/s, +/-2 g, no ASA")
        time_s, dt_s = self.timebase.stamp(raw.time_us, raw.arrival_s, raw.lost_before)
        self._watch_clock()
        if not math.isnan(self._outage_since_s):
            out_s = raw.arrival_s - self._outage_since_s
            self._outage_since_s = math.nan
            log.info("IMU data resumed after %.1f s", out_s)
            self.endpoint.statustext(MAV_SEVERITY_NOTICE, f"IMU data resumed after {out_s:.1f} s")
        if raw.time_us is None and self.stats.samples == 0:
            self.endpoint.set_sample_rate(self.estimator_rate_hz)
        sample = self.units.convert(raw, time_s, dt_s)
        if self.control.calibrating:
            # The session sees the sample before the calibration in force (apply() replaces
            # the arrays of ``sample``; this copy keeps the originals).
            self.control.feed(dataclasses.replace(sample))
        sample = self.calibrator.apply(sample)
        if sample.mag_ut is not None:
            self._last_mag_s = raw.arrival_s
            self.stats.mag_samples += 1
        if raw.time_us is None and self.stats.samples % TEXT_RATE_CHECK_SAMPLES == 0:
            self._follow_measured_rate()
        if not (_all_finite(sample.gyro_rads) and _all_finite(sample.accel_mps2)):
            self.stats.samples_invalid += 1
            self.stats.last_sample_s = raw.arrival_s  # the device is not silent
            now = self.clock()
            first = now - self._invalid_sample_s >= self.settings.link_timeout_s
            self._invalid_sample_s = now
            self._warn_every("invalid", "IMU samples not finite: check the calibration")
            if first:
                self._report_health(now)
            return
        self._update_estimator(sample, dt_s)
        self.stats.samples += 1
        self.stats.last_sample_s = raw.arrival_s
        self._snapshot_time_s = time_s
        if self.estimate_sink is not None or time_s - self._snapshot_s >= SNAPSHOT_MAX_AGE_S:
            estimate = self._snapshot()
            self.endpoint.publish(sample, estimate)
            if self.estimate_sink is not None:
                self.estimate_sink(sample, estimate)
        else:
            # The snapshot is built only if a message due now needs it (most samples send
            # none at the default rates), at most once per sample.
            self.endpoint.publish(sample, self._snapshot, self.estimator.flags)

    def _snapshot(self) -> Estimate:
        """The estimate of the latest sample, kept as ``last_estimate``."""
        estimate = self.estimator.estimate(self._snapshot_time_s)
        self.last_estimate = estimate
        self._snapshot_s = self._snapshot_time_s
        return estimate

    def _update_estimator(self, sample: ImuSample, dt_s: float) -> None:
        """The estimator's update; a non-finite output resets it (``bridge.estimate_guard``),
        with a warning and AHRS unhealthy for a while."""
        if guarded_update(self.estimator, sample, dt_s):
            self.stats.estimate_resets += 1
            now = self.clock()
            first = now - self._estimate_fault_s >= self.settings.health_interval_s
            self._estimate_fault_s = now
            self._warn_every("estimate", "estimate became non-finite: estimator reset")
            if first:
                self._report_health(now)

    def _watch_clock(self) -> None:
        frozen = self.timebase.clock_frozen
        if frozen != self._clock_frozen:
            self._clock_frozen = frozen
            if frozen:
                self.warn("IMU clock frozen: stamping by arrival time")
                self._report_health(self.clock())
            else:
                log.info("IMU clock running again")
                self.endpoint.statustext(MAV_SEVERITY_NOTICE, "IMU clock running again")

    def _on_info(self, info: DeviceInfo) -> None:
        first = self.info is None
        self.info = info
        self.units.set_device_info(info)
        self.timebase.set_nominal_rate(info.rate_hz)
        self.endpoint.set_sample_rate(info.rate_hz)
        self.set_estimator_rate(float(info.rate_hz))
        text = describe_device(info)
        if first:
            log.info("device: %s", text)
            self.endpoint.statustext(MAV_SEVERITY_INFO, text)
        for warning in device_warnings(info):
            self.warn(warning)

    def set_estimator_rate(self, rate_hz: float) -> None:
        """Rebuild the estimator for ``rate_hz`` (Hz), carrying its state over, so attitude,
        bias and position survive a device that changes its rate."""
        if not rate_hz > 0 or rate_hz == self.estimator_rate_hz:
            return
        state = self.estimator.get_state()
        estimator = create_estimator(
            self.settings.estimator, rate_hz=rate_hz, settings=self.settings.estimator_settings
        )
        estimator.set_state(state)
        self.estimator, self.estimator_rate_hz = estimator, rate_hz
        log.info("estimator %s at %.6g Hz", self.settings.estimator, rate_hz)

    def _follow_measured_rate(self) -> None:
        """Text frames carry no rate: follow the rate measured from arrivals once it departs
        from the estimator's by more than ``TEXT_RATE_TOLERANCE`` and has settled (two checks in
        a row agree within 1 %), rounded to 1 Hz, so jitter does not rebuild it again and
        again."""
        measured_hz = 1.0 / self.timebase.nominal_dt_s
        previous_hz, self._measured_rate_hz = self._measured_rate_hz, measured_hz
        settled = abs(measured_hz - previous_hz) <= 0.01 * measured_hz
        off = abs(measured_hz - self.estimator_rate_hz) > TEXT_RATE_TOLERANCE * measured_hz
        if settled and off:
            self.set_estimator_rate(float(round(measured_hz)))
            self.endpoint.set_sample_rate(self.estimator_rate_hz)

    def reset_estimator(self, why: str = "reset requested") -> None:
        """The report's ``reset``: restart the estimator, zero position and initial heading."""
        self.estimator.reset()
        self.stats.resets += 1
        log.info("estimator reset (%s)", why)
        self.endpoint.statustext(MAV_SEVERITY_INFO, "Estimator reset")

    # -- link ------------------------------------------------------------------------------

    def _request_info(self, force: bool = False) -> None:
        now = self.clock()
        if self.settings.fmt == "text" or self.decoder.stats.format == "text":
            return
        if not force and now - self._last_info_request < self.settings.info_retry_s:
            return
        self._last_info_request = now
        self.send_command(HostCommand(HostCommandType.REQUEST_INFO))

    def send_command(self, command: HostCommand) -> None:
        self._host_seq = (self._host_seq + 1) & 0xFFFF
        self.source.write(encode_command(dataclasses.replace(command, seq=self._host_seq)))

    def _on_source_event(self, kind: str, message: str) -> None:
        if kind == "disconnected":
            self.stats.disconnects += 1
            if math.isnan(self._outage_since_s) and math.isfinite(self.stats.last_sample_s):
                self._outage_since_s = self.stats.last_sample_s
            self.warn(f"IMU link lost: {message}")
            self._report_health(self.clock())
        elif kind == "reconnected":
            log.info("IMU link back: %s", message)
            self.endpoint.statustext(MAV_SEVERITY_INFO, "IMU link restored")
            self.decoder.reset()
            self.timebase.reset()
            self.input_watch.restart()
            self.info = None
            self._first_sample_wait = math.nan
            self._request_info(force=True)

    def set_recording_health(self, present: bool, healthy: bool) -> None:
        """A recorder's state, reported as MAV_SYS_STATUS_LOGGING (present, enabled, health)."""
        self._recording = (present, healthy)

    def receiving(self, now: float) -> bool:
        """Connected, with a sample within ``link_timeout_s``; else the loop idles."""
        silent_s = now - self.stats.last_sample_s
        return self.source.connected and silent_s < self.settings.link_timeout_s

    def health(self, now: float) -> LinkHealth:
        """The link as SYS_STATUS reports it; ``reason`` names the first problem found."""
        s = self.settings
        receiving = self.receiving(now)
        mag_present = self.info.mag_present if self.info is not None else True
        mag_ok = receiving and now - self._last_mag_s < s.mag_timeout_s
        stats = self.decoder.stats
        lost = stats.samples_lost - self._lost_window_mark
        received = self.stats.samples - self._received_mark
        total = lost + received
        drop = 0 if total <= 0 else min(10000, round(10000 * lost / total))
        problem = self.input_watch.problem
        samples_ok = (
            not self.timebase.clock_frozen and now - self._invalid_sample_s >= s.link_timeout_s
        )
        estimate_ok = now - self._estimate_fault_s >= s.health_interval_s
        reason = ""
        if not self.source.connected:
            reason = "device disconnected"
        elif problem is not None:
            reason = f"unusable input: {problem.value}"
        elif not receiving:
            reason = "device silent"
        elif self.timebase.clock_frozen:
            reason = "device clock frozen"
        elif not samples_ok:
            reason = "calibrated samples not finite"
        elif not estimate_ok:
            reason = "estimate not finite"
        return LinkHealth(
            device_connected=receiving,
            gyro_healthy=receiving and samples_ok,
            accel_healthy=receiving and samples_ok,
            mag_present=mag_present,
            mag_healthy=mag_ok and samples_ok,
            ahrs_healthy=receiving and samples_ok and estimate_ok,
            errors_comm=stats.frames_corrupt,
            drop_rate_comm=drop,
            samples_lost=stats.samples_lost,
            link_interruptions=self.stats.disconnects + self.stats.silences,
            device_restarts=stats.device_restarts,
            mavlink_rejected=self.endpoint.stats.packets_rejected,
            logging_present=self._recording[0],
            logging_healthy=self._recording[1],
            reason=reason,
        )

    def _report_health(self, now: float) -> None:
        health = self.health(now)
        self.endpoint.set_health(health)
        self._last_health_s = now
        self._lost_window_mark = self.decoder.stats.samples_lost
        self._received_mark = self.stats.samples
        if self._was_healthy and not health.device_connected and self.source.connected:
            self.stats.silences += 1
            if math.isnan(self._outage_since_s):
                self._outage_since_s = self.stats.last_sample_s
            self.warn(f"IMU silent: no samples for {self.settings.link_timeout_s:.1f} s")
        self._was_healthy = health.device_connected

    def _warn_every(self, key: str, text: str) -> None:
        """``warn``, at most every ``REPEAT_WARNING_S`` for one ``key``."""
        now = self.clock()
        if now - self._last_warned.get(key, -math.inf) >= REPEAT_WARNING_S:
            self._last_warned[key] = now
            self.warn(text)

    def warn(self, text: str) -> None:
        """Log a warning and send it as STATUSTEXT."""
        log.warning("%s", text)
        self.endpoint.statustext(MAV_SEVERITY_WARNING, text)
