"""What the simulated operator understands in STATUSTEXT: the calibration sessions' own words,
and texts sent in MAVLink 2 chunks."""

from __future__ import annotations

import pytest

from bridge.calibration import accel_fit, gyro_scale, session_compass
from bridge.calibration.session_base import CANCELLED_TEXT, FAILED_TEXT, SUCCESS_TEXT
from bridge.calibration.session_still import GyroSession, LevelSession, SimpleAccelSession
from bridge.records import AccelPosition
from bridge.sim.operator_prompts import STATUSTEXT_CHUNK, TextAssembler, parse_prompt

SIX = [p for p in AccelPosition if p not in (AccelPosition.SUCCESS, AccelPosition.FAILED)]


@pytest.mark.parametrize("position", SIX)
def test_six_position_prompts_name_their_position(position: AccelPosition) -> None:
    text = accel_fit.prompt(position)  # the words the session uses (ArduPilot's)
    prompt = parse_prompt(text)
    assert prompt is not None and prompt.kind == "position" and prompt.position is position
    again = parse_prompt("The vehicle did not keep still (gyro 3.1 deg/s). " + text)
    assert again is not None and again.position is position


@pytest.mark.parametrize(("axis", "turns"), [(0, 1), (1, 2), (2, 10)])
def test_gyro_scale_prompts_name_axis_and_turns(axis: int, turns: int) -> None:
    prompt = parse_prompt(gyro_scale.prompt(axis, turns))
    assert prompt is not None and prompt.kind == "turns"
    assert (prompt.axis, prompt.turns) == ("XYZ"[axis], turns)


def test_the_other_prompts_and_the_endings() -> None:
    kinds = {
        session_compass.PROMPT: ("tumble", False),
        GyroSession.prompt_text: ("still", False),
        LevelSession.prompt_text: ("still", True),
        SimpleAccelSession.prompt_text: ("still", True),
        f"{SUCCESS_TEXT}: gyro bias 0.1, 0.2, 0.3 deg/s": ("end", False),
        f"{FAILED_TEXT}: the vehicle moved (gyro); put it down, keep it still": ("end", False),
        f"{FAILED_TEXT}: the vehicle is tilted 30 deg; ... place the vehicle level": ("end", True),
        CANCELLED_TEXT: ("end", False),
    }
    for text, (kind, level) in kinds.items():
        prompt = parse_prompt(text)
        assert prompt is not None, text
        assert (prompt.kind, prompt.level) == (kind, level), text
    assert parse_prompt("EKF3 IMU0 is using GPS") is None
    assert parse_prompt("") is None


def _chunks(text: str) -> list[str]:
    return [text[i : i + STATUSTEXT_CHUNK] for i in range(0, len(text), STATUSTEXT_CHUNK)]


def test_chunked_texts_are_joined_per_sender() -> None:
    long = gyro_scale.prompt(0, 1)
    assert len(long) > STATUSTEXT_CHUNK  # so the bridge must send it in two chunks
    other = "x" * STATUSTEXT_CHUNK + "y" * 60
    texts = TextAssembler()
    out: list[str] = []
    for i, (a, b) in enumerate(zip(_chunks(long), _chunks(other), strict=False)):
        out += texts.add((1, 1), a, 7, i)
        out += texts.add((1, 200), b, 9, i)
    out += texts.add((1, 200), _chunks(other)[2], 9, 2)
    out += texts.add((1, 1), "Short and whole.", 0, 0)
    assert out == [long, other, "Short and whole."]
    assert texts.broken == 0


def test_a_chunk_sequence_that_breaks_off_is_handed_over_and_counted() -> None:
    texts = TextAssembler()
    first = "a" * STATUSTEXT_CHUNK
    assert texts.add((1, 1), first, 3, 0) == []
    assert texts.add((1, 1), "next text", 4, 0) == [first, "next text"]  # chunk 1 never came
    assert texts.add((1, 1), "tail only", 5, 2) == ["tail only"]  # its start was lost
    assert texts.broken == 2
