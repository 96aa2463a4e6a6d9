"""Where the firmware and its simulation harness are, and how to build them.

``imu-bridge run --sim firmware`` needs two build products: the firmware ELF (``make -C
firmware``) and the simavr harness that runs it (``make -C firmware/sim``). They are looked for,
in this order:

1. a checkout given by the caller (``repo_dir``) or by the ``IMU_BRIDGE_REPO`` environment
   variable: its ``firmware/build`` and ``firmware/sim/build``;
2. the checkout this package was imported from (running from a clone, or an editable install);
3. the current directory, or one of its parents, when it is a checkout;
4. the firmware sources installed with the package (``bridge/firmware_src``, shipped in the
   wheel), built into the user's cache folder (``platformdirs.user_cache_dir("imu-bridge")``)
   by ``imu-bridge firmware build``.

So a clone works as is after ``make``, and a plain ``pip install`` works anywhere after
``imu-bridge firmware build``. When the files are missing, the error names them and the exact
command that builds them.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import platformdirs

from bridge import __version__
from bridge.sources.base import SourceError

ENV_REPO = "IMU_BRIDGE_REPO"
"""Environment variable naming an imu-bridge checkout whose firmware to use."""
BUILD_COMMAND = "imu-bridge firmware build"
DEBIAN_PACKAGES = (
    "make gcc gcc-avr avr-libc binutils-avr arduino-core-avr simavr libsimavr-dev libelf-dev"
)
"""What building the firmware and the harness needs on Debian or Ubuntu."""
PACKAGE_ROOT = Path(__file__).resolve().parents[2]
"""The folder holding the ``bridge`` package: a checkout when running from one."""
PACKAGED_SOURCES = PACKAGE_ROOT / "bridge" / "firmware_src"
"""The firmware folder as the wheel installs it (absent in a checkout, which has ``firmware/``)."""


@dataclass(frozen=True)
class FirmwarePaths:
    """The firmware sources and where their build products are.

    ``source`` is the firmware folder (sketch, Makefile, ``sim/``); ``build`` and ``sim_build``
    are the ``BUILD`` folders of its two Makefiles; ``origin`` says how it was found (for
    messages).
    """

    source: Path
    build: Path
    sim_build: Path
    origin: str

    @property
    def harness(self) -> Path:
        return self.sim_build / "imu_sim"

    @property
    def firmware_elf(self) -> Path:
        return self.build / "imu_bridge.elf"

    @property
    def test_elf(self) -> Path:
        """The harness's own test firmware (``firmware/sim/testfw``)."""
        return self.sim_build / "testfw.elf"

    @property
    def in_place(self) -> bool:
        """Built inside the source folder (a checkout), not in the cache."""
        return self.build == self.source / "build"

    def make_commands(self) -> list[list[str]]:
        """The two ``make`` invocations that build everything here."""
        if self.in_place:
            return [["make", "-C", str(self.source)], ["make", "-C", str(self.source / "sim")]]
        return [
            ["make", "-C", str(self.source), f"BUILD={self.build}"],
            ["make", "-C", str(self.source / "sim"), f"BUILD={self.sim_build}"],
        ]

    def build_hint(self) -> str:
        """What a person runs to build the missing files."""
        makes = " && ".join(" ".join(cmd) for cmd in self.make_commands())
        return f"`{BUILD_COMMAND}` (or `{makes}`; Debian packages: {DEBIAN_PACKAGES})"

    def missing(self) -> list[Path]:
        return [p for p in (self.harness, self.firmware_elf) if not p.is_file()]


def _checkout_firmware(path: Path) -> Path | None:
    """``path/firmware`` when ``path`` is an imu-bridge checkout."""
    firmware = path / "firmware"
    if (firmware / "Makefile").is_file() and (firmware / "sim" / "Makefile").is_file():
        return firmware.resolve()
    return None


def _in_place(firmware: Path, origin: str) -> FirmwarePaths:
    return FirmwarePaths(firmware, firmware / "build", firmware / "sim" / "build", origin)


def cache_dir() -> Path:
    """Where the packaged firmware is built (per package version)."""
    return Path(platformdirs.user_cache_dir("imu-bridge")) / f"firmware-{__version__}"


