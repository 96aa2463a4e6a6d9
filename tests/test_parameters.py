"""The MAVLink parameters generated from the settings tree: names, order, types and ranges, the
round trip through apply_parameter, the ArduPilot conventions of the calibration terms, and
the QGroundControl metadata file."""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
import re

import numpy as np
import pytest

from bridge import parameter_metadata
from bridge.calibration.model import CalibrationSet, Calibrator
from bridge.calibration.store import CalibrationHistory
from bridge.fusion.ekf_settings import EkfSettings
from bridge.fusion.interface import estimator_names
from bridge.fusion.report2015 import Report2015Settings
from bridge.parameter_table import ParamType
from bridge.parameters import (
    CAL_VERSION,
    apply_parameter,
    is_calibration_parameter,
    main,
    parameter_names,
    parameter_specs,
    parameter_table,
)
from bridge.records import ImuSample
from bridge.rotations import ROTATION_NAMES, rotation_matrix
from bridge.settings import DEFAULT_PIPELINE_SETTINGS, ESTIMATOR_NUMBERS, PipelineSettings
from bridge.settings_meta import meta_of

DEFAULT = DEFAULT_PIPELINE_SETTINGS
T0 = dt.datetime(2026, 3, 1, 10, 0, tzinfo=dt.timezone.utc)

ISSUE_NAMES = (
    [f"INS_GYROFFS_{a}" for a in "XYZ"]
    + [f"INS_ACCOFFS_{a}" for a in "XYZ"]
    + [f"INS_ACCSCAL_{a}" for a in "XYZ"]
    + [f"COMPASS_{t}_{a}" for t in ("OFS", "DIA", "ODI") for a in "XYZ"]
    + ["AHRS_TRIM_X", "AHRS_TRIM_Y", "AHRS_ORIENTATION", "COMPASS_DEC", "AHRS_ESTIMATOR"]
    + ["R15_CF", "R15_TS", "CAL_VERSION", "SR_IMU_HZ", "SR_ATT_HZ", "SR_POS_HZ"]
)


def history_with(*sets: CalibrationSet) -> CalibrationHistory:
    h = CalibrationHistory.fresh()
    for i, cal in enumerate(sets):
        h = h.applied(cal, "gyro", T0 + dt.timedelta(minutes=i))
    return h


def other_value(spec) -> float:
    """A valid value of the parameter, different from its default."""
    if spec.values:
        return float(next(v for v in sorted(spec.values) if v != spec.default))
    lo, hi = spec.minimum, spec.maximum
    value = lo + 0.37 * (hi - lo)
    if spec.type is ParamType.INT32:
        value = float(math.floor(value))
    if spec.name == "INS_GYR1_CALTEMP":
        value = 31.5  # in range and above absolute zero
    assert value != spec.default
    return value


# --- names, order, count ---------------------------------------------------------------------


def test_names_are_short_unique_and_include_the_issues_list():
    names = parameter_names()
    assert len(names) == len(set(names))
    assert all(re.fullmatch(r"[A-Z][A-Z0-9_]{0,15}", n) for n in names), names
    assert set(ISSUE_NAMES) <= set(names)


def test_every_ekf_and_report_setting_is_a_parameter_with_unit_and_range():
    for cls in (EkfSettings, Report2015Settings):
        for f in dataclasses.fields(cls):
            meta = meta_of(f)
            assert meta is not None and meta.param in parameter_names(), f.name
            if f.type in ("float", float):
                assert meta.minimum is not None and meta.maximum is not None, f.name


def test_order_and_count_do_not_depend_on_the_values():
    changed = apply_parameter(DEFAULT, "INS_ACCOFFS_X", 0.3)
    changed = dataclasses.replace(changed, estimator="report2015")
    history = history_with(CalibrationSet(gyro_bias_rads=(0.01, 0.0, 0.0)))
    a = parameter_table(DEFAULT)
    b = parameter_table(changed, history)
    assert [s.name for s in a] == [s.name for s in b] == list(parameter_names())
    assert len(a) == len(b) == len(parameter_specs())
    assert [b.index_of(n) for n in parameter_names()] == list(range(len(b)))


def test_the_default_settings_read_as_the_specs_defaults():
    table = parameter_table(DEFAULT)
    for spec in parameter_specs():
        assert table.value(spec.name) == spec.default, spec.name
        assert spec.check(spec.default) is None, spec.name


