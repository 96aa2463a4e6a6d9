"""Throughput of the bridge: microseconds per sample for each stage and for the whole pipeline.

Run it from the repository root, with the package installed (``pip install -e .``)::

    python3 bench/throughput.py                 # 20000 samples, best of 3
    python3 bench/throughput.py --samples 5000 --repeat 5

The workload is the simulated device: the "tumble" scenario through ``Mpu9250Model(seed=0)`` at
200 Hz, as the firmware would send it (one INFO packet, then SAMPLE packets), read in 64-byte
chunks the way a USB serial read returns them. Each chunk is stamped with the time its last byte
would have arrived. Rows:

- parse: ``FrameDecoder.feed`` over the binary stream, over the same samples in the text format,
  and in "auto" mode over the binary stream (detection, then binary decoding).
- timebase + units: ``Timebase.stamp`` + ``UnitConverter.convert`` per decoded ``RawSample``, with
  the device's INFO applied (ranges, ASA, rate).
- calibration: ``Calibrator.apply`` with a calibration set that uses every term.
- estimator: ``update()`` + ``estimate()`` per sample, for every registered estimator.
- MAVLink publish: ``MavlinkEndpoint.publish`` per sample, sending over UDP to 127.0.0.1 where
  nothing listens (the datagrams still go out), once at the default stream rates and once with
  every stream at the sample rate.
- pipeline: ``Pipeline.process`` per chunk over the same byte stream, per estimator: the whole
  data path from bytes to MAVLink datagrams.
- loop: the ekf pipeline driven through ``Pipeline.step`` from an in-memory source that returns
  one frame per read (as a serial read does when the bridge keeps up), from the same simulated
  device at 1 kHz, beside the same frames handed to ``Pipeline.process`` one by one; the loop's
  own cost is the difference.

Each row gets a warm-up pass over a short prefix of the workload, then ``--repeat`` timed passes
(``time.perf_counter_ns``) over all samples on freshly built stage objects; the best pass is
reported. The garbage collector stays on, as it does in the bridge, but runs before each pass.
Building the stage objects and opening sockets is not timed. After each pass the stage's own
counters are checked (every sample decoded, processed and published), so a row never reports the
speed of doing nothing.

At 200 Hz one sample may take 5000 us, at 1 kHz (the MPU-9250's fastest) 1000 us; the headroom
printed under the table is that budget divided by the whole pipeline's cost.
"""

from __future__ import annotations

import argparse
import bisect
import dataclasses
import gc
import itertools
import math
import os
import platform
import socket
import struct
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from pathlib import Path

from bridge.calibration.model import CalibrationSet, Calibrator
from bridge.fusion import DEFAULT_ESTIMATOR, create_estimator, estimator_names
from bridge.mavlink.endpoint import EndpointSettings, MavlinkEndpoint
from bridge.pipeline import Pipeline
from bridge.protocol.binary import encode_info, encode_sample
from bridge.protocol.decoder import FrameDecoder
from bridge.protocol.text import format_sample
from bridge.records import DeviceInfo, Estimate, ImuSample, RawSample
from bridge.settings import PipelineSettings
from bridge.sim import Mpu9250Model, SimulatedImu, create_scenario
from bridge.source_factory import SourceSettings, open_source
from bridge.sources.base import SourceEvent
from bridge.sources.capture import MAGIC, iter_capture
from bridge.timebase import Timebase
from bridge.units import UnitConverter

DEFAULT_SAMPLES = 20000
DEFAULT_REPEAT = 3
RATE_HZ = 200.0
"""Device sample rate of the workload (the firmware's default)."""
CHUNK_BYTES = 64
"""Bytes per read, as a USB serial read typically returns them (one full-speed USB packet)."""
LINK_LATENCY_S = 0.001
"""Delay from a frame's last byte leaving the device to the bridge reading it (USB polling)."""
WARMUP_SAMPLES = 500
"""Samples in the untimed warm-up pass of each row."""
BUDGETS_HZ = (200.0, 1000.0)
"""Sample rates whose per-sample time budget is printed for context."""

BENCH_CALIBRATION = CalibrationSet(
    gyro_bias_rads=(0.012, -0.008, 0.004),
    gyro_temp_coeff_rads_per_degc=(1e-4, -2e-4, 5e-5),
    reference_temperature_c=25.0,
    accel_offset_mps2=(0.05, -0.03, 0.12),
    accel_scale=(1.002, 0.997, 1.004),
    mag_offset_ut=(12.0, -8.0, 30.0),
    mag_diag=(1.05, 0.97, 1.01),
    mag_offdiag=(0.02, -0.01, 0.015),
)
"""A calibration set with every term non-trivial, so ``Calibrator.apply`` does all its work."""

