"""The monitor's panels and keys at 80x24 and 160x48 against a real bridge endpoint: every panel
reachable, pause, the plot choice, a rate change that reaches the bridge, the inspector, the
help, reset asked first, and the look of a lost link."""

from __future__ import annotations

import itertools
from typing import Any

import pytest
from textual.geometry import Region
from tui_testkit import (
    BridgeThread,
    free_udp_port,
    make_estimate,
    make_sample,
    run,
    screen_text,
    wait_until,
)

from bridge.mavlink.endpoint import ResetEstimator
from tui.app import MonitorApp
from tui.client import MavlinkClient
from tui.screens.confirm import ConfirmScreen
from tui.screens.help import HelpScreen
from tui.screens.inspector import InspectorScreen
from tui.screens.monitor import PANELS, MonitorScreen
from tui.settings import ClientSettings
from tui.widgets.attitude import AttitudePanel
from tui.widgets.rate_table import RateTable
from tui.widgets.readouts import HealthReadout, ImuReadout, LinkReadout
from tui.widgets.status_log import StatusLog
from tui.widgets.trace_plot import PlotsPanel, TracePlot

SIZES = [(80, 24), (160, 48)]
LONG_WAIT_S = 10.0
"""For what depends on the bridge's rate measurements (a few seconds of window)."""


def flat(text: str) -> str:
    return " ".join(text.split())


def fully_visible(app: Any, widget_id: str) -> bool:
    """The top of the panel and at least 3 of its rows are on the screen."""
    widget = app.screen.query_one(f"#{widget_id}")
    region: Region = widget.region
    screen = app.screen.region
    return region.height >= 3 and screen.contains_region(
        Region(region.x, region.y, region.width, 3)
    )


async def linked(pilot: Any, app: Any) -> None:
    link = app.screen.query_one(LinkReadout)
    await wait_until(pilot, lambda: "system 1, component 1" in link.text)
    imu = app.screen.query_one(ImuReadout)
    await wait_until(
        pilot, lambda: "HIGHRES_IMU" in imu.border_subtitle and "Hz" in imu.border_subtitle
    )


@pytest.mark.parametrize("size", SIZES)
def test_every_panel_is_reachable_with_its_key(size):
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port):
            app = MonitorApp(url, client)
            async with app.run_test(size=size) as pilot:
                await linked(pilot, app)
                for index, (widget_id, _) in enumerate(PANELS):
                    await pilot.press(str(index + 1))
                    await wait_until(pilot, lambda wid=widget_id: fully_visible(app, wid))
                    assert app.focused is app.screen.query_one(f"#{widget_id}")
                text = screen_text(app)
                footer = text.splitlines()[-1]
        assert "? Help" in footer and "space Pause" in footer and "1-7 Panels" in footer
        assert "c Calibrate" in footer and "p Params" in footer
        assert "log: STATUSTEXT" in text

    run(scenario())


def test_a_wide_terminal_shows_every_panel_at_once():
    async def scenario() -> list[str]:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port):
            app = MonitorApp(url, client)
            async with app.run_test(size=(160, 48)) as pilot:
                await linked(pilot, app)

                def hidden() -> list[str]:
                    return [wid for wid, _ in PANELS if not fully_visible(app, wid)]

                await wait_until(pilot, lambda: hidden() == [])
                return hidden()

    assert run(scenario()) == []


def test_pause_freezes_the_values_and_resume_goes_on():
    def moving(t: float):
        return make_sample(t), make_estimate(t, roll_deg=10.0 * t)

    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port, values=moving):
            app = MonitorApp(url, client)
            async with app.run_test(size=(80, 24)) as pilot:
                await linked(pilot, app)
                panel = app.screen.query_one(AttitudePanel)
                await pilot.press("space")
                frozen = panel.text
                assert "PAUSED" in screen_text(app)
                # The client goes on receiving; the screen keeps what it showed.
                count = client.snapshot().counts["ATTITUDE"]
                await wait_until(pilot, lambda: client.snapshot().counts["ATTITUDE"] > count + 20)
                assert panel.text == frozen
                await pilot.press("space")
                await wait_until(pilot, lambda: panel.text != frozen)
                assert "PAUSED" not in screen_text(app)

    run(scenario())