def test_descriptions_come_from_the_docstrings():
    specs = {s.name: s for s in parameter_specs()}
    for spec in specs.values():
        assert spec.description and spec.long_description, spec.name
        assert "``" not in spec.long_description
    zupt = specs["EKF_ZUPT_NOISE"]
    assert zupt.long_description == "Noise of the zero-velocity measurement at rest."
    assert zupt.unit == "m/s" and (zupt.minimum, zupt.maximum) == (1e-5, 10.0)
    assert specs["R15_CF"].long_description.startswith("The report's cf: cutoff")
    assert specs["R15_CF"].unit == "Hz" and specs["R15_TS"].unit == "m/s/s"


# --- round trip ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [n for n in parameter_names() if n != CAL_VERSION])
def test_round_trip_writes_exactly_one_parameter(name):
    spec = {s.name: s for s in parameter_specs()}[name]
    value = other_value(spec)
    before = parameter_table(DEFAULT).values()
    settings = apply_parameter(DEFAULT, name, value)
    after = parameter_table(settings).values()
    assert after[name] == pytest.approx(value, rel=1e-12, abs=1e-15)
    assert {n: v for n, v in after.items() if n != name} == {
        n: v for n, v in before.items() if n != name
    }
    assert is_calibration_parameter(name) == (settings.calibration != DEFAULT.calibration)


def test_round_trip_of_cal_version_rolls_back_and_forward():
    first = CalibrationSet(gyro_bias_rads=(0.01, 0.0, 0.0))
    second = CalibrationSet(gyro_bias_rads=(0.02, 0.0, 0.0))
    history = history_with(first, second)
    settings = dataclasses.replace(DEFAULT, calibration=second)
    table = parameter_table(settings, history)
    assert table.value(CAL_VERSION) == 2
    assert table.spec(CAL_VERSION).values == {
        0: "0: none",
        1: "1: gyro, 2026-03-01 10:00 UTC",
        2: "2: gyro, 2026-03-01 10:01 UTC",
    }
    back = apply_parameter(settings, CAL_VERSION, 1, history)
    assert back.calibration == first
    assert parameter_table(back, history.rolled_back(1)).value(CAL_VERSION) == 1
    assert parameter_table(back, history).value("INS_GYROFFS_X") == 0.01
    assert apply_parameter(back, CAL_VERSION, 2, history).calibration == second


# --- what the values mean --------------------------------------------------------------------


def test_calibration_terms_land_in_the_calibration_set():
    s = DEFAULT
    for name, value in [
        ("INS_GYROFFS_Y", 0.01),
        ("INS_GYRSCAL_Z", 1.01),
        ("INS_GYR_TC_X", 1e-4),
        ("INS_GYR1_CALTEMP", 25.0),
        ("INS_ACCOFFS_Z", -0.2),
        ("INS_ACCSCAL_X", 0.99),
        ("INS_ACCODI_Y", 0.003),
        ("COMPASS_OFS_X", 250.0),
        ("COMPASS_DIA_Y", 1.03),
        ("COMPASS_ODI_Z", -0.02),
        ("AHRS_TRIM_X", 0.01),
        ("AHRS_TRIM_Y", -0.02),
    ]:
        s = apply_parameter(s, name, value)
    c = s.calibration
    assert c.gyro_bias_rads == (0.0, 0.01, 0.0)
    assert c.gyro_scale == (1.0, 1.0, 1.01)
    assert c.gyro_temp_coeff_rads_per_degc == (1e-4, 0.0, 0.0)
    assert c.reference_temperature_c == 25.0
    assert c.accel_offset_mps2 == (0.0, 0.0, -0.2)
    assert c.accel_scale == (0.99, 1.0, 1.0)
    assert c.accel_offdiag == (0.0, 0.003, 0.0)  # xz
    assert c.mag_offset_ut == (-25.0, 0.0, 0.0)
    assert c.mag_diag == (1.0, 1.03, 1.0)
    assert c.mag_offdiag == (0.0, 0.0, -0.02)  # yz
    assert c.level_trim_rad == (0.01, -0.02)


