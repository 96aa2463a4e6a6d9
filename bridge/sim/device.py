"""A simulated IMU device: a scenario sampled through the sensor model at the firmware's rate.

``SimulatedImu`` is what a simulated Arduino wraps: each ``next_sample()`` advances the clock by
one sample period and returns the ``RawSample`` the firmware would send (firmware ``micros()``
timestamp wrapping at 2^32, 16-bit sequence number, magnetometer fresh at 100 Hz) together with
the truth behind it. ``set_rate`` and ``set_ranges`` act like the firmware's host commands.

Thread safety: all methods take one lock, so a sampling thread and a command handler may call
them concurrently. ``next_seq()`` hands out numbers from the same counter ``next_sample`` uses, so
INFO packets and SAMPLE packets can share one sequence, as on the device.
"""

from __future__ import annotations

import math
import threading
from dataclasses import replace

from bridge.records import DeviceInfo, RawSample
from bridge.sim.motion import TruthState
from bridge.sim.scenarios import Scenario
from bridge.sim.sensor import Mpu9250Model

MAG_RATE_HZ = 100.0
"""AK8963 continuous mode 2 (CNTL1 0x16)."""
MAX_RATE_HZ = 1000.0
"""The MPU-9250's internal sample rate with the DLPF on: the highest the firmware can ask for."""


MIN_SET_RATE_HZ = 10
MAX_SET_RATE_HZ = 1000
"""SET_RATE range the firmware accepts (PROTOCOL.md, SET_RATE)."""


def produced_rate_hz(requested_hz: int) -> float:
    """The rate the MPU-9250 produces for a SET_RATE request: 1 kHz / (1 + SMPLRT_DIV) with
    SMPLRT_DIV = round(1000 / rate) - 1 (rounding half up, as the firmware's C ``round``)."""
    divider = int(1000.0 / requested_hz + 0.5) - 1
    return 1000.0 / (1 + divider)


def _check_rate(rate_hz: float) -> None:
    if not (math.isfinite(rate_hz) and 0 < rate_hz <= MAX_RATE_HZ):
        raise ValueError(f"sample rate must be in (0, {MAX_RATE_HZ:g}] Hz, got {rate_hz!r}")


class SimulatedImu:
    """Scenario + sensor model + firmware clock."""

    def __init__(
        self,
        scenario: Scenario,
        model: Mpu9250Model,
        rate_hz: float = 200.0,
        start_time_s: float = 0.0,
    ) -> None:
        _check_rate(rate_hz)
        if not (math.isfinite(start_time_s) and start_time_s >= 0):
            raise ValueError(f"start_time_s must be >= 0, got {start_time_s!r}")
        self._scenario = scenario
        self._model = model
        self._lock = threading.Lock()
        self._seq = 0
        self._rate_hz = rate_hz
        self._segment_start_s = start_time_s
        self._segment_index = 0
        self._mag_every = 1
        self._last_time_s: float | None = None
        self._apply_rate(rate_hz)

    def _apply_rate(self, rate_hz: float) -> None:
        """Start a new clock segment: the next sample comes one new period after the last one
        (t = start + n / rate keeps the timestamps exact instead of accumulating rounding)."""
        if self._last_time_s is not None:
            self._segment_start_s = self._last_time_s + 1.0 / rate_hz
        self._segment_index = 0
        self._rate_hz = rate_hz
        self._mag_every = max(1, round(rate_hz / MAG_RATE_HZ))
        self._model.info = replace(self._model.info, rate_hz=round(rate_hz))

    def _next_time_s(self) -> float:
        return self._segment_start_s + self._segment_index / self._rate_hz

    def _take_seq(self) -> int:
        seq = self._seq
        self._seq = (seq + 1) & 0xFFFF
        return seq

    @property
    def scenario(self) -> Scenario:
        return self._scenario

    @property
    def model(self) -> Mpu9250Model:
        return self._model

    @property
    def info(self) -> DeviceInfo:
        """The current configuration, as an INFO packet would report it."""
        return self._model.info

    @property
    def rate_hz(self) -> float:
        return self._rate_hz

    @property
    def time_s(self) -> float:
        """Scenario time of the next sample (for pacing a real-time loop)."""
        with self._lock:
            return self._next_time_s()

    def next_seq(self) -> int:
        """The next packet sequence number (16-bit, wraps), shared with ``next_sample``."""
        with self._lock:
            return self._take_seq()

    def next_sample(self) -> tuple[RawSample, TruthState]:
        """Advance one sample period: the raw sample the device sends and the truth behind it."""
        with self._lock:
            t = self._next_time_s()
            mag_due = self._segment_index % self._mag_every == 0
            self._segment_index += 1
            self._last_time_s = t
            truth = self._scenario.truth(t)
            raw = self._model.sample(
                truth,
                1.0 / self._rate_hz,
                mag_due,
                time_us=round(t * 1e6) & 0xFFFFFFFF,
                seq=self._take_seq(),
            )
            return raw, truth

    def set_rate(self, rate_hz: float) -> None:
        """Change the sample rate (SET_RATE): the next sample comes 1 / rate_hz after the last
        one, and the magnetometer is read on it. The MPU-9250 could only run at 1 kHz / (1 + n);
        the simulation takes any rate in (0, 1000] Hz as given (INFO reports it rounded)."""
        _check_rate(rate_hz)
        with self._lock:
            self._apply_rate(rate_hz)

    def set_ranges(self, gyro_fs_code: int, accel_fs_code: int, dlpf_cfg: int) -> None:
        """Change full-scale ranges and DLPF from the next sample on (SET_RANGES). Codes as in
        GYRO_CONFIG FS_SEL / ACCEL_CONFIG AFS_SEL (0..3) and CONFIG DLPF_CFG (0..7)."""
        with self._lock:
            self._model.set_ranges(gyro_fs_code, accel_fs_code, dlpf_cfg)
