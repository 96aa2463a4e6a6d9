"""Streaming adapters for the estimators a user might pick instead of ours, and for ours.

Every adapter has one shape: built by ``make(name, rate_hz, use_mag)`` (ours by ``make_ours``),
fed one sample at a time with ``update(gyr_rads, acc_mps2, mag_ut_or_None)`` in SI units, read
with ``quat_enu()`` -> (w, x, y, z) rotating sensor (body) vectors into an ENU earth frame.
``run(gyr, acc, mag)`` streams whole arrays the same way in a tight loop and times only that loop
(unit conversions a peer needs are done on the arrays before it), so the time per sample is the
peer's own streaming cost plus a bare Python loop.

The peers, as their users would set them up:

- ``vqf``: VQF (``vqf.VQF``, C++), default parameters; ``getQuat9D`` / ``getQuat6D``. ENU.
- ``vqf-basic``: ``vqf.BasicVQF``, the same without bias estimation and disturbance rejection. ENU.
- ``fusion``: x-io Fusion (``imufusion``, C) with the settings of its README example: gain 0.5,
  gyroscope range 2000 deg/s, acceleration and magnetic rejection 10 deg, a 5 s rejection timeout
  (imufusion 1.3's ``rejection_timeout`` in seconds; older releases took the same 5 s as
  ``recovery_trigger_period = 5 * rate`` samples), plus its gyroscope bias (offset) correction
  (``imufusion.Bias``, default 3 deg/s stationary threshold for 3 s). It wants deg/s and g.
  ENU; imufusion 1.3.3 ignores ``convention`` when given to the ``AhrsSettings`` constructor
  (the result is NWU), so it is set on the attribute after construction.
- ``madgwick``: ``ahrs.filters.Madgwick`` (pure Python), ``updateMARG`` / ``updateIMU`` per
  sample. Its gain is fixed at construction, so it is passed explicitly: 0.041 for MARG and 0.033
  for IMU, the package's documented defaults (Madgwick's paper). Its earth frame is NWU (gravity
  reference +z, magnetic reference in the x-z plane): ``q_enu = Rz(+90 deg) * q_nwu``.
- ``mahony``: ``ahrs.filters.Mahony`` (pure Python), its defaults k_P = 1, k_I = 0.3 (k_I must not
  be 0 in its constructor). Its earth frame is ENU: the magnetic reference is (0, |h_xy|, h_z),
  magnetic north along +y.

Madgwick and Mahony keep no attitude of their own (the caller passes the previous quaternion in),
and Madgwick's small gain takes minutes to pull in a start from the identity; as the BROAD authors
do in their own example code, both start from the attitude of the first sample (accelerometer and
magnetometer, or the accelerometer alone with heading 0 without a magnetometer). VQF and Fusion
initialise themselves.

Magnetometer samples: ``mag`` rows may be NaN (no fresh reading, as from an AK8963 at 100 Hz
against 200 Hz samples). Our estimators then get ``None``, as in the bridge. The peers get the last
fresh reading again (sample and hold, what their users do with a slower magnetometer); before the
first fresh reading they run without a magnetometer.

All earth frames here reference magnetic north, as the peers do; the caller rotates for
declination when its truth references true north.
"""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from bench.broad import Q_NED2ENU, quat_multiply, yaw_quaternion
from bridge.fusion import create_estimator
from bridge.records import STANDARD_GRAVITY_MPS2

INSTALL_HINT = "(not installed: pip install '.[bench]')"

PEER_PACKAGES: dict[str, str] = {
    "vqf": "vqf",
    "vqf-basic": "vqf",
    "fusion": "imufusion",
    "madgwick": "ahrs",
    "mahony": "ahrs",
}
"""Peer name -> the package it needs (all listed in pyproject's ``bench`` extra)."""

PEER_NAMES: tuple[str, ...] = tuple(PEER_PACKAGES)

MADGWICK_GAIN_MARG = 0.041
MADGWICK_GAIN_IMU = 0.033
MAHONY_K_P = 1.0
MAHONY_K_I = 0.3
FUSION_GAIN = 0.5
FUSION_GYROSCOPE_RANGE_DPS = 2000.0
FUSION_ACCELERATION_REJECTION_DEG = 10.0
FUSION_MAGNETIC_REJECTION_DEG = 10.0
FUSION_REJECTION_TIMEOUT_S = 5.0
FUSION_BIAS_THRESHOLD_DPS = 3.0
FUSION_BIAS_PERIOD_S = 3.0

_Q_NWU2ENU = yaw_quaternion(0.5 * math.pi)
"""NWU -> ENU: north (NWU x) becomes ENU y, a +90 deg turn about up."""


class PeerUnavailable(ImportError):
    """The package a peer needs is not installed."""


