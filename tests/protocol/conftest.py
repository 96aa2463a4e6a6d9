"""Shared fixtures for the wire-protocol tests: the vectors file and vector -> record mapping."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from bridge.records import DeviceInfo, DeviceText, Frame, HostCommand, HostCommandType, RawSample

VECTORS_PATH = Path(__file__).resolve().parents[2] / "firmware" / "protocol-vectors.json"


def record_from_fields(kind: str, fields: dict[str, Any], arrival_s: float = 0.0) -> Frame:
    """The record a vector's ``fields`` describe (field names as in bridge/records.py)."""
    f = dict(fields)
    if kind == "sample":
        return RawSample(
            accel=tuple(f["accel"]),
            gyro=tuple(f["gyro"]),
            mag=tuple(f["mag"]),
            temperature=f["temperature"],
            mag_status=f["mag_status"],
            time_us=f["time_us"],
            seq=f["seq"],
            arrival_s=arrival_s,
        )
    if kind == "info":
        f.pop("seq")
        return DeviceInfo(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in f.items()},
            arrival_s=arrival_s,
        )
    if kind == "text":
        return DeviceText(f["severity"], f["text"], arrival_s)
    if kind == "command":
        command = HostCommandType[f.pop("command")]
        return HostCommand(command, **f)
    raise AssertionError(f"no record for vector type {kind!r}")


@pytest.fixture(scope="session")
def vectors() -> dict[str, Any]:
    return json.loads(VECTORS_PATH.read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def to_record() -> Callable[..., Frame]:
    return record_from_fields
