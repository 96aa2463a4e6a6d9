"""Board orientations by ArduPilot's rotation names (AP_Math/rotations.h, MAV_SENSOR_ORIENTATION).

A rotation maps a vector in the sensor's axes to the vehicle body frame FRD:
``body = R @ sensor``. ArduPilot defines each named rotation as the Euler rotation
``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` of the angles in its name, which is how the matrices are built
here. The default, ``ROLL_180_YAW_90``, is the 2015 report's mounting: IMU y axis forward and
z axis up, so body = (imu_y, imu_x, -imu_z).
"""

from __future__ import annotations

import math
import re

import numpy as np

ROTATION_NAMES: dict[int, str] = {
    0: "NONE",
    1: "YAW_45",
    2: "YAW_90",
    3: "YAW_135",
    4: "YAW_180",
    5: "YAW_225",
    6: "YAW_270",
    7: "YAW_315",
    8: "ROLL_180",
    9: "ROLL_180_YAW_45",
    10: "ROLL_180_YAW_90",
    11: "ROLL_180_YAW_135",
    12: "PITCH_180",
    13: "ROLL_180_YAW_225",
    14: "ROLL_180_YAW_270",
    15: "ROLL_180_YAW_315",
    16: "ROLL_90",
    17: "ROLL_90_YAW_45",
    18: "ROLL_90_YAW_90",
    19: "ROLL_90_YAW_135",
    20: "ROLL_270",
    21: "ROLL_270_YAW_45",
    22: "ROLL_270_YAW_90",
    23: "ROLL_270_YAW_135",
    24: "PITCH_90",
    25: "PITCH_270",
    26: "PITCH_180_YAW_90",
    27: "PITCH_180_YAW_270",
    28: "ROLL_90_PITCH_90",
    29: "ROLL_180_PITCH_90",
    30: "ROLL_270_PITCH_90",
    31: "ROLL_90_PITCH_180",
    32: "ROLL_270_PITCH_180",
    33: "ROLL_90_PITCH_270",
    34: "ROLL_180_PITCH_270",
    35: "ROLL_270_PITCH_270",
    36: "ROLL_90_PITCH_180_YAW_90",
    37: "ROLL_90_YAW_270",
    39: "PITCH_315",
    40: "ROLL_90_PITCH_315",
    41: "PITCH_7",
    42: "ROLL_45",
    43: "ROLL_315",
}
"""ArduPilot rotation numbers and names. 38 (ROLL_90_PITCH_68_YAW_293) is left out: ArduPilot
implements it with rounded angles that its name does not state exactly."""

DEFAULT_BOARD_ORIENTATION = "ROLL_180_YAW_90"

_PART = re.compile(r"(ROLL|PITCH|YAW)_(\d+)")


def _axis_rotation(axis: str, angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    # Snap to exact values so right-angle rotations are exact permutations.
    c = round(c) if abs(c - round(c)) < 1e-12 else c
    s = round(s) if abs(s - round(s)) < 1e-12 else s
    if axis == "ROLL":
        return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "PITCH":
        return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rotation_matrix(name: str | int) -> np.ndarray:
    """The 3x3 matrix of an ArduPilot rotation, given by name (any case, with or without the
    ``ROTATION_`` prefix) or by number."""
    if isinstance(name, int):
        if name not in ROTATION_NAMES:
            raise ValueError(
                f"unknown rotation number {name}; expected one of {sorted(ROTATION_NAMES)}"
            )
        key = ROTATION_NAMES[name]
    else:
        key = name.strip().upper().removeprefix("ROTATION_")
        if key.isdigit():
            return rotation_matrix(int(key))
        if key not in ROTATION_NAMES.values():
            raise ValueError(
                f"unknown board orientation {name!r}; expected an ArduPilot rotation name such as "
                f"NONE, YAW_90, ROLL_180 or {DEFAULT_BOARD_ORIENTATION}"
            )
    if key == "NONE":
        return np.eye(3)
    angles = {"ROLL": 0.0, "PITCH": 0.0, "YAW": 0.0}
    for axis, deg in _PART.findall(key):
        angles[axis] = float(deg)
    return (
        _axis_rotation("YAW", angles["YAW"])
        @ _axis_rotation("PITCH", angles["PITCH"])
        @ _axis_rotation("ROLL", angles["ROLL"])
    )