def firmware_paths(repo_dir: str | os.PathLike[str] | None = None) -> FirmwarePaths:
    """The firmware to use (see the module docstring for the order); SourceError when there is
    none: an explicit checkout that is not one, or an installation without the sources."""
    explicit: tuple[str, Path] | None = None
    if repo_dir is not None:
        explicit = ("the given repository", Path(repo_dir))
    elif os.environ.get(ENV_REPO):
        explicit = (f"${ENV_REPO}", Path(os.environ[ENV_REPO]))
    if explicit is not None:
        what, path = explicit
        found = _checkout_firmware(path)
        if found is None:
            raise SourceError(
                f"{what} {path} is not an imu-bridge checkout (no firmware/Makefile and "
                f"firmware/sim/Makefile there); point {ENV_REPO} at the folder you cloned, or "
                f"unset it to use the firmware installed with the package"
            )
        return _in_place(found, f"{what} {path}")
    package_checkout = _checkout_firmware(PACKAGE_ROOT)
    if package_checkout is not None:
        return _in_place(package_checkout, "the checkout this package runs from")
    cwd = Path.cwd().resolve()
    for folder in (cwd, *cwd.parents):
        found = _checkout_firmware(folder)
        if found is not None:
            return _in_place(found, f"the checkout at {folder}")
    if (PACKAGED_SOURCES / "Makefile").is_file():
        build = cache_dir()
        return FirmwarePaths(PACKAGED_SOURCES, build / "firmware", build / "sim", "the package")
    raise SourceError(
        f"this installation has no firmware sources ({PACKAGED_SOURCES} is missing); reinstall "
        f"imu-bridge, or set {ENV_REPO} to an imu-bridge checkout"
    )


def toolchain_problem(for_firmware: bool = True) -> str | None:
    """What is missing to build the harness and its test firmware (and, ``for_firmware``, the
    Arduino firmware), or None when all is there."""
    missing = [tool for tool in ("make", "cc", "avr-gcc", "avr-size") if not shutil.which(tool)]
    headers = {
        "/usr/include/simavr/sim_avr.h": "libsimavr-dev",
        "/usr/include/libelf.h": "libelf-dev",
        "/usr/lib/avr/include/avr/io.h": "avr-libc",
    }
    if for_firmware:
        headers["/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h"] = (
            "arduino-core-avr"
        )
    missing += [f"{path} ({pkg})" for path, pkg in headers.items() if not Path(path).is_file()]
    if not missing:
        return None
    return (
        "the firmware simulation needs "
        + ", ".join(missing)
        + f" (Debian: apt-get install {DEBIAN_PACKAGES})"
    )


def run_make(command: list[str], timeout_s: float = 300.0) -> str:
    """Run one ``make`` command; its output, or SourceError with the tail of it."""
    try:
        done = subprocess.run(
            command, capture_output=True, text=True, timeout=timeout_s, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise SourceError(f"cannot run {' '.join(command)}: {exc}") from exc
    output = done.stdout + done.stderr
    if done.returncode != 0:
        tail = "\n".join(output.strip().splitlines()[-15:])
        raise SourceError(f"{' '.join(command)} failed (exit {done.returncode}):\n{tail}")
    return output


def build(paths: FirmwarePaths, timeout_s: float = 300.0) -> str:
    """Build the firmware and the harness (SourceError naming what is missing or what failed);
    returns make's output."""
    problem = toolchain_problem()
    if problem is not None:
        raise SourceError(problem)
    return "".join(run_make(cmd, timeout_s) for cmd in paths.make_commands())


def check_built(paths: FirmwarePaths, firmware_elf: Path | None = None) -> None:
    """SourceError naming the missing files and how to build them, if any is missing."""
    wanted = [
        ("simulation harness", paths.harness),
        ("firmware", firmware_elf or paths.firmware_elf),
    ]
    missing = [f"the {what} {path}" for what, path in wanted if not path.is_file()]
    if missing:
        raise SourceError(
            f"{' and '.join(missing)} {'is' if len(missing) == 1 else 'are'} not built "
            f"(firmware from {paths.origin}); build with {paths.build_hint()}"
        )
