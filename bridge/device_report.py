"""What the bridge says about the device it found: one line naming it (short enough for one
50-character STATUSTEXT) and the warnings its INFO calls for."""

from __future__ import annotations

from bridge import mpu9250
from bridge.records import DeviceInfo

MODELS = {mpu9250.WHO_AM_I_MPU9250: "MPU-9250", mpu9250.WHO_AM_I_MPU9255: "MPU-9255"}
"""The sensors the firmware supports, by WHO_AM_I."""


def describe_device(info: DeviceInfo) -> str:
    """E.g. "MPU-9250 fw 1.0.0 200Hz 250dps 2g"."""
    model = MODELS.get(info.who_am_i, f"0x{info.who_am_i:02X}")
    return (
        f"{model} fw {'.'.join(map(str, info.firmware_version))} {info.rate_hz}Hz "
        f"{info.gyro_range_dps}dps {info.accel_range_g}g"
    )


def device_warnings(info: DeviceInfo) -> list[str]:
    """An unexpected sensor, or a magnetometer that does not answer or is not an AK8963."""
    warnings = []
    if info.who_am_i not in MODELS:
        expected = " or ".join(f"0x{code:02X}" for code in MODELS)
        warnings.append(f"unexpected WHO_AM_I 0x{info.who_am_i:02X} (expected {expected})")
    if not info.mag_present:
        warnings.append("magnetometer (AK8963) not answering: heading from the gyro only")
    elif info.ak8963_wia != mpu9250.AK8963_WIA:
        warnings.append(
            f"unexpected AK8963 WIA 0x{info.ak8963_wia:02X} "
            f"(expected 0x{mpu9250.AK8963_WIA:02X}): is this an MPU-9250?"
        )
    return warnings
