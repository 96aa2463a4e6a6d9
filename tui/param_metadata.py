"""The bridge's parameter metadata as the parameters screen reads it: units, ranges,
descriptions and enumeration names.

The file is ``bridge/parameters.json``, QGroundControl's component-information "parameter"
format (``version`` 1 and ``parameters``, each with ``name``, ``type`` "Float" or "Int32",
``shortDesc``, ``longDesc``, ``units``, ``default``, ``min``, ``max``, ``decimalPlaces``,
``group`` and, for enumerations, ``values`` [{"value", "description"}]). It ships in the bridge
package, so it is loaded with ``importlib.resources`` from package ``bridge`` and works from a
plain install. A ground station on another machine reads the same file (it is what the bridge
publishes), so nothing here needs the bridge's code.

A parameter the file does not describe still shows (as a float without a range); an entry the
file gets wrong is skipped with the reason kept in ``ParamMetadata.problems``, never raised.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from typing import Any

__all__ = ["ParamMeta", "ParamMetadata", "load_metadata", "parse_metadata"]

METADATA_PACKAGE = "bridge"
METADATA_FILE = "parameters.json"
TYPE_FLOAT = "Float"
TYPE_INT32 = "Int32"


@dataclass(frozen=True)
class ParamMeta:
    """One parameter's metadata. ``minimum``/``maximum`` are in ``units`` (None: no bound);
    ``values`` maps each allowed number of an enumeration to its name (empty: not one)."""

    name: str
    type: str = TYPE_FLOAT
    short_desc: str = ""
    long_desc: str = ""
    units: str = ""
    default: float | None = None
    minimum: float | None = None
    maximum: float | None = None
    decimal_places: int | None = None
    group: str = ""
    values: Mapping[int, str] | None = None

    @property
    def is_integer(self) -> bool:
        return self.type == TYPE_INT32 or bool(self.values)

    @property
    def enum(self) -> Mapping[int, str]:
        return self.values or {}

    def label(self, value: float) -> str | None:
        """The enumeration's name for ``value`` ("ROLL_180_YAW_90"), or None."""
        if not self.values or not math.isfinite(value) or value != math.floor(value):
            return None
        return self.values.get(int(value))

    def matches(self, needle: str) -> bool:
        """True when ``needle`` (already lower case) is in the name or a description."""
        return (
            needle in self.name.lower()
            or needle in self.short_desc.lower()
            or needle in self.long_desc.lower()
        )


@dataclass(frozen=True)
class ParamMetadata:
    """Every described parameter by name, and what could not be read (one line each)."""

    by_name: Mapping[str, ParamMeta]
    problems: tuple[str, ...] = ()

    def get(self, name: str) -> ParamMeta | None:
        return self.by_name.get(name)

    def __len__(self) -> int:
        return len(self.by_name)


def _number(entry: Mapping[str, Any], key: str) -> float | None:
    value = entry.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


def _values(raw: Any) -> dict[int, str]:
    if not isinstance(raw, list):
        return {}
    values: dict[int, str] = {}
    for item in raw:
        if not isinstance(item, Mapping):
            continue
        number = item.get("value")
        if isinstance(number, bool) or not isinstance(number, (int, float)):
            continue
        if not math.isfinite(number) or number != math.floor(number):
            continue
        values[int(number)] = str(item.get("description", number))
    return values


def _entry(raw: Mapping[str, Any]) -> ParamMeta:
    name = raw.get("name")
    if not isinstance(name, str) or not name:
        raise ValueError("an entry without a name")
    kind = raw.get("type", TYPE_FLOAT)
    places = raw.get("decimalPlaces")
    return ParamMeta(
        name=name,
        type=kind if kind in (TYPE_FLOAT, TYPE_INT32) else TYPE_FLOAT,
        short_desc=str(raw.get("shortDesc", "")),
        long_desc=str(raw.get("longDesc", "")),
        units=str(raw.get("units", "")),
        default=_number(raw, "default"),
        minimum=_number(raw, "min"),
        maximum=_number(raw, "max"),
        decimal_places=places if isinstance(places, int) and not isinstance(places, bool) else None,
        group=str(raw.get("group", "")),
        values=_values(raw.get("values")) or None,
    )


def parse_metadata(document: Any) -> ParamMetadata:
    """The metadata in a decoded JSON ``document``; bad entries are skipped and listed."""
    problems: list[str] = []
    entries: Iterable[Any] = ()
    if not isinstance(document, Mapping):
        problems.append("the metadata is not a JSON object")
    else:
        raw = document.get("parameters")
        if isinstance(raw, list):
            entries = raw
        else:
            problems.append("the metadata has no 'parameters' list")
    by_name: dict[str, ParamMeta] = {}
    for position, raw_entry in enumerate(entries):
        if not isinstance(raw_entry, Mapping):
            problems.append(f"parameter entry {position} is not an object")
            continue
        try:
            meta = _entry(raw_entry)
        except ValueError as exc:
            problems.append(f"parameter entry {position}: {exc}")
            continue
        by_name[meta.name] = meta
    return ParamMetadata(by_name, tuple(problems))


def load_metadata(package: str = METADATA_PACKAGE, filename: str = METADATA_FILE) -> ParamMetadata:
    """The metadata shipped in ``package`` (the bridge's ``parameters.json``). A missing or
    unreadable file gives empty metadata with the reason in ``problems``: the parameters still
    show, without units and ranges."""
    try:
        text = resources.files(package).joinpath(filename).read_text(encoding="utf-8")
        document = json.loads(text)
    except (OSError, ModuleNotFoundError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return ParamMetadata({}, (f"cannot read {package}/{filename}: {exc}",))
    return parse_metadata(document)