_CAPTURE_RECORD = struct.Struct("<QI")
"""Record header of the capture format (see ``bridge.sources.capture``): time_us u64, length u32."""

Chunks = list[tuple[bytes, float]]
"""(bytes read, arrival time in s on the bridge clock)."""


@dataclass(frozen=True)
class Row:
    """One line of the table: the best pass's cost per sample."""

    stage: str
    us_per_sample: float

    @property
    def samples_per_s(self) -> float:
        return 1e6 / self.us_per_sample


class SampleClock:
    """The bridge clock for a run that goes as fast as it can: the time of the latest data.

    The endpoint reads its clock only for clock-driven streams and one-shot replies; stamping it
    from the samples keeps the run deterministic and the streams on the simulated timeline.
    """

    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


@dataclass(frozen=True)
class Workload:
    """Everything the stages are fed, built once before timing, each stage's input from the
    stage before it so that every stage sees what it would see in the bridge."""

    samples: int
    info: DeviceInfo
    binary_chunks: Chunks
    text_chunks: Chunks
    raw_samples: list[RawSample]
    """Decoded from ``binary_chunks``: counts, firmware time, sequence, arrival time."""
    imu_samples: list[ImuSample]
    """After timebase and units."""
    calibrated: list[ImuSample]
    """After calibration with ``BENCH_CALIBRATION``."""
    estimates: list[Estimate]
    """The default estimator's output for ``calibrated``."""
    capture_path: Path
    """``binary_chunks`` as a capture file: the pipeline's (never read) source, and a record of
    exactly what was measured."""


def _chunked(packets: Sequence[tuple[bytes, float]]) -> Chunks:
    """Cut the concatenated ``(packet, time_s)`` stream into reads of ``CHUNK_BYTES``. The device
    sends each packet at its ``time_s``; a read arrives the link latency after the packet holding
    its last byte was sent (so a packet split over two reads is delivered with the second)."""
    stream = b"".join(p for p, _ in packets)
    ends: list[int] = []
    end = 0
    for packet, _ in packets:
        end += len(packet)
        ends.append(end)
    chunks: Chunks = []
    for start in range(0, len(stream), CHUNK_BYTES):
        data = stream[start : start + CHUNK_BYTES]
        holder = bisect.bisect_left(ends, start + len(data))
        chunks.append((data, packets[holder][1] + LINK_LATENCY_S))
    return chunks


def _write_capture(path: Path, chunks: Chunks) -> None:
    with open(path, "wb") as file:
        file.write(MAGIC)
        for data, arrival_s in chunks:
            file.write(_CAPTURE_RECORD.pack(round(arrival_s * 1e6), len(data)))
            file.write(data)


def _check(what: str, got: int, expected: int, low: int | None = None) -> None:
    """Refuse to report a row whose stage did not do the work it was timed for: ``got`` must be
    ``expected``, or within ``low..expected`` when ``low`` is given."""
    low = expected if low is None else low
    if not low <= got <= expected:
        wanted = f"{expected}" if low == expected else f"{low}..{expected}"
        raise RuntimeError(f"benchmark stage {what}: expected {wanted}, got {got}")


