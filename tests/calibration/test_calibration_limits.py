"""Every calibration term has a sane range, and a set outside it is never put in force: not from
the calibration file, not from PARAM_SET, not as an applied set; a NaN or infinite term would
turn every sample into NaN while the link looks healthy."""

from __future__ import annotations

import dataclasses
import math

import pytest

from bridge.calibration.model import (
    CALIBRATION_LIMITS,
    IDENTITY_CALIBRATION,
    CalibrationSet,
)
from bridge.parameter_bindings import CALIBRATION_TERMS, bindings
from bridge.parameters import apply_parameter
from bridge.settings import DEFAULT_PIPELINE_SETTINGS

FIELDS = [f.name for f in dataclasses.fields(CalibrationSet)]
BAD_NUMBERS = [math.nan, math.inf, -math.inf, 1e308, -1e308]


def with_element(name: str, value: object, index: int = 0) -> CalibrationSet:
    old = getattr(IDENTITY_CALIBRATION, name)
    new = (*old[:index], value, *old[index + 1 :]) if isinstance(old, tuple) else value
    return dataclasses.replace(IDENTITY_CALIBRATION, **{name: new})


def test_every_field_has_limits_that_hold_the_identity() -> None:
    assert set(CALIBRATION_LIMITS) == set(FIELDS)
    assert IDENTITY_CALIBRATION.problems() == []
    assert IDENTITY_CALIBRATION.check() is IDENTITY_CALIBRATION


BAD_ELEMENTS = [
    (name, value)
    for name in FIELDS
    for value in [*BAD_NUMBERS, True, "1.0", None]
    # NaN is the reference temperature's "not set".
    if not (name == "reference_temperature_c" and value is BAD_NUMBERS[0])
]


@pytest.mark.parametrize(("name", "value"), BAD_ELEMENTS)
def test_a_bad_element_is_named(name: str, value: object) -> None:
    problems = with_element(name, value).problems()
    assert len(problems) == 1
    assert problems[0].startswith(name)
    with pytest.raises(ValueError, match=f"calibration refused: {name}"):
        with_element(name, value).check()


@pytest.mark.parametrize("name", FIELDS)
def test_the_limits_are_inclusive_and_a_step_beyond_is_refused(name: str) -> None:
    limits = CALIBRATION_LIMITS[name]
    for edge in (limits.minimum, limits.maximum):
        assert with_element(name, edge).problems() == []
    span = limits.maximum - limits.minimum
    for beyond in (limits.minimum - 1e-3 * span, limits.maximum + 1e-3 * span):
        (why,) = with_element(name, beyond).problems()
        assert "must be in" in why and f"{beyond:.6g}" in why


def test_the_parameter_ranges_lie_inside_the_limits() -> None:
    # So every value PARAM_SET accepts is a set the file and the store accept.
    for term in CALIBRATION_TERMS:
        limits = CALIBRATION_LIMITS[term.field]
        for value in (term.minimum, term.maximum):
            converted = term.from_param(value)
            assert limits.problem(converted) is None, (term.field, value)


CALIBRATION_BINDINGS = [b for b in bindings() if b.calibration]


@pytest.mark.parametrize("binding", CALIBRATION_BINDINGS, ids=lambda b: b.spec.name)
def test_param_set_refuses_non_finite_huge_and_boolean_values(binding) -> None:
    name = binding.spec.name
    for value in [*BAD_NUMBERS, True, False]:
        with pytest.raises(ValueError, match=name):
            apply_parameter(DEFAULT_PIPELINE_SETTINGS, name, value)  # type: ignore[arg-type]
    # The binding itself refuses too, should anything reach it without the spec's check.
    for value in BAD_NUMBERS[:3]:
        with pytest.raises(ValueError, match=name):
            binding.write(DEFAULT_PIPELINE_SETTINGS, value)
    # And what it accepts is a set that can be put in force.
    edited = apply_parameter(DEFAULT_PIPELINE_SETTINGS, name, binding.spec.maximum)
    assert edited.calibration.problems() == []
