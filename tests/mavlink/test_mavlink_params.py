"""The parameter protocol against a pymavlink ground station: list (paced), read, set and the
echo, with refusals that keep the value and say why."""

from __future__ import annotations

import math
import struct
import time

import pytest
from mavlink_testkit import GCS_COMPONENT, GCS_SYSTEM, of_type, texts

from bridge.mavlink import params
from bridge.mavlink.requests import SetParameter
from bridge.parameter_table import ParameterSpec, ParameterTable, ParamType

REAL32, INT32, REAL64 = 9, 6, 10  # MAV_PARAM_TYPE as a ground station writes it

SPECS = [
    ParameterSpec("INS_GYROFFS_X", ParamType.REAL32, 0.0, -0.5, 0.5, "Gyro x offset", "rad/s"),
    ParameterSpec("AHRS_ORIENTATION", ParamType.INT32, 2, 0, 42, "Board orientation"),
    ParameterSpec("CF", ParamType.REAL32, 0.98, 0.0, 1.0, "Complementary filter coefficient"),
    ParameterSpec("EKF_ACC_NOISE", ParamType.REAL32, 0.2, 0.01, 0.3, "Accel noise", "m/s/s"),
    ParameterSpec("SR_MODE", ParamType.INT32, 0, 0, 2, "A mode", values={0: "off", 2: "on"}),
]


def make_table(extra: int = 0) -> ParameterTable:
    """The specs above, then ``extra`` REAL32 fillers P000, P001, ... with value = index."""
    specs = [
        *SPECS,
        *(
            ParameterSpec(f"P{k:03d}", ParamType.REAL32, 0.0, -1e6, 1e6, "filler")
            for k in range(extra)
        ),
    ]
    values = {s.name: s.default for s in SPECS} | {f"P{k:03d}": float(k) for k in range(extra)}
    return ParameterTable(specs, values)


def name_of(msg) -> str:
    return params.param_name(msg.param_id)


def settle(endpoint, peer, marker: str = "end", ticks: bool = False) -> tuple[list, list]:
    """Poll what the peer sent, then everything the endpoint sent back before a marker."""
    requests = []
    time.sleep(0.02)
    for _ in range(5):
        requests.extend(endpoint.poll())
        time.sleep(0.005)
    if ticks:
        endpoint.tick()
    endpoint.statustext(6, marker)
    return peer.collect_until_marker(marker), requests


def send_set(peer, name: str, value: float, kind: int = REAL32, target=(1, 1)) -> None:
    peer.conn.mav.param_set_send(*target, name.encode("ascii"), value, kind)


@pytest.fixture
def served(linked):
    endpoint, peer = linked
    table = make_table()
    endpoint.set_parameters(table)
    return endpoint, peer, table


def test_list_sends_every_parameter_once_with_count_and_index(served):
    endpoint, peer, table = served
    peer.conn.mav.param_request_list_send(1, 1)
    msgs, _ = settle(endpoint, peer, ticks=True)
    values = of_type(msgs, "PARAM_VALUE")
    assert [m.param_index for m in values] == list(range(len(table)))
    assert {m.param_count for m in values} == {len(table)}
    assert {m.param_type for m in values} == {REAL32}  # INT32 ones too: see bridge.mavlink.params
    for m in values:
        spec = table.at(m.param_index)
        assert name_of(m) == spec.name
        assert m.param_value == pytest.approx(table.value(spec.name), rel=1e-7)
    assert values[1].param_value == 2.0  # AHRS_ORIENTATION, a whole-number float


