"""Recorded sensor data from elsewhere, and from the bridge's own captures, as ``ImuSample`` lists.

Three readers, each giving body-frame samples in SI units, uncalibrated:

- ``read_broad_npz``: a BROAD trial (Laidig et al. 2021, CC BY 4.0) converted to ``.npz`` (see
  bench/README.md), with the keys ``BROAD_FIELDS``: ``imu_gyr`` (N, 3) rad/s, ``imu_acc`` (N, 3)
  m/s^2 specific force, ``imu_mag`` (N, 3) uT, ``opt_quat`` (N, 4) w, x, y, z (the optical truth,
  sensor -> ENU, NaN where the markers were lost), ``movement`` (N,) bool (the samples the
  dataset scores) and ``sampling_rate`` Hz. The IMU's sensor frame serves as the body frame as it
  is: the dataset's metric compares earth-frame attitudes of the same sensor frame, so any
  right-handed body frame works (the estimators' NED output is turned into ENU for scoring,
  ``bridge.broad_metric``). A row of NaN magnetometer values is "no reading".
- ``read_sensor_csv``: a plain CSV with the header ``SENSOR_CSV_HEADER``: time in seconds, the
  gyro in rad/s, the accelerometer's specific force in m/s^2 (reads (0, 0, -9.81) level and still)
  and the magnetometer in uT, all in the body frame FRD (x forward, y right, z down). Empty
  magnetometer cells mean "no reading in this sample". Rows that cannot be read are counted and
  skipped, the first one named.
- ``capture_samples``: a capture written by ``imu-bridge run --record`` decoded by the same
  pipeline as a live run (frames, timebase, units) and handed over exactly where the live
  pipeline hands a calibration session its samples: after the units stage, before the
  calibration in force.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.records import ImuSample
from bridge.settings import DEFAULT_PIPELINE_SETTINGS, PipelineSettings

BROAD_FIELDS = ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement", "sampling_rate")
"""The arrays every BROAD trial file holds."""

SENSOR_CSV_HEADER = "time_s,gx_rads,gy_rads,gz_rads,ax_mps2,ay_mps2,az_mps2,mx_ut,my_ut,mz_ut"
"""The first line of a sensor CSV: body frame FRD, SI units; empty mx..mz = no reading."""
_CSV_COLUMNS = len(SENSOR_CSV_HEADER.split(","))


class OfflineDataError(ValueError):
    """A file that cannot be read as recorded data; the message names the file and the problem."""


@dataclass
class OfflineData:
    """Samples read from one file. ``truth_enu`` (N, 4) and ``movement`` (N,) only for BROAD:
    the optical reference (sensor -> ENU) and the samples the dataset scores."""

    name: str
    samples: list[ImuSample]
    rate_hz: float
    truth_enu: np.ndarray | None = None
    movement: np.ndarray | None = None
    skipped_rows: int = 0
    """Rows that could not be read (CSV) and were left out."""
    notes: list[str] = field(default_factory=list)
    """What a person should know about the reading (skipped rows, the first bad one)."""


def read_broad_npz(path: str | os.PathLike[str]) -> OfflineData:
    """One BROAD trial; ``OfflineDataError`` naming the file and the problem when malformed."""
    path = Path(path)
    try:
        with np.load(path) as data:
            missing = [k for k in BROAD_FIELDS if k not in data.files]
            if missing:
                raise OfflineDataError(
                    f"{path}: missing field(s) {', '.join(missing)}; a BROAD trial file holds "
                    f"{', '.join(BROAD_FIELDS)}"
                )
            arrays = {k: np.asarray(data[k]) for k in BROAD_FIELDS}
    except (OSError, ValueError) as exc:
        if isinstance(exc, OfflineDataError):
            raise
        raise OfflineDataError(f"{path}: not a readable .npz file ({exc})") from None
    n = len(arrays["imu_gyr"])
    for key, width in (("imu_gyr", 3), ("imu_acc", 3), ("imu_mag", 3), ("opt_quat", 4)):
        if arrays[key].shape != (n, width):
            raise OfflineDataError(
                f"{path}: {key} has shape {arrays[key].shape}, expected ({n}, {width})"
            )
    movement = arrays["movement"].reshape(-1)
    if movement.shape != (n,):
        raise OfflineDataError(f"{path}: movement has {movement.size} values, expected {n}")
    rate = arrays["sampling_rate"].reshape(-1)
    if rate.size != 1 or not (math.isfinite(float(rate[0])) and float(rate[0]) > 0):
        raise OfflineDataError(f"{path}: sampling_rate must be one positive number, got {rate!r}")
    rate_hz = float(rate[0])
    dt_s = 1.0 / rate_hz
    gyr = np.ascontiguousarray(arrays["imu_gyr"], dtype=float)
    acc = np.ascontiguousarray(arrays["imu_acc"], dtype=float)
    mag = np.ascontiguousarray(arrays["imu_mag"], dtype=float)
    fresh = np.isfinite(mag).all(axis=1)
    samples = [
        ImuSample(i * dt_s, dt_s, gyr[i], acc[i], mag[i] if fresh[i] else None) for i in range(n)
    ]
    return OfflineData(
        name=path.stem,
        samples=samples,
        rate_hz=rate_hz,
        truth_enu=np.ascontiguousarray(arrays["opt_quat"], dtype=float),
        movement=movement.astype(bool),
    )


def read_sensor_csv(path: str | os.PathLike[str]) -> OfflineData:
    """A sensor CSV (``SENSOR_CSV_HEADER``). ``dt_s`` of each sample is the time since the row
    before (the first gets the median step); rows whose time does not increase, or with a
    missing or non-numeric gyro/accelerometer value, are skipped and counted."""
    name = os.fspath(path)
    samples: list[ImuSample] = []
    skipped = 0
    first_bad = ""
    try:
        fh = open(name, encoding="utf-8", newline="")  # noqa: SIM115 (closed by the with below)
    except OSError as exc:
        raise OfflineDataError(f"{name}: cannot open ({exc.strerror or exc})") from None
    with fh:
        header = fh.readline().strip().replace(" ", "")
        if header != SENSOR_CSV_HEADER:
            raise OfflineDataError(
                f"{name} is not a sensor CSV: expected the header {SENSOR_CSV_HEADER!r}, found "
                f"{header!r}"
            )
        last_t = -math.inf
        for number, line in enumerate(fh, start=2):
            text = line.strip()
            if not text:
                continue
            problem, sample = _csv_row(text, last_t)
            if sample is None:
                skipped += 1
                if not first_bad:
                    first_bad = f"line {number}: {problem}"
                continue
            last_t = sample.time_s
            samples.append(sample)
    if not samples:
        why = f" (first bad row {first_bad})" if first_bad else ""
        raise OfflineDataError(f"{name}: no samples{why}")
    times = np.array([s.time_s for s in samples])
    steps = np.diff(times)
    median_dt = float(np.median(steps)) if len(steps) else 0.0
    samples[0].dt_s = median_dt
    for sample, step in zip(samples[1:], steps, strict=True):
        sample.dt_s = float(step)
    notes = [f"{skipped} row(s) skipped, the first at {first_bad}"] if skipped else []
    return OfflineData(
        name=Path(name).stem,
        samples=samples,
        rate_hz=1.0 / median_dt if median_dt > 0 else math.nan,
        skipped_rows=skipped,
        notes=notes,
    )


def _csv_row(text: str, last_t: float) -> tuple[str, ImuSample | None]:
    cells = [c.strip() for c in text.split(",")]
    if len(cells) != _CSV_COLUMNS:
        return f"{len(cells)} fields, expected {_CSV_COLUMNS}", None
    try:
        values = [float(c) for c in cells[:7]]
        mag_cells = cells[7:]
        mag = None if all(c == "" for c in mag_cells) else np.array([float(c) for c in mag_cells])
    except ValueError as exc:
        return str(exc), None
    if not all(math.isfinite(v) for v in values):
        return "a time, gyro or accelerometer value is not finite", None
    if values[0] <= last_t:
        return f"time {values[0]:g} s does not increase", None
    if mag is not None and not np.isfinite(mag).all():
        mag = None
    return "", ImuSample(values[0], 0.0, np.array(values[1:4]), np.array(values[4:7]), mag)


def read_recorded(path: str | os.PathLike[str]) -> OfflineData:
    """A BROAD ``.npz`` or a sensor ``.csv``, by the file's extension."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return read_broad_npz(path)
    if suffix == ".csv":
        return read_sensor_csv(path)
    raise OfflineDataError(
        f"{os.fspath(path)}: unknown kind of file {suffix or '(no extension)'!r}; expected a "
        f"BROAD trial (.npz) or a sensor CSV (.csv, header {SENSOR_CSV_HEADER})"
    )


