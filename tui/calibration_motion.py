"""What the device is doing now, from the bridge's IMU messages: still or moving, which of the
six positions it is in, how far it has turned about an axis. Pure; fed HIGHRES_IMU or
SCALED_IMU messages (``client.subscribe``), so a newcomer sees "on its LEFT side, still" before
pressing Next and the turn count grow while turning.

Readings are the bridge's calibrated body-frame values (FRD): accel m/s^2, gyro rad/s, field
uT. HIGHRES_IMU is preferred (SI floats); SCALED_IMU (mG, mrad/s, mgauss) when it is all there
is.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from tui.calibration_kinds import POSITION_UP, SIX_POSITIONS

STANDARD_GRAVITY_MPS2 = 9.80665
"""The ideal |a| of a still accelerometer (what the six-position fit scales to)."""
HIGHRES_MAG_BITS = 0b111 << 6
"""HIGHRES_IMU.fields_updated: the field's x, y and z are new."""
STILL_GYRO_RADS = math.radians(3.0)
"""Still: every reading of the window turns slower than this..."""
STILL_WINDOW_S = 0.5
"""...over this long."""
ROTATING_GYRO_RADS = math.radians(20.0)
"""Turning faster than this counts as "rotating" for the |m| spread."""
POSITION_TOLERANCE_DEG = 20.0
"""Within this of a position's "up" counts as in it (the bridge's own tolerance)."""


@dataclass(frozen=True)
class Reading:
    time_s: float
    accel_mps2: np.ndarray
    gyro_rads: np.ndarray
    mag_ut: np.ndarray | None


def reading(msg: Any) -> Reading | None:
    """A HIGHRES_IMU or SCALED_IMU message as SI values; None for anything else or garbage."""
    try:
        kind = msg.get_type()
        if kind == "HIGHRES_IMU":
            accel = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float)
            gyro = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float)
            mag = None
            if int(msg.fields_updated) & HIGHRES_MAG_BITS:
                mag = np.array([msg.xmag, msg.ymag, msg.zmag], dtype=float) * 100.0
            t = float(msg.time_usec) * 1e-6
        elif kind == "SCALED_IMU":
            accel = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float)
            accel *= STANDARD_GRAVITY_MPS2 / 1000.0
            gyro = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float) / 1000.0
            mag = np.array([msg.xmag, msg.ymag, msg.zmag], dtype=float) * 0.1
            if not mag.any():
                mag = None
            t = float(msg.time_boot_ms) * 1e-3
        else:
            return None
    except (AttributeError, TypeError, ValueError):
        return None
    if not (np.isfinite(accel).all() and np.isfinite(gyro).all() and math.isfinite(t)):
        return None
    if mag is not None and not np.isfinite(mag).all():
        mag = None
    return Reading(t, accel, gyro, mag)


def closest_position(accel: np.ndarray) -> tuple[int, float]:
    """(ACCELCAL_VEHICLE_POS, angle in degrees) of the position whose "up" is nearest to what
    the accelerometer reads."""
    norm = float(np.linalg.norm(accel))
    best, best_deg = SIX_POSITIONS[0], 180.0
    if norm == 0:
        return best, best_deg
    for position in SIX_POSITIONS:
        cos = float(np.dot(POSITION_UP[position], accel)) / norm
        deg = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
        if deg < best_deg:
            best, best_deg = position, deg
    return best, best_deg


class MotionWatch:
    """Still or moving over the last ``STILL_WINDOW_S``, and the position the device is in."""

    def __init__(self) -> None:
        self._window: deque[Reading] = deque()
        self.latest: Reading | None = None

    def add(self, r: Reading) -> None:
        if self.latest is not None and r.time_s < self.latest.time_s - 1.0:
            self._window.clear()  # the bridge restarted: its clock went back
        self.latest = r
        self._window.append(r)
        while self._window and r.time_s - self._window[0].time_s > STILL_WINDOW_S:
            self._window.popleft()

    @property
    def still(self) -> bool:
        w = self._window
        if len(w) < 3 or w[-1].time_s - w[0].time_s < 0.8 * STILL_WINDOW_S:
            return False
        return all(float(np.linalg.norm(r.gyro_rads)) < STILL_GYRO_RADS for r in w)

    @property
    def rotating(self) -> bool:
        r = self.latest
        return r is not None and float(np.linalg.norm(r.gyro_rads)) > ROTATING_GYRO_RADS

    def position(self) -> tuple[int, float] | None:
        """(position, degrees off it) from the window's mean accel; None before any reading."""
        if not self._window:
            return None
        mean = np.mean([r.accel_mps2 for r in self._window], axis=0)
        return closest_position(mean)

    def in_position(self, position: int) -> bool:
        found = self.position()
        return found is not None and found[0] == position and found[1] <= POSITION_TOLERANCE_DEG


class TurnCounter:
    """Full turns about one body axis since ``reset``, from the gyro (rad/s integrated over the
    readings' own timestamps). The bridge does not report the turn count, so the walkthrough
    counts itself what the person is doing."""

    MAX_GAP_S = 0.5
    """A longer gap between readings (lost messages) is not integrated over."""

    def __init__(self) -> None:
        self.axis = 0
        self.angle_rad = 0.0
        self._last_s: float | None = None

    def reset(self, axis: int) -> None:
        self.axis, self.angle_rad, self._last_s = axis, 0.0, None

    def add(self, r: Reading) -> None:
        if self._last_s is not None:
            dt = r.time_s - self._last_s
            if 0 < dt <= self.MAX_GAP_S:
                self.angle_rad += float(r.gyro_rads[self.axis]) * dt
        self._last_s = r.time_s

    @property
    def turns(self) -> float:
        """Full turns so far, either way round."""
        return abs(self.angle_rad) / (2.0 * math.pi)
