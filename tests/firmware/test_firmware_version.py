"""The simulated board reports the real firmware's version.

The firmware's version lives in its source (``FW_VERSION`` in imu_bridge_app.cpp, sent in
INFO); the Python simulator's is ``bridge.sim.sensor.FIRMWARE_VERSION``. A bridge log or a
ground station should not tell the two apart by version, so they must move together. Reading
the C source needs no toolchain; test_firmware_sim_firmware.py checks the built firmware's INFO
in the simulator against the same value.
"""

from __future__ import annotations

import re

from firmware_toolchain import SKETCH_DIR

from bridge.sim.sensor import DEFAULT_SIM_INFO, FIRMWARE_VERSION

_FW_VERSION = re.compile(r"FW_VERSION\[3\]\s*=\s*\{\s*(\d+)\s*,\s*(\d+)\s*,\s*(\d+)\s*\}")


def firmware_source_version() -> tuple[int, int, int]:
    """(major, minor, patch) as the sketch defines them."""
    found = _FW_VERSION.findall((SKETCH_DIR / "imu_bridge_app.cpp").read_text())
    assert len(found) == 1, f"expected one FW_VERSION definition, found {found}"
    major, minor, patch = (int(v) for v in found[0])
    return major, minor, patch


def test_simulated_board_reports_the_firmware_version() -> None:
    assert firmware_source_version() == FIRMWARE_VERSION
    assert DEFAULT_SIM_INFO.firmware_version == FIRMWARE_VERSION
