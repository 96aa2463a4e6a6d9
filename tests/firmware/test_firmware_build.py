"""firmware/Makefile builds the sketch with avr-gcc against Debian's Arduino core.

The build goes into a fresh directory (so it proves a clean build, and takes a couple of
seconds), and the default ``make -C firmware`` produces the firmware/build/imu_bridge.elf and
.hex that the simulation harness and avrdude use.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest
from firmware_toolchain import AVR_TOOLCHAIN_HINT, FIRMWARE_DIR, require_avr_toolchain, require_tool

FLASH_LIMIT_BYTES = 30720
"""ATmega328P flash left by the Nano's (old, 2 KB) bootloader."""
RAM_LIMIT_BYTES = 1024
"""Half of the 2 KB SRAM for globals; the rest is stack (the deepest path needs a few hundred)."""
FORBIDDEN_SYMBOLS = re.compile(
    r"printf|scanf|__addsf3|__mulsf3|__divsf3|__fixsf|__floatsi|dtostr|String|HardwareSerial"
)
"""Nothing of String, printf or software floating point belongs in the firmware, nor the core's
HardwareSerial (firmware/imu_bridge/serial_port.cpp replaces it, and both would claim the USART
interrupts)."""


def make(*args: str) -> subprocess.CompletedProcess[str]:
    jobs = str(max(1, min(8, os.cpu_count() or 1)))
    return subprocess.run(
        ["make", "-C", str(FIRMWARE_DIR), f"-j{jobs}", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def intel_hex_data_bytes(path: Path) -> int:
    """Data bytes in an Intel HEX file, checking every record's checksum on the way."""
    total = 0
    lines = path.read_text().split()
    assert lines[-1] == ":00000001FF", "no end-of-file record"
    for line in lines:
        assert line.startswith(":"), line
        record = bytes.fromhex(line[1:])
        assert len(record) == record[0] + 5, line
        assert sum(record) % 256 == 0, f"bad checksum: {line}"
        if record[3] == 0x00:
            total += record[0]
    return total


@pytest.fixture(scope="module")
def fresh_build(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    require_avr_toolchain()
    build_dir = tmp_path_factory.mktemp("firmware_build")
    done = make(f"BUILD={build_dir}")
    assert done.returncode == 0, f"make failed:\n{done.stdout}\n{done.stderr}"
    return build_dir, done.stdout


def test_clean_build_produces_elf_and_hex(fresh_build: tuple[Path, str]) -> None:
    build_dir, _ = fresh_build
    assert (build_dir / "imu_bridge.elf").read_bytes()[:4] == b"\x7fELF"
    assert intel_hex_data_bytes(build_dir / "imu_bridge.hex") > 4000


def test_sketch_builds_without_warnings(fresh_build: tuple[Path, str]) -> None:
    _, output = fresh_build
    # The core and Wire are built with warnings off, as the IDE does; the sketch with -Wall -Wextra.
    assert "warning:" not in output


def test_flash_and_ram_use_are_printed_and_fit(fresh_build: tuple[Path, str]) -> None:
    build_dir, output = fresh_build
    program = re.search(r"Program:\s+(\d+) bytes", output)
    data = re.search(r"Data:\s+(\d+) bytes", output)
    assert program and data, f"make did not print the avr-size summary:\n{output}"
    flash_bytes, ram_bytes = int(program.group(1)), int(data.group(1))
    assert flash_bytes <= FLASH_LIMIT_BYTES
    assert ram_bytes <= RAM_LIMIT_BYTES
    # What avrdude would write is exactly what avr-size counted.
    assert intel_hex_data_bytes(build_dir / "imu_bridge.hex") == flash_bytes


def test_firmware_has_no_printf_string_or_float_code(fresh_build: tuple[Path, str]) -> None:
    build_dir, _ = fresh_build
    nm = require_tool("avr-nm", AVR_TOOLCHAIN_HINT)
    symbols = subprocess.run(
        [nm, "-C", str(build_dir / "imu_bridge.elf")], capture_output=True, text=True, check=True
    ).stdout
    assert "I2cBus::read_regs" in symbols  # the sketch is really in there
    assert FORBIDDEN_SYMBOLS.findall(symbols) == []


def test_default_make_leaves_elf_and_hex_in_firmware_build() -> None:
    require_avr_toolchain()
    done = make()
    assert done.returncode == 0, f"make failed:\n{done.stdout}\n{done.stderr}"
    elf = FIRMWARE_DIR / "build" / "imu_bridge.elf"
    hex_file = FIRMWARE_DIR / "build" / "imu_bridge.hex"
    assert elf.is_file() and hex_file.is_file()
    assert hex_file.stat().st_mtime >= elf.stat().st_mtime
    assert "Program:" in done.stdout  # the size summary, also when nothing was rebuilt