def build_workload(samples: int, directory: Path) -> Workload:
    """Simulate ``samples`` samples and run them through the stages once (untimed)."""
    imu = SimulatedImu(create_scenario("tumble"), Mpu9250Model(seed=0), rate_hz=RATE_HZ)
    info_seq = imu.next_seq()  # INFO first, as after boot; it shares the sequence counter
    raws = [imu.next_sample()[0] for _ in range(samples)]
    info = imu.info
    sample_times = [0.0 if r.time_us is None else r.time_us * 1e-6 for r in raws]

    binary_packets = [(encode_info(info, info_seq), 0.0)]
    binary_packets += [
        (encode_sample(r, r.seq or 0), t) for r, t in zip(raws, sample_times, strict=True)
    ]
    binary_chunks = _chunked(binary_packets)
    text_chunks = _chunked([(format_sample(r), t) for r, t in zip(raws, sample_times, strict=True)])

    decoder = FrameDecoder("binary")
    decoded = [
        frame
        for data, arrival_s in binary_chunks
        for frame in decoder.feed(data, arrival_s)
        if isinstance(frame, RawSample)
    ]
    _check("workload decode (samples)", len(decoded), samples)

    timebase = Timebase()
    timebase.set_nominal_rate(info.rate_hz)
    units = UnitConverter()
    units.set_device_info(info)
    imu_samples = []
    for raw in decoded:
        time_s, dt_s = timebase.stamp(raw.time_us, raw.arrival_s)
        imu_samples.append(units.convert(raw, time_s, dt_s))

    calibrator = Calibrator(BENCH_CALIBRATION)
    calibrated = [calibrator.apply(dataclasses.replace(s)) for s in imu_samples]

    estimator = create_estimator(DEFAULT_ESTIMATOR, rate_hz=RATE_HZ)
    estimates = []
    for s in calibrated:
        estimator.update(s.gyro_rads, s.accel_mps2, s.mag_ut, s.dt_s)
        estimates.append(estimator.estimate(s.time_s))

    capture_path = directory / f"tumble-{samples}.capture"
    _write_capture(capture_path, binary_chunks)
    _check("capture file (records)", sum(1 for _ in iter_capture(capture_path)), len(binary_chunks))

    return Workload(
        samples=samples,
        info=info,
        binary_chunks=binary_chunks,
        text_chunks=text_chunks,
        raw_samples=decoded,
        imu_samples=imu_samples,
        calibrated=calibrated,
        estimates=estimates,
        capture_path=capture_path,
    )


# -- stages --------------------------------------------------------------------------------
#
# Each stage is a context manager: entering builds fresh stage objects for ``w`` (untimed) and
# yields the closure that is timed; leaving closes what was opened and checks the counters.

Stage = Callable[[Workload], AbstractContextManager[Callable[[], None]]]


def parse_stage(fmt: str, text_stream: bool) -> Stage:
    @contextmanager
    def stage(w: Workload) -> Iterator[Callable[[], None]]:
        decoder = FrameDecoder(fmt)
        chunks = w.text_chunks if text_stream else w.binary_chunks
        frames = 0

        def run() -> None:
            nonlocal frames
            feed = decoder.feed
            for data, arrival_s in chunks:
                frames += len(feed(data, arrival_s))

        yield run
        expected = w.samples + (0 if text_stream else 1)  # + the INFO packet
        _check(f"parse {fmt} (frames)", frames, expected)
        _check(f"parse {fmt} (corrupt frames)", decoder.stats.frames_corrupt, 0)

    return stage


@contextmanager
def timebase_units_stage(w: Workload) -> Iterator[Callable[[], None]]:
    timebase = Timebase()
    timebase.set_nominal_rate(w.info.rate_hz)
    units = UnitConverter()
    units.set_device_info(w.info)
    raws = w.raw_samples
    out: list[ImuSample] = []

    def run() -> None:
        stamp, convert, append = timebase.stamp, units.convert, out.append
        for raw in raws:
            time_s, dt_s = stamp(raw.time_us, raw.arrival_s)
            append(convert(raw, time_s, dt_s))

    yield run
    _check("timebase + units (samples)", len(out), w.samples)
    _check("timebase + units (restarts)", timebase.restarts, 0)


@contextmanager
def calibration_stage(w: Workload) -> Iterator[Callable[[], None]]:
    calibrator = Calibrator(BENCH_CALIBRATION)
    # apply() calibrates in place: give it copies so the workload stays uncalibrated.
    samples = [dataclasses.replace(s) for s in w.imu_samples]

    def run() -> None:
        apply = calibrator.apply
        for s in samples:
            apply(s)

    yield run
    # apply() replaces the arrays it calibrates, so each copy now holds new ones.
    replaced = sum(
        c.gyro_rads is not s.gyro_rads for c, s in zip(samples, w.imu_samples, strict=True)
    )
    _check("calibration (samples calibrated)", replaced, w.samples)


