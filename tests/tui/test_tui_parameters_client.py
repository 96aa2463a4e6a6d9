"""The parameter client's bookkeeping, fast: a fetch with lost PARAM_VALUEs, writes accepted,
refused and unanswered, on a clock the test moves. Messages are real pymavlink ones, encoded by
a "bridge" (system 1, component 1) and decoded, as the client's reader thread would deliver
them; what the client sends is decoded from the bytes it wrote."""

from __future__ import annotations

import io
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as dialect

from tui.client import MessageQueue
from tui.event_log import ORIGIN_VEHICLE, EventLog, LogEntry
from tui.param_client import FetchState, ParamClient, ParamSettings, WriteState
from tui.param_metadata import load_metadata, parse_metadata
from tui.param_values import format_number, format_range, format_value, parse_value

REAL32 = dialect.MAV_PARAM_TYPE_REAL32
SETTINGS = ParamSettings(
    list_gap_s=1.0, batch=10, read_timeout_s=1.0, read_attempts=3, write_attempts=3
)


def _decode(data: bytes) -> list[Any]:
    parser = dialect.MAVLink(None)
    return [m for m in (parser.parse_buffer(data) or []) if m is not None]


class FakeLink:
    """The three things ParamClient uses of MavlinkClient, with real MAVLink bytes."""

    def __init__(self) -> None:
        self.vehicle: tuple[int, int] | None = (1, 1)
        self.queues: list[MessageQueue] = []
        self.log = EventLog(100)
        self._out = io.BytesIO()
        self._mav = dialect.MAVLink(self._out, srcSystem=255, srcComponent=190)
        self._bridge = dialect.MAVLink(io.BytesIO(), srcSystem=1, srcComponent=1)

    def subscribe(self, types: Any, size: int = 1000) -> MessageQueue:
        queue = MessageQueue(frozenset(types), size)
        self.queues.append(queue)
        return queue

    def unsubscribe(self, queue: MessageQueue) -> None:
        self.queues.remove(queue)

    def send_message(self, write: Callable[[Any], None]) -> bool:
        write(self._mav)
        return True

    def log_since(self, index: int = 0) -> list[LogEntry]:
        return self.log.since(index)

    def sent(self) -> list[Any]:
        """Everything sent since the last call, decoded."""
        data = self._out.getvalue()
        self._out.seek(0)
        self._out.truncate()
        return _decode(data)

    def value(self, name: str, value: float, index: int, count: int = 5, mav: Any = None) -> None:
        msg = dialect.MAVLink_param_value_message(name.encode("ascii"), value, REAL32, count, index)
        buffer = (mav or self._bridge).file
        buffer.seek(0)
        buffer.truncate()
        (mav or self._bridge).send(msg)
        for decoded in _decode(buffer.getvalue()):
            for queue in self.queues:
                queue.put(decoded)

    def text(self, text: str) -> None:
        self.log.append(dialect.MAV_SEVERITY_WARNING, text, ORIGIN_VEHICLE)


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


NAMES = ["A_ONE", "A_TWO", "B_THREE", "B_FOUR", "C_FIVE"]


def fetched(link: FakeLink, clock: Clock) -> ParamClient:
    params = ParamClient(link, SETTINGS, clock)
    params.fetch_all()
    link.sent()
    for index, name in enumerate(NAMES):
        link.value(name, float(index), index)
    params.poll()
    assert params.fetch_state is FetchState.COMPLETE
    return params


def test_a_fetch_asks_again_for_the_indices_that_did_not_arrive() -> None:
    link, clock = FakeLink(), Clock()
    params = ParamClient(link, SETTINGS, clock)
    params.fetch_all()
    assert [m.get_type() for m in link.sent()] == ["PARAM_REQUEST_LIST"]
    for index in (0, 1, 3):
        link.value(NAMES[index], 0.5, index)
    params.poll()
    assert params.progress_text() == "Parameters: received 3 of 5"
    assert params.missing == [2, 4]
    clock.now += 0.5
    params.poll()
    assert link.sent() == []  # still within the gap: the list may be coming
    clock.now += 0.6
    params.poll()
    reads = link.sent()
    assert [(m.get_type(), m.param_index) for m in reads] == [
        ("PARAM_REQUEST_READ", 2),
        ("PARAM_REQUEST_READ", 4),
    ]
    link.value(NAMES[2], 2.0, 2)
    link.value(NAMES[4], 4.0, 4)
    params.poll()
    assert params.fetch_state is FetchState.COMPLETE
    assert params.progress_text() == "5 parameters, all received"
    assert [e.name for e in params.entries] == NAMES


def test_a_fetch_gives_up_on_an_index_after_its_attempts() -> None:
    link, clock = FakeLink(), Clock()
    params = ParamClient(link, SETTINGS, clock)
    params.fetch_all()
    for index in range(4):
        link.value(NAMES[index], 0.0, index)
    asked = 0
    for _ in range(SETTINGS.read_attempts + 2):
        clock.now += SETTINGS.list_gap_s + 0.01
        params.poll()
        asked += sum(1 for m in link.sent() if m.get_type() == "PARAM_REQUEST_READ")
    assert asked == SETTINGS.read_attempts
    assert params.fetch_state is FetchState.INCOMPLETE
    assert "received 4 of 5" in params.progress_text()
    assert "no answer for index 4" in params.progress_text()


