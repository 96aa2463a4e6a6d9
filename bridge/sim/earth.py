"""The Earth as the simulator sees it: a uniform magnetic field and uniform gravity.

Both are constant over the few metres a simulated run covers, so a plain vector in NED is enough.
The default field is roughly Denmark's (where the 2015 report was written): about 50 uT, dipping
70 deg below the horizon, declination 4 deg east.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge.records import STANDARD_GRAVITY_MPS2

GRAVITY_MPS2 = STANDARD_GRAVITY_MPS2
"""Gravity magnitude the simulator uses (conventional g, so a level still accelerometer reads
exactly (0, 0, -9.80665) m/s^2)."""
GRAVITY_NED_MPS2: tuple[float, float, float] = (0.0, 0.0, GRAVITY_MPS2)
"""Gravity vector in NED (pointing down)."""


@dataclass(frozen=True)
class MagneticField:
    """The local geomagnetic field.

    ``declination_deg`` is positive when magnetic north lies east of true north;
    ``inclination_deg`` positive when the field dips below the horizon (northern hemisphere).
    """

    intensity_ut: float = 50.0
    inclination_deg: float = 70.0
    declination_deg: float = 4.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.intensity_ut) and self.intensity_ut >= 0):
            raise ValueError(f"field intensity must be >= 0 uT, got {self.intensity_ut}")
        if not -90.0 <= self.inclination_deg <= 90.0:
            raise ValueError(f"inclination must be in -90..90 deg, got {self.inclination_deg}")
        if not math.isfinite(self.declination_deg):
            raise ValueError(f"declination must be finite, got {self.declination_deg}")

    @property
    def horizontal_ut(self) -> float:
        return self.intensity_ut * math.cos(math.radians(self.inclination_deg))

    def ned_ut(self) -> np.ndarray:
        """The field vector (north, east, down) in uT."""
        inc = math.radians(self.inclination_deg)
        dec = math.radians(self.declination_deg)
        horizontal = self.intensity_ut * math.cos(inc)
        return np.array(
            [
                horizontal * math.cos(dec),
                horizontal * math.sin(dec),
                self.intensity_ut * math.sin(inc),
            ]
        )


DEFAULT_FIELD = MagneticField()