def estimator_stage(name: str) -> Stage:
    @contextmanager
    def stage(w: Workload) -> Iterator[Callable[[], None]]:
        estimator = create_estimator(name, rate_hz=RATE_HZ)
        samples = w.calibrated
        out: list[Estimate] = []

        def run() -> None:
            update, estimate, append = estimator.update, estimator.estimate, out.append
            for s in samples:
                update(s.gyro_rads, s.accel_mps2, s.mag_ut, s.dt_s)
                append(estimate(s.time_s))

        yield run
        _check(f"estimator {name} (estimates)", len(out), w.samples)
        finite = sum(all(math.isfinite(q) for q in e.quaternion) for e in out)
        _check(f"estimator {name} (finite quaternions)", finite, w.samples)

    return stage


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def endpoint_settings(port: int, stream_rate_hz: float | None) -> EndpointSettings:
    """Settings sending to ``port``; ``stream_rate_hz`` sets every sample-driven stream (None:
    the defaults). The endpoint has no public per-stream rate API outside the MAVLink protocol,
    so the rates are set through its settings."""
    outputs = (f"udpout:127.0.0.1:{port}",)
    if stream_rate_hz is None:
        return EndpointSettings(outputs=outputs)
    return EndpointSettings(
        outputs=outputs,
        imu_rate_hz=stream_rate_hz,
        attitude_rate_hz=stream_rate_hz,
        position_rate_hz=stream_rate_hz,
    )


def expected_packets(
    samples: int, settings: EndpointSettings, flag_changes: int = 0
) -> tuple[int, int]:
    """(fewest, most) datagrams ``publish`` sends for ``samples`` samples at ``RATE_HZ``, whose
    estimates change their flags ``flag_changes`` times.

    At most: each stream on the first sample, then on every (RATE_HZ / rate)-th one, and the
    estimator flags once more at every change (fewer when a change falls on a due one). A few less
    when the timebase pulls two sample times together (its offset steps down when a read ends
    just after a packet, as the last, shorter read does): a stream due on the second of them
    waits for the next sample. 2 % covers that with a wide margin; a broken stream table would
    be far outside it.
    """
    rates_hz = (settings.imu_rate_hz,) * 3 + (settings.attitude_rate_hz,) * 2
    most = flag_changes + sum(
        math.ceil(samples / round(RATE_HZ / r))
        for r in (
            *rates_hz,
            settings.position_rate_hz,
            settings.position_rate_hz,
            settings.estimator_flags_rate_hz,
        )
    )
    return math.floor(0.98 * most), most


def flag_changes(estimates: Sequence[Estimate]) -> int:
    """How often the estimator flags change from one estimate to the next."""
    return sum(a.flags != b.flags for a, b in itertools.pairwise(estimates))


def mavlink_stage(port: int, stream_rate_hz: float | None) -> Stage:
    @contextmanager
    def stage(w: Workload) -> Iterator[Callable[[], None]]:
        settings = endpoint_settings(port, stream_rate_hz)
        clock = SampleClock()
        endpoint = MavlinkEndpoint(settings, clock=clock)
        endpoint.open()
        endpoint.set_sample_rate(w.info.rate_hz)
        pairs = list(zip(w.calibrated, w.estimates, strict=True))

        def run() -> None:
            publish = endpoint.publish
            for sample, estimate in pairs:
                clock.now_s = sample.time_s
                publish(sample, estimate)

        try:
            yield run
        finally:
            endpoint.close()
        (link,) = endpoint.stats.connections
        _check("mavlink publish (send errors)", link.send_errors, 0)
        fewest, most = expected_packets(w.samples, settings, flag_changes(w.estimates))
        _check("mavlink publish (datagrams)", link.packets_sent, most, low=fewest)

    return stage


def pipeline_settings(estimator: str, port: int) -> PipelineSettings:
    """The pipeline rows' settings: ``estimator``, every calibration term, default streams."""
    return PipelineSettings(
        estimator=estimator, calibration=BENCH_CALIBRATION, endpoint=endpoint_settings(port, None)
    )


def pipeline_stage(name: str, port: int) -> Stage:
    @contextmanager
    def stage(w: Workload) -> Iterator[Callable[[], None]]:
        settings = pipeline_settings(name, port)
        clock = SampleClock()
        # The source is never read: the chunks are handed to process() directly.
        source = open_source(SourceSettings(capture=str(w.capture_path), capture_speed=0.0))
        pipeline = Pipeline(source.source, settings, clock=clock)
        pipeline.endpoint.open()
        chunks = w.binary_chunks

        def run() -> None:
            process = pipeline.process
            for data, arrival_s in chunks:
                clock.now_s = arrival_s
                process(data, arrival_s)

        try:
            yield run
        finally:
            pipeline.endpoint.close()
        _check(f"pipeline {name} (samples)", pipeline.stats.samples, w.samples)
        _check(f"pipeline {name} (corrupt frames)", pipeline.decoder.stats.frames_corrupt, 0)
        (link,) = pipeline.endpoint.stats.connections
        _check(f"pipeline {name} (send errors)", link.send_errors, 0)

    return stage


