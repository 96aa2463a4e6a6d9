"""The one place that builds the bridge's byte source from settings.

A source is a serial port, a capture replay, or a device simulator on a pseudo-terminal read
through an ordinary serial source (the built-in simulated Arduino, or the real firmware in
simavr). The CLI, the tests and the benchmarks all build sources here, so a simulator is started
and stopped the same way everywhere and the serial defaults (baud rate per wire format) live in
one place.

This module sits beside the stages rather than in ``bridge/sources/``: byte sources know nothing
of the simulators, and only this factory puts a simulator at the far end of one.

    with open_source(SourceSettings(sim="python", sim_scenario="still"), clock) as opened:
        pipeline = Pipeline(opened.source, settings, clock=clock)
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from bridge.protocol.binary import DEFAULT_BAUD_BINARY
from bridge.protocol.text import DEFAULT_BAUD_TEXT
from bridge.sim.arduino import FORMATS as SIM_FORMATS
from bridge.sim.arduino import SimArduinoSettings, SimulatedArduino
from bridge.sim.device import MAX_SET_RATE_HZ
from bridge.sim.firmware import FirmwareSim, FirmwareSimSettings
from bridge.sim.motion import TruthState
from bridge.sim.operator import OperatorSettings, SimOperator
from bridge.sim.person import SimulatedPerson
from bridge.sim.poses import ControllableMotion
from bridge.sim.scenarios import SCENARIOS, Scenario, create_scenario
from bridge.sources.base import ByteSource
from bridge.sources.capture import CaptureSource, CaptureWriter
from bridge.sources.serial_port import SerialSettings, SerialSource

log = logging.getLogger(__name__)

SIM_KINDS = ("python", "firmware")
"""Device simulators: the built-in simulated Arduino, or the real firmware in simavr."""
FIRMWARE_BOOT_RATE_HZ = 200.0
"""The firmware boots at this rate, in the binary format (``--sim-rate`` and ``--sim-format``
apply to the built-in simulator only)."""

TruthSink = Callable[[float, TruthState], None]
"""Called from a simulator thread with (bridge-clock time of the sample, its ground truth)."""


def default_baud(fmt: str) -> int:
    """The baud rate a wire format is sent at by default: the 2015 report's firmware used 115200
    for its text lines; the binary protocol runs at 500000 (exact on a 16 MHz AVR)."""
    return DEFAULT_BAUD_TEXT if fmt == "text" else DEFAULT_BAUD_BINARY


@dataclass(frozen=True)
class SourceSettings:
    """Which source to read and how. Exactly one of ``port``, ``capture`` and ``sim`` is set.

    ``port``: a serial device (reconnects by itself); ``baud`` None means the default of the wire
    format ``fmt`` expected on it ("auto" counts as binary). ``capture``: a file made with
    ``record``, replayed at ``capture_speed`` times real time (0: as fast as it is read).
    ``sim``: "python" or "firmware", a device simulator on a pty; ``sim_scenario``,
    ``sim_seed``, ``sim_format`` and ``sim_rate_hz`` (the last two for "python" only);
    ``sim_link_path`` a stable symlink to the simulator's pty; ``sim_realtime`` False produces
    samples as fast as they are read. ``sim_operator_port``: also run the simulated operator
    (``bridge.sim.operator``), a MAVLink client listening on that UDP port on 127.0.0.1 that
    moves the simulated device as a person would during a calibration (the bridge needs an
    output to it); ``sim_confirm`` its way of pressing the key (None: it only moves the device;
    "qgc", "mavproxy" or "missionplanner": it also confirms each step). ``record``: also
    write every byte read to this capture file, continued in numbered files past
    ``record_max_bytes`` bytes (None: one file).
    """

    port: str | None = None
    capture: str | None = None
    sim: str | None = None
    fmt: str = "auto"
    baud: int | None = None
    record: str | None = None
    record_max_bytes: int | None = None
    capture_speed: float = 1.0
    sim_scenario: str = "tumble"
    sim_seed: int = 0
    sim_format: str = "binary"
    sim_rate_hz: float = 200.0
    sim_link_path: str | None = None
    sim_realtime: bool = True
    sim_operator_port: int | None = None
    sim_confirm: str | None = None

    def __post_init__(self) -> None:
        chosen = [name for name in ("port", "capture", "sim") if getattr(self, name) is not None]
        if len(chosen) != 1:
            raise ValueError(
                "exactly one source is needed: a serial port, a capture or a simulator; got "
                + (", ".join(chosen) if chosen else "none")
            )
        if self.baud is not None and not self.baud > 0:
            raise ValueError(f"baud must be a positive number of bit/s, got {self.baud}")
        if not (self.capture_speed >= 0 and not math.isnan(self.capture_speed)):
            raise ValueError(f"capture_speed must be >= 0 (0: unpaced), got {self.capture_speed}")
        if self.sim is None:
            return
        if self.sim not in SIM_KINDS:
            raise ValueError(f"simulator {self.sim!r} unknown; expected one of {SIM_KINDS}")
        if self.sim_scenario not in SCENARIOS:
            raise ValueError(
                f"scenario {self.sim_scenario!r} unknown; expected one of {sorted(SCENARIOS)}"
            )
        if self.sim_format not in SIM_FORMATS:
            raise ValueError(
                f"simulator format {self.sim_format!r} unknown; expected one of {SIM_FORMATS}"
            )
        if not 0 < self.sim_rate_hz <= MAX_SET_RATE_HZ:
            raise ValueError(
                f"simulator rate must be in (0, {MAX_SET_RATE_HZ}] Hz, got {self.sim_rate_hz}"
            )
        if self.sim == "firmware" and (
            self.sim_format != "binary" or self.sim_rate_hz != FIRMWARE_BOOT_RATE_HZ
        ):
            raise ValueError(
                "the simulator format and rate apply to the built-in simulator; the firmware "
                f"boots at {FIRMWARE_BOOT_RATE_HZ:.0f} Hz in the binary format"
            )


Simulator = SimulatedArduino | FirmwareSim


class OpenedSource:
    """A built source and the simulator (and simulated operator) feeding it, if any;
    ``close()`` stops them.

    The source itself is opened and closed by its reader (the pipeline); this object owns the
    simulator's lifetime. Use it as a context manager.
    """

    def __init__(
        self,
        source: ByteSource,
        simulator: Simulator | None,
        description: str,
        operator: SimOperator | None = None,
    ):
        self.source = source
        self.simulator = simulator
        self.description = description
        self.operator = operator

    def close(self) -> None:
        operator, self.operator = self.operator, None
        if operator is not None:
            operator.stop()
        simulator, self.simulator = self.simulator, None
        if simulator is not None:
            simulator.stop()

    def __enter__(self) -> OpenedSource:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def open_source(
    settings: SourceSettings,
    clock: Callable[[], float] = time.monotonic,
    truth_sink: TruthSink | None = None,
) -> OpenedSource:
    """Build the source ``settings`` describe, starting its simulator first (``SourceError``
    with a specific message when a simulator cannot start; its pty then exists).

    ``clock`` is the bridge clock, so a simulator's ground truth (``truth_sink``) is stamped on
    the clock the MAVLink messages use.
    """
    simulator: Simulator | None = None
    operator: SimOperator | None = None
    source: ByteSource
    if settings.sim is not None:
        scenario: Scenario = create_scenario(settings.sim_scenario, settings.sim_seed)
        if settings.sim_operator_port is not None:
            motion = ControllableMotion(scenario)
            scenario = motion
            operator = SimOperator(
                SimulatedPerson(motion, seed=settings.sim_seed),
                OperatorSettings(port=settings.sim_operator_port, confirm=settings.sim_confirm),
            )
            operator.start()
        try:
            simulator = _start_simulator(settings, scenario, clock, truth_sink)
        except BaseException:
            if operator is not None:
                operator.stop()
            raise
        baud = settings.baud or DEFAULT_BAUD_BINARY
        source = SerialSource(SerialSettings(port=simulator.port, baud=baud))
        if settings.sim == "firmware":
            description = f"firmware in simavr ({settings.sim_scenario}) on {simulator.port}"
        else:
            description = (
                f"simulated IMU ({settings.sim_scenario}, {settings.sim_format}, "
                f"{settings.sim_rate_hz:g} Hz) on {simulator.port}"
            )
    elif settings.capture is not None:
        source = CaptureSource(settings.capture, speed=settings.capture_speed)
        description = f"capture {settings.capture}"
    else:
        assert settings.port is not None
        baud = settings.baud or default_baud(settings.fmt)
        source = SerialSource(SerialSettings(port=settings.port, baud=baud))
        description = f"serial {settings.port} @ {baud} baud"
    if settings.record:
        source = CaptureWriter(source, settings.record, max_bytes=settings.record_max_bytes)
        description += f", recording to {settings.record}"
    return OpenedSource(source, simulator, description, operator)


def _start_simulator(
    settings: SourceSettings,
    scenario: Scenario,
    clock: Callable[[], float],
    truth_sink: TruthSink | None,
) -> Simulator:
    simulator: Simulator
    if settings.sim == "firmware":
        simulator = FirmwareSim(
            FirmwareSimSettings(
                scenario=settings.sim_scenario,
                seed=settings.sim_seed,
                realtime=settings.sim_realtime,
                link_path=settings.sim_link_path,
            ),
            truth_sink=truth_sink,
            clock=clock,
            scenario=scenario,
        )
    else:
        simulator = SimulatedArduino(
            SimArduinoSettings(
                scenario=settings.sim_scenario,
                fmt=settings.sim_format,
                rate_hz=settings.sim_rate_hz,
                seed=settings.sim_seed,
                realtime=settings.sim_realtime,
                link_path=settings.sim_link_path,
            ),
            truth_sink=truth_sink,
            clock=clock,
            scenario=scenario,
        )
    simulator.start()
    return simulator
