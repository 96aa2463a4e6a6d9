"""The calibrations the walkthroughs offer, how each is started over MAVLink, and the words of
the bridge's prompts that the walkthroughs read.

The protocol is ArduPilot's, as the bridge speaks it (``bridge.mavlink.calibration_protocol``):
MAV_CMD_PREFLIGHT_CALIBRATION for gyro (param1 = 1), six-position accelerometer (param5 = 1)
and level (param5 = 2); MAV_CMD_DO_START_MAG_CAL for the compass; the bridge's own
MAV_CMD_USER_1 (param1 = 2, param2 = turns) for the gyro scale factors. Prompts are ArduPilot's
("Place vehicle on its LEFT side and press any key.") or the bridge's ("Turn the vehicle 2 full
turns about its Y axis and put it back.").
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass

from pymavlink.dialects.v20 import all as dialect

from bridge.mavlink.calibration_run import USER_GYRO_SCALE


class Kind(enum.Enum):
    GYRO = "gyro"
    ACCEL = "accel"
    LEVEL = "level"
    COMPASS = "compass"
    GYRO_SCALE = "gyro-scale"


@dataclass(frozen=True)
class KindInfo:
    """``title`` for menus, ``key`` that starts it, ``advice`` the one instruction line shown
    before and while it runs, ``expected_s`` how long the bridge normally takes once the device
    is in place (seconds; it sets when "no progress" is said), ``stepped`` True when the person
    confirms steps with Next."""

    title: str
    key: str
    advice: str
    expected_s: float
    stepped: bool = False


KINDS: dict[Kind, KindInfo] = {
    Kind.GYRO: KindInfo(
        "Gyroscope",
        "g",
        "Place the device on a surface and leave it still until the bar is full.",
        12.0,
    ),
    Kind.ACCEL: KindInfo(
        "Accelerometer (six positions)",
        "a",
        "Put the device in each position shown, hold it still, then press Next.",
        14.0,
        stepped=True,
    ),
    Kind.LEVEL: KindInfo(
        "Level",
        "l",
        "Place the device level, as it sits in the vehicle, and leave it still.",
        12.0,
    ),
    Kind.COMPASS: KindInfo(
        "Compass",
        "m",
        "Rotate the device slowly through all orientations, upside down included, until "
        "every section of the map is filled.",
        6.0,
    ),
    Kind.GYRO_SCALE: KindInfo(
        "Gyro scale",
        "t",
        "Turn the device the number of full turns shown about each axis, put it back where it "
        "was, then press Next.",
        20.0,
        stepped=True,
    ),
}

DEFAULT_TURNS = 1
"""Full turns per axis for the gyro scale calibration (the bridge takes 1..10)."""


def start_command(
    kind: Kind, turns: int = DEFAULT_TURNS, autosave: bool = False
) -> tuple[int, tuple[float, ...]]:
    """(MAV_CMD, the seven params) that start ``kind``. The compass starts with autosave off
    (param3 = 0) unless ``autosave``: the result then waits for Accept, so Accept means
    something and a poor fit can be thrown away."""
    if kind is Kind.GYRO:
        return dialect.MAV_CMD_PREFLIGHT_CALIBRATION, (1, 0, 0, 0, 0, 0, 0)
    if kind is Kind.ACCEL:
        return dialect.MAV_CMD_PREFLIGHT_CALIBRATION, (0, 0, 0, 0, 1, 0, 0)
    if kind is Kind.LEVEL:
        return dialect.MAV_CMD_PREFLIGHT_CALIBRATION, (0, 0, 0, 0, 2, 0, 0)
    if kind is Kind.COMPASS:
        return dialect.MAV_CMD_DO_START_MAG_CAL, (0, 0, 1 if autosave else 0, 0, 0, 0, 0)
    return dialect.MAV_CMD_USER_1, (USER_GYRO_SCALE, float(turns), 0, 0, 0, 0, 0)


def cancel_command(kind: Kind | None) -> tuple[int, tuple[float, ...]]:
    """The compass has its own cancel (DO_CANCEL_MAG_CAL); every other calibration, and one
    someone else started, is cancelled by PREFLIGHT_CALIBRATION with all parameters 0, as
    QGroundControl's cancel button does."""
    if kind is Kind.COMPASS:
        return dialect.MAV_CMD_DO_CANCEL_MAG_CAL, (0, 0, 0, 0, 0, 0, 0)
    return dialect.MAV_CMD_PREFLIGHT_CALIBRATION, (0, 0, 0, 0, 0, 0, 0)


# -- the six positions ----------------------------------------------------------------------