def test_no_answer_at_all_asks_for_the_list_again_and_waits_for_a_heartbeat() -> None:
    link, clock = FakeLink(), Clock()
    link.vehicle = None
    params = ParamClient(link, SETTINGS, clock)
    params.fetch_all()
    params.poll()
    assert link.sent() == []
    assert "heartbeat" in params.progress_text()
    link.vehicle = (1, 1)
    params.poll()
    assert [m.get_type() for m in link.sent()] == ["PARAM_REQUEST_LIST"]
    kinds = []
    for _ in range(SETTINGS.read_attempts + 1):
        clock.now += SETTINGS.list_gap_s + 0.01
        params.poll()
        kinds += [m.get_type() for m in link.sent()]
    assert kinds == ["PARAM_REQUEST_LIST"] * (SETTINGS.read_attempts - 1)
    assert params.fetch_state is FetchState.INCOMPLETE
    assert params.progress_text() == "No answer from the bridge to the parameter list request"


def test_another_vehicles_parameters_are_ignored() -> None:
    link, clock = FakeLink(), Clock()
    params = ParamClient(link, SETTINGS, clock)
    params.fetch_all()
    other = dialect.MAVLink(io.BytesIO(), srcSystem=2, srcComponent=1)
    link.value("OTHER", 1.0, 0, count=1, mav=other)
    params.poll()
    assert params.entries == [] and params.count is None


def test_a_write_goes_as_real32_and_the_echo_confirms_it() -> None:
    link, clock = FakeLink(), Clock()
    params = fetched(link, clock)
    assert params.write("A_TWO", 0.1) is None
    (sent,) = link.sent()
    assert sent.get_type() == "PARAM_SET"
    assert (sent.target_system, sent.target_component) == (1, 1)
    assert sent.param_id == "A_TWO" and sent.param_type == REAL32
    assert sent.param_value == pytest.approx(float(np.float32(0.1)), abs=0)
    assert params.writes["A_TWO"].state is WriteState.SENDING
    link.value("A_TWO", 0.1, 1)
    assert params.poll() == {"A_TWO"}
    status = params.writes["A_TWO"]
    assert status.state is WriteState.ACCEPTED and status.previous == 1.0
    assert status.describe(SETTINGS) == "A_TWO = 0.1: accepted by the bridge"
    assert params.get("A_TWO").value == 0.1  # type: ignore[union-attr]


def test_a_refused_write_shows_the_bridges_reason() -> None:
    link, clock = FakeLink(), Clock()
    params = fetched(link, clock)
    link.text("B_THREE must be in 0..9, got 1")  # before the write: not its reason
    params.poll()
    params.write("B_THREE", 12.0)
    link.value("B_THREE", 2.0, 2)
    params.poll()
    status = params.writes["B_THREE"]
    assert status.state is WriteState.REFUSED and not status.done
    assert "waiting for the reason" in status.describe(SETTINGS)
    link.text("C_FIVE is something else")
    link.text("B_THREE must be in 0..9, got 12")
    params.poll()
    assert status.done and status.reason == "B_THREE must be in 0..9, got 12"
    assert status.describe(SETTINGS) == (
        "B_THREE = 12 refused by the bridge: B_THREE must be in 0..9, got 12. It stays 2."
    )


def test_a_refusal_without_a_reason_says_so_after_the_wait() -> None:
    link, clock = FakeLink(), Clock()
    params = fetched(link, clock)
    params.write("A_ONE", 3.0)
    link.value("A_ONE", 0.0, 0)
    params.poll()
    clock.now += SETTINGS.reason_wait_s
    params.poll()
    status = params.writes["A_ONE"]
    assert status.done and "no reason given" in status.describe(SETTINGS)


def test_an_unknown_name_is_refused_by_the_bridges_text_alone() -> None:
    link, clock = FakeLink(), Clock()
    params = fetched(link, clock)
    params.write("NO_SUCH", 1.0)
    link.text("Unknown parameter NO_SUCH")
    params.poll()
    status = params.writes["NO_SUCH"]
    assert status.state is WriteState.REFUSED and status.done
    assert status.reason == "Unknown parameter NO_SUCH" and status.echoed is None


def test_an_unanswered_write_is_sent_again_then_reported_and_can_be_retried() -> None:
    link, clock = FakeLink(), Clock()
    params = fetched(link, clock)
    params.write("C_FIVE", 7.0)
    sets = len(link.sent())
    for _ in range(SETTINGS.write_attempts + 1):
        clock.now += SETTINGS.write_timeout_s
        params.poll()
        sets += len(link.sent())
    assert sets == SETTINGS.write_attempts
    status = params.writes["C_FIVE"]
    assert status.state is WriteState.NO_ANSWER and status.done
    assert status.describe(SETTINGS).startswith("No answer from the bridge to C_FIVE = 7 in 3 s")
    assert params.retry_write("C_FIVE") is None
    assert [m.get_type() for m in link.sent()] == ["PARAM_SET"]
    assert params.writes["C_FIVE"].state is WriteState.SENDING


