"""The simulated Arduino's settings and counters (``bridge.sim.arduino``)."""

from __future__ import annotations

from dataclasses import dataclass

FORMATS = ("binary", "text")
"""The wire formats the simulated board speaks."""


@dataclass(frozen=True)
class SimArduinoSettings:
    """How the simulated board behaves.

    ``scenario`` names a motion from ``bridge.sim.scenarios``; ``fmt`` is ``"binary"`` or
    ``"text"``; ``rate_hz`` the boot sample rate; ``seed`` makes motion and sensor noise
    reproducible (every boot replays the same data). ``realtime`` paces samples on the clock;
    False produces them as fast as the host reads. ``link_path``: a stable symlink to the pty
    slave, so a consumer can reopen it by name after ``replug()``. ``reset_on_open`` reboots the
    board when a host opens the port, as DTR does on a Nano; ``boot_delay_s`` is the time from
    that open (or from ``start``/``replug``) to INFO.
    """

    scenario: str = "tumble"
    fmt: str = "binary"
    rate_hz: float = 200.0
    seed: int = 0
    realtime: bool = True
    link_path: str | None = None
    reset_on_open: bool = True
    boot_delay_s: float = 0.05


DEFAULT_SIM_ARDUINO = SimArduinoSettings()


@dataclass(slots=True)
class SimArduinoStats:
    """Counters since ``start()``; bytes are wire bytes incl. COBS framing or newlines.
    ``stats()`` hands out a copy; the simulator thread updates its own."""

    boots: int = 0
    samples_generated: int = 0
    samples_sent: int = 0
    samples_dropped: int = 0
    """Generated while nobody listened or the pty buffer was full; lost like on a UART."""
    bytes_sent: int = 0
    infos_sent: int = 0
    commands_received: int = 0
    commands_rejected: int = 0
    stalls: int = 0
    """Times the thread fell more than 1 s behind and resumed from the current time."""
    host_attached: bool = False