LOOP_RATE_HZ = 1000.0
"""Device rate of the loop row: at 1 kHz a read holds one frame, the case the loop is for."""


def loop_frames(samples: int) -> Chunks:
    """INFO, then ``samples`` SAMPLE frames of the simulated device at ``LOOP_RATE_HZ``, each
    with the time its read arrives."""
    imu = SimulatedImu(create_scenario("tumble"), Mpu9250Model(seed=0), rate_hz=LOOP_RATE_HZ)
    frames: Chunks = [(encode_info(imu.info, imu.next_seq()), 0.0)]
    for _ in range(samples):
        raw = imu.next_sample()[0]
        time_s = 0.0 if raw.time_us is None else raw.time_us * 1e-6
        frames.append((encode_sample(raw, raw.seq or 0), time_s + LINK_LATENCY_S))
    return frames


class FrameReads:
    """An in-memory ``ByteSource``: one frame per ``read()``, as a serial read returns it when
    the bridge keeps up with the device, moving ``clock`` to the frame's arrival."""

    def __init__(self, frames: Chunks, clock: SampleClock) -> None:
        self._reads = frames
        self._next = 0
        self._clock = clock

    description = "in-memory frames"
    connected = True

    @property
    def finished(self) -> bool:
        return self._next >= len(self._reads)

    def open(self) -> None:
        return None

    def read(self, timeout_s: float) -> bytes:
        if self.finished:
            return b""
        data, arrival_s = self._reads[self._next]
        self._next += 1
        self._clock.now_s = arrival_s
        return data

    def write(self, data: bytes) -> None:
        return None

    def close(self) -> None:
        return None

    def drain_events(self) -> list[SourceEvent]:
        return []


def loop_stage(port: int, through_step: bool) -> Stage:
    """The whole pipeline (ekf) driven through ``Pipeline.step`` on a 1 kHz device, one frame
    per read: the data path plus the loop's own work (reads, MAVLink input, clock-driven
    streams, health). Without ``through_step``, the same frames go to ``Pipeline.process``
    one by one: the data path alone, on the same stream. Frames are built untimed."""

    @contextmanager
    def stage(w: Workload) -> Iterator[Callable[[], None]]:
        # Every frame as it arrives: the loop's cost per frame, without the waits that gather
        # frames between streams (their gain is bench/cpu.py's to show).
        settings = dataclasses.replace(
            pipeline_settings(DEFAULT_ESTIMATOR, port), read_hold_max_s=0.0
        )
        clock = SampleClock()
        source = FrameReads(loop_frames(w.samples), clock)
        pipeline = Pipeline(source, settings, clock=clock)
        pipeline.endpoint.open()

        def run() -> None:
            if through_step:
                step = pipeline.step
                while not source.finished:
                    step()
                return
            process = pipeline.process
            while not source.finished:
                data = source.read(0.0)
                process(data, clock.now_s)

        try:
            yield run
        finally:
            pipeline.endpoint.close()
        _check("loop (samples)", pipeline.stats.samples, w.samples)
        _check("loop (corrupt frames)", pipeline.decoder.stats.frames_corrupt, 0)

    return stage


LOOP_DATA_ROW = f"pipeline {DEFAULT_ESTIMATOR} at {LOOP_RATE_HZ:g} Hz, process() per frame"
LOOP_ROW = f"pipeline {DEFAULT_ESTIMATOR} at {LOOP_RATE_HZ:g} Hz, step() per frame"
LOOP_OWN_ROW = "read loop's own cost (step() minus process())"


def loop_own_cost(rows: Sequence[Row]) -> Row:
    """The loop's own cost: the step()-driven pipeline minus the same pipeline on the same
    frames fed to ``process()`` (floored at 0.001 us: the difference of two noisy timings)."""
    by_stage = {row.stage: row.us_per_sample for row in rows}
    own = by_stage[LOOP_ROW] - by_stage[LOOP_DATA_ROW]
    return Row(LOOP_OWN_ROW, max(own, 1e-3))