def test_compass_parameters_follow_ardupilots_convention():
    """ArduPilot corrects a field as S @ (raw + COMPASS_OFS) in mGauss, S symmetric with
    COMPASS_DIA on the diagonal and COMPASS_ODI = (xy, xz, yz) off it: computed here by hand
    from the parameter values, it must be 10x what the bridge's calibration gives in uT."""
    ofs, dia, odi = (312.0, -180.0, 95.0), (1.03, 0.97, 1.01), (0.02, -0.015, 0.01)
    s = DEFAULT
    for axis, o, d, od in zip("XYZ", ofs, dia, odi, strict=True):
        s = apply_parameter(s, f"COMPASS_OFS_{axis}", o)
        s = apply_parameter(s, f"COMPASS_DIA_{axis}", d)
        s = apply_parameter(s, f"COMPASS_ODI_{axis}", od)
    raw_ut = np.array([23.0, -4.5, 41.0])
    sample = ImuSample(0.0, 0.005, np.zeros(3), np.zeros(3), raw_ut.copy(), math.nan)
    ours_ut = Calibrator(s.calibration).apply(sample).mag_ut
    soft = np.array([[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])
    ardupilot_mgauss = soft @ (raw_ut * 10.0 + np.array(ofs))
    assert ours_ut * 10.0 == pytest.approx(ardupilot_mgauss, rel=1e-12)


def test_declination_is_one_parameter_for_both_estimators():
    s = apply_parameter(DEFAULT, "COMPASS_DEC", 0.2)
    assert s.ekf.declination_rad == s.report2015.declination_rad == 0.2
    mixed = dataclasses.replace(
        s, report2015=dataclasses.replace(s.report2015, declination_rad=-0.1)
    )
    assert parameter_table(mixed).value("COMPASS_DEC") == 0.2  # the ekf runs
    running_report = dataclasses.replace(mixed, estimator="report2015")
    assert parameter_table(running_report).value("COMPASS_DEC") == -0.1


@pytest.mark.parametrize("number", sorted(ROTATION_NAMES))
def test_orientation_numbers_are_ardupilots(number):
    s = apply_parameter(DEFAULT, "AHRS_ORIENTATION", number)
    assert s.units.board_orientation == ROTATION_NAMES[number]
    assert np.array_equal(rotation_matrix(s.units.board_orientation), rotation_matrix(number))
    assert parameter_table(s).value("AHRS_ORIENTATION") == number


def test_orientation_given_in_any_spelling_reads_as_its_number():
    units = dataclasses.replace(DEFAULT.units, board_orientation="rotation_roll_180")
    assert parameter_table(dataclasses.replace(DEFAULT, units=units)).value("AHRS_ORIENTATION") == 8


def test_estimator_booleans_and_enumerations():
    s = apply_parameter(DEFAULT, "AHRS_ESTIMATOR", 1)
    assert s.estimator == "report2015" and isinstance(s.estimator_settings, Report2015Settings)
    assert set(ESTIMATOR_NUMBERS.values()) == set(estimator_names())
    s = apply_parameter(DEFAULT, "EKF_ACC_LAG", 0)
    assert s.ekf.accel_lag_model is False
    s = apply_parameter(DEFAULT, "R15_YAW_REF", 1)
    assert s.report2015.yaw_reference == "initial"
    s = apply_parameter(DEFAULT, "SR_IMU_HZ", 100)
    assert s.endpoint.imu_rate_hz == 100.0
    s = apply_parameter(DEFAULT, "R15_CF", 0.05)
    assert s.report2015.cutoff_hz == 0.05 and s.report2015.tau_s == pytest.approx(3.1830988618)


def test_no_temperature_reads_as_ardupilots_unset_value():
    assert math.isnan(DEFAULT.calibration.reference_temperature_c)
    assert parameter_table(DEFAULT).value("INS_GYR1_CALTEMP") == -300.0
    s = apply_parameter(
        apply_parameter(DEFAULT, "INS_GYR1_CALTEMP", 20.0), "INS_GYR1_CALTEMP", -300
    )
    assert math.isnan(s.calibration.reference_temperature_c)


# --- refusals --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "value", "reason"),
    [
        ("BOGUS", 1.0, "unknown parameter 'BOGUS'"),
        ("R15_CF", math.nan, "must be a finite number"),
        ("R15_CF", math.inf, "must be a finite number"),
        ("R15_CF", 0.0, "must be in 0.001..50 Hz, got 0"),
        ("R15_CF", 51.0, "must be in 0.001..50 Hz"),
        ("R15_CF", "0.1", "takes a number, not str"),
        ("R15_CF", True, "takes a number, not bool"),
        ("R15_CF", None, "takes a number, not NoneType"),
        ("AHRS_ORIENTATION", 2.5, "takes whole numbers"),
        ("AHRS_ORIENTATION", 44, "must be in 0..43"),
        ("AHRS_ORIENTATION", 38, "38 is not supported: ArduPilot builds ROLL_90_PITCH_68_YAW"),
        ("AHRS_ESTIMATOR", 2, "must be in 0..1, got 2"),
        ("SR_HB_HZ", 0.0, "must be in 0.2..10 Hz"),
        ("COMPASS_OFS_X", 1801.0, "must be in -1800..1800 mGauss"),
        ("INS_GYR1_CALTEMP", -280.0, "below absolute zero; -300 means not set"),
        ("CAL_VERSION", 1, "no calibration history is kept"),
        ("CAL_VERSION", 1.5, "takes whole numbers"),
    ],
)
def test_refused_values_say_why(name, value, reason):
    with pytest.raises(ValueError, match=re.escape(reason)):
        apply_parameter(DEFAULT, name, value)


