"""Byte sources: where the device bytes come from (serial port, simulated Arduino, capture).

Every source implements ``ByteSource`` (see ``base``); the pipeline reads bytes, writes host
commands and drains link events without knowing which one it has.
"""

from bridge.sources.base import ByteSource, SourceError, SourceEvent, SourceEventKind
from bridge.sources.capture import CaptureSource, CaptureWriter, iter_capture
from bridge.sources.serial_port import SerialSettings, SerialSource
from bridge.sources.sim_arduino import SimArduinoSettings, SimulatedArduino

__all__ = [
    "ByteSource",
    "CaptureSource",
    "CaptureWriter",
    "SerialSettings",
    "SerialSource",
    "SimArduinoSettings",
    "SimulatedArduino",
    "SourceError",
    "SourceEvent",
    "SourceEventKind",
    "iter_capture",
]