def test_the_plot_choice_hides_and_shows_plots():
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port):
            app = MonitorApp(url, client)
            async with app.run_test(size=(80, 24)) as pilot:
                await linked(pilot, app)
                plots = app.screen.query_one(PlotsPanel)
                assert plots.shown == ["accel", "gyro", "mag", "attitude"]
                await pilot.press("2")
                footer = screen_text(app).splitlines()[-1]
                assert "a Accel" in footer and "m Mag" in footer
                await pilot.press("g", "m")
                assert plots.shown == ["accel", "attitude"]
                text = screen_text(app)
                assert "gyro x" not in text and "accel x" in text
                assert "hidden: gyro mag" in flat(text)
                await pilot.press("g")
                assert plots.shown == ["accel", "gyro", "attitude"]
                accel = app.screen.query_one("#plot-accel", TracePlot)
                await wait_until(pilot, lambda: accel.series.latest is not None)
                assert accel.series.latest == pytest.approx((0.5, -0.25, -9.8), abs=1e-6)

    run(scenario())


def test_a_rate_change_from_the_table_reaches_the_bridge():
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port):
            app = MonitorApp(url, client)
            async with app.run_test(size=(80, 24)) as pilot:
                await linked(pilot, app)
                await pilot.press("6")
                table = app.screen.query_one(RateTable)
                await wait_until(pilot, lambda: "ODOMETRY" in [r[0] for r in table.rows_text()])
                row = [r[0] for r in table.rows_text()].index("ODOMETRY")
                table.move_cursor(row=row)
                assert table.chosen_kind == "ODOMETRY"
                await pilot.press("e")
                for key in "2":
                    await pilot.press(key)
                await pilot.press("enter")
                log = app.screen.query_one(StatusLog)
                await wait_until(
                    pilot,
                    lambda: "rate ODOMETRY 2 Hz: COMMAND_ACK ACCEPTED" in flat(log.text),
                )
                # The bridge sends it at 2 Hz now (it was 10): the measured rate follows.
                await wait_until(
                    pilot,
                    lambda: client.snapshot().rates_hz.get("ODOMETRY", 99.0) < 3.0,
                    timeout_s=LONG_WAIT_S,
                )
                await pilot.press("plus")  # 2 -> 5 Hz
                await wait_until(
                    pilot,
                    lambda: "rate ODOMETRY 5 Hz: COMMAND_ACK ACCEPTED" in flat(log.text),
                )
                assert app.focused is table

    run(scenario())


def test_a_typed_rate_that_is_not_a_rate_is_refused_in_words():
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port):
            app = MonitorApp(url, client)
            async with app.run_test(size=(80, 24)) as pilot:
                await linked(pilot, app)
                await pilot.press("6")
                table = app.screen.query_one(RateTable)
                await wait_until(pilot, lambda: table.row_count > 0)
                await pilot.press("e", "f", "a", "s", "t", "enter")
                await pilot.pause(0.2)
                messages = [n.message for n in app._notifications]
                await pilot.press("escape")
                assert app.focused is table
        assert any("'fast' is not a rate" in m for m in messages)

    run(scenario())


def test_the_inspector_shows_every_field_of_the_chosen_message():
    async def scenario() -> str:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port):
            app = MonitorApp(url, client)
            async with app.run_test(size=(80, 24)) as pilot:
                await linked(pilot, app)
                await pilot.press("6")
                table = app.screen.query_one(RateTable)
                await wait_until(pilot, lambda: "HIGHRES_IMU" in [r[0] for r in table.rows_text()])
                table.move_cursor(row=[r[0] for r in table.rows_text()].index("HIGHRES_IMU"))
                await pilot.press("enter")
                await wait_until(pilot, lambda: isinstance(app.screen, InspectorScreen))
                inspector = app.screen
                assert isinstance(inspector, InspectorScreen)
                await wait_until(pilot, lambda: "xacc" in inspector.text)
                text = inspector.text
                await pilot.press("escape")
                assert isinstance(app.screen, MonitorScreen)
                return text

    text = run(scenario())
    assert text.startswith("HIGHRES_IMU (id 105) from system 1, component 1")
    from pymavlink.dialects.v20 import all as dialect

    for field in dialect.MAVLink_highres_imu_message.fieldnames:
        assert any(line.startswith(field + " ") for line in text.splitlines()), field
    xacc = next(line for line in text.splitlines() if line.startswith("xacc "))
    assert xacc.split()[1:] == ["0.5", "m/s/s"]


