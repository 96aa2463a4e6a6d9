"""The parameters' metadata as QGroundControl reads it: the component-information "parameter"
format (MAVLink's component_metadata/parameter.schema.json, COMP_METADATA_TYPE_PARAMETER).

One JSON object: ``version`` 1 (the only one QGroundControl's CompInfoParam loads) and
``parameters``, each with ``name``, ``type`` ("Float" or "Int32"), ``shortDesc``, ``longDesc``,
``units``, ``default``, ``min``, ``max``, ``decimalPlaces``, ``group`` and, for enumerations,
``values`` ([{"value", "description"}]). Generated from the specs with their defaults
(``bridge.parameters.parameter_specs``), committed as ``bridge/parameters.json`` and shipped
with the package; a test checks that the committed file is what the code generates.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bridge.parameter_table import ParameterSpec, ParamType

METADATA_PATH = Path(__file__).with_name("parameters.json")
FORMAT_VERSION = 1

NO_DEFAULT = frozenset({"CAL_VERSION"})
"""Parameters without a default to reset to: a ground station then offers no "reset to
default" (resetting CAL_VERSION would roll the calibration back to the identity)."""

_TYPES = {ParamType.REAL32: "Float", ParamType.INT32: "Int32"}


def _number(spec: ParameterSpec, value: float) -> int | float:
    return int(value) if spec.type is ParamType.INT32 else float(value)


def parameter_entry(spec: ParameterSpec) -> dict[str, Any]:
    """One parameter in QGroundControl's metadata format."""
    entry: dict[str, Any] = {
        "name": spec.name,
        "type": _TYPES[spec.type],
        "shortDesc": spec.description,
        "longDesc": spec.long_description or spec.description,
        "units": spec.unit,
    }
    if spec.name not in NO_DEFAULT:
        entry["default"] = _number(spec, spec.default)
    entry["min"] = _number(spec, spec.minimum)
    entry["max"] = _number(spec, spec.maximum)
    if spec.decimal_places is not None:
        entry["decimalPlaces"] = spec.decimal_places
    entry["group"] = spec.group
    if spec.values:
        entry["values"] = [
            {"value": number, "description": label} for number, label in spec.values.items()
        ]
    return entry


def metadata_document() -> dict[str, Any]:
    from bridge.parameters import parameter_specs

    return {
        "version": FORMAT_VERSION,
        "parameters": [parameter_entry(spec) for spec in parameter_specs()],
    }


def metadata_json() -> str:
    """The metadata file's text (stable: same code, same bytes)."""
    return json.dumps(metadata_document(), indent=2, ensure_ascii=False) + "\n"


def write_metadata(path: Path = METADATA_PATH) -> None:
    from bridge.toml_file import write_atomically

    write_atomically(path, metadata_json())


def is_current(path: Path = METADATA_PATH) -> bool:
    """True when the file at ``path`` is what the code generates."""
    try:
        return path.read_text(encoding="utf-8") == metadata_json()
    except OSError:
        return False
