"""Byte sources: where the device bytes come from (a serial port or a capture replay).

Every source implements ``ByteSource`` (see ``base``); the pipeline reads bytes, writes host
commands and drains link events without knowing which one it has.
"""

from bridge.sources.base import ByteSource, SourceError, SourceEvent, SourceEventKind
from bridge.sources.capture import CaptureSource, CaptureWriter, iter_capture
from bridge.sources.serial_port import SerialSettings, SerialSource

__all__ = [
    "ByteSource",
    "CaptureSource",
    "CaptureWriter",
    "SerialSettings",
    "SerialSource",
    "SourceError",
    "SourceEvent",
    "SourceEventKind",
    "iter_capture",
]
