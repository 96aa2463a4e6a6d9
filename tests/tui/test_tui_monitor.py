"""The live monitor in a real (headless) Textual app against a real bridge endpoint."""

from __future__ import annotations

import math
import re
import socket

import pytest
from tui_testkit import (
    ACCEL_MPS2,
    GYRO_DEG_S,
    HEADING_DEG,
    MAG_UT,
    PITCH_DEG,
    POSITION_M,
    RATES_DEG_S,
    ROLL_DEG,
    TEMPERATURE_C,
    VELOCITY_MPS,
    YAW_DEG,
    BridgeThread,
    free_udp_port,
    run,
    screen_text,
    wait_until,
)

from bridge.mavlink import EndpointError
from bridge.mavlink.endpoint import ResetEstimator
from tui.app import MonitorApp, run_monitor
from tui.client import MavlinkClient
from tui.screens.confirm import ConfirmScreen
from tui.settings import ClientSettings
from tui.widgets.attitude import AttitudePanel
from tui.widgets.odometry import PositionReadout
from tui.widgets.rate_table import RateTable
from tui.widgets.readouts import (
    NO_HEARTBEAT_TEXT,
    HealthReadout,
    ImuReadout,
    LinkReadout,
)
from tui.widgets.status_log import StatusLog

SIZE = (120, 40)
NUMBER = re.compile(r"-?\d+\.\d+")


def numbers(text: str, label: str) -> list[float]:
    """The decimal numbers on the line of ``text`` that starts with ``label``."""
    for line in text.splitlines():
        if line.startswith(label):
            return [float(v) for v in NUMBER.findall(line[len(label) :])]
    raise AssertionError(f"no line starting with {label!r} in:\n{text}")


def flat(text: str) -> str:
    """``text`` with every run of whitespace (line wraps included) as one space."""
    return " ".join(text.split())


def line_of(text: str, label: str) -> str:
    return next(line for line in text.splitlines() if line.startswith(label))


def test_monitor_shows_what_the_bridge_publishes():
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port):
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                screen = app.screen
                await wait_until(
                    pilot,
                    lambda: (
                        "HIGHRES_IMU" in screen.query_one(ImuReadout).border_subtitle
                        and "MAG_HDG" in screen.query_one(AttitudePanel).text
                        and "SYS_STATUS" in screen.query_one(HealthReadout).border_subtitle
                        # Each panel refreshes on its own; the link one names the vehicle once
                        # its first HEARTBEAT is in.
                        and "system 1, component 1" in screen.query_one(LinkReadout).text
                    ),
                )
                link = screen.query_one(LinkReadout).text
                health = screen.query_one(HealthReadout).text
                attitude = screen.query_one(AttitudePanel).text
                imu = screen.query_one(ImuReadout).text
                position = screen.query_one(PositionReadout).text

        assert f"connection udpin:127.0.0.1:{port}" in link
        assert "vehicle    system 1, component 1" in link
        assert re.search(r"heartbeat  \d\.\d s ago", link)
        assert "state      ACTIVE" in link

        assert line_of(health, "gyro").split() == ["gyro", "present", "healthy"]
        assert line_of(health, "accel").split() == ["accel", "present", "healthy"]
        assert line_of(health, "mag").split() == ["mag", "present", "UNHEALTHY"]
        assert line_of(health, "AHRS").split() == ["AHRS", "present", "healthy"]
        assert line_of(health, "device link").split() == [
            "device", "link", "frame", "errors", "7", "lost", "samples", "1.25", "%"
        ]  # fmt: skip

        for label, angle, rate in zip(
            ("roll", "pitch", "heading"),
            (ROLL_DEG, PITCH_DEG, YAW_DEG % 360.0),
            RATES_DEG_S,
            strict=True,
        ):
            assert numbers(attitude, label) == pytest.approx([angle, rate], abs=0.006), label
        assert numbers(attitude, "mag hdg") == pytest.approx([HEADING_DEG], abs=0.006)

        accel_norm = math.sqrt(sum(v * v for v in ACCEL_MPS2))
        assert numbers(imu, "accel") == pytest.approx([*ACCEL_MPS2, accel_norm], abs=6e-4)
        assert numbers(imu, "gyro") == pytest.approx(GYRO_DEG_S, abs=0.006)
        mag_norm = math.sqrt(sum(v * v for v in MAG_UT))
        assert numbers(imu, "mag") == pytest.approx([*MAG_UT, mag_norm], abs=0.006)
        assert numbers(imu, "temp") == pytest.approx([TEMPERATURE_C], abs=0.006)

        assert numbers(position, "position NED") == pytest.approx(POSITION_M, abs=6e-4)
        assert numbers(position, "velocity NED") == pytest.approx(VELOCITY_MPS, abs=6e-4)
        assert "unknown (no covariance sent)" in position

    run(scenario())


