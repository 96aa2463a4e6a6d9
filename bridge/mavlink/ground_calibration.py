"""Calibrations driven from a script, the way ground stations drive them (``imu-bridge
calibrate``): the start command, the person's confirmations, and the end.

- gyro, level, simple accelerometer: MAV_CMD_PREFLIGHT_CALIBRATION, done when its final
  COMMAND_ACK comes (ACCEPTED or FAILED).
- six-position accelerometer and gyro scale: started, then each prompt is confirmed as
  QGroundControl does (COMMAND_ACK, result 1, command 0) once the person says so; done at
  "Calibration successful" or "Calibration FAILED".
- compass (ellipsoid, or the 2015 report's min/max): started, MAG_CAL_PROGRESS shown, done at
  MAG_CAL_REPORT.

The numbering of the bridge's own commands (MAV_CMD_USER_1) is ``bridge.mavlink.calibration_run``'s.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import all as dialect

from bridge.mavlink.calibration_run import (
    PREFLIGHT,
    START_MAG,
    USER_1,
    USER_COMPASS_MINMAX,
    USER_GYRO_SCALE,
    USER_ROLLBACK,
    VEHICLE_POS,
)
from bridge.mavlink.ground_station import GroundStation

MAV_RESULT_ACCEPTED = dialect.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = dialect.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_IN_PROGRESS = dialect.MAV_RESULT_IN_PROGRESS
MAG_CAL_SUCCESS = dialect.MAG_CAL_SUCCESS
POSITION_NAMES = {1: "level", 2: "LEFT", 3: "RIGHT", 4: "nose DOWN", 5: "nose UP", 6: "BACK"}
POSITION_SUCCESS = dialect.ACCELCAL_VEHICLE_POS_SUCCESS
POSITION_FAILED = dialect.ACCELCAL_VEHICLE_POS_FAILED
KINDS = ("gyro", "accel", "level", "simple-accel", "compass", "compass-minmax", "gyro-scale")

Confirm = Callable[[str], None]
"""Blocks until the person has done what ``prompt`` asks (e.g. waits for Enter)."""


@dataclass(frozen=True)
class Outcome:
    """How a calibration ended: ``ok``, and what the bridge said (its last words)."""

    ok: bool
    summary: str


def _start_command(kind: str, turns: int, autosave: bool) -> tuple[int, tuple[float, ...]]:
    if kind == "gyro":
        return PREFLIGHT, (1, 0, 0, 0, 0, 0, 0)
    if kind == "accel":
        return PREFLIGHT, (0, 0, 0, 0, 1, 0, 0)
    if kind == "level":
        return PREFLIGHT, (0, 0, 0, 0, 2, 0, 0)
    if kind == "simple-accel":
        return PREFLIGHT, (0, 0, 0, 0, 4, 0, 0)
    if kind == "compass":
        return START_MAG, (0, 0, 1 if autosave else 0, 0, 0, 0, 0)
    if kind == "compass-minmax":
        return USER_1, (USER_COMPASS_MINMAX, 1 if autosave else 0, 0, 0, 0, 0, 0)
    if kind == "gyro-scale":
        return USER_1, (USER_GYRO_SCALE, turns, 0, 0, 0, 0, 0)
    raise ValueError(f"unknown calibration {kind!r}; expected one of {', '.join(KINDS)}")


def calibrate(
    station: GroundStation,
    kind: str,
    confirm: Confirm,
    *,
    turns: int = 1,
    autosave: bool = True,
    timeout_s: float = 600.0,
    on_progress: Callable[[float], None] | None = None,
) -> Outcome:
    """Run one calibration to its end; ``confirm(prompt)`` is called for each step a person
    must confirm. TimeoutError when the bridge stops answering for ``timeout_s``."""
    command, params = _start_command(kind, turns, autosave)
    seen = len(station.conversation.texts)  # the first prompt may come with the ACK
    result = station.command_and_ack(command, *params, timeout_s=timeout_s)
    if kind in ("gyro", "level", "simple-accel"):
        return _outcome(station, result == MAV_RESULT_ACCEPTED, result)
    if result != MAV_RESULT_ACCEPTED:
        return _outcome(station, False, result)
    if kind in ("compass", "compass-minmax"):
        return _compass(station, timeout_s, on_progress)
    return _stepped(station, confirm, timeout_s, seen)


def roll_back(station: GroundStation) -> Outcome:
    """Put the calibration set in force before the current one back."""
    result = station.command_and_ack(USER_1, USER_ROLLBACK)
    return _outcome(station, result == MAV_RESULT_ACCEPTED, result)


def _outcome(station: GroundStation, ok: bool, result: int) -> Outcome:
    station.pump(0.3)  # the STATUSTEXT that explains it follows the ACK
    texts = [t for _, t in station.conversation.texts[-3:]]
    summary = texts[-1] if texts else ("done" if ok else f"refused (MAV_RESULT {result})")
    return Outcome(ok, summary)


def _stepped(station: GroundStation, confirm: Confirm, timeout_s: float, seen: int) -> Outcome:
    """Six positions or gyro-scale turns: confirm each prompt once, as QGroundControl does
    (``seen``: how many texts came before the start)."""
    confirmed_prompts = 0
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        station.pump(0.1)
        texts = station.conversation.texts[seen:]
        for _, text in texts:
            if text.startswith("Calibration successful"):
                return Outcome(True, text)
            if text.startswith("Calibration FAILED"):
                return Outcome(False, text)
        position = _asked_position(station)
        if position in (POSITION_SUCCESS, POSITION_FAILED):
            station.pump(0.5)
            return _ending(station, seen, position == POSITION_SUCCESS)
        prompts = [t for _, t in texts if t.startswith(("Place ", "Turn "))]
        if len(prompts) > confirmed_prompts:
            confirm(prompts[-1])
            confirmed_prompts = len(prompts)
            station.send_ack(0, MAV_RESULT_TEMPORARILY_REJECTED)
            deadline = time.monotonic() + timeout_s
    raise TimeoutError(f"the calibration did not end within {timeout_s:g} s of its last step")


def _asked_position(station: GroundStation) -> int | None:
    msg = station.conversation.last.get("COMMAND_LONG")
    if msg is None or msg.command != VEHICLE_POS:
        return None
    return int(msg.param1)


def _ending(station: GroundStation, seen: int, ok: bool) -> Outcome:
    for _, text in station.conversation.texts[seen:]:
        if text.startswith("Calibration"):
            return Outcome(ok, text)
    return Outcome(ok, "Calibration successful" if ok else "Calibration FAILED")


def _compass(
    station: GroundStation, timeout_s: float, on_progress: Callable[[float], None] | None
) -> Outcome:
    reports: list[Any] = []
    last_pct = [-1.0]

    def on(msg: Any) -> None:
        kind = msg.get_type()
        if kind == "MAG_CAL_PROGRESS" and on_progress is not None:
            if msg.completion_pct != last_pct[0]:
                last_pct[0] = float(msg.completion_pct)
                on_progress(last_pct[0])
        elif kind == "MAG_CAL_REPORT":
            reports.append(msg)

    with station.listening(on):
        station.wait_until("MAG_CAL_REPORT", lambda: bool(reports), timeout_s=timeout_s)
    report = reports[0]
    ok = int(report.cal_status) == MAG_CAL_SUCCESS
    offsets = ", ".join(f"{v:.1f}" for v in (report.ofs_x, report.ofs_y, report.ofs_z))
    summary = (
        f"compass fitness {report.fitness:.1f} mGauss, offsets {offsets} mGauss, "
        f"{'saved' if report.autosaved else 'not saved (accept it)'}"
        if ok
        else f"compass calibration failed (MAG_CAL_REPORT status {int(report.cal_status)})"
    )
    return Outcome(ok, summary)