def test_the_endpoints_check_gives_the_same_reasons():
    table = parameter_table(DEFAULT)
    assert "ROLL_90_PITCH_68_YAW_293" in table.check("AHRS_ORIENTATION", 38)
    assert table.check("AHRS_ORIENTATION", 8) is None
    assert table.check("NOPE", 1) == "unknown parameter 'NOPE'"
    with pytest.raises(ValueError, match="must be a finite number"):
        table.set_value("R15_TS", math.nan)


def test_a_version_no_longer_kept_is_refused_with_those_that_are():
    history = history_with(*[CalibrationSet(gyro_bias_rads=(0.001 * i, 0, 0)) for i in range(7)])
    assert history.versions == (2, 3, 4, 5, 6, 7)
    with pytest.raises(ValueError, match=r"must be one of 2\.\.7, got 1"):
        apply_parameter(DEFAULT, CAL_VERSION, 1, history)
    assert parameter_table(DEFAULT, history).check(CAL_VERSION, 1) is not None


# --- QGroundControl metadata -----------------------------------------------------------------

SCHEMA_KEYS = {
    "name": str,
    "type": str,
    "shortDesc": str,
    "longDesc": str,
    "units": str,
    "default": (int, float),
    "decimalPlaces": int,
    "min": (int, float),
    "max": (int, float),
    "group": str,
    "values": list,
}
"""The keys of MAVLink's component_metadata/parameter.schema.json this file uses, with their
JSON types (the schema allows a few more and no others)."""


def test_the_committed_metadata_is_what_the_code_generates():
    committed = parameter_metadata.METADATA_PATH.read_text(encoding="utf-8")
    assert committed == parameter_metadata.metadata_json(), (
        "run python3 -m bridge.parameters --write-metadata"
    )
    assert main(["--check-metadata"]) == 0


def test_metadata_follows_the_parameter_schema():
    doc = json.loads(parameter_metadata.metadata_json())
    assert set(doc) == {"version", "parameters"} and doc["version"] == 1
    entries = doc["parameters"]
    assert [e["name"] for e in entries] == list(parameter_names())
    for e, spec in zip(entries, parameter_specs(), strict=True):
        assert set(e) <= set(SCHEMA_KEYS), e["name"]
        for key, value in e.items():
            assert isinstance(value, SCHEMA_KEYS[key]) and not isinstance(value, bool), key
        assert re.fullmatch(r"[.\-a-zA-Z0-9_{}]{1,16}", e["name"])
        assert e["type"] == {"REAL32": "Float", "INT32": "Int32"}[spec.type.value]
        assert e["min"] == spec.minimum and e["max"] == spec.maximum
        assert e.get("default", spec.default) == spec.default
        if spec.values:
            assert e["values"] == [
                {"value": v, "description": label} for v, label in spec.values.items()
            ]
    by_name = {e["name"]: e for e in entries}
    assert "default" not in by_name[CAL_VERSION]
    assert by_name["COMPASS_OFS_X"]["units"] == "mGauss"
    assert by_name["AHRS_ORIENTATION"]["default"] == 10  # ROLL_180_YAW_90
    assert {v["value"] for v in by_name["AHRS_ORIENTATION"]["values"]} == set(ROTATION_NAMES)


def test_the_default_settings_tree_is_the_one_the_metadata_describes():
    assert PipelineSettings() == DEFAULT