def test_no_write_while_the_list_comes_in() -> None:
    link, clock = FakeLink(), Clock()
    params = ParamClient(link, SETTINGS, clock)
    params.fetch_all()
    link.sent()
    why = params.write("A_ONE", 1.0)
    assert why is not None and "still coming in" in why
    assert link.sent() == []


def test_a_read_by_name_and_an_unknown_one() -> None:
    link, clock = FakeLink(), Clock()
    params = fetched(link, clock)
    assert params.refresh("B_FOUR") is None
    (sent,) = link.sent()
    assert (sent.get_type(), sent.param_id, sent.param_index) == (
        "PARAM_REQUEST_READ",
        "B_FOUR",
        -1,
    )
    assert params.reading("B_FOUR")
    link.value("B_FOUR", 9.5, 3)
    params.poll()
    assert not params.reading("B_FOUR") and params.get("B_FOUR").value == 9.5  # type: ignore[union-attr]
    params.refresh("NOPE")
    link.text("Unknown parameter NOPE")
    params.poll()
    assert not params.reading("NOPE")
    assert params.notes == ["Reading NOPE: Unknown parameter NOPE"]


def test_a_new_count_starts_the_table_again() -> None:
    link, clock = FakeLink(), Clock()
    params = fetched(link, clock)
    link.sent()
    link.value("NEW_ONE", 1.0, 0, count=2)
    params.poll()
    assert params.count == 2 and [e.name for e in params.entries] == ["NEW_ONE"]
    assert params.fetch_state is FetchState.LISTING
    assert [m.get_type() for m in link.sent()] == ["PARAM_REQUEST_LIST"]
    assert "now has 2 parameters" in params.notes[0]


# values and metadata


def test_values_show_as_float32_carries_them() -> None:
    meta = load_metadata()
    assert format_number(float(np.float32(0.1))) == "0.1"
    assert format_number(50.0) == "50"
    assert format_number(float(np.float32(1e-9))) == "1e-09"
    assert format_number(-300.0) == "-300"
    assert format_value(10.0, meta.get("AHRS_ORIENTATION")) == "10 ROLL_180_YAW_90"
    assert format_value(1.0, meta.get("AHRS_ESTIMATOR")) == "1 report2015"
    assert format_range(meta.get("EKF_HDG_STD0")) == "0.0001..3.141593"
    assert format_range(None) == ""


def test_typed_values_are_checked_against_the_metadata() -> None:
    meta = load_metadata()
    tau = meta.get("EKF_ACC_TAU")
    assert parse_value("0.1", tau).value == 0.1  # type: ignore[union-attr]
    assert parse_value("1000", tau) == "EKF_ACC_TAU must be at most 100 s"
    assert parse_value("0.001", tau) == "EKF_ACC_TAU must be at least 0.01 s"
    assert parse_value("abc", tau) == "'abc' is not a number"
    assert parse_value("nan", tau) == "EKF_ACC_TAU takes a finite number, not nan"
    assert parse_value("", tau) == "type a value"
    orientation = meta.get("AHRS_ORIENTATION")
    assert parse_value("roll_180", orientation).value == 8.0  # type: ignore[union-attr]
    assert parse_value("10 ROLL_180_YAW_90", orientation).value == 10.0  # type: ignore[union-attr]
    assert parse_value("1.5", orientation) == "AHRS_ORIENTATION takes whole numbers, not 1.5"
    assert "no choice 38" in parse_value("38", orientation)  # type: ignore[operator]
    assert parse_value("3.1415927", meta.get("EKF_HDG_STD0")) == (
        "EKF_HDG_STD0 must be at most 3.141593 rad"
    )
    assert parse_value("12.5", None, "UNKNOWN").value == 12.5  # type: ignore[union-attr]
    assert "too large" in parse_value("1e39", tau)  # type: ignore[operator]


def test_the_shipped_metadata_loads_and_bad_entries_are_skipped() -> None:
    meta = load_metadata()
    assert meta.problems == () and len(meta) == 95
    estimator = meta.get("AHRS_ESTIMATOR")
    assert (
        estimator is not None
        and estimator.is_integer
        and estimator.values
        == {
            0: "ekf",
            1: "report2015",
        }
    )
    assert meta.get("SR_IMU_HZ").units == "Hz"  # type: ignore[union-attr]
    parsed = parse_metadata({"version": 1, "parameters": [{"name": "OK"}, {"min": 1}, 3]})
    assert list(parsed.by_name) == ["OK"] and len(parsed.problems) == 2
    assert parse_metadata([]).problems == ("the metadata is not a JSON object",)
    missing = load_metadata("tui", "no-such.json")
    assert len(missing) == 0 and "cannot read tui/no-such.json" in missing.problems[0]