SIX_POSITIONS = (
    dialect.ACCELCAL_VEHICLE_POS_LEVEL,
    dialect.ACCELCAL_VEHICLE_POS_LEFT,
    dialect.ACCELCAL_VEHICLE_POS_RIGHT,
    dialect.ACCELCAL_VEHICLE_POS_NOSEDOWN,
    dialect.ACCELCAL_VEHICLE_POS_NOSEUP,
    dialect.ACCELCAL_VEHICLE_POS_BACK,
)
"""ACCELCAL_VEHICLE_POS values in ArduPilot's order (the order the bridge asks for them)."""
POSITION_SUCCESS = dialect.ACCELCAL_VEHICLE_POS_SUCCESS
POSITION_FAILED = dialect.ACCELCAL_VEHICLE_POS_FAILED

POSITION_WORDS = {
    dialect.ACCELCAL_VEHICLE_POS_LEVEL: "level",
    dialect.ACCELCAL_VEHICLE_POS_LEFT: "on its LEFT side",
    dialect.ACCELCAL_VEHICLE_POS_RIGHT: "on its RIGHT side",
    dialect.ACCELCAL_VEHICLE_POS_NOSEDOWN: "nose DOWN",
    dialect.ACCELCAL_VEHICLE_POS_NOSEUP: "nose UP",
    dialect.ACCELCAL_VEHICLE_POS_BACK: "on its BACK",
}
"""ArduPilot's words for the positions, as in its prompts."""

POSITION_UP = {
    dialect.ACCELCAL_VEHICLE_POS_LEVEL: (0.0, 0.0, -1.0),
    dialect.ACCELCAL_VEHICLE_POS_LEFT: (0.0, 1.0, 0.0),
    dialect.ACCELCAL_VEHICLE_POS_RIGHT: (0.0, -1.0, 0.0),
    dialect.ACCELCAL_VEHICLE_POS_NOSEDOWN: (-1.0, 0.0, 0.0),
    dialect.ACCELCAL_VEHICLE_POS_NOSEUP: (1.0, 0.0, 0.0),
    dialect.ACCELCAL_VEHICLE_POS_BACK: (0.0, 0.0, 1.0),
}
"""Where "up" is in the body frame FRD in each position: a still accelerometer reads g times
this (level reads (0, 0, -g); on its left side the right side, +y, is up)."""

AXES = ("X", "Y", "Z")
"""The gyro scale calibration's axes, in the order the bridge asks for them."""

_POSITION_RE = re.compile(
    r"Place vehicle (level|on its LEFT side|on its RIGHT side|nose DOWN|nose UP|on its BACK)"
)
_TURNS_RE = re.compile(r"Turn the vehicle (\d+) full turns? about its ([XYZ]) axis")
_WORD_POSITIONS = {words: position for position, words in POSITION_WORDS.items()}


def asked_position(text: str) -> int | None:
    """The position a six-position prompt asks for (it may follow a reason), or None."""
    match = _POSITION_RE.search(text)
    return None if match is None else _WORD_POSITIONS[match.group(1)]


def asked_turns(text: str) -> tuple[int, int] | None:
    """(axis index 0..2, full turns) a gyro-scale prompt asks for, or None."""
    match = _TURNS_RE.search(text)
    return None if match is None else (AXES.index(match.group(2)), int(match.group(1)))


def reason_before_prompt(text: str) -> str:
    """What went wrong, when a prompt repeats after a reason ("The vehicle did not keep still
    (...). Place vehicle level and press any key."): the part before the prompt, else ""."""
    for pattern in (_POSITION_RE, _TURNS_RE):
        match = pattern.search(text)
        if match is not None:
            return text[: match.start()].strip()
    return ""


# -- compass --------------------------------------------------------------------------------

FITNESS_GOOD_MGAUSS = 8.0
FITNESS_OK_MGAUSS = 16.0
"""Fitness bands (RMS residual of the fit, mGauss; lower is better), from ArduPilot's
COMPASS_CAL_FIT settings: 8 is its "Strict", 16 its default acceptance limit. Green up to 8,
yellow up to 16, red beyond (a fit ArduPilot would reject with its default setting)."""


def fitness_band(fitness_mgauss: float) -> str:
    """ "good" (green), "fair" (yellow) or "poor" (red)."""
    if fitness_mgauss <= FITNESS_GOOD_MGAUSS:
        return "good"
    if fitness_mgauss <= FITNESS_OK_MGAUSS:
        return "fair"
    return "poor"


MAG_CAL_FAILURES = {
    dialect.MAG_CAL_FAILED: "the fit failed",
    dialect.MAG_CAL_FAILED_ORIENTATION: "the compass orientation looks wrong",
    dialect.MAG_CAL_FAILED_RADIUS: "the field strength is implausible (a magnet or metal nearby?)",
}
"""MAG_CAL_REPORT.cal_status of a failure, in words (the STATUSTEXT says more)."""