def test_a_long_list_is_paced_over_ticks(linked, clock):
    endpoint, peer = linked
    table = make_table(extra=45)
    endpoint.set_parameters(table)
    peer.conn.mav.param_request_list_send(1, 1)
    settle(endpoint, peer, "asked")
    per_tick = []
    dt = 1 / 32  # s, exact in binary: 6.25 tokens a tick
    for k in range(8):
        clock.now_s = 1.0 + k * dt
        endpoint.tick()
        endpoint.statustext(6, f"tick{k}")
        per_tick.append(len(of_type(peer.collect_until_marker(f"tick{k}"), "PARAM_VALUE")))
    # A burst of BURST, then NETWORK_PARAMS_PER_S * dt per tick, until all 50 are out.
    step = params.NETWORK_PARAMS_PER_S * dt
    expected, left = [], len(table)
    tokens = params.BURST
    for _ in range(8):
        sent = min(left, math.floor(tokens))
        expected.append(sent)
        left -= sent
        tokens = min(params.BURST, tokens - sent + step)
    assert per_tick == expected
    assert sum(per_tick) == len(table) and per_tick[0] == params.BURST


def test_asking_again_restarts_the_list(linked, clock):
    endpoint, peer = linked
    endpoint.set_parameters(make_table(extra=15))
    peer.conn.mav.param_request_list_send(1, 1)
    first, _ = settle(endpoint, peer, "first", ticks=True)
    peer.conn.mav.param_request_list_send(1, 1)
    clock.now_s = 1.0
    again, _ = settle(endpoint, peer, "again", ticks=True)
    assert [m.param_index for m in of_type(first + again, "PARAM_VALUE")] == [
        *range(10),
        *range(10),
    ]


@pytest.mark.parametrize(
    ("url", "per_s"),
    [
        ("udpout:127.0.0.1:14550", params.NETWORK_PARAMS_PER_S),
        ("tcp:127.0.0.1:5760", params.NETWORK_PARAMS_PER_S),
        ("/dev/ttyUSB0,57600", 0.3 * 5760 / 39),
        ("/dev/ttyUSB0", 0.3 * 11520 / 39),
    ],
)
def test_serial_lists_take_a_share_of_the_line(url, per_s):
    assert params.params_per_s(url) == pytest.approx(per_s)


def test_read_by_index_and_by_name(served):
    endpoint, peer, _ = served
    peer.conn.mav.param_request_read_send(1, 1, b"", 2)
    peer.conn.mav.param_request_read_send(1, 1, b"EKF_ACC_NOISE", -1)
    peer.conn.mav.param_request_read_send(1, 1, b"cf", -1)  # names match ignoring case
    msgs, _ = settle(endpoint, peer)
    got = [(name_of(m), m.param_index, m.param_count) for m in of_type(msgs, "PARAM_VALUE")]
    assert got == [("CF", 2, 5), ("EKF_ACC_NOISE", 3, 5), ("CF", 2, 5)]


def test_reading_what_does_not_exist_is_said(served):
    endpoint, peer, _ = served
    peer.conn.mav.param_request_read_send(1, 1, b"", 5)
    peer.conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    msgs, _ = settle(endpoint, peer)
    assert of_type(msgs, "PARAM_VALUE") == []
    assert texts(msgs) == ["Unknown parameter index 5 (0..4)", "Unknown parameter NO_SUCH_PARAM"]


def test_a_good_write_becomes_a_request_and_is_echoed_when_applied(peers, endpoints, clock):
    a, b = peers(), peers()
    endpoint = endpoints(a.bridge_output, b.bridge_output, clock=clock)
    table = make_table()
    endpoint.set_parameters(table)
    endpoint.tick()
    a.wait_type("HEARTBEAT")
    send_set(a, "CF", 0.5)
    send_set(a, "CF", 0.5)  # a ground station's repeat while it waits for the echo
    msgs, requests = settle(endpoint, a, "asked")
    assert requests == [SetParameter(GCS_SYSTEM, GCS_COMPONENT, a.bridge_output, "CF", 0.5)]
    assert of_type(msgs, "PARAM_VALUE") == []  # no echo before the pipeline applied it
    table.set_value("CF", 0.5)
    endpoint.parameter_applied("CF", True)
    for peer in (a, b):  # every connection learns the new value
        echo = peer.wait_type("PARAM_VALUE")
        assert (name_of(echo), echo.param_value, echo.param_index) == ("CF", 0.5, 2)