def stages(port: int) -> list[tuple[str, Stage]]:
    """(row label, stage) in table order."""
    rows: list[tuple[str, Stage]] = [
        (f"parse binary ({CHUNK_BYTES}-byte reads)", parse_stage("binary", text_stream=False)),
        (f"parse text ({CHUNK_BYTES}-byte reads)", parse_stage("text", text_stream=True)),
        ("parse auto (binary stream)", parse_stage("auto", text_stream=False)),
        ("timebase + units", timebase_units_stage),
        ("calibration", calibration_stage),
    ]
    rows += [(f"estimator {name}", estimator_stage(name)) for name in estimator_names()]
    rows += [
        ("mavlink publish (default rates)", mavlink_stage(port, None)),
        (f"mavlink publish (all streams {RATE_HZ:g} Hz)", mavlink_stage(port, RATE_HZ)),
    ]
    rows += [(f"pipeline {name}", pipeline_stage(name, port)) for name in estimator_names()]
    rows += [(LOOP_DATA_ROW, loop_stage(port, False)), (LOOP_ROW, loop_stage(port, True))]
    return rows


# -- timing --------------------------------------------------------------------------------


def measure(stage: Stage, workload: Workload, warmup: Workload, repeat: int) -> float:
    """Best of ``repeat`` passes over ``workload``, in microseconds per sample."""
    with stage(warmup) as run:
        run()
    best_ns = math.inf
    for _ in range(repeat):
        with stage(workload) as run:
            gc.collect()
            start_ns = time.perf_counter_ns()
            run()
            elapsed_ns = time.perf_counter_ns() - start_ns
        best_ns = min(best_ns, elapsed_ns)
    return best_ns / workload.samples / 1000.0


def run_benchmark(samples: int, repeat: int) -> list[Row]:
    """Build the workload and time every stage; the rows in table order."""
    port = free_udp_port()
    with tempfile.TemporaryDirectory(prefix="imu-bridge-bench-") as tmp:
        directory = Path(tmp)
        workload = build_workload(samples, directory)
        warmup = build_workload(min(samples, WARMUP_SAMPLES), directory)
        rows = [
            Row(label, measure(stage, workload, warmup, repeat)) for label, stage in stages(port)
        ]
        return [*rows, loop_own_cost(rows)]


# -- report --------------------------------------------------------------------------------


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as file:
            for line in file:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and value.strip():
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def format_report(rows: Sequence[Row], samples: int, repeat: int) -> str:
    python = f"{platform.python_version()} ({platform.python_implementation()})"
    lines = [
        f"imu-bridge throughput: {samples} samples at {RATE_HZ:g} Hz ('tumble' scenario), "
        f"best of {repeat}",
        f"Python {python} on {cpu_name()} ({os.cpu_count()} CPUs), {platform.system()}",
        "",
    ]
    width = max(len("stage"), *(len(r.stage) for r in rows))
    lines.append(f"{'stage':<{width}}  {'us/sample':>10}  {'samples/s':>12}")
    lines.append(f"{'-' * width}  {'-' * 10}  {'-' * 12}")
    for r in rows:
        lines.append(f"{r.stage:<{width}}  {r.us_per_sample:>10.2f}  {r.samples_per_s:>12,.0f}")

    lines.append("")
    budgets = ", ".join(f"{1e6 / hz:.0f} us at {hz:g} Hz" for hz in BUDGETS_HZ)
    lines.append(f"sample budget: {budgets}")
    lines.append("headroom (budget / whole pipeline):")
    for r in rows:
        if r.stage.startswith("pipeline "):
            factors = "  ".join(
                f"{hz:g} Hz: {1e6 / hz / r.us_per_sample:>6.1f}x" for hz in BUDGETS_HZ
            )
            lines.append(f"  {r.stage:<{width - 2}}  {factors}")
    return "\n".join(lines)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Microseconds per sample for each imu-bridge stage and the whole pipeline."
    )
    parser.add_argument(
        "--samples",
        type=_positive_int,
        default=DEFAULT_SAMPLES,
        help=f"samples in the workload (default {DEFAULT_SAMPLES}, {DEFAULT_SAMPLES / RATE_HZ:g} "
        f"s of data at {RATE_HZ:g} Hz)",
    )
    parser.add_argument(
        "--repeat",
        type=_positive_int,
        default=DEFAULT_REPEAT,
        help=f"timed passes per row; the best is reported (default {DEFAULT_REPEAT})",
    )
    args = parser.parse_args(argv)
    rows = run_benchmark(args.samples, args.repeat)
    print(format_report(rows, args.samples, args.repeat))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