def capture_samples(
    path: str | os.PathLike[str], settings: PipelineSettings = DEFAULT_PIPELINE_SETTINGS
) -> Iterator[ImuSample]:
    """The samples of a capture, in order, exactly as a live pipeline with ``settings`` hands
    them to a calibration session: decoded, stamped by the timebase and converted by the units
    stage (board orientation included), before any calibration. ``SourceError`` for a file that
    is not a capture; a truncated tail ends the samples after the last complete record."""
    from bridge.mavlink.endpoint import MavlinkEndpoint
    from bridge.pipeline import Pipeline
    from bridge.pipeline_control import ControlPlane
    from bridge.replay import ReplaySource, VirtualClock
    from bridge.sources.capture import iter_capture

    class SampleTap(ControlPlane):
        """The control plane of a pipeline in which a calibration always runs: every sample
        the live pipeline would feed a session comes out here."""

        def __init__(self, pipeline: Pipeline, sink: Callable[[ImuSample], None]) -> None:
            super().__init__(pipeline, pipeline.control.store)
            self._sink = sink

        @property
        def calibrating(self) -> bool:
            return True

        def feed(self, sample: ImuSample) -> None:
            self._sink(sample)

    clock = VirtualClock()
    endpoint_settings = dataclasses.replace(settings.endpoint, outputs=())
    endpoint = MavlinkEndpoint(endpoint_settings, clock=clock)  # never opened: sends nothing
    pipeline = Pipeline(ReplaySource(path, clock), settings, clock=clock, endpoint=endpoint)
    pending: list[ImuSample] = []
    pipeline.control = SampleTap(pipeline, pending.append)
    for record in iter_capture(path):
        clock.time_s = record.time_s
        pipeline.process(record.data, record.time_s)
        if pending:
            yield from pending
            pending.clear()