def test_rates_table_lists_every_stream_with_its_rate():
    """The table shows each type's id, count and the client's measured rate. The rates the
    bridge thread achieves depend on the machine's load (the RateMeter's accuracy has tests of
    its own, and the client test checks the nominal rates without a UI competing for the
    interpreter), so here the shown rate is checked against the client's own measurement of the
    same instant and against what the stream's configuration allows."""

    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port):
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                table = app.screen.query_one(RateTable)

                def rows() -> dict[str, tuple[str, ...]]:
                    return {row[0]: row for row in table.rows_text()}

                await wait_until(
                    pilot,
                    lambda: (
                        int(rows().get("HEARTBEAT", ("", "", "", "0"))[3]) >= 2
                        and int(rows().get("LOCAL_POSITION_NED", ("", "", "", "0"))[3]) >= 10
                    ),
                    timeout_s=4.0,
                )
                await pilot.press("6")  # the messages panel, below the others at this size
                await wait_until(pilot, lambda: "messages (6)" in screen_text(app))
                text = screen_text(app)
                # The table refreshes once a second; shown here from the client's rates of
                # this same moment, so the two can be compared.
                measured = client.snapshot()
                table.show(measured)
                shown = rows()

        configured_hz = {
            "ATTITUDE": ("30", 50.0),
            "ATTITUDE_QUATERNION": ("31", 50.0),
            "HIGHRES_IMU": ("105", 50.0),
            "SCALED_IMU": ("26", 50.0),
            "LOCAL_POSITION_NED": ("32", 10.0),
            "HEARTBEAT": ("0", 1.0),
            "SYS_STATUS": ("1", 1.0),
        }
        for kind, (msg_id, rate_hz) in configured_hz.items():
            _, shown_id, shown_rate, count = shown[kind]
            assert shown_id == msg_id, kind
            assert float(shown_rate) == pytest.approx(measured.rates_hz[kind], abs=0.051), kind
            assert 0.0 < float(shown_rate) <= 1.25 * rate_hz, kind
            assert 2 <= int(count) == measured.counts[kind], kind
        # The clock-driven streams keep their rate under load (a 1 Hz stream is late by a
        # fraction of its period at worst); the sample-driven ones share one schedule.
        for kind in ("HEARTBEAT", "SYS_STATUS"):
            assert float(shown[kind][2]) == pytest.approx(1.0, rel=0.25), kind
        attitude_hz = float(shown["ATTITUDE"][2])
        for kind in ("ATTITUDE_QUATERNION", "HIGHRES_IMU", "SCALED_IMU"):
            assert float(shown[kind][2]) == pytest.approx(attitude_hz, rel=0.1), kind
        assert "RAW_IMU" not in shown  # the hand-made samples carry no raw record
        assert "messages (6)" in text and "ATTITUDE" in text

    run(scenario())


def test_r_resets_the_estimator_and_the_ack_shows_in_the_log():
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port) as bridge:
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                log = app.screen.query_one(StatusLog)
                link = app.screen.query_one(LinkReadout)
                await wait_until(pilot, lambda: "system 1, component 1" in link.text)
                await pilot.press("r")
                await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
                await pilot.press("y")
                await wait_until(pilot, lambda: "reset: COMMAND_ACK ACCEPTED" in flat(log.text))
                await wait_until(pilot, lambda: bridge.requests != [])
                requests = bridge.requests
                footer = screen_text(app).splitlines()[-1]

        assert len(requests) == 1 and isinstance(requests[0], ResetEstimator)
        assert "r Reset est." in footer and "q Quit" in footer

    run(scenario())