def test_a_write_of_the_current_value_is_echoed_at_once(served):
    endpoint, peer, _ = served
    send_set(peer, "AHRS_ORIENTATION", 2.0, INT32)
    msgs, requests = settle(endpoint, peer)
    assert requests == []
    assert [(name_of(m), m.param_value) for m in of_type(msgs, "PARAM_VALUE")] == [
        ("AHRS_ORIENTATION", 2.0)
    ]


def test_the_pipeline_refusing_a_write_echoes_the_old_value_and_why(served):
    endpoint, peer, _ = served
    send_set(peer, "CF", 0.25)
    _, requests = settle(endpoint, peer, "asked")
    assert len(requests) == 1
    endpoint.parameter_applied("CF", False, "the config file is read-only")
    msgs, _ = settle(endpoint, peer)
    assert [(name_of(m), m.param_value) for m in of_type(msgs, "PARAM_VALUE")] == [
        ("CF", pytest.approx(0.98))
    ]
    assert texts(msgs) == ["the config file is read-only"]


@pytest.mark.parametrize(
    ("name", "value", "kind", "why"),
    [
        ("CF", math.nan, REAL32, None),  # None: the reason the table gives
        ("CF", 1.5, REAL32, None),
        ("INS_GYROFFS_X", -0.75, REAL32, None),
        ("AHRS_ORIENTATION", 2.5, REAL32, None),  # INT32: whole numbers only
        ("SR_MODE", 1.0, INT32, None),  # not one of its values
        ("CF", 0.5, REAL64, "MAV_PARAM_TYPE 10 not supported: REAL32 or int32"),
    ],
)
def test_a_bad_write_keeps_the_value_and_says_why(served, name, value, kind, why):
    endpoint, peer, table = served
    before = table.value(name)
    send_set(peer, name, value, kind)
    msgs, requests = settle(endpoint, peer)
    assert requests == []
    (echo,) = of_type(msgs, "PARAM_VALUE")
    assert name_of(echo) == name
    assert echo.param_value == pytest.approx(before)
    reason = why if why is not None else table.check(name, value)
    assert reason and texts(msgs) == [reason]


def test_an_unknown_name_is_refused_with_a_statustext(served):
    endpoint, peer, _ = served
    send_set(peer, "NO_SUCH_PARAM", 1.0)
    msgs, requests = settle(endpoint, peer)
    assert requests == [] and of_type(msgs, "PARAM_VALUE") == []
    assert texts(msgs) == ["Unknown parameter NO_SUCH_PARAM"]


def test_integer_writes_are_read_in_either_encoding(served):
    endpoint, peer, _ = served
    bytewise = struct.unpack("<f", struct.pack("<i", 7))[0]  # QGroundControl's union
    send_set(peer, "AHRS_ORIENTATION", bytewise, INT32)
    send_set(peer, "SR_MODE", 0.0, INT32)  # unchanged: echoed
    send_set(peer, "SR_MODE", 2.0, INT32)  # MAVProxy / ArduPilot's C cast
    _, requests = settle(endpoint, peer)
    assert [(r.name, r.value) for r in requests] == [("AHRS_ORIENTATION", 7.0), ("SR_MODE", 2.0)]


def test_float32_values_arrive_as_their_decimal(served):
    endpoint, peer, _ = served
    send_set(peer, "EKF_ACC_NOISE", 0.1)
    send_set(peer, "EKF_ACC_NOISE", 0.3)  # the maximum, though float32(0.3) > 0.3
    _, requests = settle(endpoint, peer)
    assert [r.value for r in requests] == [0.1, 0.3]
    assert params.from_float32(float.fromhex("0x1.333334p-2")) == 0.3


def test_writes_and_reads_for_another_system_are_ignored(served):
    endpoint, peer, _ = served
    send_set(peer, "CF", 0.5, target=(7, 1))
    peer.conn.mav.param_request_read_send(1, 42, b"CF", -1)
    peer.conn.mav.param_request_list_send(2, 0)
    msgs, requests = settle(endpoint, peer, ticks=True)
    assert requests == [] and of_type(msgs, "PARAM_VALUE") == []


