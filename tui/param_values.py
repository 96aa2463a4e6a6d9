"""Parameter values as the screen shows them, and a typed value checked before it is sent.

Every value travels in PARAM_VALUE's float32 (the bridge sends all of them as
MAV_PARAM_TYPE_REAL32), so 0.1 arrives as 0.100000001490116. ``format_value`` shows the
shortest decimal that rounds to that float32 ("0.1"), which is also how the bridge reads a
float32 it is sent; ``parse_value`` checks text against the metadata (number, whole number for
Int32 and enumerations, min/max, the enumeration's numbers or names) on that same float32
value, so what passes here is what the bridge's own range check sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tui.param_metadata import ParamMeta

__all__ = [
    "ParsedValue",
    "as_float32",
    "format_bound",
    "format_number",
    "format_range",
    "format_value",
    "parse_value",
]

FLOAT32_MAX = float(np.finfo(np.float32).max)
SCIENTIFIC_BELOW = 1e-4
SCIENTIFIC_FROM = 1e7
"""Magnitudes shown in scientific notation (1e-09), so a tiny noise density stays readable."""


def as_float32(value: float) -> float:
    """The shortest decimal that rounds to the float32 nearest ``value`` (0.1f -> 0.1)."""
    if not math.isfinite(value):
        return float(value)
    if abs(value) > FLOAT32_MAX:
        return math.copysign(math.inf, value)
    return float(str(np.float32(value)))


def format_number(value: float) -> str:
    """``value`` as float32 carries it, shortest form: 0.1, 50, -300, 1e-09."""
    if not math.isfinite(value):
        return str(value)
    f32 = np.float32(value)
    if f32 == 0:
        return "0"
    magnitude = abs(float(f32))
    if SCIENTIFIC_BELOW <= magnitude < SCIENTIFIC_FROM:
        return np.format_float_positional(f32, trim="-")
    return np.format_float_scientific(f32, trim="-", exp_digits=2)


def format_bound(value: float) -> str:
    """A range end from the metadata (a float64: the bridge checks against it exactly), to 7
    significant digits: pi shows as 3.141593, inside the range, not as float32's 3.1415927."""
    if math.isfinite(value) and value == math.floor(value) and abs(value) < 1e15:
        return str(int(value))
    return f"{value:.7g}"


def format_value(value: float, meta: ParamMeta | None) -> str:
    """The value column: the number, and for an enumeration its name ("10 ROLL_180_YAW_90")."""
    text = format_number(value)
    if meta is not None:
        label = meta.label(as_float32(value))
        if label is not None:
            return f"{text} {label}"
    return text


def format_range(meta: ParamMeta | None) -> str:
    """The range column: "0.8..1.2", "0..43 (42 choices)", or "" without metadata."""
    if meta is None:
        return ""
    low = "" if meta.minimum is None else format_bound(meta.minimum)
    high = "" if meta.maximum is None else format_bound(meta.maximum)
    text = f"{low}..{high}" if (low or high) else ""
    if meta.values:
        text = f"{text} ({len(meta.values)} choices)".strip()
    return text


@dataclass(frozen=True)
class ParsedValue:
    """A typed value that passed the checks: ``value`` is what goes in PARAM_SET (already
    the float32's shortest decimal), ``text`` how the screen repeats it."""

    value: float
    text: str


def _number_or_name(text: str, meta: ParamMeta | None) -> float | str:
    cleaned = text.strip()
    if not cleaned:
        return "type a value"
    if meta is not None and meta.values:
        head = cleaned.split()[0]
        for number, label in meta.values.items():
            if label.lower() in (cleaned.lower(), head.lower()):
                return float(number)
        cleaned = head  # "10 ROLL_180_YAW_90" (the value column's form) means 10
    try:
        return float(cleaned)
    except ValueError:
        if meta is not None and meta.values:
            return f"{text.strip()!r} is neither a number nor one of the names"
        return f"{text.strip()!r} is not a number"


def parse_value(text: str, meta: ParamMeta | None, name: str = "") -> ParsedValue | str:
    """``text`` as a value for the parameter ``meta`` describes, or why it cannot be sent.

    Numbers in any Python float form (1.5, -2e-3); for an enumeration its number or name
    (case-insensitive). Int32 and enumerations take whole numbers only; min/max and the
    enumeration's numbers are checked when the metadata has them."""
    label = name or (meta.name if meta is not None else "the parameter")
    number = _number_or_name(text, meta)
    if isinstance(number, str):
        return number
    if not math.isfinite(number):
        return f"{label} takes a finite number, not {text.strip()}"
    value = as_float32(number)
    if not math.isfinite(value):
        return f"{text.strip()} is too large for a 32-bit float"
    if meta is None:
        return ParsedValue(value, format_number(value))
    units = f" {meta.units}" if meta.units else ""
    if meta.is_integer and value != math.floor(value):
        return f"{label} takes whole numbers, not {format_number(value)}"
    # The bridge compares the float32's shortest decimal with its exact bounds: so does this.
    if meta.minimum is not None and value < meta.minimum:
        return f"{label} must be at least {format_bound(meta.minimum)}{units}"
    if meta.maximum is not None and value > meta.maximum:
        return f"{label} must be at most {format_bound(meta.maximum)}{units}"
    if meta.values and int(value) not in meta.values:
        return f"{label} has no choice {int(value)}: pick one of the listed values"
    return ParsedValue(value, format_value(value, meta))