def test_question_mark_lists_the_keys():
    async def scenario() -> str:
        port = free_udp_port()
        app = MonitorApp(f"udpin:127.0.0.1:{port}")
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("question_mark")
            await wait_until(pilot, lambda: isinstance(app.screen, HelpScreen))
            help_screen = app.screen
            assert isinstance(help_screen, HelpScreen)
            text = help_screen.text
            await pilot.press("escape")
            assert isinstance(app.screen, MonitorScreen)
            return text

    text = run(scenario())
    for key, what in (
        ("?", "Help"),
        ("space", "Pause"),
        ("r", "Reset est."),
        ("a", "Accel"),
        ("t", "Attitude"),
        ("+", "Rate +"),
        ("e", "Type rate"),
        ("i", "Inspect"),
        ("q", "Quit"),
        ("^q", "Quit"),
        ("c", "Calibrate"),
        ("p", "Params"),
    ):
        assert any(line.split()[:1] == [key] and what in line for line in text.splitlines()), key
    for _, name in PANELS:
        assert name in text


def test_r_asks_first_and_only_yes_resets():
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port) as bridge:
            app = MonitorApp(url, client)
            async with app.run_test(size=(80, 24)) as pilot:
                await linked(pilot, app)
                await pilot.press("r")
                await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
                assert "Reset the estimator?" in flat(screen_text(app))
                await pilot.press("n")
                await wait_until(pilot, lambda: isinstance(app.screen, MonitorScreen))
                log = app.screen.query_one(StatusLog)
                await pilot.pause(0.3)
                assert bridge.requests == []
                assert "reset:" not in log.text
                await pilot.press("r")
                await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
                await pilot.press("y")
                await wait_until(pilot, lambda: "reset: COMMAND_ACK ACCEPTED" in flat(log.text))
                await wait_until(pilot, lambda: bridge.requests != [])
                assert [type(r) for r in bridge.requests] == [ResetEstimator]

    run(scenario())


@pytest.mark.parametrize("size", SIZES)
def test_a_lost_link_makes_every_value_stale(size):
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url, ClientSettings(heartbeat_timeout_s=0.5)) as client:
            app = MonitorApp(url, client)
            async with app.run_test(size=size) as pilot:
                text = screen_text(app)
                assert "waiting for heartbeat" in text
                with BridgeThread(port):
                    await linked(pilot, app)
                    health = app.screen.query_one(HealthReadout)
                    await wait_until(pilot, lambda: "healthy" in health.text)
                await wait_until(pilot, lambda: client.snapshot().link_state == "lost")
                await wait_until(pilot, lambda: "LINK LOST" in screen_text(app))
                screen = app.screen
                await wait_until(pilot, lambda: "STALE" in health.border_subtitle)
                link = screen.query_one(LinkReadout).text
                imu = screen.query_one(ImuReadout)
                assert "ACTIVE" not in link.replace("last known ACTIVE", "")
                assert "present  healthy" not in health.text
                assert "unknown  was healthy" in health.text
                assert "STALE" in imu.border_subtitle
                assert "STALE" in screen.query_one(AttitudePanel).border_subtitle
                struck = [
                    seg.style
                    for strip in imu.render_lines(Region(0, 0, *imu.size))
                    for seg in strip
                    if "9.800" in seg.text
                ]
                assert struck and all(s is not None and s.strike for s in struck)
                await pilot.press("2")
                assert "STALE" in screen_text(app)

    run(scenario())


def test_roll_through_180_degrees_plots_without_a_jump():
    def rolling(t: float):
        # Roll turns through +-180 deg at 60 deg/s, starting at 150 deg.
        roll = (150.0 + 60.0 * t + 180.0) % 360.0 - 180.0
        return make_sample(t), make_estimate(t, roll_deg=roll)

    async def scenario() -> list[float]:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port, values=rolling):
            app = MonitorApp(url, client)
            async with app.run_test(size=(80, 24)) as pilot:
                plot = app.screen.query_one("#plot-attitude", TracePlot)
                await wait_until(
                    pilot,
                    lambda: len(plot.series.values[0]) > 5 and max(plot.series.values[0]) > 200,
                    timeout_s=LONG_WAIT_S,
                )
                return list(plot.series.values[0])

    roll = run(scenario())
    steps = [b - a for a, b in itertools.pairwise(roll)]
    # No wrap from +180 to -180 (a step of about -360 deg). The plot's points are the UI's
    # refreshes: on a loaded machine one may come a second late (60 deg of roll), so the
    # bound is half a turn, which any wrap exceeds.
    assert all(abs(step) < 180.0 for step in steps), steps
    assert all(step > 0 for step in steps)  # a steady turn