@dataclass(frozen=True)
class StreamResult:
    quat_enu: np.ndarray
    """(N, 4) w, x, y, z after each sample, sensor -> ENU (magnetic north for the peers)."""
    elapsed_s: float
    """Time of the per-sample loop (update + reading the quaternion), perf_counter seconds."""
    position_ned_m: np.ndarray | None = None
    """(N, 3) NED position after each sample, for estimators that have one (when asked)."""


class Streaming(Protocol):
    name: str

    def update(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> None:
        """One sample: rad/s, m/s^2 (specific force), uT or None (no fresh reading)."""

    def quat_enu(self) -> np.ndarray:
        """(w, x, y, z), sensor -> ENU."""

    def run(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> StreamResult: ...


def missing(name: str) -> str | None:
    """None when peer ``name`` can run, else the install hint."""
    if name not in PEER_PACKAGES:
        raise ValueError(f"unknown peer {name!r}; expected one of: {', '.join(PEER_NAMES)}")
    try:
        importlib.import_module(PEER_PACKAGES[name])
    except ImportError:
        return INSTALL_HINT
    return None


def _import(name: str) -> Any:
    hint = missing(name)
    if hint is not None:
        raise PeerUnavailable(f"{name} {hint}")
    return importlib.import_module(PEER_PACKAGES[name])


# --- helpers -------------------------------------------------------------------------------------


def _rows(a: np.ndarray, width: int, label: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"{label} must have shape (N, {width}), got {a.shape}")
    return a


def held_mag_rows(mag: np.ndarray | None, n: int) -> list[np.ndarray | None]:
    """Per sample the latest fresh magnetometer row (sample and hold), None before the first one
    or for every sample when ``mag`` is None. NaN rows are "no fresh reading"."""
    if mag is None:
        return [None] * n
    mag = _rows(mag, 3, "mag")
    out: list[np.ndarray | None] = []
    last: np.ndarray | None = None
    fresh = np.isfinite(mag).all(axis=1)
    for i in range(n):
        if fresh[i]:
            last = mag[i]
        out.append(last)
    return out


def fresh_mag_rows(mag: np.ndarray | None, n: int) -> list[np.ndarray | None]:
    """Per sample the magnetometer row, or None where it is NaN (or everywhere without ``mag``)."""
    if mag is None:
        return [None] * n
    mag = _rows(mag, 3, "mag")
    fresh = np.isfinite(mag).all(axis=1)
    return [mag[i] if fresh[i] else None for i in range(n)]


def _quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation matrix (Shepperd's method, stable for every angle)."""
    m = np.asarray(r, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    out /= np.linalg.norm(out)
    return out if out[0] >= 0.0 else -out


def initial_quaternion(acc: np.ndarray, mag: np.ndarray | None, earth: str) -> np.ndarray:
    """The sensor -> earth attitude one sample gives: up from the specific force, magnetic north
    from the horizontal part of the field (heading 0 without ``mag``). ``earth``: "ENU" or "NWU".
    """
    up = np.asarray(acc, dtype=float)
    up = up / np.linalg.norm(up)
    if mag is not None:
        north = np.asarray(mag, dtype=float) - np.dot(mag, up) * up
    else:
        # Heading 0: the sensor axis that lies most nearly horizontal, as north.
        axis = np.eye(3)[int(np.argmin(np.abs(up)))]
        north = axis - np.dot(axis, up) * up
    north = north / np.linalg.norm(north)
    if earth == "ENU":
        rows = (np.cross(north, up), north, up)
    elif earth == "NWU":
        rows = (north, np.cross(up, north), up)
    else:
        raise ValueError(f"earth frame must be 'ENU' or 'NWU', got {earth!r}")
    # Rows: the earth axes in sensor coordinates, so v_earth = R @ v_sensor.
    return _quat_from_matrix(np.array(rows))


def _finish(quats: list[Any], to_enu: np.ndarray | None, elapsed: float) -> StreamResult:
    q = np.array(quats, dtype=float).reshape(-1, 4)
    if to_enu is not None:
        q = quat_multiply(to_enu, q)
    return StreamResult(q, elapsed)


# --- the peers -----------------------------------------------------------------------------------


class VqfPeer:
    """VQF (full) or BasicVQF; both already report sensor -> ENU."""

    def __init__(self, rate_hz: float, use_mag: bool, basic: bool = False) -> None:
        vqf = _import("vqf-basic" if basic else "vqf")
        self.name = "vqf-basic" if basic else "vqf"
        self.use_mag = use_mag
        self._filter = (vqf.BasicVQF if basic else vqf.VQF)(1.0 / rate_hz)

    def update(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> None:
        g = np.ascontiguousarray(gyr, dtype=float)
        a = np.ascontiguousarray(acc, dtype=float)
        if self.use_mag and mag is not None:
            self._filter.update(g, a, np.ascontiguousarray(mag, dtype=float))
        else:
            self._filter.update(g, a)

    def quat_enu(self) -> np.ndarray:
        f = self._filter
        return np.asarray(f.getQuat9D() if self.use_mag else f.getQuat6D(), dtype=float)

    def run(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> StreamResult:
        g_rows, a_rows = _rows(gyr, 3, "gyr"), _rows(acc, 3, "acc")
        n = len(g_rows)
        f = self._filter
        update = f.update
        out: list[Any] = []
        append = out.append
        if self.use_mag:
            m_rows = held_mag_rows(mag, n)
            read = f.getQuat9D
            t0 = time.perf_counter()
            for g, a, m in zip(g_rows, a_rows, m_rows, strict=True):
                update(g, a, m)
                append(read())
        else:
            read = f.getQuat6D
            t0 = time.perf_counter()
            for g, a in zip(g_rows, a_rows, strict=True):
                update(g, a)
                append(read())
        return _finish(out, None, time.perf_counter() - t0)


class FusionPeer:
    """x-io Fusion AHRS + gyroscope bias correction, README-example settings, ENU."""

    name = "fusion"

    def __init__(self, rate_hz: float, use_mag: bool) -> None:
        imufusion = _import("fusion")
        self.use_mag = use_mag
        settings = imufusion.AhrsSettings(
            sample_rate=rate_hz,
            gain=FUSION_GAIN,
            gyroscope_range=FUSION_GYROSCOPE_RANGE_DPS,
            acceleration_rejection=FUSION_ACCELERATION_REJECTION_DEG,
            magnetic_rejection=FUSION_MAGNETIC_REJECTION_DEG,
            rejection_timeout=FUSION_REJECTION_TIMEOUT_S,
        )
        # imufusion 1.3.3 drops a convention passed to the constructor: set the attribute.
        settings.convention = imufusion.CONVENTION_ENU
        if settings.convention != imufusion.CONVENTION_ENU:
            raise RuntimeError("imufusion did not accept the ENU convention")
        self._ahrs = imufusion.Ahrs()
        self._ahrs.set_settings(settings)
        self._ahrs.set_sample_period(1.0 / rate_hz)
        self._bias = imufusion.Bias()
        self._bias.set_settings(
            imufusion.BiasSettings(
                sample_rate=rate_hz,
                stationary_threshold=FUSION_BIAS_THRESHOLD_DPS,
                stationary_period=FUSION_BIAS_PERIOD_S,
            )
        )

    def update(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> None:
        g = self._bias.update(np.degrees(np.asarray(gyr, dtype=float)))
        a = np.asarray(acc, dtype=float) / STANDARD_GRAVITY_MPS2
        if self.use_mag and mag is not None:
            self._ahrs.update(g, a, np.asarray(mag, dtype=float))
        else:
            self._ahrs.update_no_magnetometer(g, a)

    def quat_enu(self) -> np.ndarray:
        return np.asarray(self._ahrs.get_quaternion(), dtype=float)

    def run(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> StreamResult:
        g_rows = np.degrees(_rows(gyr, 3, "gyr"))
        a_rows = _rows(acc, 3, "acc") / STANDARD_GRAVITY_MPS2
        n = len(g_rows)
        m_rows = held_mag_rows(mag if self.use_mag else None, n)
        ahrs = self._ahrs
        bias = self._bias.update
        update, update_6d, read = ahrs.update, ahrs.update_no_magnetometer, ahrs.get_quaternion
        out: list[Any] = []
        append = out.append
        t0 = time.perf_counter()
        for g, a, m in zip(g_rows, a_rows, m_rows, strict=True):
            if m is None:
                update_6d(bias(g), a)
            else:
                update(bias(g), a, m)
            append(read())
        return _finish(out, None, time.perf_counter() - t0)


class AhrsPeer:
    """ahrs.filters Madgwick (NWU) or Mahony (ENU), per sample, from the first sample's attitude."""

    def __init__(self, name: str, rate_hz: float, use_mag: bool) -> None:
        ahrs = _import(name)
        self.name = name
        self.use_mag = use_mag
        self._dt = 1.0 / rate_hz
        if name == "madgwick":
            gain = MADGWICK_GAIN_MARG if use_mag else MADGWICK_GAIN_IMU
            self._filter = ahrs.filters.Madgwick(frequency=rate_hz, gain=gain)
            self._earth = "NWU"
            self._to_enu: np.ndarray | None = _Q_NWU2ENU
        elif name == "mahony":
            self._filter = ahrs.filters.Mahony(frequency=rate_hz, k_P=MAHONY_K_P, k_I=MAHONY_K_I)
            self._earth = "ENU"
            self._to_enu = None
        else:
            raise ValueError(f"not an ahrs peer: {name!r}")
        self._q: np.ndarray | None = None

    def update(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> None:
        g = np.asarray(gyr, dtype=float)
        a = np.asarray(acc, dtype=float)
        m = np.asarray(mag, dtype=float) if (self.use_mag and mag is not None) else None
        if self._q is None:
            self._q = initial_quaternion(a, m, self._earth)
        f = self._filter
        if m is None:
            self._q = f.updateIMU(self._q, g, a, self._dt)
        else:
            self._q = f.updateMARG(self._q, g, a, m, self._dt)

    def quat_enu(self) -> np.ndarray:
        if self._q is None:
            raise RuntimeError(f"{self.name}: no sample yet")
        q = np.asarray(self._q, dtype=float)
        return q if self._to_enu is None else quat_multiply(self._to_enu, q)

    def run(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> StreamResult:
        g_rows, a_rows = _rows(gyr, 3, "gyr"), _rows(acc, 3, "acc")
        n = len(g_rows)
        m_rows = held_mag_rows(mag if self.use_mag else None, n)
        if n == 0:
            return StreamResult(np.empty((0, 4)), 0.0)
        q = (
            self._q
            if self._q is not None
            else initial_quaternion(a_rows[0], m_rows[0], self._earth)
        )
        f = self._filter
        imu, marg, dt = f.updateIMU, f.updateMARG, self._dt
        out: list[Any] = []
        append = out.append
        t0 = time.perf_counter()
        for g, a, m in zip(g_rows, a_rows, m_rows, strict=True):
            q = imu(q, g, a, dt) if m is None else marg(q, g, a, m, dt)
            append(q)
        elapsed = time.perf_counter() - t0
        self._q = q
        return _finish(out, self._to_enu, elapsed)


_FACTORIES: dict[str, Callable[[float, bool], Streaming]] = {
    "vqf": lambda rate, use_mag: VqfPeer(rate, use_mag),
    "vqf-basic": lambda rate, use_mag: VqfPeer(rate, use_mag, basic=True),
    "fusion": lambda rate, use_mag: FusionPeer(rate, use_mag),
    "madgwick": lambda rate, use_mag: AhrsPeer("madgwick", rate, use_mag),
    "mahony": lambda rate, use_mag: AhrsPeer("mahony", rate, use_mag),
}


def make(name: str, rate_hz: float, use_mag: bool) -> Streaming:
    """A fresh peer adapter; PeerUnavailable (with the install hint) when its package is missing."""
    if name not in _FACTORIES:
        raise ValueError(f"unknown peer {name!r}; expected one of: {', '.join(PEER_NAMES)}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    return _FACTORIES[name](rate_hz, use_mag)


# --- ours ----------------------------------------------------------------------------------------


class OurEstimator:
    """One of the bridge's estimators (``bridge.fusion``), called exactly as the bridge calls it:
    ``update(gyro, accel, mag_or_None, dt)`` then ``.quaternion`` (body -> NED), reported in ENU.
    """

    def __init__(
        self,
        name: str,
        rate_hz: float,
        use_mag: bool,
        record_position: bool = False,
        **settings: Any,
    ) -> None:
        self.name = name
        self.use_mag = use_mag
        self.record_position = record_position
        self._dt = 1.0 / rate_hz
        self.estimator = create_estimator(name, rate_hz=rate_hz, **settings)

    def update(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> None:
        self.estimator.update(gyr, acc, mag if self.use_mag else None, self._dt)

    def quat_enu(self) -> np.ndarray:
        return quat_multiply(Q_NED2ENU, np.asarray(self.estimator.quaternion, dtype=float))

    def run(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> StreamResult:
        g_rows, a_rows = _rows(gyr, 3, "gyr"), _rows(acc, 3, "acc")
        n = len(g_rows)
        m_rows = fresh_mag_rows(mag if self.use_mag else None, n)
        est = self.estimator
        update, dt = est.update, self._dt
        out: list[Any] = []
        append = out.append
        positions: list[Any] = []
        if self.record_position:
            t0 = time.perf_counter()
            for g, a, m in zip(g_rows, a_rows, m_rows, strict=True):
                update(g, a, m, dt)
                append(est.quaternion)
                positions.append(est.position)
        else:
            t0 = time.perf_counter()
            for g, a, m in zip(g_rows, a_rows, m_rows, strict=True):
                update(g, a, m, dt)
                append(est.quaternion)
        elapsed = time.perf_counter() - t0
        result = _finish(out, Q_NED2ENU, elapsed)
        if self.record_position:
            pos = np.array(positions, dtype=float).reshape(-1, 3)
            return StreamResult(result.quat_enu, elapsed, pos)
        return result