def test_without_a_table_nothing_is_served(linked):
    endpoint, peer = linked
    peer.conn.mav.param_request_list_send(1, 1)
    send_set(peer, "CF", 0.5)
    msgs, requests = settle(endpoint, peer, ticks=True)
    assert requests == [] and of_type(msgs, "PARAM_VALUE") == []


def test_a_value_the_pipeline_changed_itself_is_announced(peers, endpoints, clock, caplog):
    a, b = peers(), peers()
    endpoint = endpoints(a.bridge_output, b.bridge_output, clock=clock)
    table = make_table()
    endpoint.set_parameters(table)
    table.set_value("INS_GYROFFS_X", 0.125)  # a new gyro calibration, say
    endpoint.parameter_applied("INS_GYROFFS_X", True)
    for peer in (a, b):
        echo = peer.wait_type("PARAM_VALUE")
        assert (name_of(echo), echo.param_value, echo.param_index) == ("INS_GYROFFS_X", 0.125, 0)
    endpoint.parameter_applied("NO_SUCH_PARAM", True)  # a pipeline bug: logged, nothing sent
    assert "NO_SUCH_PARAM" in caplog.text


def test_a_closed_endpoint_takes_reports_without_sending(peers, clock):
    from bridge.mavlink import EndpointSettings, MavlinkEndpoint
    from bridge.records import CalibrationKind, CalibrationProgress, CalibrationState

    peer = peers()
    endpoint = MavlinkEndpoint(EndpointSettings(outputs=(peer.bridge_output,)), clock=clock)
    endpoint.set_parameters(make_table())
    endpoint.parameter_applied("CF", True)
    endpoint.calibration_update(CalibrationProgress(CalibrationKind.GYRO, CalibrationState.FAILED))
    endpoint.tick()
    assert endpoint.poll() == [] and endpoint.stats.packets_sent == 0


def test_a_rebuilt_table_announces_what_changed_and_keeps_the_list_going(linked, clock):
    endpoint, peer = linked
    table = make_table(extra=15)  # 20 parameters: two ticks' worth
    endpoint.set_parameters(table)
    peer.conn.mav.param_request_list_send(1, 1)
    first, _ = settle(endpoint, peer, "first", ticks=True)
    values = {s.name: table.value(s.name) for s in table} | {"INS_GYROFFS_X": 0.25, "P003": -3.0}
    endpoint.set_parameters(ParameterTable(list(table), values))  # a calibration was applied
    clock.now_s = 1.0
    rest, _ = settle(endpoint, peer, "rest", ticks=True)
    got = of_type(first + rest, "PARAM_VALUE")
    # The two changed values at once, then the list goes on from where it was.
    assert [(name_of(m), m.param_value) for m in got[10:12]] == [
        ("INS_GYROFFS_X", 0.25),
        ("P003", -3.0),
    ]
    assert [m.param_index for m in got[:10] + got[12:]] == list(range(20))


def test_a_table_with_other_parameters_restarts_the_list(linked, clock):
    endpoint, peer = linked
    endpoint.set_parameters(make_table(extra=15))
    peer.conn.mav.param_request_list_send(1, 1)
    first, _ = settle(endpoint, peer, "first", ticks=True)
    endpoint.set_parameters(make_table(extra=16))
    clock.now_s = 1.0
    rest, _ = settle(endpoint, peer, "rest", ticks=True)
    got = of_type(first + rest, "PARAM_VALUE")
    assert [m.param_index for m in got] == [*range(10), *range(10)]
    assert {m.param_count for m in got[10:]} == {21}


def test_a_write_the_pipeline_applies_by_rebuilding_the_table_is_echoed_once(served):
    endpoint, peer, table = served
    send_set(peer, "CF", 0.5)
    _, requests = settle(endpoint, peer, "asked")
    assert len(requests) == 1
    values = {s.name: table.value(s.name) for s in table} | {"CF": 0.5}
    endpoint.set_parameters(ParameterTable(list(table), values))  # as the pipeline does
    endpoint.parameter_applied("CF", True)
    msgs, _ = settle(endpoint, peer)
    assert [(name_of(m), m.param_value) for m in of_type(msgs, "PARAM_VALUE")] == [("CF", 0.5)]
