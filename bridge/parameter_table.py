"""The bridge's parameters as the MAVLink parameter protocol serves them: what each one is
(``ParameterSpec``: name, type, unit, range, default, description) and its current value.

The table knows nothing of MAVLink or of the settings it stands for: ``bridge.parameters`` builds
it from the settings tree and the calibration set, and maps a write back onto them; the MAVLink
endpoint serves it (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET) and checks a write against
the spec before it asks the pipeline to apply it.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field

PARAM_ID_MAX_LEN = 16
"""PARAM_VALUE.param_id is char[16]: names are at most 16 ASCII characters."""


class ParamType(enum.Enum):
    """The MAV_PARAM_TYPE a parameter is sent as."""

    REAL32 = "REAL32"
    INT32 = "INT32"


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: ``name`` (ArduPilot's where one exists), ``type``, ``unit`` (as
    QGroundControl's metadata writes it, e.g. "rad/s", "m/s/s", "Hz", "" for none), inclusive
    ``minimum``/``maximum``, ``default``, a one-line ``description`` and optional ``values``
    (an INT32 enumeration: value -> label). ``group`` sorts parameters in a ground station's
    list (e.g. "Calibration", "EKF", "Streams").

    ``long_description`` is the full text a ground station shows on request (QGroundControl's
    ``longDesc``), ``decimal_places`` how many decimals it displays (None: it decides), and
    ``refused`` says why particular numbers of an enumeration are not among its ``values``
    (e.g. an ArduPilot rotation the bridge does not implement), so that the refusal names the
    reason instead of listing every allowed value."""

    name: str
    type: ParamType
    default: float
    minimum: float
    maximum: float
    description: str
    unit: str = ""
    group: str = ""
    values: Mapping[int, str] = field(default_factory=dict)
    long_description: str = ""
    decimal_places: int | None = None
    refused: Mapping[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (0 < len(self.name) <= PARAM_ID_MAX_LEN and self.name.isascii()):
            raise ValueError(f"parameter name {self.name!r} must be 1..16 ASCII characters")
        if not self.minimum <= self.default <= self.maximum:
            raise ValueError(
                f"parameter {self.name}: default {self.default} outside "
                f"[{self.minimum}, {self.maximum}]"
            )
        if not (math.isfinite(self.minimum) and math.isfinite(self.maximum)):
            raise ValueError(f"parameter {self.name}: its range must be finite")
        if self.decimal_places is not None and self.decimal_places < 0:
            raise ValueError(f"parameter {self.name}: decimal_places must be >= 0")

    def check(self, value: float) -> str | None:
        """Why ``value`` cannot be written to this parameter, or None when it can."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{self.name} takes a number, not {type(value).__name__}"
        if not math.isfinite(value):
            return f"{self.name} must be a finite number, got {value}"
        if self.type is ParamType.INT32 and value != math.floor(value):
            return f"{self.name} takes whole numbers, got {value:g}"
        if not self.minimum <= value <= self.maximum:
            unit = f" {self.unit}" if self.unit else ""
            return f"{self.name} must be in {self.minimum:g}..{self.maximum:g}{unit}, got {value:g}"
        if self.values and int(value) not in self.values:
            why = self.refused.get(int(value))
            if why:
                return f"{self.name} {int(value)} is not supported: {why}"
            return f"{self.name} must be one of {_compact(self.values)}, got {int(value)}"
        return None


def _compact(numbers: Iterable[int]) -> str:
    """Whole numbers as short runs: 0..37, 39..43 (a STATUSTEXT has room for 50 characters)."""
    runs: list[list[int]] = []
    for n in sorted(numbers):
        if runs and n == runs[-1][1] + 1:
            runs[-1][1] = n
        else:
            runs.append([n, n])
    return ", ".join(
        str(a) if a == b else f"{a}, {b}" if b == a + 1 else f"{a}..{b}" for a, b in runs
    )


class ParameterTable:
    """The parameters in a fixed order (their 0-based index) and their current values.

    The order and count never change while the bridge runs, so a ground station's index-based
    requests stay valid; only values change (``set_value``).
    """

    def __init__(self, specs: Iterable[ParameterSpec], values: Mapping[str, float]):
        self._specs = tuple(specs)
        self._index = {spec.name: i for i, spec in enumerate(self._specs)}
        if len(self._index) != len(self._specs):
            names = [s.name for s in self._specs]
            twice = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"parameter names listed twice: {', '.join(twice)}")
        missing = [s.name for s in self._specs if s.name not in values]
        if missing:
            raise ValueError(f"no value for parameters: {', '.join(missing)}")
        self._values = {s.name: float(values[s.name]) for s in self._specs}

    def __len__(self) -> int:
        return len(self._specs)

    def __iter__(self) -> Iterator[ParameterSpec]:
        return iter(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def spec(self, name: str) -> ParameterSpec:
        return self._specs[self._index[name]]

    def index_of(self, name: str) -> int:
        return self._index[name]

    def at(self, index: int) -> ParameterSpec:
        return self._specs[index]

    def value(self, name: str) -> float:
        return self._values[name]

    def values(self) -> dict[str, float]:
        """A copy of every current value by name."""
        return dict(self._values)

    def check(self, name: str, value: float) -> str | None:
        """Why ``name`` cannot be set to ``value`` (unknown name, type, range), or None."""
        if name not in self._index:
            return f"unknown parameter {name!r}"
        return self.spec(name).check(value)

    def set_value(self, name: str, value: float) -> None:
        """Record a value that was applied; ValueError when the spec refuses it."""
        why = self.check(name, value)
        if why is not None:
            raise ValueError(why)
        self._values[name] = float(value)
