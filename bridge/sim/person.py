"""The simulated person: what someone calibrating the device does with it, in simulated time.

Asked for an accelerometer position, the person reads the prompt, reaches for the device after a
human reaction time, turns it there and puts it down, never exactly: as with a square box on a
level table, each position is tilted by up to ``placement_tilt_deg`` about a random horizontal
axis and turned by up to ``placement_heading_deg`` about the vertical. For the compass they
tumble it through all orientations; for the gyro, level and simple accelerometer calibrations
they keep it still; for the gyro scale they make the full turns asked for about the axis asked
for. Afterwards they put the device back where the base scenario starts, and it carries on. All
choices come from one seeded generator, drawn in the order the requests come, so the same
requests give the same motion.

This module is the behaviour only; ``bridge.sim.operator`` reads a bridge's MAVLink traffic and
calls it, and ``bridge.sim.first_start`` calls it directly while it feeds calibration sessions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge import quaternion as qm
from bridge.records import AccelPosition
from bridge.sim.poses import ControllableMotion, MotionChange

Quat = tuple[float, float, float, float]

POSITION_EULER_DEG: dict[AccelPosition, tuple[float, float]] = {
    AccelPosition.LEVEL: (0.0, 0.0),
    AccelPosition.LEFT: (-90.0, 0.0),
    AccelPosition.RIGHT: (90.0, 0.0),
    AccelPosition.NOSEDOWN: (0.0, -90.0),
    AccelPosition.NOSEUP: (0.0, 90.0),
    AccelPosition.BACK: (180.0, 0.0),
}
"""(roll, pitch) of each of ArduPilot's six accelerometer positions, body FRD: on its LEFT side
is rolled left (the left side down), nose DOWN is pitched down, on its BACK is upside down."""


def position_attitude(position: AccelPosition, heading_rad: float) -> Quat:
    """The attitude (w, x, y, z) of ``position`` with the device facing ``heading_rad``."""
    try:
        roll, pitch = POSITION_EULER_DEG[position]
    except KeyError:
        raise ValueError(f"{position!r} is not one of the six accelerometer positions") from None
    return qm.from_euler(math.radians(roll), math.radians(pitch), heading_rad)


def heading_of(q: Quat | np.ndarray) -> float:
    """Which way the device faces (rad from north): its nose projected on the horizontal, or,
    when the nose points up or down, its top (up for nose down, down for nose up) projected."""
    nose = qm.rotate(q, (1.0, 0.0, 0.0))
    if math.hypot(nose[0], nose[1]) > 0.3:
        return math.atan2(nose[1], nose[0])
    down = qm.rotate(q, (0.0, 0.0, 1.0))
    sign = 1.0 if nose[2] < 0.0 else -1.0
    return math.atan2(sign * down[1], sign * down[0])


@dataclass(frozen=True)
class PersonSettings:
    """How the simulated person behaves (simulated seconds)."""

    reaction_s: tuple[float, float] = (0.8, 2.0)
    """From a request to the first move: reading the prompt and reaching for the device."""
    placement_tilt_deg: float = 0.5
    """Each accelerometer position is tilted by up to this much (the squareness of a box on a
    table; a six-position fit reads the misalignment terms from the directions, so each degree
    here costs about 0.017 in them)."""
    placement_heading_deg: float = 3.0
    """... and turned about the vertical by up to this much (harmless to the accelerometer)."""
    heading_deg: float | None = None
    """Heading the positions face; None: the heading of the device when the person takes it."""

    def __post_init__(self) -> None:
        low, high = self.reaction_s
        if not (0.0 <= low <= high and math.isfinite(high)):
            raise ValueError(f"reaction_s must be 0 <= low <= high, got {self.reaction_s!r}")
        for name in ("placement_tilt_deg", "placement_heading_deg"):
            value = getattr(self, name)
            if not (0.0 <= value < 20.0):
                raise ValueError(f"PersonSettings.{name} must be in [0, 20) deg, got {value!r}")


DEFAULT_PERSON = PersonSettings()


class SimulatedPerson:
    """Moves ``motion`` as a person would; each method returns the ``MotionChange`` made.

    Not thread-safe by itself: one caller (the operator's thread, or the first-start routine)
    drives a person. ``motion`` is safe to sample from another thread meanwhile.
    """

    def __init__(
        self, motion: ControllableMotion, settings: PersonSettings = DEFAULT_PERSON, seed: int = 0
    ) -> None:
        self.motion = motion
        self.settings = settings
        self._rng = np.random.default_rng([seed, 0x504552])
        self._heading: float | None = None
        self.holding = False
        """True from the first request until the device is put back (the base is paused)."""

    def _reaction(self) -> float:
        return float(self._rng.uniform(*self.settings.reaction_s))

    def _take(self) -> None:
        if not self.holding:
            self.holding = True
            self._heading = None

    def heading(self) -> float:
        """The heading the positions face (fixed once the person has taken the device)."""
        if self._heading is None:
            s = self.settings
            if s.heading_deg is not None:
                self._heading = math.radians(s.heading_deg)
            else:
                self._heading = heading_of(self.motion.truth_at(self.motion.now_s).quaternion)
        return self._heading

    def place(self, position: AccelPosition) -> MotionChange:
        """Turn the device into ``position`` (after a reaction time) and put it down there."""
        self._take()
        s = self.settings
        rng = self._rng
        heading = self.heading() + math.radians(s.placement_heading_deg) * rng.uniform(-1, 1)
        bearing = rng.uniform(0.0, 2.0 * math.pi)
        tilt = math.radians(s.placement_tilt_deg) * rng.uniform()
        # A tilt about a horizontal axis of the earth frame, applied after the position.
        off = qm.exp((tilt * math.cos(bearing), tilt * math.sin(bearing), 0.0))
        target = qm.multiply(off, position_attitude(position, float(heading)))
        return self.motion.turn_to(target, delay_s=self._reaction())

    def hold_still(self) -> MotionChange:
        """Stop the device where it is and keep it still."""
        self._take()
        return self.motion.hold()

    def tumble(self) -> MotionChange:
        """Turn the device through all orientations until told otherwise."""
        self._take()
        a, b, c = (float(p) for p in self._rng.uniform(0.0, 2.0 * math.pi, size=3))
        return self.motion.tumble(delay_s=self._reaction(), phases=(a, b, c))

    def turn_about(self, axis: str, turns: int) -> MotionChange:
        """``turns`` full turns about body ``axis`` ("X", "Y" or "Z"), then hold still."""
        self._take()
        return self.motion.turn_about(axis, turns, delay_s=self._reaction())

    def put_back(self) -> MotionChange:
        """Carry the device back to where the base scenario starts and let it carry on."""
        change = self.motion.resume_base(delay_s=self._reaction())
        self.holding = False
        self._heading = None
        return change
