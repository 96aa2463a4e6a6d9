"""Locating the tools the firmware tests need, with the skip-or-fail rule they share.

On a developer machine without the AVR toolchain (or a host C compiler) the firmware tests skip
and say what to install. In CI (the ``CI`` environment variable is set) a missing tool is a
failure instead: ``.ci/run`` installs the toolchain, so a skip there would hide a broken setup.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

REPO_DIR = Path(__file__).resolve().parents[2]
FIRMWARE_DIR = REPO_DIR / "firmware"
SKETCH_DIR = FIRMWARE_DIR / "imu_bridge"
VECTORS_PATH = FIRMWARE_DIR / "protocol-vectors.json"
ARDUINO_CORE_DIR = Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino")

AVR_TOOLCHAIN_HINT = "apt-get install gcc-avr avr-libc binutils-avr arduino-core-avr"


def in_ci() -> bool:
    return bool(os.environ.get("CI"))


def missing(what: str, hint: str) -> None:
    """Skip the test (developer machine) or fail it (CI) because ``what`` is not installed."""
    message = f"{what} not found; install it with: {hint}"
    if in_ci():
        pytest.fail(f"CI is set, so the firmware tests must run: {message}")
    pytest.skip(message)


def require_tool(name: str, hint: str) -> str:
    """The full path of the program ``name``, or skip/fail as ``missing`` does."""
    path = shutil.which(name)
    if path is None:
        missing(f"'{name}'", hint)
    assert path is not None
    return path


def require_avr_toolchain() -> None:
    """avr-gcc, avr-size, make and Debian's Arduino AVR core, as firmware/Makefile needs."""
    require_tool("make", "apt-get install make")
    for tool in ("avr-gcc", "avr-g++", "avr-objcopy", "avr-size"):
        require_tool(tool, AVR_TOOLCHAIN_HINT)
    if not (ARDUINO_CORE_DIR / "Arduino.h").is_file():
        missing(f"the Arduino AVR core ({ARDUINO_CORE_DIR})", AVR_TOOLCHAIN_HINT)
