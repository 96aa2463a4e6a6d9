"""Each MAVLink parameter tied to the setting it stands for: its spec, how to read its value from
a ``PipelineSettings`` and how to write one back (a new ``PipelineSettings``).

Two kinds:

- settings fields declared with ``bridge.settings_meta.setting(param=...)`` (and the endpoint's,
  ``bridge.settings.ENDPOINT_META``): generated, with the field's unit, range, default and
  docstring. A boolean is an INT32 0/1, a string with ``values`` an INT32 enumeration. A name
  given to fields of several sections (COMPASS_DEC: both estimators' ``declination_rad``) is one
  parameter: it reads the running estimator's field and writes all of them.
- the calibration set's terms, under ArduPilot's names where ArduPilot has the term
  (AP_InertialSensor's INS_*, AP_Compass's COMPASS_*, AP_AHRS's AHRS_TRIM_*) and in their
  style where it does not; written by hand here because ``CalibrationSet`` holds vectors and
  some terms are converted (``CALIBRATION_TERMS``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from bridge.calibration.model import CALIBRATION_LIMITS, IDENTITY_CALIBRATION, CalibrationSet
from bridge.fusion.ekf_settings import EkfSettings
from bridge.fusion.report2015 import Report2015Settings
from bridge.mavlink.endpoint import EndpointSettings
from bridge.parameter_table import ParameterSpec, ParamType
from bridge.settings import (
    DEFAULT_PIPELINE_SETTINGS,
    PipelineSettings,
    field_description,
    field_meta,
)
from bridge.settings_meta import BOOL_VALUES, SettingMeta, first_sentence
from bridge.units import UnitsSettings

Reader = Callable[[PipelineSettings], float]
Writer = Callable[[PipelineSettings, float], PipelineSettings]


@dataclass(frozen=True)
class Binding:
    """A parameter's spec, how its value is read from the settings and how a value is written
    (ValueError with the reason when the settings refuse it). ``calibration``: the value lives
    in the calibration set (and its file), not in the config file."""

    spec: ParameterSpec
    read: Reader
    write: Writer
    calibration: bool = False


SECTIONS: tuple[tuple[str | None, type, str], ...] = (
    (None, PipelineSettings, "Estimator"),
    ("units", UnitsSettings, "Board"),
    ("endpoint", EndpointSettings, "Streams"),
    ("ekf", EkfSettings, "EKF"),
    ("report2015", Report2015Settings, "Report 2015"),
)
"""Settings sections with parameters, in table order: (PipelineSettings attribute or None for
its own fields, class, parameter group)."""

UNSET_TEMPERATURE_C = -300.0
"""INS_GYR1_CALTEMP's "not set" (ArduPilot's value): no gyro temperature term."""


def plain(text: str) -> str:
    """A docstring as a ground station shows it (no reStructuredText literals)."""
    return text.replace("``", "")


def decimals_for(default: float, minimum: float, maximum: float) -> int:
    """Decimals that show three significant digits of the default (or, for a zero default, of
    the smaller end of the range)."""
    magnitudes = [abs(default)] if default else [abs(x) for x in (minimum, maximum) if x]
    if not magnitudes:
        return 3
    return max(0, min(12, 2 - math.floor(math.log10(min(magnitudes)))))


# --- settings fields -------------------------------------------------------------------------


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


@dataclass(frozen=True)
class _Field:
    section: str | None
    cls: type
    name: str
    meta: SettingMeta

    def get(self, settings: PipelineSettings) -> object:
        holder = settings if self.section is None else getattr(settings, self.section)
        return getattr(holder, self.name)

    def put(self, settings: PipelineSettings, value: object) -> PipelineSettings:
        change: dict[str, Any] = {self.name: value}
        if self.section is None:
            return dataclasses.replace(settings, **change)
        holder = dataclasses.replace(getattr(settings, self.section), **change)
        return dataclasses.replace(settings, **{self.section: holder})

    @property
    def kind(self) -> type:
        hint = _hints(self.cls)[self.name]
        if typing.get_origin(hint) is typing.Literal:
            return str
        if hint not in (bool, int, float, str):
            raise TypeError(f"{self.cls.__name__}.{self.name}: no parameter for {hint!r}")
        return typing.cast(type, hint)

    def to_param(self, value: object) -> float:
        kind = self.kind
        if kind is str:
            number = self.meta.label_number(str(value))
            if number is None:
                raise ValueError(
                    f"{self.name} {value!r} has no {self.meta.param} number; expected one of "
                    f"{', '.join((self.meta.values or {}).values())}"
                )
            return float(number)
        return float(typing.cast(float, value))

    def from_param(self, value: float) -> object:
        kind = self.kind
        if kind is bool:
            return bool(int(value))
        if kind is str:
            return (self.meta.values or {})[int(value)]
        if kind is int:
            return int(value)
        return float(value)


def _setting_fields() -> Iterator[tuple[str, list[_Field], str]]:
    """(parameter name, its fields, group) in table order."""
    by_param: dict[str, list[_Field]] = {}
    groups: dict[str, str] = {}
    for section, cls, group in SECTIONS:
        for f in dataclasses.fields(cls):
            meta = field_meta(cls, f.name)
            if meta.param is None:
                continue
            by_param.setdefault(meta.param, []).append(_Field(section, cls, f.name, meta))
            groups.setdefault(meta.param, meta.group or group)
    for param, fields in by_param.items():
        yield param, fields, groups[param]


def _setting_binding(param: str, fields: list[_Field], group: str) -> Binding:
    first = fields[0]
    meta, kind = first.meta, first.kind
    doc = plain(field_description(first.cls, first.name))
    default = first.to_param(first.get(DEFAULT_PIPELINE_SETTINGS))
    values: Mapping[int, str] = {}
    if kind is bool:
        values = BOOL_VALUES
    elif meta.values:
        values = meta.values
    if values:
        ptype, lo, hi = ParamType.INT32, float(min(values)), float(max(values))
    else:
        if meta.minimum is None or meta.maximum is None:
            raise TypeError(f"{param}: a numeric parameter needs a minimum and a maximum")
        ptype = ParamType.INT32 if kind is int else ParamType.REAL32
        lo, hi = float(meta.minimum), float(meta.maximum)
    spec = ParameterSpec(
        name=param,
        type=ptype,
        default=default,
        minimum=lo,
        maximum=hi,
        description=meta.label or first_sentence(doc),
        unit=meta.unit,
        group=group,
        values=values,
        long_description=doc,
        decimal_places=(
            0 if ptype is ParamType.INT32 else meta.decimals or decimals_for(default, lo, hi)
        ),
        refused=meta.refused or {},
    )

    def read(settings: PipelineSettings) -> float:
        chosen = next((f for f in fields if f.section == settings.estimator), first)
        return chosen.to_param(chosen.get(settings))

    def write(settings: PipelineSettings, value: float) -> PipelineSettings:
        for f in fields:
            settings = f.put(settings, f.from_param(value))
        return settings

    return Binding(spec, read, write)


# --- the calibration set ---------------------------------------------------------------------


def _identity(x: float) -> float:
    return x


def _ut_to_ardupilot_mgauss(offset_ut: float) -> float:
    # ArduPilot corrects S @ (raw + COMPASS_OFS) in mGauss; CalibrationSet S @ (raw - offset)
    # in uT, and 1 uT = 10 mGauss. (+ 0.0 turns -0.0 into 0.0.)
    return -10.0 * offset_ut + 0.0


def _ardupilot_mgauss_to_ut(ofs_mgauss: float) -> float:
    return -ofs_mgauss / 10.0 + 0.0


def _temperature_to_param(t_c: float) -> float:
    return UNSET_TEMPERATURE_C if math.isnan(t_c) else t_c


def _temperature_from_param(value: float) -> float:
    if value == UNSET_TEMPERATURE_C:
        return math.nan
    if value < -273.15:
        raise ValueError(
            f"INS_GYR1_CALTEMP {value:g} degC is below absolute zero; "
            f"{UNSET_TEMPERATURE_C:g} means not set"
        )
    return value


@dataclass(frozen=True)
class _CalTerm:
    field: str
    names: Sequence[str]
    unit: str
    minimum: float
    maximum: float
    decimals: int
    short: str
    """One line; ``{axis}`` is the axis (or term) name."""
    long: str
    to_param: Callable[[float], float] = _identity
    from_param: Callable[[float], float] = _identity


_XYZ = ("X", "Y", "Z")
_PAIRS = ("XY", "XZ", "YZ")

CALIBRATION_TERMS: tuple[_CalTerm, ...] = (
    _CalTerm(
        "gyro_bias_rads",
        ("INS_GYROFFS_X", "INS_GYROFFS_Y", "INS_GYROFFS_Z"),
        "rad/s",
        -0.5,
        0.5,
        5,
        "Gyro offset, {axis} axis",
        "Gyro bias subtracted from the reading (ArduPilot's INS_GYROFFS): "
        "w = scale * (w_raw - offset), body frame FRD, at INS_GYR1_CALTEMP.",
    ),
    _CalTerm(
        "gyro_scale",
        ("INS_GYRSCAL_X", "INS_GYRSCAL_Y", "INS_GYRSCAL_Z"),
        "",
        0.8,
        1.2,
        5,
        "Gyro scale factor, {axis} axis",
        "True rate over measured rate, from a known number of full turns about the axis "
        "(ArduPilot has no such parameter; the bridge's gyro-scale calibration sets it).",
    ),
    _CalTerm(
        "gyro_temp_coeff_rads_per_degc",
        ("INS_GYR_TC_X", "INS_GYR_TC_Y", "INS_GYR_TC_Z"),
        "rad/s/degC",
        -0.01,
        0.01,
        7,
        "Gyro offset temperature slope, {axis} axis",
        "Change of the gyro offset per degC away from INS_GYR1_CALTEMP: the offset in use is "
        "INS_GYROFFS + slope * (T - INS_GYR1_CALTEMP).",
    ),
    _CalTerm(
        "reference_temperature_c",
        ("INS_GYR1_CALTEMP",),
        "degC",
        UNSET_TEMPERATURE_C,
        150.0,
        1,
        "Gyro calibration temperature",
        "Die temperature at which the gyro offsets were measured (ArduPilot's "
        "INS_GYR1_CALTEMP); -300 means not set, which turns the temperature slope off.",
        _temperature_to_param,
        _temperature_from_param,
    ),
    _CalTerm(
        "accel_offset_mps2",
        ("INS_ACCOFFS_X", "INS_ACCOFFS_Y", "INS_ACCOFFS_Z"),
        "m/s/s",
        -3.5,
        3.5,
        4,
        "Accelerometer offset, {axis} axis",
        "Offset subtracted from the reading (ArduPilot's INS_ACCOFFS, same range): "
        "a = A @ (a_raw - offset), A symmetric with INS_ACCSCAL on its diagonal.",
    ),
    _CalTerm(
        "accel_scale",
        ("INS_ACCSCAL_X", "INS_ACCSCAL_Y", "INS_ACCSCAL_Z"),
        "",
        0.8,
        1.2,
        5,
        "Accelerometer scale, {axis} axis",
        "Diagonal of the accelerometer correction matrix A (ArduPilot's INS_ACCSCAL, same range).",
    ),
    _CalTerm(
        "accel_offdiag",
        ("INS_ACCODI_X", "INS_ACCODI_Y", "INS_ACCODI_Z"),
        "",
        -0.2,
        0.2,
        5,
        "Accelerometer misalignment, {axis} term",
        "Off-diagonal (cross-axis) terms of the symmetric accelerometer correction matrix A, "
        "_X = xy, _Y = xz, _Z = yz as COMPASS_ODI (ArduPilot stores none for the accelerometer).",
    ),
    _CalTerm(
        "mag_offset_ut",
        ("COMPASS_OFS_X", "COMPASS_OFS_Y", "COMPASS_OFS_Z"),
        "mGauss",
        -1800.0,
        1800.0,
        1,
        "Compass offset (hard iron), {axis} axis",
        "Hard-iron offset with ArduPilot's sign and unit: the corrected field is "
        "COMPASS_DIA/ODI @ (raw + COMPASS_OFS); 10 mGauss = 1 uT. The range is the offset "
        "CompassCalibrator accepts (COMPASS_OFFS_MAX's default).",
        _ut_to_ardupilot_mgauss,
        _ardupilot_mgauss_to_ut,
    ),
    _CalTerm(
        "mag_diag",
        ("COMPASS_DIA_X", "COMPASS_DIA_Y", "COMPASS_DIA_Z"),
        "",
        0.2,
        5.0,
        4,
        "Compass soft-iron diagonal, {axis} axis",
        "Diagonal of the symmetric soft-iron matrix (ArduPilot's COMPASS_DIA; the range is what "
        "CompassCalibrator accepts).",
    ),
    _CalTerm(
        "mag_offdiag",
        ("COMPASS_ODI_X", "COMPASS_ODI_Y", "COMPASS_ODI_Z"),
        "",
        -1.0,
        1.0,
        4,
        "Compass soft-iron off-diagonal, {axis} term",
        "Off-diagonal terms of the symmetric soft-iron matrix (ArduPilot's COMPASS_ODI): "
        "_X = xy, _Y = xz, _Z = yz.",
    ),
    _CalTerm(
        "level_trim_rad",
        ("AHRS_TRIM_X", "AHRS_TRIM_Y"),
        "rad",
        -0.1745,
        0.1745,
        4,
        "Level trim, {axis}",
        "Roll (_X) and pitch (_Y) of the device when the vehicle is level (ArduPilot's "
        "AHRS_TRIM, same +/-10 deg range); every reading is turned by Ry(pitch) Rx(roll).",
    ),
)


def _element_name(term: _CalTerm, i: int) -> str:
    if len(term.names) == 1:
        return ""
    if term.field in ("accel_offdiag", "mag_offdiag"):
        return _PAIRS[i]
    if term.field == "level_trim_rad":
        return ("roll", "pitch")[i]
    return _XYZ[i]


def _calibration_binding(term: _CalTerm, i: int) -> Binding:
    def get(cal: CalibrationSet) -> float:
        value = getattr(cal, term.field)
        return float(value[i] if isinstance(value, tuple) else value)

    def read(settings: PipelineSettings) -> float:
        return term.to_param(get(settings.calibration))

    def write(settings: PipelineSettings, value: float) -> PipelineSettings:
        if type(value) is bool or not isinstance(value, (int, float)) or math.isnan(value):
            raise ValueError(f"{term.names[i]} takes a number, got {value!r}")
        new = term.from_param(float(value))
        why = CALIBRATION_LIMITS[term.field].problem(new)
        if why is not None:  # the spec's range is inside the term's: a last line of defence
            raise ValueError(f"{term.names[i]} {why}")
        old = getattr(settings.calibration, term.field)
        if isinstance(old, tuple):
            new_value: Any = (*old[:i], new, *old[i + 1 :])
        else:
            new_value = new
        change: dict[str, Any] = {term.field: new_value}
        cal = dataclasses.replace(settings.calibration, **change)
        return dataclasses.replace(settings, calibration=cal)

    spec = ParameterSpec(
        name=term.names[i],
        type=ParamType.REAL32,
        default=term.to_param(get(IDENTITY_CALIBRATION)),
        minimum=term.minimum,
        maximum=term.maximum,
        description=term.short.format(axis=_element_name(term, i)),
        unit=term.unit,
        group="Calibration",
        long_description=term.long,
        decimal_places=term.decimals,
    )
    return Binding(spec, read, write, calibration=True)


@functools.cache
def bindings() -> tuple[Binding, ...]:
    """Every parameter but CAL_VERSION, in table order: the calibration, then the settings."""
    found = [
        _calibration_binding(term, i) for term in CALIBRATION_TERMS for i in range(len(term.names))
    ]
    found += [_setting_binding(p, fields, group) for p, fields, group in _setting_fields()]
    return tuple(found)
