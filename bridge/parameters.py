"""The bridge's MAVLink parameters, generated from the settings tree: what the parameter
protocol serves (``parameter_table``) and how a write changes the settings
(``apply_parameter``).

The table has a fixed order and count (the calibration terms, CAL_VERSION, then every settings
field declared with a parameter name, ``bridge.parameter_bindings``), so a ground station's
index-based requests stay valid; only values change.

CAL_VERSION (INT32) is the version of the calibration set in force
(``bridge.calibration.store``: versions number the sets as they were made; the file keeps the
current one and the five before it). Its enumeration lists the kept versions with what made
them and when; writing a kept version puts that set back in force (a rollback, or a roll
forward again after one) without making a new version, so the value read back is the value
written. A version no longer kept is refused with the versions that are.

``python3 -m bridge.parameters --write-metadata`` regenerates ``bridge/parameters.json``, the
QGroundControl parameter metadata (``bridge.parameter_metadata``); ``--check-metadata`` exits 1
when the committed file is out of date.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import sys
from collections.abc import Mapping, Sequence

from bridge.calibration.store import CalibrationHistory
from bridge.parameter_bindings import Binding, bindings
from bridge.parameter_table import ParameterSpec, ParameterTable, ParamType
from bridge.settings import PipelineSettings

CAL_VERSION = "CAL_VERSION"
CAL_VERSION_MAX = 1 << 24
"""Versions up to 2**24 travel exactly in PARAM_VALUE's float."""


def _cal_version_spec(history: CalibrationHistory | None) -> ParameterSpec:
    values: Mapping[int, str] = (
        {e.version: e.label() for e in history.entries} if history is not None else {}
    )
    return ParameterSpec(
        name=CAL_VERSION,
        type=ParamType.INT32,
        default=0.0 if history is None else float(history.current_version),
        minimum=0.0,
        maximum=float(CAL_VERSION_MAX),
        description="Calibration version in force (write a kept one to roll back)",
        group="Calibration",
        values=values,
        long_description=(
            "Version of the calibration set in force. Each calibration makes a new version; "
            "the calibration file keeps the current set and the five before it. Writing a kept "
            "version puts that set back in force (the values above change with it); writing "
            "the newer one again undoes the rollback."
        ),
        decimal_places=0,
    )


@functools.cache
def _by_name() -> Mapping[str, Binding]:
    return {b.spec.name: b for b in bindings()}


def _calibration_count() -> int:
    return sum(1 for b in bindings() if b.calibration)


def parameter_specs(history: CalibrationHistory | None = None) -> tuple[ParameterSpec, ...]:
    """Every parameter's spec in table order; CAL_VERSION lists the kept versions of
    ``history`` (none without one, as in the published metadata)."""
    specs = [b.spec for b in bindings()]
    specs.insert(_calibration_count(), _cal_version_spec(history))
    return tuple(specs)


def parameter_names() -> tuple[str, ...]:
    return tuple(s.name for s in parameter_specs())


def is_calibration_parameter(name: str) -> bool:
    """True for CAL_VERSION and the calibration terms: they live in the calibration file, the
    others in the config file."""
    return name == CAL_VERSION or (name in _by_name() and _by_name()[name].calibration)


def parameter_table(
    settings: PipelineSettings, history: CalibrationHistory | None = None
) -> ParameterTable:
    """The parameters with the values of ``settings`` (its ``calibration`` is the set in force)
    and CAL_VERSION from ``history`` (0 without one). Same names, order and count for any
    settings and history."""
    values = {b.spec.name: b.read(settings) for b in bindings()}
    values[CAL_VERSION] = 0.0 if history is None else float(history.current_version)
    return ParameterTable(parameter_specs(history), values)


def apply_parameter(
    settings: PipelineSettings,
    name: str,
    value: float,
    history: CalibrationHistory | None = None,
) -> PipelineSettings:
    """``settings`` with parameter ``name`` set to ``value``: a new PipelineSettings (for a
    calibration term, a new ``calibration``). ValueError with the reason when the value is
    refused: unknown name, wrong type, NaN, out of range, or refused by the settings (a
    CAL_VERSION that is not kept, a temperature below absolute zero...).

    CAL_VERSION needs ``history``; the result carries the set of that version, and the caller
    puts the version in force in the file (``SettingsStore.set_parameter`` does both)."""
    if name == CAL_VERSION:
        why = _cal_version_spec(history).check(value)
        if why is not None:
            raise ValueError(why)
        if history is None:
            raise ValueError("CAL_VERSION cannot be set: no calibration history is kept")
        entry = history.entry(int(value))
        return dataclasses.replace(settings, calibration=entry.calibration)
    binding = _by_name().get(name)
    if binding is None:
        raise ValueError(f"unknown parameter {name!r}")
    why = binding.spec.check(value)
    if why is not None:
        raise ValueError(why)
    try:
        return binding.write(settings, float(value))
    except (ValueError, TypeError) as exc:
        text = str(exc)
        raise ValueError(text if text.startswith(name) else f"{name}: {text}") from None


def main(argv: Sequence[str] | None = None) -> int:
    from bridge import parameter_metadata

    parser = argparse.ArgumentParser(
        prog="python3 -m bridge.parameters",
        description="List the bridge's MAVLink parameters, or write their QGroundControl "
        "metadata (bridge/parameters.json).",
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write-metadata", action="store_true", help="regenerate the JSON file")
    group.add_argument(
        "--check-metadata", action="store_true", help="exit 1 if the JSON file is out of date"
    )
    args = parser.parse_args(argv)
    path = parameter_metadata.METADATA_PATH
    if args.write_metadata:
        parameter_metadata.write_metadata(path)
        print(f"wrote {path} ({len(parameter_specs())} parameters)")
        return 0
    if args.check_metadata:
        if parameter_metadata.is_current(path):
            return 0
        print(f"{path} is out of date: run python3 -m bridge.parameters --write-metadata")
        return 1
    for spec in parameter_specs():
        unit = f" {spec.unit}" if spec.unit else ""
        print(
            f"{spec.name:16} {spec.type.value:6} {spec.default:<10g} "
            f"[{spec.minimum:g}, {spec.maximum:g}]{unit}  {spec.description}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