def test_statustext_is_logged_in_its_severity_colour():
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port) as bridge:
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                log = app.screen.query_one(StatusLog)
                await wait_until(pilot, lambda: client.snapshot().vehicle is not None)
                bridge.call(lambda e: e.statustext(3, "device lost [serial]"))
                bridge.call(lambda e: e.statustext(4, "drop rate 2 %"))
                await wait_until(pilot, lambda: "drop rate 2 %" in flat(log.text))
                styles = {
                    segment.text.strip(): segment.style
                    for strip in log.lines
                    for segment in strip
                    if segment.text.strip()
                }

        error = styles["device lost [serial]"]
        warning = styles["drop rate 2 %"]
        assert error is not None and error.color is not None and error.color.name == "red"
        assert warning is not None and warning.color is not None
        assert warning.color.name == "yellow"

    run(scenario())


def test_without_a_bridge_the_monitor_says_so_and_r_explains():
    async def scenario() -> None:
        port = free_udp_port()
        app = MonitorApp(f"udpin:127.0.0.1:{port}")
        async with app.run_test(size=SIZE) as pilot:
            await pilot.pause(0.3)
            link = app.screen.query_one(LinkReadout).text
            text = screen_text(app)
            log = app.screen.query_one(StatusLog)
            await pilot.press("r", "y")
            await wait_until(pilot, lambda: "reset: not sent" in flat(log.text))
            imu = app.screen.query_one(ImuReadout).text
        assert NO_HEARTBEAT_TEXT in link
        assert "no bridge heartbeat yet" in flat(text)
        assert "no bridge heartbeat yet, so there is nobody to send it to" in flat(log.text)
        assert imu == "waiting for HIGHRES_IMU"
        assert not app.client.running  # the app made the client and closed it on exit

    run(scenario())


def test_a_lost_bridge_shows_on_the_link_panel():
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url, ClientSettings(heartbeat_timeout_s=0.5)) as client:
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                link = app.screen.query_one(LinkReadout)
                with BridgeThread(port):
                    await wait_until(pilot, lambda: "ACTIVE" in link.text)
                await wait_until(pilot, lambda: "LOST: last one" in link.text)
                assert "last known ACTIVE" in link.text
                log = app.screen.query_one(StatusLog)
                await wait_until(pilot, lambda: "bridge heartbeat lost" in flat(log.text))

    run(scenario())


def test_a_busy_port_is_shown_instead_of_crashing():
    async def scenario() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
            busy.bind(("127.0.0.1", 0))
            port = busy.getsockname()[1]
            app = MonitorApp(f"udpin:127.0.0.1:{port}")
            async with app.run_test(size=SIZE) as pilot:
                await pilot.pause(0.2)
                link = app.screen.query_one(LinkReadout).text
                log = app.screen.query_one(StatusLog).text
        assert "(not open)" in link
        assert "already in use" in flat(log)

    run(scenario())


def test_q_quits():
    async def scenario() -> None:
        port = free_udp_port()
        app = MonitorApp(f"udpin:127.0.0.1:{port}")
        async with app.run_test(size=SIZE) as pilot:
            assert app.is_running
            await pilot.press("q")
            await pilot.pause()
            assert not app.is_running
        assert app.return_code == 0

    run(scenario())


def test_a_client_for_another_url_is_refused():
    client = MavlinkClient("udpin:127.0.0.1:14551")
    with pytest.raises(ValueError, match="14551"):
        MonitorApp("udpin:127.0.0.1:14550", client)


def test_run_monitor_reports_a_bad_connection_before_taking_the_terminal():
    with pytest.raises(EndpointError, match="unknown connection type"):
        run_monitor("udpx:127.0.0.1:14550")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        with pytest.raises(EndpointError, match="already in use"):
            run_monitor(f"udpin:127.0.0.1:{busy.getsockname()[1]}")
